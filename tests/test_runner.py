"""stewart_drake.experiments.runner and ClosedLoop.logs: the logged rows are the values in
effect at their times, results are saved atomically (and cleaned up after a failure), a run
that fails midway keeps what it logged, and every scenario file of diagrams/ loads."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

import stewart_drake.experiments.runner as runner_module
from stewart_drake.digital.commands import four_axis_command
from stewart_drake.digital.estimator import PoseEstimator
from stewart_drake.experiments.closed_loop import build_closed_loop
from stewart_drake.experiments.runner import RunResult, run_scenario, save_results
from stewart_drake.experiments.scenarios import (
    LoggingConfig,
    Scenario,
    dump_scenario,
    library_names,
    load_paper_scenario,
    load_scenario,
    paper_scenarios,
)
from stewart_drake.framework.sampled import SAMPLE_PERIOD

REPO = Path(__file__).resolve().parents[1]


def short_scenario(duration: float, log_period: float = 0.003) -> Scenario:
    # No fade-in: the command moves from t = 0, so a row one period late would show.
    return Scenario(
        name="runner_test",
        duration=duration,
        command=four_axis_command(),
        logging=LoggingConfig(period=log_period, metrics_start=duration / 2),
    )


# --------------------------------------------------------------------------------------
# ClosedLoop.logs: row k is what was in effect at time[k]
# --------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("log_period", [0.001, 0.003])
def test_logged_rows_are_the_values_in_effect_at_their_times(log_period):
    scenario = short_scenario(0.1, log_period)
    loop = build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    loop.initialize(context)
    simulator.Initialize()
    # The plant's truth read straight off the context at every logging time.
    truth_port = loop.truth.GetOutputPort("task_pose")
    truth_context = loop.truth.GetMyContextFromRoot(context)
    count = int(math.floor(scenario.duration / log_period + 1e-9)) + 1
    truth = [truth_port.Eval(truth_context).copy()]
    for k in range(1, count):
        simulator.AdvanceTo(k * log_period)
        truth.append(truth_port.Eval(truth_context).copy())
    simulator.AdvanceTo(scenario.duration)
    logs = loop.logs(context)

    t = logs["time"]
    # Every logging time up to the end (a last row whose value cannot be known may be left
    # out, never one in the middle).
    assert len(t) in (count, count - 1)
    np.testing.assert_allclose(t, np.arange(len(t)) * log_period, rtol=0, atol=1e-12)
    # The command is a zero-order hold at 3 ms: in effect at t_k is its sample at
    # floor(t_k / 3 ms) * 3 ms (t_k itself included when it is a sample time).
    held = np.floor(t / SAMPLE_PERIOD + 1e-9) * SAMPLE_PERIOD
    q, qd, qdd = loop.trajectory.evaluate(held)
    expected = np.hstack([q, qd, qdd])
    assert logs["reference"].shape == expected.shape
    np.testing.assert_allclose(logs["reference"], expected, rtol=0, atol=1e-12)
    # ... which a one-sample shift would not match (the test can tell them apart).
    assert np.max(np.abs(np.roll(expected, 1, axis=0)[1:] - expected[1:])) > 1e-6
    np.testing.assert_allclose(logs["pose"], np.array(truth[: len(t)]), rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------
# save_results: atomic replacement, no temporary folder left, cleanup after a failure
# --------------------------------------------------------------------------------------
def fake_result(value: float) -> RunResult:
    logs = {"time": np.arange(4) * 0.003, "pose": np.full((4, 6), value)}
    summary = {"status": "completed", "value": value}
    return RunResult(
        Scenario(name=f"saved_{value:g}"),
        "completed",
        "",
        logs,
        summary,
        wall_time=0.1,
        simulated_time=0.009,
    )


def hidden_entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture
def old_run(tmp_path) -> Path:
    """A results folder from an earlier run, with a file the new run does not write."""
    out = save_results(fake_result(1.0), tmp_path / "run", replay_html="<html>old</html>")
    return out


def test_save_results_replaces_the_old_folder(old_run, monkeypatch):
    seen = []  # what each rename moves into place, at the moment it does
    real_replace = os.replace

    def spy(src, dst):
        if Path(dst) == old_run:
            seen.append(sorted(p.name for p in Path(src).iterdir()))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    assert save_results(fake_result(2.0), old_run) == old_run
    # The new folder was complete before it took the name.
    assert seen == [["logs.npz", "scenario.yaml", "signals.json", "summary.json"]]
    assert sorted(p.name for p in old_run.iterdir()) == [
        "logs.npz",
        "scenario.yaml",
        "signals.json",
        "summary.json",
    ]
    with np.load(old_run / "logs.npz") as data:
        np.testing.assert_array_equal(data["pose"], np.full((4, 6), 2.0))
    assert json.loads((old_run / "summary.json").read_text())["value"] == 2.0
    assert load_scenario(old_run / "scenario.yaml").name == "saved_2"
    assert hidden_entries(old_run.parent) == []


def test_save_results_into_a_new_folder_leaves_no_temporary(tmp_path):
    out = save_results(fake_result(3.0), tmp_path / "deep" / "run")
    assert sorted(p.name for p in out.iterdir()) == [
        "logs.npz",
        "scenario.yaml",
        "signals.json",
        "summary.json",
    ]
    assert hidden_entries(out.parent) == []


def _fail_writing(monkeypatch):
    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(runner_module.np, "savez_compressed", broken)


def _fail_moving_into_place(monkeypatch):
    real_replace = os.replace

    def broken(src, dst):  # refuse moving the NEW folder (a hidden temporary) into place
        if Path(dst).name == "run" and ".old-" not in Path(src).name:
            raise OSError("rename refused")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", broken)


@pytest.mark.parametrize(
    "break_it", [_fail_writing, _fail_moving_into_place], ids=["writing", "moving_into_place"]
)
def test_failed_save_keeps_the_old_folder_and_leaves_no_temporary(old_run, monkeypatch, break_it):
    before = {p.name: p.read_bytes() for p in old_run.iterdir()}
    break_it(monkeypatch)
    with pytest.raises(OSError):
        save_results(fake_result(2.0), old_run)
    monkeypatch.undo()
    assert old_run.is_dir()
    assert {p.name: p.read_bytes() for p in old_run.iterdir()} == before
    assert hidden_entries(old_run.parent) == []


# --------------------------------------------------------------------------------------
# A run that fails midway keeps its logs and its summary
# --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_failed_run_keeps_the_logs_up_to_the_failure(tmp_path, monkeypatch):
    calls = {"n": 0}
    step = PoseEstimator.write_step
    fail_after = 60  # one step per 3 ms sample: the estimator breaks at t = 0.177 s

    def breaking_step(self, context, x, out):
        calls["n"] += 1
        if calls["n"] > fail_after:
            raise RuntimeError("estimator broke on purpose")
        return step(self, context, x, out)

    monkeypatch.setattr(PoseEstimator, "write_step", breaking_step)
    scenario = short_scenario(0.5)
    scenario.logging.metrics_start = 0.1
    result = run_scenario(scenario, out_dir=tmp_path / "run")
    assert result.status == "failed" and not result.ok
    assert "estimator broke on purpose" in result.message
    fail_time = (fail_after - 1) * SAMPLE_PERIOD
    assert fail_time - 0.01 < result.simulated_time < fail_time + 0.01
    t = result.logs["time"]
    assert t[0] == 0.0 and fail_time - 0.01 < t[-1] < fail_time + 0.01
    for name, signal in result.logs.items():
        assert len(signal) == len(t) and np.all(np.isfinite(signal)), name
    saved = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert saved["status"] == "failed" and "estimator broke on purpose" in saved["message"]
    assert saved["samples"] == int(np.sum(t >= 0.1)) > 0
    with np.load(tmp_path / "run" / "logs.npz") as data:
        np.testing.assert_array_equal(data["time"], t)


# --------------------------------------------------------------------------------------
# Every scenario of the library diagrams/scenarios.yaml
# --------------------------------------------------------------------------------------
LIBRARY = REPO / "diagrams" / "scenarios.yaml"
PAPER = (
    "default",
    "four_axis",
    "four_axis_payload",
    "four_axis_payload_integral",
    "four_axis_legs_model",
    "single_axis_roll",
    "estimator_check",
    "angular_rate_check",
    "pid_vs_pidffc",
)


def test_the_paper_scenarios_are_there():
    assert set(library_names(LIBRARY.read_text())) >= set(PAPER)
    assert set(paper_scenarios()) >= set(PAPER)


@pytest.mark.parametrize("name", PAPER)
def test_paper_scenario_loads_and_validates(name):
    scenario = load_scenario(LIBRARY, child_name=name)
    assert scenario.name == name
    scenario.validate()
    assert dump_scenario(load_paper_scenario(name)) == dump_scenario(scenario)
