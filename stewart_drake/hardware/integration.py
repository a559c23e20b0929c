"""How the continuous plant is integrated: the step chosen from the plant's modes before a
run starts, a step the scenario sets checked against them (docs/integration.md).

Semi-explicit Euler (the default: symplectic, one derivative evaluation per step, no
numerical damping) is stable on a mode ``lambda = -sigma +- i omega_d`` (natural frequency
``omega = |lambda|``) only below

    h_max = 2 (sqrt(sigma^2 + omega^2) - sigma) / omega^2     (and h sigma < 1)

(the scalar mode ``x'' + 2 sigma x' + omega^2 x = 0`` stepped by ``v += h a(x, v)``,
``x += h v``: the trace and determinant of its step matrix, ``2 - h^2 omega^2 - 2 h sigma``
and ``1 - 2 h sigma``), and on a first-order state (the friction's bristles, stepped by
explicit Euler) below ``2 / |lambda|``. :func:`plan_integration` linearizes the plant where
the run starts (its derivatives by central differences, plant and friction states), adds
the modes that the linearization at rest does not see (a rod against its end stop, the
bristles' relaxation while sliding), and

* for the default integrator (``default_simulator_config``) takes the longest step
  ``3 ms / n`` with ``n >= 10`` (0.3 ms, the measured default) that keeps every mode below
  ``h_max / FREQUENCY_MARGIN`` and on which every periodic event of the run falls (the 3 ms
  samples and the logger: an event between two grid points would cut steps into an
  irregular pattern, and semi-explicit Euler with unequal steps is unstable on modes that
  its regular step integrates stably, docs/integration.md);
* for a fixed step the scenario sets, refuses it (one line) when a mode is beyond the
  scheme's stability limit or when the step does not divide those periods;
* for an error-controlled or implicit scheme states what it is (nothing to choose).

The frequency margin covers the modes' rise away from the pose where they were computed:
over the workspace the stiffest mode rises by up to 22 % (docs/integration.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import SimulatorConfig

from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.mechanism.leg_stiffness import axial_mass

#: The step is chosen as if every mode were this much faster (see the module docstring).
FREQUENCY_MARGIN = 1.3
#: The default step, 3 ms / 10 = 0.3 ms: never lengthened (runs of the default plant keep
#: it), shortened when the plant's modes need it.
MIN_STEPS_PER_SAMPLE = 10
#: Below 10 us (300 steps per 3 ms sample) the run is refused: a plant that stiff wants an
#: implicit scheme (``simulator: {integration_scheme: radau3, use_error_control: true}``).
MAX_STEPS_PER_SAMPLE = 300
#: Relative perturbation of the central differences.
DIFFERENCE_STEP = 1e-7
#: Explicit Runge-Kutta schemes, fixed step: the coefficients of their stability
#: polynomials ``R(z) = sum c_k z^k`` (Drake's runge_kutta5 is Dormand-Prince, whose
#: polynomial has the extra z^6 / 600; bogacki_shampine3 is third order in 3 stages).
EXPLICIT_POLYNOMIALS = {
    "explicit_euler": (1.0, 1.0),
    "runge_kutta2": (1.0, 1.0, 1 / 2),
    "runge_kutta3": (1.0, 1.0, 1 / 2, 1 / 6),
    "bogacki_shampine3": (1.0, 1.0, 1 / 2, 1 / 6),
    "runge_kutta5": (1.0, 1.0, 1 / 2, 1 / 6, 1 / 24, 1 / 120, 1 / 600),
}
#: Schemes whose stability does not bound the step (A-stable implicit ones).
IMPLICIT_SCHEMES = ("implicit_euler", "radau1", "radau3", "velocity_implicit_euler", "cenic")


@dataclass(frozen=True)
class Mode:
    """One eigenvalue of the plant's linearization (1/s) and where it comes from."""

    eigenvalue: complex
    source: str

    @property
    def frequency(self) -> float:
        """rad/s, the natural frequency |lambda|."""
        return float(abs(self.eigenvalue))

    @property
    def damping_ratio(self) -> float:
        return float(-self.eigenvalue.real / abs(self.eigenvalue)) if self.eigenvalue else 0.0

    @property
    def oscillatory(self) -> bool:
        return abs(self.eigenvalue.imag) > 1e-9 * abs(self.eigenvalue)


def semi_explicit_euler_limit(mode: Mode, first_order: bool = False) -> float:
    """The longest stable semi-explicit Euler step on ``mode`` (s; inf for a mode that no
    step destabilizes): the formula of the module docstring for an oscillatory mode,
    ``2 / |lambda|`` for a real one (a first-order state, or an overdamped pair, whose fast
    root is what limits explicit steps)."""
    lam = complex(mode.eigenvalue)
    if lam.real >= 0.0 or abs(lam) == 0.0:
        return math.inf  # neutral or unstable: physics, not the step's doing
    if first_order or not mode.oscillatory:
        return 2.0 / abs(lam)
    sigma, omega = -lam.real, abs(lam)
    return min(2.0 * (math.hypot(sigma, omega) - sigma) / omega**2, 1.0 / sigma)


def explicit_limit(coefficients, mode: Mode) -> float:
    """The longest step ``h`` with ``|R(h lambda)| <= 1`` for the stability polynomial
    ``R`` (bisection from 0: the stable interval of an explicit scheme)."""
    lam = complex(mode.eigenvalue)
    if lam.real >= 0.0 or abs(lam) == 0.0:
        return math.inf
    poly = np.polynomial.Polynomial(coefficients)
    lo, hi = 0.0, 10.0 / abs(lam)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if abs(poly(mid * lam)) <= 1.0 + 1e-12 else (lo, mid)
    return lo


def step_limit(scheme: str, mode: Mode) -> float:
    """The stability limit of a fixed-step ``scheme`` on ``mode`` (s)."""
    if scheme in IMPLICIT_SCHEMES:
        return math.inf
    if scheme == "semi_explicit_euler":
        return semi_explicit_euler_limit(mode, first_order=mode.source == BRISTLES_SLIDING)
    return explicit_limit(EXPLICIT_POLYNOMIALS[scheme], mode)


# ------------------------------------------------------------------------------------------
# The modes
# ------------------------------------------------------------------------------------------
LINEARIZED = "the plant linearized where the run starts (closures, legs, plate)"
ROD_ON_STOP = "a rod against its end stop (plant.end_stops)"
ROD_BRAKED = "a rod held by its brake (plant.brakes)"
BRISTLES_SLIDING = (
    "bristles while sliding (plant.friction.max_relaxation_rate, plant.brakes.release_rate)"
)


def linearized_modes(platform, root_context) -> list[Mode]:
    """The eigenvalues of the continuous plant's linearization at the state in
    ``root_context``: the plant's positions and velocities and its force element's states
    (friction bristles), everything else (the digital stages' held forces, the drives) held.
    Central differences of the derivatives; the context is left as it was."""
    plant, element = platform.plant, platform.cylinder_forces
    plant_context = plant.GetMyMutableContextFromRoot(root_context)
    element_context = element.GetMyMutableContextFromRoot(root_context)
    parts = [
        (plant, plant_context),
        (element, element_context),
    ]
    x0 = [c.get_continuous_state_vector().CopyToVector() for _, c in parts]
    sizes = [len(x) for x in x0]
    n = sum(sizes)
    A = np.zeros((n, n))

    def derivatives():
        return np.concatenate(
            [
                s.EvalTimeDerivatives(c).CopyToVector()
                for s, c in parts
                if c.num_continuous_states()
            ]
        )

    def set_state(context, i, value):
        # each mutable access invalidates what depends on the state (a write through a
        # vector obtained earlier would not)
        context.get_mutable_continuous_state_vector().SetAtIndex(i, value)

    column = 0
    for k, (_, context) in enumerate(parts):
        for i in range(sizes[k]):
            delta = DIFFERENCE_STEP * max(1.0, abs(x0[k][i]))
            set_state(context, i, x0[k][i] + delta)
            up = derivatives()
            set_state(context, i, x0[k][i] - delta)
            down = derivatives()
            set_state(context, i, x0[k][i])
            A[:, column] = (up - down) / (2.0 * delta)
            column += 1
    return [Mode(complex(lam), LINEARIZED) for lam in np.linalg.eigvals(A)]


def contact_modes(platform) -> list[Mode]:
    """What the linearization at rest inside the stroke does not see: a rod (and its
    reflected rotor) pressed against its end stop or held by its engaged brake, in
    parallel with the leg's axial closure and viscous friction, and the bristles'
    relaxation rates (friction, brakes) while sliding."""
    config, geometry = platform.config, platform.geometry
    modes = []
    m = axial_mass(geometry)
    viscous = float(np.max(config.friction.viscous_array))
    closure = (
        (config.bushing_stiffness, config.bushing_damping)
        if config.closure == "bushing"
        else (0.0, 0.0)
    )
    laws = []
    if config.end_stops.enabled:
        laws.append((config.end_stops.stiffness, config.end_stops.damping, ROD_ON_STOP))
    if platform.brake_input is not None:
        laws.append((config.brakes.stiffness, config.brakes.damping, ROD_BRAKED))
        modes.append(Mode(complex(-config.brakes.release_rate), BRISTLES_SLIDING))
    for k, c, source in laws:
        for lam in np.roots([m, c + viscous + closure[1], k + closure[0]]):
            modes.append(Mode(complex(lam), source))
    friction = config.friction
    if friction.enabled and np.any(friction.coulomb_array > 0):
        modes.append(Mode(complex(-friction.max_relaxation_rate), BRISTLES_SLIDING))
    return modes


# ------------------------------------------------------------------------------------------
# The plan
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class IntegrationPlan:
    """How the run integrates its continuous plant, and why (``summary.json``'s
    ``integration``)."""

    scheme: str
    step: float  # s; 0: error-controlled (the step follows the accuracy)
    chosen: str  # "from the plant's modes", "as the scenario sets", "the plant's own step"
    limiting_mode: Mode | None
    step_limit: float  # s, the scheme's stability limit on the limiting mode
    margin: float  # the frequency margin the step keeps (step_limit / step)

    @property
    def steps_per_sample(self) -> float:
        return SAMPLE_PERIOD / self.step if self.step > 0 else math.nan

    def as_dict(self) -> dict:
        mode = self.limiting_mode
        return {
            "scheme": self.scheme,
            "step_s": self.step,
            "steps_per_sample": self.steps_per_sample,
            "chosen": self.chosen,
            "stiffest_mode_rad_s": None if mode is None else mode.frequency,
            "stiffest_mode_damping_ratio": None if mode is None else mode.damping_ratio,
            "stiffest_mode_source": None if mode is None else mode.source,
            "stability_limit_s": None if math.isinf(self.step_limit) else self.step_limit,
            "margin": None if math.isinf(self.margin) else self.margin,
        }

    def simulator_config(self, base: SimulatorConfig) -> SimulatorConfig:
        """``base`` with this plan's step (unchanged for a plan that chose nothing)."""
        if self.chosen != CHOSEN_FROM_MODES:
            return base
        return SimulatorConfig(
            integration_scheme=base.integration_scheme,
            max_step_size=self.step,
            accuracy=base.accuracy,
            use_error_control=base.use_error_control,
            start_time=base.start_time,
            target_realtime_rate=base.target_realtime_rate,
            publish_every_time_step=base.publish_every_time_step,
        )


CHOSEN_FROM_MODES = "from the plant's modes"
CHOSEN_BY_SCENARIO = "as the scenario sets"
ERROR_CONTROLLED = "error-controlled (the step follows simulator.accuracy)"
PLANT_STEP = "the discrete plant's own step (plant.discrete_time_step)"


def same_config(a: SimulatorConfig, b: SimulatorConfig) -> bool:
    fields = (
        "integration_scheme",
        "max_step_size",
        "accuracy",
        "use_error_control",
        "start_time",
        "target_realtime_rate",
        "publish_every_time_step",
    )
    return all(getattr(a, f) == getattr(b, f) for f in fields)


def _divides(step: float, period: float) -> bool:
    ratio = period / step
    return abs(ratio - round(ratio)) < 1e-9


def _limiting(scheme, modes):
    limits = [(step_limit(scheme, m), m) for m in modes]
    return min(limits, key=lambda pair: pair[0]) if limits else (math.inf, None)


def _describe(mode: Mode) -> str:
    return f"{mode.frequency:.4g} rad/s, damping ratio {mode.damping_ratio:.3g}: {mode.source}"


def plan_integration(
    platform,
    root_context,
    simulator: SimulatorConfig,
    *,
    automatic: bool,
    event_periods=(SAMPLE_PERIOD,),
) -> IntegrationPlan:
    """The plan for the plant of ``platform`` from the state in ``root_context`` (see the
    module docstring). ``automatic``: the scenario left ``simulator`` at its default, so
    the step is chosen here; otherwise it is checked. ``event_periods``: the periods of
    the run's periodic events (the samples, the logger), each a multiple of the step.
    Raises :class:`ConfigurationError` (one line) for a plant or step refused."""
    config = platform.config
    if config.closure != "bushing":
        return _plan_discrete(platform)
    scheme = simulator.integration_scheme
    if simulator.use_error_control or scheme in IMPLICIT_SCHEMES:
        modes = linearized_modes(platform, root_context) + contact_modes(platform)
        limit, mode = _limiting("semi_explicit_euler", modes)
        chosen = ERROR_CONTROLLED if simulator.use_error_control else CHOSEN_BY_SCENARIO
        step = 0.0 if simulator.use_error_control else simulator.max_step_size
        return IntegrationPlan(scheme, step, chosen, mode, math.inf, math.inf)
    modes = linearized_modes(platform, root_context) + contact_modes(platform)
    limit, mode = _limiting(scheme, modes)
    if automatic:
        return _choose_step(scheme, limit, mode, event_periods)
    step = float(simulator.max_step_size)
    if step > limit:
        raise ConfigurationError(
            f"simulator.max_step_size = {step:g} is invalid: {scheme} is unstable at that "
            f"step on this plant's stiffest mode ({_describe(mode)}), which allows at most "
            f"{limit:.3g} s; leave simulator: out to have the step chosen from the plant's "
            "modes (docs/integration.md)"
        )
    for period in event_periods:
        if not _divides(step, period):
            raise ConfigurationError(
                f"simulator.max_step_size = {step:g} is invalid: allowed a step that "
                f"divides {period:g} s (the 3 ms sample and logging.period), or the events "
                "there cut the steps into an irregular pattern on which semi-explicit "
                "Euler can diverge (docs/integration.md)"
            )
    return IntegrationPlan(scheme, step, CHOSEN_BY_SCENARIO, mode, limit, limit / step)


def _choose_step(scheme, limit, mode, event_periods) -> IntegrationPlan:
    multiple = 1
    for period in event_periods:
        per_sample = SAMPLE_PERIOD / period  # events per sample (>= 1 on the 3 ms grid)
        if per_sample >= 1.0 and abs(per_sample - round(per_sample)) < 1e-9:
            multiple = math.lcm(multiple, int(round(per_sample)))
    needed = SAMPLE_PERIOD * FREQUENCY_MARGIN / limit if math.isfinite(limit) else 0.0
    n = max(MIN_STEPS_PER_SAMPLE, math.ceil(needed - 1e-9))
    n = math.ceil(n / multiple) * multiple
    if n > MAX_STEPS_PER_SAMPLE:
        raise ConfigurationError(
            f"plant is invalid for {scheme}: its stiffest mode ({_describe(mode)}) needs "
            f"a step below {limit / FREQUENCY_MARGIN * 1e6:.3g} us ({n} steps per 3 ms "
            f"sample, allowed at most {MAX_STEPS_PER_SAMPLE}); make that part softer or "
            "less damped, or integrate it with an implicit scheme (simulator: "
            "{integration_scheme: radau3, use_error_control: true, accuracy: 1.0e-4})"
        )
    step = SAMPLE_PERIOD / n
    return IntegrationPlan(scheme, step, CHOSEN_FROM_MODES, mode, limit, limit / step)


def _plan_discrete(platform) -> IntegrationPlan:
    """The discrete (SAP) plant steps itself, implicitly; its force laws (end stops,
    friction's micro-damping) act explicitly over each step: the rod's modes on them must
    be stable at the plant's step."""
    config = platform.config
    h = config.discrete_time_step
    modes = contact_modes(platform)
    friction = config.friction
    if friction.enabled and np.any(friction.coulomb_array > 0):
        m = axial_mass(platform.geometry)
        for lam in np.roots([m, friction.bristle_damping, friction.bristle_stiffness]):
            modes.append(Mode(complex(lam), "the friction's bristles while sticking"))
    modes = [m for m in modes if m.source != BRISTLES_SLIDING]  # exact update per step
    limit, mode = _limiting("semi_explicit_euler", modes)
    if h > limit:
        raise ConfigurationError(
            f"plant.discrete_time_step = {h:g} is invalid: the force laws act explicitly "
            f"over each step of the discrete plant, and {_describe(mode)} allows at most "
            f"{limit:.3g} s; choose a shorter step (3 ms divided by an integer) or a softer "
            "or less damped law"
        )
    return IntegrationPlan("SAP (discrete plant)", h, PLANT_STEP, mode, limit, limit / h)
