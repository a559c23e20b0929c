"""The reproduction job on short runs: report.json's shape, the figures, report.md's table; and the
report's reading, checked on made-up numbers whose ranking is known."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import numpy as np
import pytest

from stewart_drake import cli
from stewart_drake.digital.gains import PAPER_CONTROLLERS, PAPER_KV, ControllerConfig
from stewart_drake.reproduction import report, reproduce

FIGURES = [
    "fig05_estimator_check.png",
    "fig06_angular_rate_check.png",
    "fig07_pid_vs_pidffc.png",
    "fig08_roll_PIDFFC.png",
    "fig09_roll_NCFFC.png",
    "fig10_roll_RNTC.png",
    "fig11_four_axis_PIDFFC.png",
    "fig12_four_axis_NCFFC.png",
    "fig13_four_axis_RNTC.png",
    "fig14_max_errors.png",
]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "out"
    code = cli.main(
        [
            "reproduce",
            "--out",
            str(out),
            "--duration",
            "1.0",
            "--metrics-start",
            "0.5",
            "--jobs",
            "2",
            "--no-html",
        ]
    )
    return code, out


@pytest.mark.slow
def test_reproduce_exits_zero_and_writes_everything(reproduced):
    code, out = reproduced
    assert code == 0
    assert {p.name for p in out.iterdir()} == set(FIGURES) | {"report.json", "report.md", "runs"}
    runs = {p.name for p in (out / "runs").iterdir()}
    assert runs == {f"{e}_{c}" for e in reproduce.EXPERIMENTS for c in PAPER_CONTROLLERS} | {
        f"{e}_{c}" for e, c in reproduce.EXTENSION_RUNS
    }


@pytest.mark.slow
def test_report_json_shape(reproduced):
    _, out = reproduced
    data = json.loads((out / "report.json").read_text())
    # Every run follows its command: errors below the commanded amplitudes (four-axis: 5 mm
    # of heave, 2 deg the smallest angle; roll: 5 deg), and PID is the worst of the four in
    # rotation (no friction feed-forward, Fig. 7).
    for experiment, (mm, deg) in (("four_axis", (5.0, 2.0)), ("single_axis_roll", (5.0, 5.0))):
        runs = data["experiments"][experiment]
        assert set(runs) == set(PAPER_CONTROLLERS)
        for entry in runs.values():
            assert entry["status"] == "completed"
            assert 0 < entry["max_translation_mm"] < mm and 0 < entry["max_rotation_deg"] < deg
        assert max(runs, key=lambda c: runs[c]["max_rotation_deg"]) == "PID"
    # Every claim of the table has a verdict (every run it reads completed).
    assert [r["id"] for r in data["claims"] if r["verdict"] == "no data"] == []
    # Fig. 5: the paper's claim, IK of the estimates within 0.1 % of 435 mm of the encoders.
    assert 0 < data["checks"]["estimator_check"]["max_percent_of_home_length"] < 0.1
    assert set(data["checks"]["angular_rate_check"]["error_deg_s"]["roll"]) == {"max", "rms"}
    assert data["settings"]["duration_s"]["four_axis_RNTC"] == 1.0
    assert data["all_completed"] is True and data["reading"]
    # beyond the paper: the legs in the task-space laws' nominal model remove most of the
    # heave offset their weight leaves under the plate-only model
    offsets = {
        (r["experiment"], r["controller"]): r["heave_offset_mm"] for r in data["heave_offset"]
    }
    for kind in ("RNTC", "NCFFC"):
        plate, legs = offsets[("four_axis", kind)], offsets[("four_axis_legs_model", kind)]
        assert plate < -0.1 and abs(legs) < 0.5 * abs(plate)


@pytest.mark.slow
def test_figures_are_images(reproduced):
    _, out = reproduced
    for name in FIGURES:
        image = mpimg.imread(out / name)
        assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 500
        assert image[..., :3].std() > 0.05  # something is drawn


@pytest.mark.slow
def test_report_md_has_the_table(reproduced):
    _, out = reproduced
    text = (out / "report.md").read_text()
    assert "| experiment | controller | status | max transl. (mm) | paper (mm)" in text
    for experiment in ("four_axis", "single_axis_roll"):
        for kind in PAPER_CONTROLLERS:
            assert f"| {experiment} | {kind} | completed |" in text
    assert "| four_axis | RNTC | completed |" in text and "| < 0.4 |" in text
    assert "## Reading" in text
    assert "| four-axis | RNTC | plate + legs + rotors |" in text


@pytest.mark.slow
def test_reproduce_exits_1_when_a_run_fails(tmp_path, capsys):
    """The task-space runs go unstable (Kv 100 times the paper's, as in test_cli) and the
    supervisor (on by default) stops them: the job still writes its report, lists them as
    failed and exits 1."""
    kv = (100 * np.array(PAPER_KV)).tolist()
    out = tmp_path / "out"
    code = cli.main(
        [
            "reproduce",
            "--out",
            str(out),
            "--duration",
            "0.8",
            "--metrics-start",
            "0.1",
            "--jobs",
            "2",
            "--no-html",
            "--set",
            f"controller.task_space.Kv={json.dumps(kv)}",
        ]
    )
    assert code == 1
    data = json.loads((out / "report.json").read_text())
    assert data["all_completed"] is False
    assert {"four_axis/RNTC", "four_axis/NCFFC"} <= set(data["failed_runs"])
    assert "four_axis/PID" not in data["failed_runs"]  # the joint-space PID has no Kv
    assert "failed: four_axis_RNTC: faulted" in capsys.readouterr().err


def test_reproduce_user_error_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["reproduce", "--out", str(out), "--duration", "0.5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "logging.metrics_start" in err
    assert not out.exists()


# ---------------------------------------------------------------------------------------
# The reading on made-up numbers
# ---------------------------------------------------------------------------------------
def _summary(mm: float, deg: float, roll: float | None = None) -> dict:
    tracking = {d: {"max": mm, "rms": mm / 3} for d in ("x", "y", "z")}
    tracking.update({d: {"max": deg, "rms": deg / 3} for d in ("roll", "pitch", "yaw")})
    if roll is not None:
        tracking["roll"] = {"max": roll, "rms": roll / 3}
    return {
        "status": "completed",
        "max_translation_mm": mm,
        "max_rotation_deg": deg,
        "tracking": tracking,
        "max_force_n": 100.0,
    }


def _data(four_axis: dict, roll: dict) -> dict:
    summaries = {
        "four_axis": {c: _summary(*v) for c, v in four_axis.items()},
        "single_axis_roll": {c: _summary(*v) for c, v in roll.items()},
    }
    configs = {k: ControllerConfig(kind=k) for k in PAPER_CONTROLLERS}
    return report.build(
        summaries,
        {},
        configs,
        {
            "duration_s": {"a": 5.0},
            "metrics_start_s": {"a": 1.0},
            "jobs": 1,
            "runs_wall_time_s": 1.0,
        },
        [],
    )


PAPER_LIKE = {"RNTC": (0.3, 0.2), "NCFFC": (0.6, 0.5), "PIDFFC": (1.2, 2.0), "PID": (3, 3)}


def test_reading_states_a_reproduced_ranking_and_its_ratios():
    data = _data(
        PAPER_LIKE,
        {
            "RNTC": (0.1, 0.1, 0.12),
            "NCFFC": (0.2, 0.2, 0.11),
            "PIDFFC": (0.4, 0.3, 0.1),
            "PID": (1, 1, 1),
        },
    )
    assert data["ranking"]["four_axis"]["max_translation_mm"]["reproduces"] is True
    assert data["ranking"]["four_axis"]["max_translation_mm"]["NCFFC_over_RNTC"] == pytest.approx(
        2.0
    )
    text = " ".join(data["reading"])
    assert "Four-axis, max translational error: RNTC < NCFFC < PIDFFC: holds" in text
    assert "NCFFC/RNTC = 2x" in text and "does NOT" not in text
    assert "Four-axis RNTC, max translational error: holds (0.3 mm; expected < 0.4 mm" in text
    assert "along roll itself RNTC is slightly worse than the best of the others: holds" in text
    verdicts = {r["id"]: r["verdict"] for r in data["claims"]}
    assert all(
        verdicts[f"four_axis.bound.{c}.{m}"] == "holds"
        for c in report.RANKED
        for m in ("translation", "rotation")
    )


def test_reading_states_a_broken_ranking_and_a_missed_bound():
    four = dict(PAPER_LIKE, RNTC=(0.7, 0.2), PIDFFC=(0.5, 2.0))  # PIDFFC < NCFFC < RNTC
    data = _data(
        four,
        {
            "RNTC": (0.1, 0.1, 0.1),
            "NCFFC": (0.2, 0.2, 0.2),
            "PIDFFC": (0.4, 0.3, 0.3),
            "PID": (1, 1, 1),
        },
    )
    rank = data["ranking"]["four_axis"]["max_translation_mm"]
    assert rank["reproduces"] is False and rank["order"] == ["PIDFFC", "NCFFC", "RNTC"]
    text = " ".join(data["reading"])
    assert "RNTC < NCFFC < PIDFFC: does NOT hold (PIDFFC < NCFFC < RNTC" in text
    assert "Four-axis RNTC, max translational error: does NOT hold (0.7 mm" in text
    assert "integral action" in text  # PIDFFC ahead of a task-space law
    # RNTC best along roll, unlike the paper
    assert "slightly worse than the best of the others: does NOT hold" in text


FAILED = {"status": "failed"}  # what a run that raised leaves: no metrics at all


@pytest.mark.parametrize(
    "failed",
    [
        {
            "four_axis": ["RNTC", "PID"],
            "single_axis_roll": ["NCFFC"],
            "four_axis_payload": ["RNTC", "PIDFFC"],
        },
        {e: list(PAPER_CONTROLLERS) for e in reproduce.EXPERIMENTS},
    ],
    ids=["some_in_every_experiment", "all"],
)
def test_report_of_failed_runs_is_built_and_lists_them(failed):
    assert set(failed) == set(reproduce.EXPERIMENTS)  # four_axis_payload included
    summaries = {
        e: {
            c: dict(FAILED) if c in failed[e] else _summary(*PAPER_LIKE[c])
            for c in PAPER_CONTROLLERS
        }
        for e in reproduce.EXPERIMENTS
    }
    configs = {k: ControllerConfig(kind=k) for k in PAPER_CONTROLLERS}
    settings = {
        "duration_s": {"a": 5.0},
        "metrics_start_s": {"a": 1.0},
        "jobs": 1,
        "runs_wall_time_s": 1.0,
    }
    data = report.build(summaries, {}, configs, settings, [])
    expected = {f"{e}/{c}" for e, kinds in failed.items() for c in kinds}
    assert data["all_completed"] is False and set(data["failed_runs"]) == expected
    text = report.markdown(data)
    assert "NOT all runs completed" in text
    reading = text.split("## Reading")[1].split("## Controller settings")[0]
    for run in expected:
        assert run in reading, run
    for e in reproduce.EXPERIMENTS:
        for c in PAPER_CONTROLLERS:
            status = "failed" if c in failed[e] else "completed"
            assert f"| {e} | {c} | {status} |" in text
    assert "None" not in text  # a missing number reads n/a, never Python's None


def test_a_job_stopped_before_any_run_reports_every_run_as_not_run(tmp_path, monkeypatch, capsys):
    """Stopped before its first run started (the runner raises at once, as a Ctrl-C in
    the client does): the report lists every planned run with status not-run and
    ``all_completed: false``, and the command exits nonzero (130)."""

    def stopped_at_once(specs, runs_dir, jobs, on_run_done=None):
        error = reproduce.Interrupted("stopped by a signal")
        error.outcomes = []
        raise error

    monkeypatch.setattr(reproduce, "run_all", stopped_at_once)
    out = tmp_path / "reproduce"
    argv = ["reproduce", "--out", str(out), "--duration", "0.3", "--metrics-start", "0.1"]
    assert cli.main([*argv, "--no-html"]) == cli.INTERRUPTED
    assert "interrupted" in capsys.readouterr().err
    data = json.loads((out / "report.json").read_text())
    assert data["status"] == "interrupted" and data["all_completed"] is False
    listed = {
        f"{e}_{c}": entry["status"]
        for e, runs in data["experiments"].items()
        for c, entry in runs.items()
    }
    planned = reproduce.plan()
    assert listed == {spec.key: "not-run" for spec in planned}
    assert sorted(data["failed_runs"]) == sorted(f"{s.experiment}/{s.controller}" for s in planned)
    assert f"0 of {len(planned)} runs were started" in data["interrupted"]
    assert "NOT all runs completed" in (out / "report.md").read_text()
    assert not (out / "runs").exists() or not any((out / "runs").iterdir())
