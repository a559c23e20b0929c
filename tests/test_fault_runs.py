"""Faults injected into the closed loop (docs/supervisor.md): each reference fault of
fault_cases.py under RNTC and PIDFFC is detected (encoder faults within 30 ms), the supervisor
reacts as configured, the plate ends at rest inside the stroke, nothing logged is NaN (but the
injected dropout itself), and logs and status are saved. A frozen encoder and a permanent dropout
end in a controlled stop within 5 mm of where the fault began. The fault-free paper experiments
raise no fault."""

import json
import math

import numpy as np
import pytest

from stewart_drake.analysis.fault_cases import CASES, Case, run_case
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_paper_scenario, paper_scenarios
from stewart_drake.hardware.faults import ENCODER_KINDS

START, DURATION = 0.5, 2.0
#: With forces off the brakes hold the plate where it was (hardware/brakes.py); the run
#: goes on long enough for a residual detector's slow trip (0.5 s after the onset).
FORCES_OFF_DURATION = 5.5
FORCE_KINDS = ("force_cut", "force_scale", "delay")
#: A quicker stop than the defaults (the same stages), so that a 2 s run ends on the stops.
QUICK_STOP = dict(hold_time=0.3, lower_speed=0.2, ramp_time=0.1)
STROKE = (0.365, 0.51)
#: A plate at rest on the stops compresses them by its weight / stiffness (< 0.1 mm).
STOP_COMPRESSION = 1e-3


def check_final_rest(row):
    assert row["nan_logs"] == []
    assert row["final_speed_mm_s"] < 2.0 and row["final_rate_deg_s"] < 0.2
    lo, hi = row["final_lengths_mm"]
    assert STROKE[0] - STOP_COMPRESSION <= lo * 1e-3 and hi * 1e-3 <= STROKE[1] + STOP_COMPRESSION


def check_saved(out_dir, row):
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["status"] == "faulted"
    first = summary["supervisor"]["first_fault"]
    assert first["fault"] == row["fault"] and first["time_s"] == pytest.approx(row["time_s"])
    logs = np.load(out_dir / "logs.npz")
    assert {"supervisor_status", "applied_force", "force"} <= set(logs.files)


def fault_case_params():
    quick = {("frozen", "RNTC"), ("dropout", "PIDFFC"), ("force_cut", "RNTC")}
    for case in CASES:
        for controller in ("RNTC", "PIDFFC"):
            marks = () if (case.kind, controller) in quick else (pytest.mark.slow,)
            yield pytest.param(case, controller, marks=marks, id=f"{case.kind}-{controller}")


@pytest.mark.parametrize("case, controller", fault_case_params())
def test_fault_is_detected_and_the_platform_stopped(case, controller, tmp_path):
    duration = FORCES_OFF_DURATION if case.kind in FORCE_KINDS else DURATION
    stop = QUICK_STOP
    if len(case.legs) > 1 and case.kind in ENCODER_KINDS:
        # two bad encoders: the fitted pose leaves two directions to the prior; lowered at
        # the default 50 mm/s (at 200 mm/s the plate was still moving at 2 s)
        duration, stop = 3.5, {}
    row = run_case(case, controller, START, duration, out_dir=tmp_path / "run", **stop)
    assert row["detected"] and row["status"] == "faulted"
    if case.kind in ENCODER_KINDS:
        assert 0 <= row["detection_ms"] <= 30.0
        if len(case.legs) == 1:
            assert row["leg"] == case.legs[0]
    else:
        assert row["detection_ms"] >= 0
    # a cylinder that does not follow its force: forces off (actuator_reaction), since
    # the stop's forces would go through the broken amplifier; otherwise the stop
    off = row["fault"] == "cylinder_not_following"
    assert row["reaction"] == ("forces_off" if off else "controlled_stop")
    assert row["final_state"] == ("off" if off else "stopped")
    check_final_rest(row)
    check_saved(tmp_path / "run", row)


@pytest.mark.parametrize(
    "kind, controller",
    [
        ("frozen", "RNTC"),
        pytest.param("frozen", "PIDFFC", marks=pytest.mark.slow),
        ("dropout", "RNTC"),
        pytest.param("dropout", "PIDFFC", marks=pytest.mark.slow),
    ],
)
def test_frozen_and_lost_encoders_end_in_a_controlled_stop_within_5_mm(kind, controller):
    """The supervisor's defaults: the plate held, at rest, with every joint within 5 mm of
    where it was when the fault began (they ran away within 0.19 s before)."""
    row = run_case(Case(kind), controller, START, START + 0.5)
    assert row["detected"] and row["final_state"] == "hold"
    assert row["max_offset_in_hold_mm"] < 5.0
    assert row["hold_speed_mm_s"] < 2.0
    assert row["nan_logs"] == []


@pytest.mark.parametrize(
    "controller, friction",
    [
        ("RNTC", True),
        ("RNTC", False),
        pytest.param("PIDFFC", True, marks=pytest.mark.slow),
        pytest.param("NCFFC", False, marks=pytest.mark.slow),
    ],
)
def test_forces_off_leaves_the_plate_held_by_its_brakes(controller, friction, tmp_path):
    """Forces off (a frozen encoder, reaction forces_off), friction on and off: the brakes
    hold the plate within a millimetre of where it was (without them, a frictionless
    plant collapses sideways until its state is no longer finite); the summary states
    the final pose and speed."""
    row = run_case(
        Case("frozen"),
        controller,
        START,
        1.5,
        out_dir=tmp_path / "run",
        overrides=[f"plant.friction.enabled={str(friction).lower()}"],
        reaction="forces_off",
    )
    assert row["detected"] and row["reaction"] == "forces_off" and row["final_state"] == "off"
    check_final_rest(row)
    final = json.loads((tmp_path / "run" / "summary.json").read_text())["final"]
    assert final["finite"] and final["at_rest"] and final["speed_mm_s"] < 0.1
    assert np.all(np.isfinite(final["pose"]))


def false_alarm_params():
    for name in paper_scenarios():
        yield pytest.param(name, None, id=name)
    for controller in ("NCFFC", "PIDFFC", "PID"):
        yield pytest.param("four_axis", controller, id=f"four_axis-{controller}")
    yield pytest.param("single_axis_roll", "PID", id="single_axis_roll-PID")


@pytest.mark.slow
@pytest.mark.parametrize("name, controller", false_alarm_params())
def test_no_fault_on_the_fault_free_paper_experiments(name, controller):
    """3 s: the 1 s fade-in and a full period of the slowest (0.5 Hz) sinusoid."""
    scenario = load_paper_scenario(name)
    scenario.duration = 3.0
    if controller:
        scenario.controller.kind = controller
    result = run_scenario(scenario)
    assert result.status == "completed", result.message
    assert not result.summary["supervisor"]["faulted"]
    assert result.summary["bounds"]["within_bounds"], result.summary["bounds"]
    np.testing.assert_array_equal(result.logs["applied_force"], result.logs["force"])


def test_out_of_bounds_run_is_flagged_and_exits_1(tmp_path):
    """effort_limit 10 N: the plate cannot be lifted off its stops (the issue's run that
    said `completed`). With the supervisor off, the run completes out of bounds; the CLI
    exits 1."""
    from stewart_drake.cli import main

    path = tmp_path / "weak.yaml"
    path.write_text(
        "duration: 1.2\ngeometry: {cylinder: {effort_limit: 10.0}}\n"
        "supervisor: {enabled: false}\nlogging: {metrics_start: 0.5}\n"
    )
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and not summary["bounds"]["within_bounds"]
    assert any("max_translation_mm" in v for v in summary["bounds"]["violations"])
    assert math.isfinite(summary["max_translation_mm"])
