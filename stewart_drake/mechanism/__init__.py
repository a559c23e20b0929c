"""The mechanism layer: the platform as mathematics, with no simulation engine.

The geometry of paper Table 1 (the one source of truth), the rotations and the inverse
and forward kinematics of Sec. 2, the plate's nominal model of Eq. 1, the cylinders'
friction law, the workspace (reachability, singularity, force capability) and kinematic
calibration (identification and pose design, docs/calibration.md). Both the simulated rig
(:mod:`stewart_drake.hardware`) and the 3 ms computer (:mod:`stewart_drake.digital`) build
on it.
"""
