"""The whole loop (plant -> sensor -> estimator -> controller -> plant) under the paper's
four-axis command (SPEC section 7), and bad input refused before anything is simulated.

The plant is the default one: bushing closures, LuGre friction per cylinder, leg and rotor
inertia the controllers' nominal model does not know, encoder noise (LengthSensorConfig's
2 um standard deviation) with quantisation.
"""

import math

import numpy as np
import pytest

import stewart_drake.closed_loop as closed_loop_module
import stewart_drake.runner as runner_module
from stewart_drake.commands import CommandConfig, Sinusoid, four_axis_command
from stewart_drake.errors import ConfigurationError
from stewart_drake.gains import ControllerConfig
from stewart_drake.geometry import PlatformGeometry
from stewart_drake.kinematics import inverse_kinematics
from stewart_drake.metrics import tracking_error
from stewart_drake.plant import PlantConfig
from stewart_drake.runner import run_scenario
from stewart_drake.scenarios import Scenario, load_scenario

GEOMETRY = PlatformGeometry()
METRICS_START = 1.0  # s: the end of the command's fade-in

# Bounds on the tracking error of RNTC (mm, deg), from the physics, not from a run:
# - the largest force the nominal model leaves out is the legs' weight, 49 N, nearly all in
#   heave (docs/robust_term.md); against the heave stiffness Kp_z = 2.5e5 N/m it is a
#   0.2 mm offset that neither NCFFC nor RNTC integrates away;
# - the paper's hardware RNTC stays below 0.4 mm / 0.3 deg (SPEC section 7). The simulated
#   plant has the same kinds of uncertainty (friction spread, unmodelled legs, encoder
#   noise), so 1 mm (2.5x the paper, 5x the legs' offset) and the paper's own 0.3 deg
#   separate "bounded and paper-like" from a loop that rings or drifts.
RNTC_MAX_TRANSLATION_MM = 1.0
RNTC_MAX_ROTATION_DEG = 0.3
# The bushings (the legs' 5e7 N/m, docs/leg_stiffness.md) carry the plate's share of the
# load, about 40 N of weight per leg plus small inertial forces on this command
# (< 1.4 rad/s^2), and the legs' own few newtons across them (5e6 N/m): 0.005 mm = 250 N
# along a leg (issue 7's bound).
MAX_CLOSURE_GAP_MM = 0.005

# Stability bounds of the baselines over a shorter run (mm, deg). The joint-space PID without
# the friction feed-forward fights the breakaway force 1.2 Fc <= 106 N with its proportional
# stiffness A kp = 267 * 100 = 2.67e4 N/m: up to 4 mm of leg error before the integral
# catches up, so 5 mm / 3 deg; with the feed-forward (PIDFFC) or the task-space law (NCFFC)
# the remaining error is friction mismatch and the legs' weight, well below 2 mm / 1 deg
# (the paper's hardware PIDFFC: > 1.0 mm / > 1.5 deg, NCFFC > 0.5 mm / > 0.4 deg).
BASELINE_BOUNDS = {"NCFFC": (2.0, 1.0), "PIDFFC": (2.0, 1.0), "PID": (5.0, 3.0)}


def four_axis_scenario(kind: str = "RNTC", duration: float = 5.0) -> Scenario:
    return Scenario(duration=duration, command=four_axis_command(fade_in=1.0),
                    controller=ControllerConfig(kind=kind))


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
def test_rntc_completes_the_four_axis_command(rntc_run):
    assert rntc_run.status == "completed", rntc_run.message
    assert rntc_run.simulated_time == pytest.approx(5.0)
    # (the last logged row is dropped: its held values were never logged, see
    # ClosedLoop.logs)
    assert rntc_run.logs["time"][-1] > 5.0 - 2 * rntc_run.scenario.logging.period


def test_rntc_tracking_errors_are_bounded(rntc_run):
    error = error_in_report_units(rntc_run)  # recomputed from the logs and the command
    assert np.all(np.isfinite(error))
    assert error[:, :3].max() < RNTC_MAX_TRANSLATION_MM
    assert error[:, 3:].max() < RNTC_MAX_ROTATION_DEG
    # The command moves heave by 5 mm and the angles by 2-5 deg: the loop must follow it,
    # not just stay near home (the error is far below the motion it tracks).
    motion = np.ptp(rntc_run.logs["pose"][rntc_run.logs["time"] >= METRICS_START], axis=0)
    assert motion[2] > 9e-3 and np.degrees(motion[3:]).min() > 3.5


def test_rntc_error_does_not_grow(rntc_run):
    """Stable, not slowly diverging: the error of the last second is no worse than that of
    the full command period (2 s) before it."""
    logs = rntc_run.logs
    error = np.abs(tracking_error(logs, rntc_run.loop.trajectory))
    t = logs["time"]
    late, earlier = error[t >= 4.0].max(axis=0), error[(t >= 2.0) & (t < 4.0)].max(axis=0)
    assert np.all(late <= 1.5 * earlier + np.r_[[5e-5] * 3, [math.radians(0.01)] * 3])


def test_rntc_never_saturates_and_fk_never_fails(rntc_run):
    logs = rntc_run.logs
    assert not np.any(logs["saturated"] > 0.5)  # over the whole run, fade-in included
    assert np.max(np.abs(logs["force"])) < GEOMETRY.cylinder.effort_limit
    assert np.all(logs["fk_status"][:, 0] == 1.0)
    assert np.all(logs["fk_status"][:, 2] <= 1e-7)  # the FK tolerance (paper Sec. 4.1)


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


def test_rntc_estimate_follows_the_true_pose(rntc_run):
    """The controller acts on q_hat: it must be close to the truth (Fig. 5 order: 0.1 %
    of 435 mm in length is 0.435 mm; the pose error is well below the tracking bound)."""
    logs = rntc_run.logs
    window = logs["time"] >= METRICS_START
    est = np.abs(logs["q_hat"] - logs["pose"])[window]
    assert est[:, :3].max() < 0.1e-3
    assert np.degrees(est[:, 3:].max()) < 0.05


# --------------------------------------------------------------------------------------
# The three baselines, 2.5 s each
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["NCFFC", "PIDFFC", "PID"])
def test_baseline_controller_is_stable(kind):
    result = run_scenario(four_axis_scenario(kind, 2.5))
    assert result.status == "completed", result.message
    assert result.simulated_time == pytest.approx(2.5)
    error = error_in_report_units(result)
    max_mm, max_deg = BASELINE_BOUNDS[kind]
    assert error[:, :3].max() < max_mm
    assert error[:, 3:].max() < max_deg
    assert not np.any(result.logs["saturated"] > 0.5)
    assert np.all(result.logs["fk_status"][:, 0] == 1.0)
    # The baselines push harder (PID fights the breakaway friction): each bushing stretches
    # by the force through it over its axial stiffness, at most the cylinder's force plus
    # the leg's weight, with some margin for the lateral part.
    leg_weight = 9.81 * (PlatformGeometry().cylinder.housing_mass
                         + PlatformGeometry().cylinder.rod_mass)
    bound = 1.5 * (np.abs(result.logs["force"]).max() + leg_weight) \
        / PlantConfig().bushing_stiffness
    assert np.max(result.logs["closure_gap"]) < bound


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

    monkeypatch.setattr(closed_loop_module, "add_stewart_platform",
                        forbidden("add_stewart_platform"))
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
    message = refuse(mutated(task_space__Kv=Kv.tolist()), tmp_path / "run", nothing_may_run,
                     "controller.task_space.Kv", "min eigenvalue", "positive definite")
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
    message = refuse(scenario, tmp_path / "run", nothing_may_run, "command: leg",
                     "length at t =", f"{GEOMETRY.stroke_min + 0.002:.4f}",
                     f"{GEOMETRY.stroke_max - 0.002:.4f}")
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
