"""The digital layer: the 3 ms control computer of paper Sec. 4.

The command generator and its terms (steps, ramps, waypoints, chirps, multisines), the
alpha-beta-gamma trackers, the pose estimator, the gains and
their checks, the four controllers and the safety supervisor. It sees only what a real
controller sees (the encoders, its own estimate and command) and never imports
:mod:`stewart_drake.hardware`: what is derived from the plant (the legs' model of
``controller.nominal_model: plate_and_legs``, the supervisor's leg terms) is computed by the
loop's assembly (:mod:`stewart_drake.experiments.closed_loop`) and passed in.
"""
