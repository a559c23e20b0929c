"""A safety supervisor in the 3 ms loop, between the controller and the cylinders
(docs/supervisor.md).

:class:`Supervisor` sees only what the real controller sees: the encoder readings, the
estimator's outputs (``q_hat``, ``fk_status``), the command and the controller's force and
saturation flags, plus the force it sent itself. Never the plant's truth. Every sample it
runs the detectors of :data:`FAULTS` (in that order; the first that trips is reported):

==========================  ==========================================================
``encoder_not_finite``      a reading NaN/inf for ``max_invalid_samples`` samples in a row
``encoder_out_of_stroke``   a reading beyond the stroke by more than an end stop can
                            yield under the full force (``effort_limit / stiffness``)
``encoder_jump``            ``|l_k - 2 l_{k-1} + l_{k-2}|`` above what the full force can
                            do in one sample, ``a_max T^2`` (+ the encoder's noise)
``encoder_frozen``          a reading bit-identical for ``frozen_samples`` samples while
                            the force sent beyond the static load exceeds the breakaway
                            friction (+ ``frozen_force_margin``): the leg had to move
``lengths_inconsistent``    FK did not converge and its residual stays above
                            ``closure_residual``: a set of lengths no pose closes
``fk_failures``             FK failed ``max_fk_failures`` samples in a row
``estimator_coasting``      the estimator coasted on its prediction (no FK update) for
                            longer than ``max_coast_time``
``tracking_envelope``       ``|q_hat - q_d|`` beyond ``tracking_envelope`` on an axis
``force_saturated``         a cylinder saturated for longer than ``max_saturation_time``
``cylinder_not_following``  the force a cylinder delivers, seen through the plate's
                            motion, differs from the one sent by more than the plant the
                            supervisor allows for explains (the friction within
                            ``friction_range`` of the controller's identified values, an
                            unknown payload up to ``unknown_payload_mass``) +
                            ``follow_force_margin`` (averaged over ``follow_time``, for
                            half of ``follow_time`` in a row); that cylinder gets no force
                            during the stop
``controller_output_invalid``  the controller's force not finite (``max_invalid_outputs``
                            samples in a row), or stale: bit-identical on every cylinder it
                            does not saturate while its inputs change
                            (``stale_output_samples`` in a row)
``force_chattering``        a cylinder saturated on more than ``max_saturated_fraction``
                            of its samples, averaged over ``saturation_window``
==========================  ==========================================================

On the first fault the supervisor latches it and reacts (``reaction``; for
``cylinder_not_following``, ``actuator_reaction``, by default ``forces_off``: the stop's
forces would pass through the same broken amplifier):

* ``controlled_stop``: HOLD the leg lengths read at detection (a bad encoder's leg: the
  length of the pose fitted to the good encoders, with the last good pose as prior) with a
  leg-space PD of ``hold_bandwidth`` (critically damped on the legs' apparent mass) plus the
  nominal plate weight, for ``hold_time``; then LOWER the set points at ``lower_speed`` to
  the bottom of the stroke; then RAMP the forces to zero over ``ramp_time``: STOPPED, the
  plate resting on the end stops. The pose fitted to the good encoders keeps the hold
  pose in the directions only the bad ones measured (the fit's prior is the estimate of
  30 ms before the detection), so a bad encoder's leg is servoed on its fitted length.
* ``forces_off``: every force zero from the detection on (OFF).

Outputs ``force`` (6, N), ``force_residual`` (6, N, the averaged residual of
:meth:`Supervisor.force_residual`), ``brake`` (1: the cylinders' holding brakes engaged,
while it sends no force: forces off, or stopped) and ``status`` (4): ``[state, fault code,
leg (-1: none or not one leg), fault time (s, -1: none)]`` with the state and code numbering of
:data:`STATES` and :data:`FAULTS` (code 0: no fault). Thresholds not set in the scenario
are derived from the geometry, the cylinders and the encoders in :func:`supervisor_limits`
(one source of truth; docs/supervisor.md gives the numbers): the supervisor knows what the
controller knows (the nominal geometry, the controller's identified friction, the legs'
model of the nominal geometry), and allows for what the controller's model leaves out
(``friction_range``, ``unknown_payload_mass``) rather than calling it a drive fault.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from stewart_drake.digital.supervisor_kernel import (
    ENCODER_FAULTS,
    FAULTS,
    PRIOR_DELAY,
    SUPERVISOR_OUTPUTS,
    SUPERVISOR_PARAMETERS,
    SUPERVISOR_STATE,
    supervisor_detect,
    supervisor_force_residual,
    supervisor_normal_step,
    supervisor_residual_band,
)
from stewart_drake.framework.errors import require
from stewart_drake.framework.sampled import SAMPLE_PERIOD, SampledSystem
from stewart_drake.mechanism.friction import FrictionConfig
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import fast_kinematics, jacobian
from stewart_drake.mechanism.nominal_model import GRAVITY, NominalPlateModel

__all__ = [
    "ENCODER_FAULTS",
    "FAULTS",
    "REACTIONS",
    "STATES",
    "STOP_REQUESTS",
    "Supervisor",
    "SupervisorConfig",
    "SupervisorLimits",
    "describe_status",
    "fault_code",
    "fault_name",
    "supervisor_limits",
]

STATES = ("normal", "hold", "lower", "ramp", "stopped", "off")
REACTIONS = ("controlled_stop", "forces_off")
NORMAL, HOLD, LOWER, RAMP, STOPPED, OFF = range(6)
#: Input ports and sizes.
INPUTS = (
    ("measured_lengths", 6),
    ("q_hat", 6),
    ("qdot_hat", 6),
    ("qddot_hat", 6),
    ("fk_status", 3),
    ("reference", 18),
    ("force", 6),
    ("saturated", 6),
)


#: Stops asked for from outside the detectors (:meth:`Supervisor.request_stop`), coded
#: after :data:`FAULTS`: an operator's Stop button, the controller's status stream gone
#: stale.
STOP_REQUESTS = ("stop_requested", "status_stale")
_CODES = FAULTS + STOP_REQUESTS


def fault_code(name: str) -> int:
    return _CODES.index(name) + 1


def fault_name(code) -> str:
    code = int(code)
    return _CODES[code - 1] if 1 <= code <= len(_CODES) else "none"


@dataclass
class SupervisorConfig:
    """The scenario's ``supervisor:`` section (s, m, rad, N, Hz). Defaults never trip on
    the paper's experiments (tests/test_supervisor.py, docs/supervisor.md)."""

    enabled: bool = True
    reaction: str = "controlled_stop"  # or "forces_off"
    # for a cylinder that does not follow its force: the stop's forces would go through
    # the same broken amplifier (a reversed or delayed one destabilises the hold)
    actuator_reaction: str = "forces_off"
    max_invalid_samples: int = 3
    max_fk_failures: int = 3
    max_coast_time: float = 0.015  # s
    closure_residual: float = 1e-3  # m
    frozen_samples: int = 5
    # N, over the highest breakaway allowed (friction_range) and the payload's half-width,
    # beyond the resting load: a net 10 N moves a leg of 38 kg apparent mass by 12 encoder
    # counts within frozen_samples (15 ms)
    frozen_force_margin: float = 10.0
    tracking_envelope: list[float] = field(
        default_factory=lambda: [0.01, 0.01, 0.01, 0.05, 0.05, 0.05]
    )  # m, rad
    max_saturation_time: float = 0.1  # s
    follow_force_margin: float = 30.0  # N, over the band, on the averaged force residual
    follow_time: float = 0.06  # s
    # What the controller's model leaves out, allowed for by the residual and frozen
    # detectors (docs/supervisor.md): each cylinder's friction between these multiples of
    # the controller's identified values (its feed-forward's friction: Coulomb, viscous,
    # breakaway), and a payload the controller does not know, up to this mass with its
    # centre of mass within unknown_payload_offset of the plate's axis and
    # unknown_payload_height above it.
    friction_range: list[float] = field(default_factory=lambda: [0.0, 1.25])
    unknown_payload_mass: float = 0.0  # kg: none unless the scenario declares one
    unknown_payload_offset: float = 0.03  # m
    unknown_payload_height: float = 0.15  # m
    # The controller's output: not finite, or stale (bit-identical while its inputs change)
    max_invalid_outputs: int = 1  # samples
    stale_output_samples: int = 2  # samples
    # Chattering saturation: the saturated fraction of each cylinder's samples, averaged
    # over saturation_window (exponentially)
    saturation_window: float = 0.5  # s
    max_saturated_fraction: float = 0.25
    hold_time: float = 0.5  # s
    hold_bandwidth: float = 5.0  # Hz
    lower_speed: float = 0.05  # m/s
    ramp_time: float = 0.2  # s

    def __post_init__(self):
        self.validate()

    def validate(self, prefix: str = "supervisor") -> None:
        require(isinstance(self.enabled, bool), f"{prefix}.enabled", self.enabled, "true or false")
        for name in ("reaction", "actuator_reaction"):
            require(
                getattr(self, name) in REACTIONS,
                f"{prefix}.{name}",
                getattr(self, name),
                f"one of {', '.join(REACTIONS)}",
            )
        for name, lo, hi in (
            ("max_invalid_samples", 1, 10),
            ("max_fk_failures", 1, 10),
            ("frozen_samples", 2, 10),
            ("max_invalid_outputs", 1, 10),
            ("stale_output_samples", 1, 10),
        ):
            value = getattr(self, name)
            require(
                isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi,
                f"{prefix}.{name}",
                value,
                f"an integer in [{lo}, {hi}] samples (at most 30 ms)",
            )
        for name, lo, hi, unit in (
            ("max_coast_time", 0.003, 0.03, "s"),
            ("closure_residual", 1e-6, 0.05, "m"),
            ("frozen_force_margin", 0.0, 2670.0, "N"),
            ("max_saturation_time", 0.003, 10.0, "s"),
            ("follow_force_margin", 0.0, 2670.0, "N"),
            ("follow_time", 0.006, 1.0, "s"),
            ("hold_time", 0.0, 3600.0, "s"),
            ("hold_bandwidth", 0.5, 20.0, "Hz"),
            ("lower_speed", 1e-3, 0.5, "m/s"),
            ("ramp_time", 0.003, 10.0, "s"),
            ("unknown_payload_mass", 0.0, 200.0, "kg"),
            ("unknown_payload_offset", 0.0, 0.2, "m"),
            ("unknown_payload_height", 0.0, 0.5, "m"),
            ("saturation_window", 0.006, 10.0, "s"),
            ("max_saturated_fraction", 0.01, 1.0, ""),
        ):
            value = getattr(self, name)
            require(
                _real(value) and lo <= value <= hi,
                f"{prefix}.{name}",
                value,
                f"[{lo:g}, {hi:g}] {unit}",
            )
        _check_lists(self, prefix)


def _real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_lists(config: SupervisorConfig, prefix: str) -> None:
    """The list fields of :class:`SupervisorConfig`: ``friction_range``,
    ``tracking_envelope``."""
    band = config.friction_range
    require(
        isinstance(band, list)
        and len(band) == 2
        and all(_real(v) for v in band)
        and 0.0 <= band[0] <= 1.0 <= band[1] <= 5.0,
        f"{prefix}.friction_range",
        band,
        "[low, high] with 0 <= low <= 1 <= high <= 5 (multiples of the controller's "
        "identified friction)",
    )
    env = config.tracking_envelope
    require(
        isinstance(env, list) and len(env) == 6 and all(_real(v) and v > 0 for v in env),
        f"{prefix}.tracking_envelope",
        env,
        "6 positive numbers [m, m, m, rad, rad, rad]",
    )


@dataclass
class SupervisorLimits:
    """The numbers the detectors and the stop use, derived by :func:`supervisor_limits`."""

    stroke: tuple  # (l_min, l_max) of the mechanism, m
    stroke_margin: float  # m, a reading beyond the stroke by more is implausible
    jump_limit: float  # m, bound on the second difference of a reading
    static_force: np.ndarray  # N (6), the nominal plate weight on each leg at home
    breakaway: np.ndarray  # N (6), nominal static friction of each cylinder
    leg_mass: np.ndarray  # kg (6), apparent mass of each leg at home (plate + legs)
    kp: np.ndarray  # N/m (6), hold PD
    kd: np.ndarray  # N s/m (6)
    force_limit: float  # N
    max_acceleration: float  # m/s^2, a_max behind jump_limit
    leg_inertia: np.ndarray  # 6x6, the legs' task-space inertia at home
    leg_gravity: np.ndarray  # (6,), the legs' generalized weight at home
    coulomb: np.ndarray  # N (6), the controller's identified friction
    viscous: np.ndarray  # N s/m (6)
    sign_velocity: float  # m/s, smoothing of the nominal friction's sign
    friction_range: tuple = (1.0, 1.0)  # the plant's friction / the identified, allowed
    resting_load: np.ndarray = None  # N (6), plate, legs and half the payload at home
    payload_centre: np.ndarray = None  # N (6), half the unknown payload's weight per leg
    payload_half_width: np.ndarray = None  # N (6), the rest of it, either way


def supervisor_limits(
    geometry: PlatformGeometry,
    config: SupervisorConfig,
    *,
    legs_inertia=None,
    legs_gravity=None,
    sensor_resolution: float = 2.5e-6,
    sensor_noise_std: float = 2e-6,
    end_stop_stiffness: float = 1e6,
    friction: FrictionConfig | None = None,
    period: float = SAMPLE_PERIOD,
    sign_velocity: float = 1e-3,
) -> SupervisorLimits:
    """Thresholds from the geometry, cylinders, encoders and stops (docs/supervisor.md).

    ``legs_inertia`` (6x6) and ``legs_gravity`` (6): the legs' task-space inertia and
    weight at home, which the plate's nominal model leaves out; the loop's assembly derives
    them from the plant's model (:mod:`stewart_drake.experiments.closed_loop`); None: the
    plate alone.

    * ``a_max``: the largest leg acceleration all six forces at ``effort_limit`` can give,
      ``max_i sum_j |(J M^-1 J^T)_ij| f_max + g``, with ``M`` the plate's (Eq. 1) plus the
      legs' inertia at home; ``jump_limit = a_max T^2 + 4 (q + 3
      sigma)`` (encoder step ``q``, noise ``sigma``: the second difference of four noisy
      quantised readings).
    * stroke margin: ``effort_limit / end_stop_stiffness`` (the stop's compression under
      the full force) + 2 encoder steps.
    * static load: ``J^-T G0`` at home; breakaway: the controller's nominal friction,
      ``breakaway_ratio * coulomb``.
    * hold PD: ``kp = m w^2``, ``kd = 2 m w`` (critically damped) with ``m`` the diagonal of
      the leg-space inertia ``J^-T M J^-1`` and ``w = 2 pi hold_bandwidth``.
    * force residual: the legs' inertia and weight at home beside the plate's Eq. 1
      terms; the controller's nominal friction.
    * what the controller's model leaves out (``config.friction_range``, the unknown
      payload): an unknown payload of mass in ``[0, m]`` whose centre of mass is within
      ``r = unknown_payload_offset + 0.1 unknown_payload_height`` of the plate's axis (the
      height's lever at a 0.1 rad tilt) weighs on leg i between 0 and
      ``m g (|A_iz| + r (|A_i,roll| + |A_i,pitch|))``, ``A = J^-T`` at home: the centre
      ``m g A_iz / 2`` and the half-width ``m g (1.1 |A_iz| / 2 + r (...))`` (1.1: vertical
      accelerations up to 0.1 g). The frozen detector's resting load: the plate's and the
      legs' weight and the payload's centre; its threshold the highest breakaway allowed
      plus the payload's half-width.
    """
    q = geometry.home_pose
    J = jacobian(geometry, q)
    plate = NominalPlateModel(geometry)
    legs_inertia = np.zeros((6, 6)) if legs_inertia is None else np.asarray(legs_inertia, float)
    legs_gravity = np.zeros(6) if legs_gravity is None else np.asarray(legs_gravity, float)
    require(
        legs_inertia.shape == (6, 6)
        and legs_gravity.shape == (6,)
        and np.isfinite(legs_inertia).all()
        and np.isfinite(legs_gravity).all(),
        "supervisor legs' model",
        (legs_inertia.shape, legs_gravity.shape),
        "a finite 6x6 inertia and a 6-vector of weight",
    )
    M = plate.mass_matrix(q) + legs_inertia
    Jinv = np.linalg.inv(J)
    mobility = J @ np.linalg.solve(M, J.T)  # leg accelerations per unit leg force
    f_max = float(geometry.cylinder.effort_limit)
    a_max = float(np.max(np.abs(mobility).sum(axis=1))) * f_max + GRAVITY
    jump = a_max * period**2 + 4.0 * (sensor_resolution + 3.0 * sensor_noise_std)
    leg_mass = np.diag(Jinv.T @ M @ Jinv).copy()
    w = 2.0 * math.pi * config.hold_bandwidth
    if friction is None:
        friction = FrictionConfig()
    breakaway = friction.breakaway_ratio * friction.coulomb_array
    A = np.linalg.inv(J.T)  # leg forces per task-space force, at home
    mass = config.unknown_payload_mass
    lever = config.unknown_payload_offset + 0.1 * config.unknown_payload_height
    vertical = GRAVITY * A[:, 2]
    tilting = GRAVITY * lever * (np.abs(A[:, 3]) + np.abs(A[:, 4]))
    payload_centre = 0.5 * mass * vertical
    payload_half = 0.5 * mass * 1.1 * np.abs(vertical) + mass * tilting
    static = np.linalg.solve(J.T, plate.gravity(q))
    return SupervisorLimits(
        stroke=(geometry.stroke_min, geometry.stroke_max),
        stroke_margin=f_max / end_stop_stiffness + 2.0 * sensor_resolution,
        jump_limit=jump,
        static_force=static,
        breakaway=np.asarray(breakaway, dtype=float),
        leg_mass=leg_mass,
        kp=leg_mass * w**2,
        kd=2.0 * leg_mass * w,
        force_limit=f_max,
        max_acceleration=a_max,
        leg_inertia=legs_inertia,
        leg_gravity=legs_gravity,
        coulomb=friction.coulomb_array.copy(),
        viscous=friction.viscous_array.copy(),
        sign_velocity=float(sign_velocity),
        friction_range=tuple(float(v) for v in config.friction_range),
        resting_load=static + A @ legs_gravity + payload_centre,
        payload_centre=payload_centre,
        payload_half_width=payload_half,
    )


# Indices of the state's scalars and slices of its per-leg blocks
# (supervisor_kernel.SUPERVISOR_STATE, the layout the kernel reads).
_STATE = SUPERVISOR_STATE
_MODE, _CODE, _LEG, _TFAULT, _K, _TMODE, _FKFAIL, _COAST = (
    _STATE.blocks[name].start
    for name in ("mode", "code", "leg", "fault_time", "k", "mode_time", "fk_failures", "coasting")
)
_SLICES = {b.name: _STATE.slice(b.name) for b in _STATE if b.size > 1}
STATE_SIZE = _STATE.size
_ZEROS6 = np.zeros(6)

#: A leg within this of the bottom of the stroke has landed (m).
LANDED = 1e-3
#: Time after the set points reached the bottom before the forces ramp down anyway (s).
LANDING_TIMEOUT = 0.3
#: Weight of the prior (the last good pose) in the fit of a pose to the good encoders.
PRIOR_WEIGHT = 1e-4


class Supervisor(SampledSystem):
    """The supervisor (see the module docstring). Inputs :data:`INPUTS`; outputs ``force``
    (6), ``status`` (4) and ``force_residual`` (6).

    ``limits``: the thresholds of :func:`supervisor_limits` (None: derived from the
    geometry and the configuration with the plate alone, no legs' model)."""

    def __init__(
        self,
        geometry: PlatformGeometry,
        config: SupervisorConfig | None = None,
        *,
        limits: SupervisorLimits | None = None,
        period: float = SAMPLE_PERIOD,
        initial_pose=None,
        offset: float = 0.0,
    ):
        config = SupervisorConfig() if config is None else config
        config.validate()  # again: a YAML loader sets fields after __post_init__
        super().__init__(period, offset)
        self.geometry, self.config = geometry, config
        self.limits = (
            supervisor_limits(geometry, config, period=period) if limits is None else limits
        )
        self._kin = fast_kinematics(geometry)
        self._envelope = np.asarray(config.tracking_envelope, dtype=float)
        self._ports = {name: self.DeclareVectorInputPort(name, size) for name, size in INPUTS}
        x0 = np.zeros(STATE_SIZE)
        x0[_TFAULT] = -1.0
        x0[_LEG] = -1.0
        q0 = geometry.home_pose if initial_pose is None else np.asarray(initial_pose, float)
        x0[_SLICES["q_est"]] = q0
        x0[_SLICES["q_hist"]] = np.tile(q0, PRIOR_DELAY)
        lim = self.limits
        self._lo = lim.stroke[0] - lim.stroke_margin
        self._hi = lim.stroke[1] + lim.stroke_margin
        self._plate = NominalPlateModel(geometry)
        low, high = lim.friction_range
        self._parameters = SUPERVISOR_PARAMETERS.pack(
            max_invalid_samples=config.max_invalid_samples,
            stroke_low=self._lo,
            stroke_high=self._hi,
            jump_limit=lim.jump_limit,
            frozen_samples=config.frozen_samples,
            closure_residual=config.closure_residual,
            max_fk_failures=config.max_fk_failures,
            coast_samples=max(1, int(round(config.max_coast_time / period))),
            saturation_samples=max(1, int(round(config.max_saturation_time / period))),
            residual_gain=1.0 - math.exp(-period / config.follow_time),
            follow_samples=max(1, int(round(0.5 * config.follow_time / period))),
            sign_velocity=lim.sign_velocity,
            plate_mass=self._plate.mass,
            max_invalid_outputs=config.max_invalid_outputs,
            stale_samples=config.stale_output_samples,
            saturation_gain=1.0 - math.exp(-period / config.saturation_window),
            max_saturated_fraction=config.max_saturated_fraction,
            friction_centre=0.5 * (low + high),
            friction_half_width=0.5 * (high - low),
            friction_high=high,
            resting_load=lim.resting_load,
            frozen_force=high * lim.breakaway
            + lim.payload_half_width
            + config.frozen_force_margin,
            follow_force=lim.payload_half_width + config.follow_force_margin,
            tracking_envelope=self._envelope,
            coulomb=lim.coulomb,
            viscous=lim.viscous,
            breakaway=lim.breakaway,
            payload_centre=lim.payload_centre,
            legs_inertia=lim.leg_inertia,
            legs_gravity=lim.leg_gravity,
            plate_inertia=self._plate.inertia,
            a=geometry.base_points,
            b=geometry.top_points,
        )
        # the residual's band starts as it is at rest (no average has built up yet)
        supervisor_residual_band(
            np.zeros(6),
            self._parameters,
            x0[_SLICES["residual_shift"]],
            x0[_SLICES["residual_band"]],
        )
        self.declare_sampled_state(x0)
        self.declare_sampled_outputs(SUPERVISOR_OUTPUTS)
        self._kernel_ports = [
            self._ports[name]
            for name in (
                "measured_lengths",
                "force",
                "q_hat",
                "qdot_hat",
                "qddot_hat",
                "fk_status",
                "reference",
                "saturated",
            )
        ]
        self._blamed = np.zeros(6, dtype=np.bool_)

    def set_initial_pose(self, context, q0) -> None:
        x = self.get_state(context)
        x[_SLICES["q_est"]] = q0
        x[_SLICES["q_hist"]] = np.tile(q0, PRIOR_DELAY)
        self.set_state(context, x)

    @property
    def parameters(self) -> np.ndarray:
        """The detectors' constant parameters (:data:`.supervisor_kernel
        .SUPERVISOR_PARAMETERS`), as the kernel reads them."""
        return self._parameters

    # -- detection ----------------------------------------------------------------------
    def force_residual(self, f, q_hat, qdot_hat, qddot_hat) -> np.ndarray:
        """The leg forces sent minus those the plate's motion shows (N, 6)::

            r = f + f_fric0(J qdot) - J^-T [(M0 + M_legs) qddot + C0 qdot + G0 + G_legs]

        (Eq. 1 with the nominal friction ``f_fric0 = -(Fc tanh(v / v_s) + b v)``, the
        estimator's ``q_hat, qdot_hat, qddot_hat``): about zero while every cylinder
        delivers its force, the missing force of a cylinder that does not. NaN where the
        Jacobian is singular. The detectors' own computation
        (:func:`.supervisor_kernel.supervisor_force_residual`)."""
        out = np.empty(6)
        if supervisor_force_residual(
            *(np.asarray(v, dtype=float) for v in (f, q_hat, qdot_hat, qddot_hat)),
            self._parameters,
            out,
        ):
            out[:] = math.nan
        return out

    def _detect(self, x, z, command, q_hat, qdot_hat, qddot_hat, fk, reference, saturated):
        """The detectors of one NORMAL sample, in place on the state ``x`` (and the
        estimate's history before them): ``(code, blamed)``, the first fault that trips
        (0: none) and the legs it blames (6 bools), by the compiled detectors."""
        blamed = np.zeros(6, dtype=np.bool_)
        code = supervisor_detect(
            x,
            z,
            command,
            q_hat,
            qdot_hat,
            qddot_hat,
            fk,
            reference,
            saturated,
            self._parameters,
            blamed,
        )
        return code, blamed

    # -- the stop -----------------------------------------------------------------------
    def request_stop(self, context, reason: str = "stop_requested") -> bool:
        """Start the controlled stop from outside the detectors, between two samples
        (``reason``: one of :data:`STOP_REQUESTS`, reported as the fault): HOLD the
        lengths last read, then LOWER and RAMP as for a detected fault, whatever
        ``reaction`` says (a person's Stop, or a controller that lost its status stream,
        asks for the stop, not for the forces to vanish). Returns False, changing
        nothing, when the supervisor is disabled or already stopping."""
        require(reason in STOP_REQUESTS, "reason", reason, f"one of {', '.join(STOP_REQUESTS)}")
        x = self.get_state(context).copy()
        if not self.config.enabled or x[_MODE] != NORMAL:
            return False
        z = self._ports["measured_lengths"].Eval(context)
        q_hat = self._ports["q_hat"].Eval(context)
        self._start_stop(
            x, z, q_hat, fault_code(reason), None, x[_K] * self.period, "controlled_stop"
        )
        self.set_state(context, x)
        return True

    def _fit_pose(self, q, z, good, prior=None):
        """The pose that fits the good encoders, closest to ``prior`` (default ``q``) in
        the directions they do not see: two Gauss-Newton steps from ``q`` on
        ``sum_good (IK_i(q) - z_i)^2 + PRIOR_WEIGHT |q - prior|^2``."""
        q = np.array(q, dtype=float)
        prior = q.copy() if prior is None else np.asarray(prior, dtype=float)
        for _ in range(2):
            r, J = self._kin.residual_and_jacobian(q, np.where(good, z, 0.0))
            Jg, rg = J[good], r[good]
            A = Jg.T @ Jg + PRIOR_WEIGHT * np.eye(6)
            dq = np.linalg.solve(A, -(Jg.T @ rg + PRIOR_WEIGHT * (q - prior)))
            q = q + dq
        return q

    def _stop_measurement(self, x, z):
        """The leg lengths the stop servoes: sane readings, the fitted pose elsewhere."""
        S = _SLICES
        good = np.isfinite(z) & (x[S["bad"]] < 0.5)
        with np.errstate(invalid="ignore"):
            good &= (z >= self._lo) & (z <= self._hi)
        if good.all():
            return z.copy()
        if good.sum() >= 3:
            x[S["q_est"]] = self._fit_pose(x[S["q_est"]], z, good, x[S["q_prior"]])
        ell = self._kin.residual_and_jacobian(x[S["q_est"]], np.zeros(6), False)[0]
        # a fitted length beyond the stroke is wrong in the directions the good encoders
        # do not see (a leg on its stop moves the plate there): the stop is where it is
        return np.where(good, z, np.clip(ell, *self.limits.stroke))

    def _start_stop(self, x, z, q_hat, code, blamed, t, reaction=None):
        S = _SLICES
        x[_CODE] = code
        legs = np.flatnonzero(blamed) if blamed is not None else []
        x[_LEG] = float(legs[0]) if len(legs) == 1 else -1.0
        x[_TFAULT] = t
        x[_TMODE] = t
        bad = np.zeros(6, dtype=bool)
        if fault_name(code) in ENCODER_FAULTS or fault_name(code) == "estimator_coasting":
            bad = np.asarray(blamed, dtype=bool) & (len(legs) < 6)
        x[S["bad"]] = bad
        # a cylinder that does not follow its force is not driven any more
        x[S["dead"]] = np.asarray(blamed, dtype=bool) & (
            fault_name(code) == "cylinder_not_following"
        )
        if reaction is None:
            reaction = (
                self.config.actuator_reaction
                if fault_name(code) == "cylinder_not_following"
                else self.config.reaction
            )
        if reaction == "forces_off":
            x[_MODE] = OFF
            return
        x[_MODE] = HOLD
        # the last good pose: the estimate PRIOR_DELAY samples before the detection (the
        # estimator has used a wrong reading at most since the detection's latency)
        x[S["q_prior"]] = x[S["q_hist"]][-6:]
        x[S["q_est"]] = x[S["q_prior"]]
        m = self._stop_measurement(x, z)
        x[S["l_hold"]] = m
        x[S["m_prev"]] = m

    def _stop_force(self, x, z, t):
        S, cfg, lim = _SLICES, self.config, self.limits
        mode = int(x[_MODE])
        if mode in (STOPPED, OFF):
            return np.zeros(6)
        m = self._stop_measurement(x, z)
        rate = (m - x[S["m_prev"]]) / self.period
        x[S["m_prev"]] = m
        elapsed = t - x[_TMODE]
        target = x[S["l_hold"]]
        if mode == HOLD and elapsed >= cfg.hold_time - 1e-9:
            x[_MODE], x[_TMODE], mode, elapsed = LOWER, t, LOWER, 0.0
        if mode in (LOWER, RAMP):
            # down to the stops, and through the friction onto them
            floor = lim.stroke[0] - lim.breakaway / lim.kp
            travel = cfg.lower_speed * (elapsed if mode == LOWER else math.inf)
            target = np.maximum(target - travel, floor)
            # landed: every set point at the bottom and every leg within 1 mm of the stop
            # (a bad encoder's leg: its fitted length); or given up waiting
            travel_time = float(np.max(x[S["l_hold"]] - floor)) / cfg.lower_speed
            landed = elapsed >= travel_time and np.all(m < lim.stroke[0] + LANDED)
            if mode == LOWER and (landed or elapsed >= travel_time + LANDING_TIMEOUT):
                x[_MODE], x[_TMODE], mode, elapsed = RAMP, t, RAMP, 0.0
        force = lim.static_force + lim.kp * (target - m) - lim.kd * rate
        force[x[S["dead"]] > 0.5] = 0.0
        if mode == RAMP:
            scale = 1.0 - elapsed / cfg.ramp_time
            if scale <= 0.0:
                x[_MODE], x[_TMODE] = STOPPED, t
                return np.zeros(6)
            force = scale * force
        return np.clip(force, -lim.force_limit, lim.force_limit)

    # -- SampledSystem ------------------------------------------------------------------
    def write_step(self, context, x, out):
        """``out = [force, status, force residual, x_next]``: in NORMAL mode one compiled
        call (:func:`.supervisor_kernel.supervisor_normal_step`) while nothing trips, else
        :meth:`step` (the sample a fault trips, the stop, a disabled supervisor)."""
        if self.config.enabled and x[_MODE] == NORMAL:
            z, f, q, qd, qdd, fk, ref, sat = self._kernel_ports
            code = supervisor_normal_step(
                x,
                z.Eval(context),
                f.Eval(context),
                q.Eval(context),
                qd.Eval(context),
                qdd.Eval(context),
                fk.Eval(context),
                ref.Eval(context),
                sat.Eval(context),
                self._parameters,
                self._blamed,
                out,
            )
            if not code:
                return
        super().write_step(context, x, out)

    def step(self, context, x):
        """``(x_next, y)`` of one sample with the stop in Python (the detectors by the
        kernel); ``x`` a copy, updated in place."""
        p = self._ports
        z = p["measured_lengths"].Eval(context)
        command = p["force"].Eval(context)
        t = x[_K] * self.period
        x[_K] += 1.0
        if not self.config.enabled:
            force = command
        else:
            if x[_MODE] == NORMAL:
                q_hat = p["q_hat"].Eval(context)
                code, blamed = self._detect(
                    x,
                    z,
                    command,
                    q_hat,
                    p["qdot_hat"].Eval(context),
                    p["qddot_hat"].Eval(context),
                    p["fk_status"].Eval(context),
                    p["reference"].Eval(context),
                    p["saturated"].Eval(context),
                )
                if code:
                    self._start_stop(x, z, q_hat, code, blamed, t)
            force = command if x[_MODE] == NORMAL else self._stop_force(x, z, t)
        if not np.isfinite(force).all():  # never send NaN: hold the last force
            force = x[_SLICES["f_prev"]].copy()
        x[_SLICES["f_prev"]] = force
        y = np.empty(SUPERVISOR_OUTPUTS.size)
        y[SUPERVISOR_OUTPUTS.slice("force")] = force
        y[SUPERVISOR_OUTPUTS.slice("status")] = (x[_MODE], x[_CODE], x[_LEG], x[_TFAULT])
        y[SUPERVISOR_OUTPUTS.slice("force_residual")] = x[_SLICES["residual"]]
        # no force sent: the brakes hold the platform (hardware/brakes.py)
        y[SUPERVISOR_OUTPUTS.slice("brake")] = float(
            self.config.enabled and x[_MODE] in (STOPPED, OFF)
        )
        return x, y


def describe_status(status) -> dict:
    """The last row of a logged ``supervisor_status`` as a JSON-ready dict."""
    state, code, leg, t = (float(v) for v in status)
    return {
        "state": STATES[int(state)] if 0 <= int(state) < len(STATES) else "unknown",
        "fault": fault_name(code),
        "fault_code": int(code),
        "leg": int(leg),
        "time_s": t,
    }
