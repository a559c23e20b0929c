"""A plain 3 ms leg-length PD with a static gravity feed-forward: the plant's test rig.

Not one of the paper's controllers (see :mod:`.controllers`): it reads the TRUE leg
lengths and velocities at each sample ``t_k`` and holds the force until ``t_{k+1}``,
so the plant can be exercised and benchmarked without the sensing chain.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from .geometry import PlatformGeometry
from .kinematics import fast_kinematics
from .sampled import SAMPLE_PERIOD


_ZEROS6 = np.zeros(6)


class SampledLegPD(LeafSystem):
    """``f_k = f0 + kp (l_d(t_k) - l(t_k)) + kd (ldot_d(t_k) - ldot(t_k))``, held (ZOH).

    Inputs ``leg_lengths`` and ``leg_velocities`` (6 each, the plant truth); output
    ``force`` (6, N). ``pose_reference(t) -> (q_d, qdot_d)`` gives the task-space
    reference, mapped to the legs by inverse kinematics and the Jacobian. The default kd
    keeps the rod's axial mode against the bushing stable at 3 ms even with friction off
    (4000 N s/m is not).
    """

    def __init__(self, geometry: PlatformGeometry, pose_reference, kp: float = 2.0e5,
                 kd: float = 2.0e3, feedforward=None, period: float = SAMPLE_PERIOD):
        super().__init__()
        self._g, self._reference = geometry, pose_reference
        self._kinematics = fast_kinematics(geometry)
        self._kp, self._kd = kp, kd
        self._f0 = np.zeros(6) if feedforward is None else np.asarray(feedforward, float)
        self._limit = geometry.cylinder.effort_limit
        self.DeclareVectorInputPort("leg_lengths", 6)
        self.DeclareVectorInputPort("leg_velocities", 6)
        state = self.DeclareDiscreteState(BasicVector(self._f0.copy()))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("force", state)

    def _update(self, context, discrete_state):
        q_d, qdot_d = self._reference(context.get_time())
        l_d, J_d = self._kinematics.residual_and_jacobian(q_d, _ZEROS6)
        ldot_d = J_d @ qdot_d
        e = l_d - self.get_input_port(0).Eval(context)
        edot = ldot_d - self.get_input_port(1).Eval(context)
        f = np.clip(self._f0 + self._kp * e + self._kd * edot, -self._limit, self._limit)
        discrete_state.get_mutable_vector(0).SetFromVector(f)


def sinusoidal_pose_reference(geometry: PlatformGeometry, amplitude, frequency_hz):
    """q_d(t) = home + amplitude sin(2 pi f t) per axis (amplitude in m and rad)."""
    amplitude = np.asarray(amplitude, dtype=float)
    w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)
    home = geometry.home_pose

    def reference(t):
        return home + amplitude * np.sin(w * t), amplitude * w * np.cos(w * t)

    return reference
