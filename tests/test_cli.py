"""The ``stewart-drake`` command line: help, user errors (one line, exit 2, nothing written),
``simulate`` results on disk, a diverging run, ``validate`` and ``diagram``."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from stewart_drake import cli
from stewart_drake.digital.commands import trajectory
from stewart_drake.digital.gains import PAPER_KV
from stewart_drake.experiments.scenarios import load_scenario
from stewart_drake.mechanism.kinematics import inverse_kinematics

SHORT = {
    "name": "short",
    "duration": 1.5,
    "logging": {"metrics_start": 0.5},
    "command": {
        "fade_in": 0.5,
        "sinusoids": [{"axis": "roll", "amplitude": 2.0, "frequency": 0.5}],
    },
}


def write_scenario(tmp_path: Path, data: dict | str, name: str = "scenario.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    "command",
    [
        [],
        ["simulate"],
        ["reproduce"],
        ["diagram"],
        ["validate"],
        ["workspace"],
        ["trajectory"],
        ["calibrate"],
        ["teleop"],
        ["rig"],
        ["control"],
        ["export"],
    ],
)
def test_help_exits_zero(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(command + ["--help"])
    assert exit_info.value.code == 0
    assert "usage: stewart-drake" in capsys.readouterr().out


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.startswith("stewart-drake ")


BAD_SCENARIOS = {
    "unknown nested key": (
        dict(SHORT, controller={"robust": {"r9": 1.0}}),
        "controller.robust.r9",
    ),
    "wrong type": (dict(SHORT, duration="abc"), "'duration'"),
    "wrong type in a list": (
        dict(
            SHORT,
            command={
                "sinusoids": [
                    {"axis": "roll", "amplitude": 1.0, "frequency": 0.5},
                    {"axis": "z", "amplitude": "big", "frequency": 0.5},
                ]
            },
        ),
        "command.sinusoids[1].amplitude",
    ),
    "negative duration": (dict(SHORT, duration=-1.0), "duration = -1.0"),
    "command outside the workspace": (
        dict(SHORT, command={"sinusoids": [{"axis": "z", "amplitude": 300.0, "frequency": 0.5}]}),
        "command: leg",
    ),
    "YAML syntax": ("duration: [1.5\n", "YAML syntax error at line"),
}


@pytest.mark.parametrize("case", list(BAD_SCENARIOS))
@pytest.mark.parametrize("command", ["simulate", "validate"])
def test_bad_scenario_is_one_line_exit_2_nothing_written(case, command, tmp_path, capsys):
    data, named = BAD_SCENARIOS[case]
    path = write_scenario(tmp_path, data)
    out = tmp_path / "out"
    argv = [command, str(path)] + (["--out", str(out)] if command == "simulate" else [])
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("stewart-drake: error: ") and named in lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenario.yaml"]


def test_missing_scenario_file(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["simulate", str(tmp_path / "nope.yaml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.yaml" in err and "no such file" in err
    assert not out.exists()


def test_metrics_window_beyond_the_run_is_a_user_error(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["simulate", "four_axis", "--duration", "0.5", "--out", str(out)]) == 2
    assert "logging.metrics_start" in capsys.readouterr().err
    assert not out.exists()


def test_bad_option_value_exits_2(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["simulate", "four_axis", "--duration", "-3"])
    assert exit_info.value.code == 2
    assert "must be > 0" in capsys.readouterr().err


@pytest.mark.slow
def test_installed_entry_point_reports_user_error_without_traceback(tmp_path):
    exe = shutil.which("stewart-drake")
    argv = [exe] if exe else [sys.executable, "-m", "stewart_drake.cli"]
    path = write_scenario(tmp_path, dict(SHORT, duration="abc"))
    done = subprocess.run(
        argv + ["validate", str(path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"stewart-drake: error: scenario file {str(path)!r} is invalid: key 'duration': "
        "could not convert string to float: 'abc'"
    ]


def test_validate_ok(tmp_path, capsys):
    assert cli.main(["validate", str(write_scenario(tmp_path, SHORT)), "--controller", "PID"]) == 0
    assert capsys.readouterr().out.startswith("OK: ")


@pytest.mark.slow
def test_simulate_writes_logs_summary_and_scenario(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        cli.main(
            [
                "simulate",
                str(write_scenario(tmp_path, SHORT)),
                "--controller",
                "NCFFC",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "completed" in printed and "roll" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["controller"] == "NCFFC"
    logs = np.load(out / "logs.npz")
    assert logs["time"][-1] == pytest.approx(1.5, abs=0.004)
    assert logs["pose"].shape == (len(logs["time"]), 6)
    # The roll command (2 deg) shows in the true pose: the run really tracked it.
    assert np.degrees(np.ptp(logs["pose"][:, 3])) > 2.0
    again = load_scenario(out / "scenario.yaml")  # what was run, loadable as a scenario
    assert again.duration == 1.5 and again.controller.kind == "NCFFC"
    assert sorted(p.name for p in out.iterdir()) == [
        "logs.npz",
        "scenario.yaml",
        "signals.json",
        "summary.json",
    ]
    # The command's margins, kept with the run: the least stroke margin per leg, as the
    # inverse kinematics of the command every 3 ms says.
    traj = trajectory(again.command, again.geometry)
    lengths = inverse_kinematics(
        again.geometry, traj.evaluate(np.append(np.arange(0, 1.5, 0.003), 1.5))[0]
    )
    lo, hi = again.geometry.stroke
    np.testing.assert_allclose(
        summary["command_margins"]["stroke_margin_mm"]["per_leg"],
        1e3 * np.minimum(lengths - lo, hi - lengths).min(axis=0),
        rtol=1e-6,
    )


@pytest.mark.slow
def test_diverging_run_keeps_its_logs_and_status(tmp_path, capsys):
    """A Kv 100 times the paper's passes Lemma 3.1 (it is still symmetric positive definite)
    but makes the 3 ms loop unstable: without the supervisor the run stops as diverged;
    with it, the supervisor stops the platform (faulted); exit code 1 both times."""
    kv = (100 * np.array(PAPER_KV)).tolist()
    controller = {"kind": "NCFFC", "task_space": {"Kv": kv}}
    path = write_scenario(
        tmp_path, dict(SHORT, controller=controller, supervisor={"enabled": False})
    )
    out = tmp_path / "run"
    assert cli.main(["simulate", str(path), "--out", str(out)]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "diverged" and summary["simulated_time_s"] < 1.5
    assert "diverged" in capsys.readouterr().out
    assert len(np.load(out / "logs.npz")["time"]) >= 1
    path = write_scenario(tmp_path, dict(SHORT, controller=controller))
    assert cli.main(["simulate", str(path), "--out", str(out)]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "faulted" and summary["supervisor"]["faulted"]
    assert "supervisor:" in capsys.readouterr().out


def test_diagram_dot(tmp_path, capsys):
    target = tmp_path / "loop.dot"
    assert cli.main(["diagram", "--out", str(target)]) == 0
    text = target.read_text()
    assert text.lstrip().startswith("digraph") and "estimator" in text


def test_diagram_rejects_unknown_format(tmp_path, capsys):
    assert cli.main(["diagram", "--out", str(tmp_path / "loop.jpg")]) == 2
    assert "--out" in capsys.readouterr().err and not (tmp_path / "loop.jpg").exists()


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_redraws_on_a_terminal_and_stays_short_elsewhere():
    log, tty = io.StringIO(), _Tty()
    for stream in (log, tty):
        bar = cli.ProgressBar(10, "run", stream=stream)
        for k in range(1, 11):
            bar.update(k, note="a run finished" if k == 10 else "")
        bar.close()
    assert log.getvalue().count("\n") == 1 and "10.0/10" in log.getvalue()
    assert tty.getvalue().count("\r") == 10 and tty.getvalue().endswith("\n")
    assert "[" + "#" * 28 + "]" in tty.getvalue()


def test_diagram_without_graphviz_writes_the_dot_file_and_says_so(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cli.shutil, "which", lambda name: None)
    assert cli.main(["diagram", "--out", str(tmp_path / "loop.svg")]) == 1
    assert "'dot' program is not installed" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["loop.dot"]


@pytest.mark.slow
def test_diagram_svg(tmp_path, capsys):
    if shutil.which("dot") is None:  # .ci/run installs Graphviz; under CI=true it must be
        why = "Graphviz's dot is not installed (apt-get install graphviz)"
        pytest.fail(why) if os.environ.get("CI") == "true" else pytest.skip(why)
    target = tmp_path / "loop.svg"
    assert cli.main(["diagram", "--out", str(target)]) == 0
    text = target.read_text()
    assert "<svg" in text and "estimator" in text


@pytest.mark.slow
def test_ctrl_c_during_a_run_exits_130_and_saves_it_as_interrupted(tmp_path, monkeypatch, capsys):
    """Ctrl-C (KeyboardInterrupt) in the middle of the simulation: exit code 130, and the
    partial run is saved with status ``interrupted`` and what it logged."""
    from stewart_drake.digital.estimator import PoseEstimator

    calls = {"n": 0}
    step = PoseEstimator.write_step

    def interrupted_step(self, context, x, out):
        calls["n"] += 1
        if calls["n"] > 100:  # t = 0.3 s
            raise KeyboardInterrupt
        return step(self, context, x, out)

    monkeypatch.setattr(PoseEstimator, "write_step", interrupted_step)
    out = tmp_path / "run"
    assert cli.main(["simulate", str(write_scenario(tmp_path, SHORT)), "--out", str(out)]) == 130
    saved = [json.loads(p.read_text()) for p in tmp_path.rglob("summary.json")]
    assert [s["status"] for s in saved] == ["interrupted"]
    assert 0.25 < saved[0]["simulated_time_s"] < 0.35


def test_realtime_paces_the_run_and_the_summary_states_the_achieved_rate(tmp_path, capsys):
    """``--realtime 2`` sets the simulator's target rate: the run may not go faster than
    twice real time (Drake's Simulator sleeps), and summary.json holds the target and the
    achieved rate, which the printed line quotes."""
    out = tmp_path / "run"
    argv = ["simulate", str(write_scenario(tmp_path, dict(SHORT, duration=0.6)))]
    argv += ["--metrics-start", "0.3", "--realtime", "2", "--out", str(out)]
    assert cli.main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    realtime = summary["realtime"]
    assert realtime["target_rate"] == 2.0
    assert 0.0 < realtime["achieved_rate"] <= 2.0 * 1.02
    assert summary["wall_time_s"] >= 0.6 / 2.0 * 0.98
    assert "target 2x" in capsys.readouterr().out


@pytest.mark.parametrize("rate", ["0", "-1", "abc"])
def test_a_bad_realtime_rate_or_port_is_a_user_error(rate, capsys):
    for argv, words in (
        (["--realtime", rate, "--duration", "1"], "--realtime"),
        (["--meshcat-port", "70000"], "[1, 65535]"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            cli.main(["simulate", *argv])
        assert exit_info.value.code == 2
        assert words in capsys.readouterr().err


@pytest.mark.slow
def test_a_live_meshcat_run_keeps_its_recording(tmp_path):
    """A run shown live in Meshcat records itself: the recording is published into that
    Meshcat (its animation plays the run back) and saved as replay.html."""
    from stewart_drake.experiments.runner import run_scenario
    from stewart_drake.experiments.visualization import start_meshcat

    scenario = load_scenario(write_scenario(tmp_path, dict(SHORT, duration=0.6)))
    scenario.logging.metrics_start = 0.3
    meshcat = start_meshcat(verbose=False)
    result = run_scenario(scenario, tmp_path / "run", meshcat=meshcat)
    assert result.status == "completed"
    html = (tmp_path / "run" / "replay.html").read_text()
    assert "animation" in html and len(html) > 1e5
    assert "replay.html" in json.loads((tmp_path / "run" / "summary.json").read_text())["files"]
