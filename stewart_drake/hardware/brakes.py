"""The cylinders' holding brakes: what holds the platform when the drives are off
(docs/supervisor.md, "Reactions").

An electric cylinder that carries a vertical load has a spring-applied holding brake on its
motor: it engages when the drive is disabled (safe torque off with safe brake control), and
is released by the drive. Without it an unpowered hexapod is held by nothing but its
cylinders' friction, and a plant without friction collapses sideways (the legs turn on
their joints until the plate passes below the base: this model has no joint-angle limits).
The supervisor engages the brakes whenever it sends no force (``forces_off``, and at the end
of a controlled stop); the rig's ``brake_command`` input (0 released, 1 engaged) carries it.

A brake is dry friction on the motor shaft, seen along the leg: the LuGre law of
:mod:`stewart_drake.mechanism.friction` at a Coulomb level of ``holding_force`` while
engaged (no Stribeck, no viscous part, a constant bristle damping), with its own bristle
state per cylinder::

    g = e F_hold                                  e: the brake command, 0 or 1
    dz/dt = e lambda (z_ss - z) - (1 - e) r z     lambda = min(sigma |v| / g, r)
    f = -e (sigma z + c dz/dt)                    z_ss = sign(v) g / sigma

Engaged at rest it is a stiff damped spring (``stiffness``, ``damping``: the rod stops within
micrometres); sliding (a load beyond ``holding_force``) it yields at that force. Released,
its force is zero and its state relaxes at ``release_rate``.
"""

import math
from dataclasses import dataclass

from stewart_drake.framework.errors import require
from stewart_drake.mechanism.force_laws import LegForceLaw

#: A Coulomb level below this (N) counts as none (no division by zero when released).
TINY_FORCE = 1e-9


@dataclass
class BrakeConfig:
    """The holding brakes (N, N/m, N s/m, 1/s)."""

    enabled: bool = True
    holding_force: float = 2670.0  # N along the leg: sized for the cylinder's rated force
    # N/m, the brake, coupling and screw while it holds: the rod and rotor (4.75 kg) on it
    # at 918 rad/s, which the discrete plant's explicit laws take at steps up to 1.35 ms
    # (plant.discrete_time_step = 1 ms included; hardware/integration.py)
    stiffness: float = 4e6
    damping: float = 4.36e3  # N s/m: damping ratio 0.5 with the rod and rotor
    release_rate: float = 2000.0  # 1/s, also the cap of the sliding relaxation rate

    def __post_init__(self):
        self.validate()

    def validate(self, prefix: str = "brakes") -> None:
        require(isinstance(self.enabled, bool), f"{prefix}.enabled", self.enabled, "true or false")
        for name, lo, hi, unit in (
            ("holding_force", 0.0, 1e5, "N"),
            ("stiffness", 1e3, 1e9, "N/m"),
            ("damping", 0.0, 1e6, "N s/m"),
            ("release_rate", 1.0, 1e6, "1/s"),
        ):
            value = getattr(self, name)
            require(
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
                and lo <= value <= hi,
                f"{prefix}.{name}",
                value,
                f"[{lo:g}, {hi:g}] {unit}",
            )


class HoldingBrakeLaw(LegForceLaw):
    """The law of the module docstring, one state per cylinder; its one input (the brake
    command, bound by :meth:`bind_inputs`) is shared by the six cylinders."""

    num_states = 1
    num_inputs = 1

    def __init__(self, config: BrakeConfig):
        config.validate()
        self.config = config
        self.engaged = 0.0

    def bind_inputs(self, inputs) -> None:
        """The command's variable (a symbolic one in a force element, a number in numpy)."""
        self.engaged = inputs[0]

    def _terms(self, z, v, m):
        c, e = self.config, self.engaged
        g = e * c.holding_force
        rate = m.minimum(c.stiffness * abs(v) / m.maximum(g, TINY_FORCE), c.release_rate)
        steady = m.where(v >= 0.0, g, -g) / c.stiffness
        return e, rate, steady

    def rates(self, i, z, l, v, m):
        c = self.config
        e, rate, steady = self._terms(z, v, m)
        return [e * rate * (steady - z[0]) - (1.0 - e) * c.release_rate * z[0]]

    def next_states(self, i, z, l, v, m, h):
        """Exact for a velocity and a command held over the step."""
        c = self.config
        e, rate, steady = self._terms(z, v, m)
        held = steady + (z[0] - steady) * m.exp(-rate * h)
        return [e * held + (1.0 - e) * z[0] * m.exp(-c.release_rate * h)]

    def force(self, i, z, l, v, m):
        c = self.config
        e = self.engaged
        zdot = self.rates(i, z, l, v, m)[0]
        return -e * (c.stiffness * z[0] + c.damping * zdot)
