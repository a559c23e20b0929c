"""A reference filter for a pose asked for by a person: rate-, acceleration- and
jerk-limited, so that the task-space laws get a twice-differentiable reference (Eq. 13
needs ``qddot_d``).

Per task axis, every 3 ms sample, from the request ``r`` and the state ``(q, v, a)``::

    v* = clip(w (r - q), +-v_max)           the speed toward the request
    a* = clip(3 w (v* - v), +-a_max)        the acceleration toward that speed
    j  = clip(9 w (a* - a), +-j_max)        the jerk toward that acceleration

held for the sample and integrated exactly (``q += v T + a T^2/2 + j T^3/6``, ...): ``q`` is
piecewise cubic in time with continuous velocity and acceleration. Unsaturated, the three
cascaded first-order loops (each three times faster than the one outside it) make ``q``
follow ``r`` with a lag of about ``1 / w`` (the triple pole ``(s + 3 w)^3``) and no
overshoot for a step (2e-6 of it, from holding the jerk over the sample); saturated, at
``v_max``, ``a_max`` and ``j_max``. The filter is stable for ``9 w T < 1`` (checked).

Output ``reference`` (18): ``[q_d, qdot_d, qddot_d]`` as :class:`.commands.TaskSpaceCommand`
gives it (SI: m, rad; per s, per s^2).
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from stewart_drake.framework.errors import require
from stewart_drake.framework.sampled import SAMPLE_PERIOD

#: The cascade's gains: the velocity loop 3 w, the acceleration loop 9 w.
VELOCITY_RATIO, ACCELERATION_RATIO = 3.0, 9.0


@dataclass
class ReferenceFilterConfig:
    """``bandwidth`` (Hz: w = 2 pi bandwidth) and the limits per task axis
    ``[x, y, z, roll, pitch, yaw]`` (m and rad per s, s^2, s^3)."""

    bandwidth: float = 2.0
    max_speed: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.05, 0.5, 0.5, 0.5])
    max_acceleration: list[float] = field(default_factory=lambda: [0.5, 0.5, 0.5, 5.0, 5.0, 5.0])
    max_jerk: list[float] = field(default_factory=lambda: [20.0, 20.0, 20.0, 200.0, 200.0, 200.0])

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.bandwidth

    def validate(self, prefix: str = "teleop.filter", period: float = SAMPLE_PERIOD) -> None:
        highest = 1.0 / (ACCELERATION_RATIO * 2.0 * math.pi * period)
        require(
            isinstance(self.bandwidth, (int, float))
            and math.isfinite(self.bandwidth)
            and 0 < self.bandwidth < highest,
            f"{prefix}.bandwidth",
            self.bandwidth,
            f"(0, {highest:.3g}) Hz (the cascade is stable for 9 w T < 1 at T = {period} s)",
        )
        for name in ("max_speed", "max_acceleration", "max_jerk"):
            values = getattr(self, name)
            require(
                len(values) == 6 and all(math.isfinite(v) and v > 0 for v in values),
                f"{prefix}.{name}",
                values,
                "6 positive values (x, y, z in m; roll, pitch, yaw in rad; per s^n)",
            )


def filter_step(state: np.ndarray, request: np.ndarray, config: ReferenceFilterConfig, period):
    """The next ``[q, v, a]`` (18) from ``state`` toward ``request`` (6): one sample."""
    q, v, a = state[0:6], state[6:12], state[12:18]
    w = config.omega
    v_star = np.clip(w * (request - q), -np.asarray(config.max_speed), config.max_speed)
    a_star = np.clip(
        VELOCITY_RATIO * w * (v_star - v),
        -np.asarray(config.max_acceleration),
        config.max_acceleration,
    )
    j = np.clip(
        ACCELERATION_RATIO * w * (a_star - a), -np.asarray(config.max_jerk), config.max_jerk
    )
    T = period
    return np.concatenate(
        (
            q + v * T + a * T**2 / 2 + j * T**3 / 6,
            v + a * T + j * T**2 / 2,
            a + j * T,
        )
    )


class ReferenceFilter(LeafSystem):
    """Input ``pose_request`` (6), output ``reference`` (18), a periodic discrete update
    every ``period`` at ``offset`` (see the module docstring); starts at rest at
    ``initial_pose``."""

    def __init__(
        self,
        config: ReferenceFilterConfig,
        initial_pose,
        *,
        period: float = SAMPLE_PERIOD,
        offset: float = 0.0,
    ):
        super().__init__()
        config.validate(period=period)
        self.config, self.period = config, float(period)
        initial = np.concatenate((np.asarray(initial_pose, dtype=float), np.zeros(12)))
        self._state = self.DeclareDiscreteState(BasicVector(initial))
        self._request = self.DeclareVectorInputPort("pose_request", 6)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, float(offset), self._update)
        self.DeclareStateOutputPort("reference", self._state)

    def _update(self, context, discrete_state) -> None:
        state = context.get_discrete_state(self._state).get_value()
        request = self._request.Eval(context)
        discrete_state.set_value(
            self._state, filter_step(state, request, self.config, self.period)
        )

    def set_pose(self, context, q) -> None:
        """At rest at ``q``."""
        context.get_mutable_discrete_state(self._state).SetFromVector(
            np.concatenate((np.asarray(q, dtype=float), np.zeros(12)))
        )
