"""The integration plan (stewart_drake/hardware/integration.py, docs/integration.md) against
independent references: the semi-explicit Euler step matrix of a mode and of the plant's
linearization (numpy eigenvalues), runs at a ten times finer step and Drake's error-controlled
RK3, and the per-step monitor of non-finite states (experiments/numerics.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from stewart_drake.analysis.leg_pd import four_axis_reference, simulate_leg_pd
from stewart_drake.experiments import numerics, runner
from stewart_drake.experiments.closed_loop import build_closed_loop
from stewart_drake.experiments.numerics import NonFiniteMonitor, plan_loop
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.hardware.end_stops import EndStopConfig
from stewart_drake.hardware.integration import (
    CHOSEN_BY_SCENARIO,
    CHOSEN_FROM_MODES,
    FREQUENCY_MARGIN,
    IntegrationPlan,
    Mode,
    linearized_modes,
    plan_integration,
    semi_explicit_euler_limit,
)
from stewart_drake.hardware.plant import DEFAULT_STEP, PlantConfig, build_platform_diagram
from stewart_drake.mechanism.friction import FrictionConfig

NO_FRICTION = FrictionConfig(enabled=False)
T = 3e-3


def see_step_matrix(omega, sigma, h):
    """``x'' = -omega^2 x - 2 sigma x'`` stepped by v += h a(x, v); x += h v (on [x, v])."""
    return np.array(
        [
            [1.0 - h * h * omega**2, h * (1.0 - 2.0 * sigma * h)],
            [-h * omega**2, 1.0 - 2.0 * sigma * h],
        ]
    )


def radius(matrix) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


@pytest.mark.parametrize(
    "omega, zeta", [(4643.0, 0.043), (4645.0, 0.072), (1e4, 0.3), (500.0, 0.9)]
)
def test_the_step_limit_is_where_the_step_matrix_leaves_the_unit_circle(omega, zeta):
    sigma = zeta * omega
    lam = complex(-sigma, omega * np.sqrt(1 - zeta**2))
    h = semi_explicit_euler_limit(Mode(lam, "test"))
    assert radius(see_step_matrix(omega, sigma, 0.99 * h)) <= 1.0 + 1e-12
    assert radius(see_step_matrix(omega, sigma, 1.01 * h)) > 1.0


def plant_at_rest(config):
    diagram, platform = build_platform_diagram(config=config)
    context = diagram.CreateDefaultContext()
    plant_context = platform.plant.GetMyMutableContextFromRoot(context)
    force = platform.static_balance(plant_context, platform.geometry.home_pose)
    diagram.get_input_port(0).FixValue(context, force)
    return diagram, platform, context


def linearization(diagram, platform, context):
    """The plant's A by central differences of the whole diagram's derivatives (a second,
    independent computation from the one of integration.linearized_modes), with the
    number of positions, velocities."""
    x0 = context.get_continuous_state_vector().CopyToVector()
    A = np.zeros((len(x0), len(x0)))
    for i in range(len(x0)):
        d = []
        for s in (1.0, -1.0):
            x = x0.copy()
            x[i] += s * 1e-7
            context.SetContinuousState(x)
            d.append(diagram.EvalTimeDerivatives(context).CopyToVector())
        A[:, i] = (d[0] - d[1]) / 2e-7
    context.SetContinuousState(x0)
    return A, platform.plant.num_positions(), platform.plant.num_velocities()


def see_step(A, nq, nv, h):
    """One semi-explicit Euler step of x' = A x (velocities first, the positions with the
    new velocities, the force element's states explicitly)."""
    n = len(A)
    eye = np.eye(n)
    velocities = eye[nq : nq + nv] + h * A[nq : nq + nv]
    positions = eye[:nq] + h * A[:nq, nq : nq + nv] @ velocities
    rest = eye[nq + nv :] + h * A[nq + nv :]
    return np.vstack([positions, velocities, rest])


def test_the_plants_step_limit_holds_for_its_coupled_linearization():
    """The default plant (friction on: no unstable physical mode): the limit from its
    modes one by one against the spectral radius of the coupled linearized step (the
    closures' damping is not proportional: the modes do not decouple exactly)."""
    diagram, platform, context = plant_at_rest(PlantConfig())
    limit = min(semi_explicit_euler_limit(m) for m in linearized_modes(platform, context))
    assert 3.9e-4 < limit < 4.1e-4  # docs/integration.md: 0.40 ms
    A, nq, nv = linearization(diagram, platform, context)

    def spectral(h):
        ev = np.linalg.eigvals(see_step(A, nq, nv, h))
        return float(np.max(np.abs(ev[np.abs(ev - 1.0) > 1e-6])))  # quaternion norm: 1

    assert spectral(0.98 * limit) <= 1.0
    assert spectral(1.02 * limit) > 1.0
    assert spectral(DEFAULT_STEP) < 1.0


def test_the_default_plant_keeps_the_default_step_with_the_stated_margin():
    scenario = load_paper_scenario("four_axis")
    loop = build_closed_loop(scenario)
    context = Simulator(loop.diagram).get_mutable_context()
    loop.initialize(context)
    plan = plan_loop(loop, context)
    assert plan.chosen == CHOSEN_FROM_MODES and plan.step == pytest.approx(DEFAULT_STEP)
    assert plan.margin >= FREQUENCY_MARGIN
    assert 4600 < plan.limiting_mode.frequency < 4700  # the plate's heave on the legs
    # a logger every 1 ms: the step falls on its grid too (0.25 ms), not 0.3 ms cut short
    scenario.logging.period = 1e-3
    loop = build_closed_loop(scenario)
    context = Simulator(loop.diagram).get_mutable_context()
    loop.initialize(context)
    assert plan_loop(loop, context).step == pytest.approx(T / 12)


def fixed(scheme: str, step: float) -> SimulatorConfig:
    return SimulatorConfig(
        integration_scheme=scheme,
        max_step_size=step,
        use_error_control=False,
        publish_every_time_step=False,
    )


def test_a_step_the_plant_cannot_take_is_refused_in_one_line():
    diagram, platform, context = plant_at_rest(PlantConfig())
    too_long = fixed("semi_explicit_euler", 5e-4)
    with pytest.raises(ConfigurationError) as error:
        plan_integration(platform, context, too_long, automatic=False)
    assert "simulator.max_step_size = 0.0005" in str(error.value)
    assert "\n" not in str(error.value)
    off_grid = fixed("semi_explicit_euler", 2.4e-4)
    with pytest.raises(ConfigurationError, match="divides"):
        plan_integration(platform, context, off_grid, automatic=False)
    rk3 = fixed("runge_kutta3", 6e-4)
    with pytest.raises(ConfigurationError, match="runge_kutta3 is unstable"):
        plan_integration(platform, context, rk3, automatic=False)
    ok = fixed("semi_explicit_euler", 2.5e-4)
    plan = plan_integration(platform, context, ok, automatic=False)
    assert plan.chosen == CHOSEN_BY_SCENARIO and plan.margin > 1.5


def test_a_plant_too_stiff_for_an_explicit_step_is_refused_naming_the_part():
    config = PlantConfig(end_stops=EndStopConfig(damping=1e6))
    diagram, platform, context = plant_at_rest(config)
    default = fixed("semi_explicit_euler", 3e-4)
    with pytest.raises(ConfigurationError) as error:
        plan_integration(platform, context, default, automatic=True)
    assert "plant.end_stops" in str(error.value) and "radau3" in str(error.value)


def test_a_stiffer_closure_gets_a_shorter_step_that_agrees_with_a_ten_times_finer_one(geometry):
    """Legs of 4e8 N/m (8x the default): the 0.3 ms step diverges on them, the chosen one
    agrees with one ten times finer (leg PD, friction off, the four-axis fade-in)."""
    config = PlantConfig(friction=NO_FRICTION, bushing_stiffness=4e8, bushing_damping=2600.0)
    diagram, platform, context = plant_at_rest(config)
    default = fixed("semi_explicit_euler", 3e-4)
    plan = plan_integration(platform, context, default, automatic=True, event_periods=(T, 1e-3))
    assert plan.step < 0.6 * DEFAULT_STEP and T / plan.step == round(T / plan.step)
    reference = four_axis_reference(geometry)

    def run(step):
        return simulate_leg_pd(
            geometry,
            config,
            reference,
            0.06,
            simulator_config=fixed("semi_explicit_euler", step),
            kp=26700.0,
            kd=2000.0,
        )

    chosen, fine = run(plan.step), run(plan.step / 10)
    assert np.abs(chosen.pose - fine.pose)[:, :3].max() < 1e-6  # m
    try:
        with np.errstate(invalid="ignore", over="ignore"):
            blown = np.nanmax(np.abs(run(DEFAULT_STEP).pose - fine.pose)[:, :3])
    except RuntimeError as error:  # Drake refuses the NaN forces of the diverged PD
        assert "NaN" in str(error)
        blown = np.inf
    assert blown > 1e-3


@pytest.mark.slow
def test_the_frictionless_leg_pd_under_the_default_settings_agrees_with_rk3(geometry):
    """The 3 ms leg-length PD (kp 26,700 N/m, kd 2,000 N s/m on the true lengths, the
    plant's static balance as feed-forward), friction off, the four-axis command for 3 s,
    logged every 1 ms (the default of simulate_leg_pd): against RK3 at accuracy 1e-7.
    With the 0.3 ms step cut short by the 1 ms logger, it diverged from 2.1 s on (74 mm)."""
    reference = four_axis_reference(geometry)
    kw = dict(kp=26700.0, kd=2000.0)
    default = simulate_leg_pd(geometry, PlantConfig(friction=NO_FRICTION), reference, 3.0, **kw)
    rk3 = SimulatorConfig(
        integration_scheme="runge_kutta3",
        accuracy=1e-7,
        use_error_control=True,
        max_step_size=3e-4,
        publish_every_time_step=False,
    )
    accurate = simulate_leg_pd(
        geometry, PlantConfig(friction=NO_FRICTION), reference, 3.0, simulator_config=rk3, **kw
    )
    diff = np.abs(default.pose - accurate.pose)
    assert diff[:, :3].max() < 0.05e-3  # m
    assert diff[:, 3:].max() * geometry.top_radius < 0.05e-3  # rad, as motion at the anchors


def test_a_non_finite_state_is_caught_at_its_step_with_its_subsystem():
    scenario = load_paper_scenario(
        "four_axis", overrides=["duration=0.2", "logging.metrics_start=0.1"]
    )
    loop = build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    loop.initialize(context)
    tripped = []
    monitor = NonFiniteMonitor(loop, tripped)
    monitor.attach(simulator)
    simulator.Initialize()
    simulator.AdvanceTo(0.03)
    steps = simulator.get_integrator().get_num_steps_taken()
    plant_context = loop.platform.plant.GetMyMutableContextFromRoot(context)
    index = loop.platform.plant.num_positions() + loop.platform.leg_velocity_indices[3]
    # a rod speed at the edge of the floats: the plant's next step overflows (a state put
    # in non-finite directly would be refused by the plant's input checks before the step)
    plant_context.get_mutable_continuous_state_vector().SetAtIndex(index, 1e307)
    with pytest.raises(RuntimeError, match="non-finite"):
        simulator.AdvanceTo(0.06)
    report = monitor.report
    assert report["integrator_step"] == steps + 1
    assert report["time_s"] == pytest.approx(0.03 + DEFAULT_STEP)
    assert report["non_finite_states"] and "more" in report["non_finite_states"][0]
    assert "integration" in report["source"] and tripped == [report["message"]]


def test_a_diverging_run_stops_at_the_step_and_saves_what_it_logged(tmp_path, monkeypatch):
    """A 1 ms step forced on the default plant (beyond its 0.40 ms limit): the run stops
    as diverged at the step its state stops being finite, saves the logs up to there."""

    def forced(loop, context):
        loop.scenario.simulator.max_step_size = 1e-3
        return IntegrationPlan("semi_explicit_euler", 1e-3, CHOSEN_BY_SCENARIO, None, 4e-4, 0.4)

    monkeypatch.setattr(runner, "plan_loop", forced)
    monkeypatch.setattr(numerics, "plan_loop", forced)
    # the 30 ms tracking check would stop it first, as a tracking error
    monkeypatch.setattr(runner, "DIVERGENCE_LIMITS", np.full(6, np.inf))
    scenario = load_paper_scenario(
        "four_axis", overrides=["duration=0.5", "logging.metrics_start=0.1"]
    )
    result = runner.run_scenario(scenario, tmp_path / "run")
    assert result.status == "diverged"
    assert "non-finite" in result.message and "integrator step" in result.message
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "diverged" and summary["non_finite"]["integrator_step"] > 0
    assert summary["simulated_time_s"] < 0.5
    logs = np.load(tmp_path / "run" / "logs.npz")
    assert len(logs["time"]) > 0 and logs["time"][-1] <= summary["simulated_time_s"]
