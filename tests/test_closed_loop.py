"""The whole loop (plant -> sensor -> estimator -> controller -> plant) under the paper's
four-axis command (docs/paper.md, "Experiments"), and bad input refused before anything is
simulated.

The plant is the default one: bushing closures, LuGre friction per cylinder, leg and rotor
inertia the controllers' nominal model does not know, encoder noise (LengthSensorConfig's
2 um standard deviation) with quantisation.
"""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

import stewart_drake.experiments.closed_loop as closed_loop_module
import stewart_drake.experiments.rig as rig_module
import stewart_drake.experiments.runner as runner_module
from stewart_drake.digital.commands import CommandConfig, Sinusoid, four_axis_command
from stewart_drake.digital.gains import ControllerConfig
from stewart_drake.experiments.metrics import tracking_error
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import Scenario, load_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.framework.sampled import SampledSystem
from stewart_drake.hardware.actuators import ActuatorConfig
from stewart_drake.hardware.faults import FaultConfig
from stewart_drake.hardware.plant import PlantConfig
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics

GEOMETRY = PlatformGeometry()
METRICS_START = 1.0  # s: the end of the command's fade-in

# The bushings (the legs' 5e7 N/m, docs/leg_stiffness.md) carry the plate's share of the
# load, about 40 N of weight per leg plus small inertial forces on this command
# (< 1.4 rad/s^2), and the legs' own few newtons across them (5e6 N/m): 0.005 mm = 250 N
# along a leg (the closure's bound, docs/leg_stiffness.md).
MAX_CLOSURE_GAP_MM = 0.005
#: RNTC's rotation error below NCFFC's by at least this factor (paper Sec. 4.2's ranking;
#: simulated: 1.8x on the four-axis command).
RNTC_ROTATION_MARGIN = 1.3
#: PID without the friction feed-forward against PIDFFC (paper Fig. 7: "drastically" worse;
#: simulated on the four-axis command: 5x in rotation, 9x in translation).
PID_OVER_PIDFFC = 2.0
BASELINE_DURATION = 2.5  # s


def unmodelled_heave_force() -> float:
    """The heave force the controllers' plate-only nominal model leaves out at home (N):
    J^T f of the cylinder forces that hold the whole plant at rest (plate, legs, rotors)
    minus the nominal gravity G0 of the plate: the legs' weight on the plate, 49 N."""
    from pydrake.systems.framework import DiagramBuilder

    from stewart_drake.hardware.plant import add_stewart_platform
    from stewart_drake.mechanism.kinematics import jacobian
    from stewart_drake.mechanism.nominal_model import NominalPlateModel

    q = GEOMETRY.home_pose
    platform = add_stewart_platform(DiagramBuilder(), GEOMETRY, PlantConfig())
    f = platform.static_balance(platform.plant.CreateDefaultContext(), q)
    return float((jacobian(GEOMETRY, q).T @ f)[2] - NominalPlateModel(GEOMETRY).gravity(q)[2])


#: The heave offset a PD-type task-space law keeps against that force: F / Kp_z (m). RNTC's
#: robust term may absorb at most its bound, about 11 N of the 49 (docs/robust_term.md).
HEAVE_OFFSET_M = unmodelled_heave_force() / ControllerConfig().task_space.Kp[2][2]


def four_axis_scenario(kind: str = "RNTC", duration: float = 5.0) -> Scenario:
    return Scenario(
        duration=duration,
        command=four_axis_command(fade_in=1.0),
        controller=ControllerConfig(kind=kind),
    )


@pytest.fixture(scope="module")
def rntc_run():
    return run_scenario(four_axis_scenario("RNTC", 5.0))


def error_in_report_units(result) -> np.ndarray:
    """|q - q_d| after the fade-in, mm for x, y, z and deg for the angles."""
    logs = result.logs
    window = logs["time"] >= METRICS_START
    error = np.abs(tracking_error(logs, result.loop.trajectory)[window])
    return error * np.r_[[1e3] * 3, [180 / math.pi] * 3]


# --------------------------------------------------------------------------------------
# RNTC, 5 s of the four-axis command
# --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_rntc_completes_the_four_axis_command(rntc_run):
    assert rntc_run.status == "completed", rntc_run.message
    assert rntc_run.simulated_time == pytest.approx(5.0)
    # (the last logged row is dropped: its held values were never logged, see
    # ClosedLoop.logs)
    assert rntc_run.logs["time"][-1] > 5.0 - 2 * rntc_run.scenario.logging.period


@pytest.mark.slow
def test_rntc_heave_error_is_the_legs_weight_over_kp_z(rntc_run):
    """The translational error is the constant heave offset that the legs' unmodelled weight
    leaves under RNTC's PD-type law: F / Kp_z (0.2 mm), less what the bounded robust term
    absorbs (at most 11 of 49 N), plus the tracking lag (a fraction of it)."""
    error = error_in_report_units(rntc_run)
    assert np.all(np.isfinite(error))
    signed = tracking_error(rntc_run.logs, rntc_run.loop.trajectory)[
        rntc_run.logs["time"] >= METRICS_START
    ]
    offset = -np.mean(signed[:, 2])  # the plate sags below the command
    assert 0.6 * HEAVE_OFFSET_M < offset < 1.3 * HEAVE_OFFSET_M, (offset, HEAVE_OFFSET_M)
    assert error[:, :3].max() < 2.0 * HEAVE_OFFSET_M * 1e3  # mm: offset plus a small lag
    # The command moves heave by 5 mm and the angles by 2-5 deg: the loop must follow it,
    # not just stay near home (the error is far below the motion it tracks).
    motion = np.ptp(rntc_run.logs["pose"][rntc_run.logs["time"] >= METRICS_START], axis=0)
    assert motion[2] > 9e-3 and np.degrees(motion[3:]).min() > 3.5


@pytest.mark.slow
def test_rntc_error_does_not_grow(rntc_run):
    """Stable, not slowly diverging: the error of the last second is no worse than that of
    the full command period (2 s) before it."""
    logs = rntc_run.logs
    error = np.abs(tracking_error(logs, rntc_run.loop.trajectory))
    t = logs["time"]
    late, earlier = error[t >= 4.0].max(axis=0), error[(t >= 2.0) & (t < 4.0)].max(axis=0)
    assert np.all(late <= 1.5 * earlier + np.r_[[5e-5] * 3, [math.radians(0.01)] * 3])


@pytest.mark.slow
def test_rntc_never_saturates_and_fk_never_fails(rntc_run):
    logs = rntc_run.logs
    assert not np.any(logs["saturated"] > 0.5)  # over the whole run, fade-in included
    assert np.max(np.abs(logs["force"])) < GEOMETRY.cylinder.effort_limit
    assert np.all(logs["fk_status"][:, 0] == 1.0)
    assert np.all(logs["fk_status"][:, 2] <= 1e-7)  # the FK tolerance (paper Sec. 4.1)


@pytest.mark.slow
def test_rntc_loop_closure_holds(rntc_run):
    logs = rntc_run.logs
    gap = logs["closure_gap"]
    assert np.max(gap) * 1e3 < MAX_CLOSURE_GAP_MM
    # Triangle inequality: the rod tip is the cylinder's length from its base joint and the
    # plate anchor is IK(pose) from it, so the two lengths differ by at most the gap.
    stretch = np.abs(inverse_kinematics(GEOMETRY, logs["pose"]) - logs["leg_lengths"])
    assert np.all(stretch <= gap + 1e-9)
    # At rest (t = 0, static balance) the plate hangs on the bushings only: their forces,
    # each at most k_axial * gap (the lateral spring is the softer one), carry its weight (Drake's
    # default gravity, 9.81 m/s^2).
    plant = rntc_run.scenario.plant
    assert plant.bushing_lateral_stiffness <= plant.bushing_stiffness
    assert plant.bushing_stiffness * gap[0].sum() >= GEOMETRY.plate_mass * 9.81


@pytest.mark.slow
def test_rntc_estimate_follows_the_true_pose(rntc_run):
    """The controller acts on q_hat: it must be close to the truth (Fig. 5 order: 0.1 %
    of 435 mm in length is 0.435 mm; the pose error is well below the tracking bound)."""
    logs = rntc_run.logs
    window = logs["time"] >= METRICS_START
    est = np.abs(logs["q_hat"] - logs["pose"])[window]
    assert est[:, :3].max() < 0.1e-3
    assert np.degrees(est[:, 3:].max()) < 0.05


# --------------------------------------------------------------------------------------
# The three baselines, 2.5 s each, against RNTC and each other
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def baselines():
    return {
        kind: run_scenario(four_axis_scenario(kind, BASELINE_DURATION))
        for kind in ("NCFFC", "PIDFFC", "PID")
    }


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["NCFFC", "PIDFFC", "PID"])
def test_baseline_controller_is_stable(kind, baselines):
    result = baselines[kind]
    assert result.status == "completed", result.message
    assert result.simulated_time == pytest.approx(BASELINE_DURATION)
    error = error_in_report_units(result)
    # it follows the command (5 mm of heave, 2-5 deg), not only stays bounded
    assert error[:, :3].max() < 5.0 and error[:, 3:].max() < 2.0  # the amplitudes
    assert not np.any(result.logs["saturated"] > 0.5)
    assert np.all(result.logs["fk_status"][:, 0] == 1.0)
    # The baselines push harder (PID fights the breakaway friction): each bushing stretches
    # by the force through it over its axial stiffness, at most the cylinder's force plus
    # the leg's weight, with some margin for the lateral part.
    leg_weight = 9.81 * (
        PlatformGeometry().cylinder.housing_mass + PlatformGeometry().cylinder.rod_mass
    )
    bound = (
        1.5 * (np.abs(result.logs["force"]).max() + leg_weight) / PlantConfig().bushing_stiffness
    )
    assert np.max(result.logs["closure_gap"]) < bound


@pytest.mark.slow
def test_rntc_rotation_error_is_below_ncffcs_by_a_margin(rntc_run, baselines):
    """The paper's rotational ranking RNTC < NCFFC (Sec. 4.2), on the same window."""
    window = rntc_run.logs["time"] <= BASELINE_DURATION
    rntc = error_in_report_units(rntc_run)[window[rntc_run.logs["time"] >= METRICS_START]]
    ncffc = error_in_report_units(baselines["NCFFC"])
    assert rntc[:, 3:].max() * RNTC_ROTATION_MARGIN < ncffc[:, 3:].max()


@pytest.mark.slow
def test_ncffc_keeps_the_same_heave_offset(baselines):
    """NCFFC has no robust term: its offset is the full F / Kp_z."""
    result = baselines["NCFFC"]
    signed = tracking_error(result.logs, result.loop.trajectory)[
        result.logs["time"] >= METRICS_START
    ]
    assert 0.8 * HEAVE_OFFSET_M < -np.mean(signed[:, 2]) < 1.3 * HEAVE_OFFSET_M


@pytest.mark.slow
def test_pid_without_friction_feed_forward_is_much_worse(baselines):
    """Paper Fig. 7: PID without the friction feed-forward is far worse than PIDFFC."""
    pid, ffc = (error_in_report_units(baselines[k]) for k in ("PID", "PIDFFC"))
    assert pid[:, :3].max() > PID_OVER_PIDFFC * ffc[:, :3].max()
    assert pid[:, 3:].max() > PID_OVER_PIDFFC * ffc[:, 3:].max()


# --------------------------------------------------------------------------------------
# Bad input: refused before anything is built or simulated, the message naming the value.
# Each gain check itself is unit-tested in test_controllers.py; here one case per kind of
# input that only the scenario can check: a gain assigned after construction (as a YAML
# loader does) and a command that leaves the stroke.
# --------------------------------------------------------------------------------------
@pytest.fixture
def nothing_may_run(monkeypatch):
    """Fail the test if the plant is built or a Simulator is created."""
    calls = []

    def forbidden(name):
        def spy(*args, **kwargs):
            calls.append(name)
            raise AssertionError(f"{name} was called for an invalid scenario")

        return spy

    monkeypatch.setattr(rig_module, "add_stewart_platform", forbidden("add_stewart_platform"))
    monkeypatch.setattr(runner_module, "Simulator", forbidden("Simulator"))
    return calls


def refuse(scenario: Scenario, out_dir, calls, *fragments: str) -> str:
    with pytest.raises(ConfigurationError) as info:
        run_scenario(scenario, out_dir=out_dir)
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    assert calls == []
    assert not out_dir.exists() and list(out_dir.parent.iterdir()) == []
    return message


def mutated(**controller_fields) -> Scenario:
    """A valid scenario whose fields are then overwritten, as a YAML loader does (it assigns
    fields after ``__post_init__``, so only ``Scenario.validate`` can catch them)."""
    scenario = four_axis_scenario("RNTC", 2.0)
    for path, value in controller_fields.items():
        target = scenario.controller
        *parents, leaf = path.split("__")
        for name in parents:
            target = getattr(target, name)
        setattr(target, leaf, value)
    return scenario


def test_indefinite_gain_matrix_is_refused(tmp_path, nothing_may_run):
    Kv = np.diag([1350.0, 2700.0, 20300.0, -50.0, 200.0, 27.0])  # symmetric, not > 0
    message = refuse(
        mutated(task_space__Kv=Kv.tolist()),
        tmp_path / "run",
        nothing_may_run,
        "controller.task_space.Kv",
        "min eigenvalue",
        "positive definite",
    )
    assert "-50" in message


def test_k3_at_its_lower_bound_is_accepted():
    scenario = mutated(robust__k3=(0.01 + 2 * 0.2 + 0.01 * 0.2) / 1.2 + 1e-12)
    scenario.validate()  # no error


def test_command_leaving_the_stroke_is_refused(tmp_path, nothing_may_run):
    # Heave 80 mm: the legs (435 mm at home, tilted about 21 deg from vertical) change by
    # about +/-80 mm * cos(21 deg) = 75 mm, past both stroke ends (365 and 510 mm) less their
    # 2 mm margin.
    scenario = four_axis_scenario("RNTC", 3.0)
    scenario.command = CommandConfig(sinusoids=[Sinusoid("z", 80.0, 0.5)], fade_in=1.0)
    message = refuse(
        scenario,
        tmp_path / "run",
        nothing_may_run,
        "command: leg",
        "length at t =",
        f"{GEOMETRY.stroke_min + 0.002:.4f}",
        f"{GEOMETRY.stroke_max - 0.002:.4f}",
    )
    # the value named is a length outside the allowed stroke (the lower end comes first)
    value = float(message.split(" = ")[2].split(" ")[0])
    assert not GEOMETRY.stroke_min + 0.002 <= value <= GEOMETRY.stroke_max - 0.002


def test_bad_scenario_text_is_refused():
    """The YAML path (scenarios.load_scenario) refuses the same values, naming the field."""
    text = """
duration: 2.0
controller:
  kind: RNTC
  robust: {eps2: -1.0}
"""
    with pytest.raises(ConfigurationError, match=r"controller\.robust\.eps2 = -1\.0"):
        load_scenario(text=text)


def all_system_names(diagram) -> set:
    """The names of every system in ``diagram``, those inside its sub-diagrams included."""
    names = set()
    for system in diagram.GetSystems():
        names.add(system.get_name())
        if hasattr(system, "GetSystems"):
            names |= all_system_names(system)
    return names


def test_identity_stages_are_left_out_and_change_nothing(monkeypatch):
    """Without faults of their kind the fault stages, and with ideal drives the actuators,
    are not in the diagram (each would cost a Python call per sample and the
    simulator's bookkeeping per step). Built in, with faults that start only at 0.27 s
    and the actuators' identity PassThrough, they change no logged sample before then."""
    start = 0.27

    def run(faults=()):
        scenario = Scenario(
            duration=0.3, command=four_axis_command(fade_in=1.0), faults=list(faults)
        )
        scenario.logging.metrics_start = 0.0
        result = run_scenario(scenario)
        assert result.ok, result.message
        return result, all_system_names(result.loop.diagram)

    stages = {"encoder_faults", "force_faults", "actuators"}
    lean, names = run()
    assert not names & stages
    loop = lean.loop
    assert loop.encoder_faults is None and loop.force_faults is None
    assert loop.actuators is None
    monkeypatch.setattr(ActuatorConfig, "is_identity", property(lambda self: False))
    full, names = run(
        [
            FaultConfig(kind="bias", start=start, magnitude=1e-3),
            FaultConfig(kind="force_scale", start=start, magnitude=0.5),
        ]
    )
    assert stages <= names
    before = lean.logs["time"] < start - 1e-9
    assert before.sum() == 90
    for name, signal in lean.logs.items():
        np.testing.assert_array_equal(signal[before], full.logs[name][before], err_msg=name)
    # and the faults do act once started: the stages are wired in
    after = ~before
    assert (
        np.abs(full.logs["encoder_readings"][after] - lean.logs["encoder_readings"][after]).max()
        > 0.5e-3
    )


def test_routed_outputs_equal_the_stages_own_ports():
    """Readers of the estimator, controller, supervisor and truth are fed by the
    ``stage_outputs`` Selector (one Python call per stage and sample): after 0.1 s of the
    four-axis command each of its outputs equals the named port of its stage, and the
    readers' inputs equal those ports."""
    scenario = Scenario(duration=0.1, command=four_axis_command(fade_in=0.05))
    scenario.logging.metrics_start = 0.0
    loop = closed_loop_module.build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    loop.initialize(context)
    simulator.AdvanceTo(scenario.duration)
    stages = {
        s.get_name(): s for s in (loop.estimator, loop.controller, loop.supervisor, loop.truth)
    }
    # rig: truth's leg_lengths, task_pose, task_velocity; controller stack: estimator's
    # q_hat, qdot_hat, qddot_hat, fk_status, RNTC's force, saturated, supervisor's force,
    # status, brake
    selectors = {
        part: getattr(loop, part).diagram.GetSubsystemByName("stage_outputs")
        for part in ("rig", "stack")
    }
    assert {k: s.num_output_ports() for k, s in selectors.items()} == {"rig": 3, "stack": 9}
    for selector in selectors.values():
        for i in range(selector.num_output_ports()):
            port = selector.get_output_port(i)
            stage, name = port.get_name().split(".")
            own = stages[stage].GetOutputPort(name)
            value = port.Eval(selector.GetMyContextFromRoot(context))
            np.testing.assert_array_equal(
                value,
                own.Eval(stages[stage].GetMyContextFromRoot(context)),
                err_msg=port.get_name(),
            )
            assert np.any(value != 0.0) or name in (
                "fk_status",
                "saturated",
                "status",
                "brake",  # released in normal operation
            ), name
    for reader, name, stage in (
        (loop.controller, "q_hat", loop.estimator),
        (loop.supervisor, "force", loop.controller),
        (loop.sensor, "true_lengths", loop.truth),
    ):
        source = "leg_lengths" if stage is loop.truth else name
        np.testing.assert_array_equal(
            reader.GetInputPort(name).Eval(reader.GetMyContextFromRoot(context)),
            stage.GetOutputPort(source).Eval(stage.GetMyContextFromRoot(context)),
        )


def test_each_stage_steps_once_per_sample_not_per_integrator_step(monkeypatch):
    """The stages' steps are cached between samples: in 0.3 s (100 samples, 1000 steps of
    the plant) each runs its step about once per sample. A router whose outputs depended
    on time (a Demultiplexer) would rerun the chain at every derivative evaluation."""
    calls = {}
    original = SampledSystem._calc_block

    def counted(self, context, value):
        calls[self.get_name()] = calls.get(self.get_name(), 0) + 1
        return original(self, context, value)

    monkeypatch.setattr(SampledSystem, "_calc_block", counted)
    scenario = Scenario(duration=0.3, command=four_axis_command(fade_in=0.2))
    scenario.logging.metrics_start = 0.0
    result = run_scenario(scenario)
    assert result.ok, result.message
    assert set(calls) == {"estimator", result.loop.controller.get_name(), "supervisor"}
    for name, n in calls.items():
        assert 100 <= n <= 103, (name, n)
