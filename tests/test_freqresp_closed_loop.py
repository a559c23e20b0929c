"""The closed loop's frequency responses (``stewart-drake freqresp``,
docs/frequency_response.md): the rig's optional plate-wrench input against Newton-Euler,
RNTC's low-frequency tracking on every axis at home, the report's files, and bad input
refused before any run."""

from __future__ import annotations

import argparse
import copy
import csv
import json

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from stewart_drake import cli
from stewart_drake.analysis.frequency_response import response_metrics
from stewart_drake.analysis.frequency_response_runs import ExcitationPlan, plan_tasks, run_task
from stewart_drake.experiments.closed_loop import build_closed_loop
from stewart_drake.experiments.rig import build_rig
from stewart_drake.experiments.runner import PROGRESS_INTERVAL, run_scenario
from stewart_drake.experiments.scenarios import load_paper_scenario, load_scenario
from stewart_drake.mechanism.geometry import AXES
from stewart_drake.mechanism.rotations import rotation_matrix

#: A short plan: lines from 0.67 to 150 Hz, two realizations of one 1.5 s period each, the
#: default amplitudes and amplitude spectrum; 4.2 s per run.
SHORT = ExcitationPlan(
    band=(0.6, 150.0), lines=20, period=1.5, periods=1, realizations=2, settle=0.3, taper=0.3
)


def system_names(diagram) -> set[str]:
    return {s.get_name() for s in diagram.GetSystems()}


def input_names(diagram) -> set[str]:
    return {diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())}


def test_the_plate_wrench_input_exists_only_when_asked_for():
    """Without the option the rig and the loop have no extra system or port (their logs
    stay bit for bit those of before); with it, one system and one input more."""
    scenario = load_scenario(text="{}")
    q0 = scenario.geometry.home_pose
    plain, with_wrench = (build_rig(scenario, initial_pose=q0, plate_wrench=w) for w in (0, 1))
    assert "force_command" in input_names(plain.diagram)
    assert input_names(with_wrench.diagram) - input_names(plain.diagram) == {"plate_wrench"}
    assert system_names(with_wrench.diagram) - system_names(plain.diagram) == {"plate_wrench"}
    assert system_names(plain.diagram) <= system_names(with_wrench.diagram)
    assert input_names(build_closed_loop(scenario).diagram) == set()
    assert input_names(build_closed_loop(scenario, plate_wrench=True).diagram) == {"plate_wrench"}


def logs_with_a_fixed_plate_wrench(scenario, wrench) -> dict:
    """The logs of ``scenario`` built with the ``plate_wrench`` input, held at ``wrench``,
    advanced in the runner's chunks."""
    loop = build_closed_loop(scenario, plate_wrench=True)
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    loop.initialize(context)
    loop.diagram.GetInputPort("plate_wrench").FixValue(context, np.asarray(wrench, float))
    simulator.Initialize()
    t = 0.0
    while t < scenario.duration:
        t = min(scenario.duration, t + PROGRESS_INTERVAL)
        simulator.AdvanceTo(t)
    return loop.logs(context)


@pytest.mark.slow
def test_a_default_run_is_bit_identical_with_a_zero_plate_wrench_and_moved_by_one():
    """A short four-axis run by the runner (no plate wrench: the default) logs exactly, bit
    for bit, what the loop built with the input and a zero wrench logs; 1 N on the plate
    changes the pose (so the comparison can fail)."""
    scenario = load_paper_scenario("four_axis")
    scenario.duration, scenario.logging.metrics_start = 0.3, 0.0
    default = run_scenario(copy.deepcopy(scenario)).logs
    zero = logs_with_a_fixed_plate_wrench(copy.deepcopy(scenario), np.zeros(6))
    assert default.keys() == zero.keys()
    for name in default:
        assert np.array_equal(default[name], zero[name], equal_nan=True), name
    pushed = logs_with_a_fixed_plate_wrench(scenario, [0, 0, 1.0, 0, 0, 0])
    assert not np.array_equal(default["pose"], pushed["pose"])


def test_a_plate_wrench_accelerates_the_plate_as_newton_euler_says():
    """At rest, the legs' bushings (springs) pass no force at the instant the wrench is
    applied: the plate's acceleration changes by F / m and R I^-1 R^T tau (its centre of
    mass is its origin, the wrench in the world frame), at a pose rotated on every axis."""
    scenario = load_scenario(text="{}")
    g = scenario.geometry
    q0 = g.home_pose + np.array([0.002, -0.001, 0.003, *np.radians([3.0, -2.0, 10.0])])
    rig = build_rig(scenario, initial_pose=q0, plate_wrench=True)
    context = rig.diagram.CreateDefaultContext()
    plant, plate = rig.platform.plant, rig.platform.plate
    plant_context = plant.GetMyMutableContextFromRoot(context)
    force = rig.platform.static_balance(plant_context, q0)
    rig.diagram.GetInputPort("force_command").FixValue(context, force)
    if rig.diagram.HasInputPort("brake_command"):
        rig.diagram.GetInputPort("brake_command").FixValue(context, [0.0])  # released

    def acceleration(wrench):
        rig.diagram.GetInputPort("plate_wrench").FixValue(context, np.asarray(wrench))
        a = plant.EvalBodySpatialAccelerationInWorld(plant_context, plate)
        return np.concatenate([a.translational(), a.rotational()])

    w = np.array([10.0, -5.0, 7.0, 1.0, -2.0, 3.0])
    change = acceleration(w) - acceleration(np.zeros(6))
    R = rotation_matrix(q0[3:])
    inertia = np.diag(g.plate_inertia_diagonal)
    assert np.allclose(change[:3], w[:3] / g.plate_mass, rtol=1e-9, atol=1e-12)
    assert np.allclose(change[3:], R @ np.linalg.solve(inertia, R.T @ w[3:]), rtol=1e-9)
    # torque and force swapped (Drake's SpatialForce is [tau, f]) would not pass
    assert not np.allclose(change[:3], w[3:] / g.plate_mass, rtol=0.1)


@pytest.fixture(scope="module")
def rntc_at_home():
    """RNTC's reference runs on every axis of the four-axis scenario's home pose."""
    scenario = load_paper_scenario("four_axis")
    tasks = [
        t for t in plan_tasks(scenario, SHORT, controllers=("RNTC",)) if t.kind == "reference"
    ]
    return {task.axis: run_task(task) for task in tasks}


@pytest.mark.slow
def test_rntc_tracks_the_reference_within_1_db_at_low_frequency_on_every_axis(rntc_at_home):
    """The four-axis scenario's home pose (its command's pose at t = 0), RNTC: reference
    -> pose within 1 dB of 0 dB at the lowest reliable line (0.67 Hz), and the estimator's
    response (its trackers have a unit gain at rest) within 0.05 dB of it."""
    for axis in AXES:
        result = rntc_at_home[axis]
        assert result.status == "completed", result.message
        assert result.saturated_share == 0.0
        tracking = response_metrics(result.responses["complementary_sensitivity"])
        estimator = response_metrics(result.responses["estimator"])
        assert tracking["low_frequency_hz"] == pytest.approx(1 / SHORT.period)
        assert abs(tracking["low_frequency_db"]) < 1.0, axis
        assert abs(estimator["low_frequency_db"]) < 0.05, axis


@pytest.mark.slow
def test_freqresp_writes_its_report(tmp_path, capsys):
    out = tmp_path / "freqresp"
    code = cli.main(
        [
            "freqresp",
            "four_axis",
            "--axes",
            "z",
            "--controllers",
            "PID",
            "--band",
            "1-30",
            "--period",
            "0.6",
            "--lines",
            "6",
            "--realizations",
            "2",
            "--workers",
            "1",
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "bandwidth (-3 dB) of reference -> pose" in printed
    summary = json.loads((out / "frequency_response.json").read_text())
    assert sorted(summary["files"]) == sorted(
        ["frequency_response.csv", "metrics.csv", "report.md", "bode_z.png"]
    )
    assert {r["transfer"] for r in summary["responses"]} == {
        "complementary_sensitivity",
        "compliance",
        "estimator",
    }
    assert [r["status"] for r in summary["runs"]] == ["completed", "completed"]
    a = summary["assumptions"]
    assert a["band_hz"] == [1.0, 30.0] and a["coherence_threshold"] == 0.99
    assert a["reference_peak"] == {"translation_mm": 5.0, "rotation_deg": 1.5}
    assert summary["operating_point"]["label"] == "home"
    with open(out / "frequency_response.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert {r["unit"] for r in rows} == {"1", "m/N"}
    assert len(rows) == 3 * len(a["excited_lines_hz"])
    compliance = [r for r in rows if r["response"] == "compliance"]
    assert all(float(r["magnitude"]) > 0 for r in compliance)
    with open(out / "metrics.csv", newline="") as stream:
        metrics = list(csv.DictReader(stream))
    assert len(metrics) == 3
    named = {
        "axis",
        "controller",
        "response",
        "unit",
        "low-frequency line [Hz]",
        "low-frequency magnitude [dB]",
        "bandwidth (-3 dB) [Hz]",
        "peak [dB]",
        "peak frequency [Hz]",
        "phase [deg]",
    }
    assert named <= set(metrics[0])
    by_response = {m["response"]: m for m in metrics}
    assert by_response["compliance"]["unit"] == "m/N"
    assert by_response["compliance"]["bandwidth (-3 dB) [Hz]"] == ""  # no 0 dB: none
    assert summary["responses"][0]["lines"]["unit"] in {"1", "m/N"}
    assert "## Bandwidth (-3 dB) of reference -> pose, Hz" in (out / "report.md").read_text()
    assert (out / "bode_z.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "options, named",
    [
        (["--band", "30-1"], "--band"),
        (["--axes", "surge"], "axes"),
        (["--controllers", "LQR"], "controllers"),
        (["--period", "1.0001"], "excitation period"),
        (["--amplitude", "5"], "--amplitude"),
        (
            ["--amplitude", "25,1"],
            "amplitude = [25.0, 1.0] is invalid: allowed two peaks: (0, 20] mm",
        ),
        (["--wrench-amplitude", "100,500"], "(0, 100] N m"),
        (["--band", "1-400"], "< 166.7 Hz"),
        (["--coherence", "1.5"], "coherence threshold"),
        (["--operating-point", "0,0,200,0,0,0"], "leg"),
        (["--figure-format", "bmp"], "--figure-format"),
    ],
)
def test_freqresp_refuses_bad_input_on_one_line_before_any_run(options, named, tmp_path, capsys):
    out = tmp_path / "never"
    try:
        code = cli.main(["freqresp", "four_axis", *options, "--out", str(out)])
    except SystemExit as stop:  # argparse's refusals
        code = stop.code
    assert code == cli.USER_ERROR
    error = capsys.readouterr().err.strip()
    assert error.startswith("stewart-drake: error:") and named in error
    assert len(error.splitlines()) == 1
    assert not out.exists()


def test_freqresp_help(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["freqresp", "--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    assert "usage: stewart-drake freqresp" in text and "docs/frequency_response.md" in text


def test_the_help_states_the_excitation_plans_defaults():
    """``freqresp --help`` names its defaults in words (the CLI does not import the runs'
    module to build its parser); they are the excitation plan's, so a default changed in
    one place and not the other fails here."""
    from stewart_drake.analysis.frequency_response_runs import ExcitationPlan
    from stewart_drake.cli import build_parser

    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    helps = {a.dest: a.help for a in sub.choices["freqresp"]._actions}
    plan = ExcitationPlan()
    stated = {
        "band": f"{plan.band[0]:g}-{plan.band[1]:g}",
        "amplitude": f"{plan.amplitude[0]:g},{plan.amplitude[1]:g}",
        "wrench_amplitude": f"{plan.wrench_amplitude[0]:g},{plan.wrench_amplitude[1]:g}",
        "lines": f"({plan.lines})",
        "period": f"(default {plan.period:g})",
        "realizations": f"(default {plan.realizations})",
        "coherence": f"(default {plan.coherence_threshold:g})",
    }
    for dest, text in stated.items():
        assert text in helps[dest], (dest, text, helps[dest])
