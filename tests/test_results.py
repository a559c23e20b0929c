"""Results are never lost: a user's files in ``--out`` are never deleted
or overwritten, a folder has one writer at a time, an interrupted run keeps the results it
replaces in ``previous/``, and a Drake failure raised as SystemExit is recorded."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stewart_drake.digital.estimator import PoseEstimator
from stewart_drake.experiments import results
from stewart_drake.experiments.results import (
    check_results_folder,
    folder_lock,
    foreign_entries,
    publish,
    remove_leftovers,
    staging_folder,
    write_atomically,
)
from stewart_drake.experiments.runner import run_scenario, save_results
from stewart_drake.experiments.scenarios import load_scenario
from stewart_drake.framework.errors import ConfigurationError

REPO = Path(__file__).resolve().parents[1]


def files(folder: Path) -> dict:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def run_folder(path: Path, status: str = "completed", value: str = "1") -> Path:
    path.mkdir(parents=True)
    (path / "summary.json").write_text(json.dumps({"status": status, "value": value}))
    (path / "logs.npz").write_bytes(value.encode())
    return path


def short_scenario(duration: float = 0.3):
    return load_scenario(
        text=f"{{name: short, duration: {duration}, logging: {{metrics_start: 0.1}}}}"
    )


# --------------------------------------------------------------------------------------
# Which folders are ours
# --------------------------------------------------------------------------------------
def test_a_missing_or_empty_folder_or_a_run_folder_is_ours(tmp_path):
    assert foreign_entries(tmp_path / "nothing") == []
    assert foreign_entries(tmp_path) == []
    run = run_folder(tmp_path / "run")
    run_folder(run / "previous")
    assert foreign_entries(run) == []


@pytest.mark.parametrize(
    "make, named",
    [
        (lambda d: (d / "notes.txt").write_text("x"), ["notes.txt"]),
        (lambda d: (d / "data").mkdir(), ["data/"]),
        (lambda d: (d / "previous" / "mine.txt").write_text("x"), ["previous/mine.txt"]),
        (lambda d: (d / "link").symlink_to(d / "logs.npz"), ["link"]),
    ],
    ids=["file", "folder", "file_in_previous", "symlink"],
)
def test_a_run_folder_with_anything_else_is_not(tmp_path, make, named):
    run = run_folder(tmp_path / "run")
    run_folder(run / "previous")
    make(run)
    assert foreign_entries(run) == named


def test_a_summary_json_not_written_by_a_run_does_not_make_a_folder_ours(tmp_path):
    (tmp_path / "summary.json").write_text('{"total": 3}')  # the user's own
    assert foreign_entries(tmp_path) == ["summary.json"]


def test_a_reproduce_folder_is_ours_and_user_files_under_runs_are_named(tmp_path):
    (tmp_path / "report.json").write_text('{"all_completed": true}')
    (tmp_path / "report.md").write_text("#")
    (tmp_path / "fig13_four_axis_RNTC.png").write_bytes(b"png")
    run_folder(tmp_path / "runs" / "four_axis_RNTC")
    assert foreign_entries(tmp_path) == []
    (tmp_path / "runs" / "mine.csv").write_text("x")
    (tmp_path / "runs" / "four_axis_RNTC" / "mine.csv").write_text("x")
    assert foreign_entries(tmp_path) == ["runs/four_axis_RNTC/mine.csv", "runs/mine.csv"]


def test_a_user_folder_is_refused_naming_its_files_and_kept(tmp_path):
    (tmp_path / "a.txt").write_text("mine")
    (tmp_path / "b.txt").write_text("mine too")
    before = files(tmp_path)
    with pytest.raises(ConfigurationError, match=r"--out = .* \(a.txt, b.txt\)"):
        check_results_folder(tmp_path)
    with pytest.raises(ConfigurationError, match="a.txt"):
        run_scenario(short_scenario(), tmp_path)
    assert files(tmp_path) == before


def test_save_results_never_replaces_a_user_file_in_a_run_folder(tmp_path):
    result = run_scenario(short_scenario(), tmp_path / "run")
    (tmp_path / "run" / "notes.txt").write_text("mine")
    before = files(tmp_path)
    with pytest.raises(ConfigurationError, match="notes.txt"):
        save_results(result, tmp_path / "run")
    assert files(tmp_path) == before


def test_a_path_under_a_file_says_which_part_is_a_file(tmp_path):
    (tmp_path / "a_file").write_text("mine")
    with pytest.raises(ConfigurationError, match=r"'.*a_file' is a file, not a folder"):
        check_results_folder(tmp_path / "a_file" / "sub")


# --------------------------------------------------------------------------------------
# One writer per folder
# --------------------------------------------------------------------------------------
HOLD = """
import sys
from stewart_drake.experiments.results import folder_lock
with folder_lock(sys.argv[1]):
    print("locked", flush=True)
    sys.stdin.readline()
"""


HOLD_COMMAND_PART = "sys.stdin.readline() '"  # the end of `python -c HOLD`, on one line


def test_a_second_writer_is_refused_naming_the_holder(tmp_path, capsys):
    from stewart_drake import cli

    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out)],
        text=True,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(ConfigurationError) as refused:
            with folder_lock(out):
                pass
        line = str(refused.value)
        named = f"is in use: process {holder.pid} on {socket.gethostname()} (started 20"
        assert named in line and f"{HOLD_COMMAND_PART} {out}) is writing it" in line, line
        assert "\n" not in line
        assert (
            cli.main(
                [
                    "simulate",
                    "four_axis",
                    "--duration",
                    "0.3",
                    "--metrics-start",
                    "0.1",
                    "--out",
                    str(out),
                ]
            )
            == 2
        )
        assert "is in use" in capsys.readouterr().err
        assert not out.exists()
    finally:
        holder.communicate("\n", timeout=30)
    assert holder.returncode == 0
    assert not results.lock_path(out).exists()  # released and removed
    with folder_lock(out):  # free again, and reentrant in one process
        with folder_lock(out):
            assert results.lock_path(out).exists()
    assert not results.lock_path(out).exists()


def test_a_killed_holders_lock_is_taken_over_with_a_note_naming_it(tmp_path):
    """SIGKILL leaves the lock file with its holder's record (the kernel drops the flock
    itself): the next writer takes it over, told whose it was, and holds it as its own."""
    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out)],
        text=True,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    assert holder.stdout.readline().strip() == "locked"
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=30)
    assert json.loads(results.lock_path(out).read_text())["pid"] == holder.pid  # left
    notes = []
    with folder_lock(out, notify=notes.append):
        record = json.loads(results.lock_path(out).read_text())
        assert record["pid"] == os.getpid() and record["host"] == socket.gethostname()
    assert len(notes) == 1 and f"process {holder.pid} on {socket.gethostname()}" in notes[0]
    assert "no longer running" in notes[0]
    assert not results.lock_path(out).exists()
    with folder_lock(out, notify=notes.append):  # nothing left behind: no note
        pass
    assert len(notes) == 1


def test_a_lock_left_by_a_process_of_another_host_is_refused_naming_its_file(tmp_path):
    """On a shared file system a record of another host cannot be checked from here: it
    is refused (naming the file to remove), never taken over."""
    out = tmp_path / "run"
    record = {"pid": 4242, "host": "another-host", "started": "2026-01-01T00:00:00Z"}
    results.lock_path(out).write_text(json.dumps(record | {"command": "stewart-drake study"}))
    with pytest.raises(ConfigurationError) as refused:
        with folder_lock(out):
            pass
    line = str(refused.value)
    assert "process 4242 on another-host (started 2026-01-01T00:00:00Z; command: " in line
    assert str(results.lock_path(out)) in line and results.lock_path(out).exists()


SAVE_REPEATEDLY = """
import sys, time
from stewart_drake.experiments.runner import RunResult, save_results
from stewart_drake.experiments.scenarios import load_scenario
from stewart_drake.framework.errors import ConfigurationError
import numpy as np
out, seconds = sys.argv[1], float(sys.argv[2])
scenario = load_scenario(text="{name: short, duration: 0.3, logging: {metrics_start: 0.1}}")
result = RunResult(scenario, "completed", "", {"time": np.zeros(3)},
                   {"status": "completed", "controller": "RNTC"}, 0.0, 0.3)
print("ready", flush=True)
sys.stdin.readline()
saved = refused = 0
errors = []
end = time.monotonic() + seconds
while time.monotonic() < end:
    try:
        save_results(result, out)
        saved += 1
    except ConfigurationError as error:
        if "is in use" in str(error):  # the other one holds the lock: a refusal, not an error
            refused += 1  # and try again at once
        else:
            errors.append(str(error))
    except OSError as error:
        errors.append(repr(error))
print(saved, refused, len(errors), errors[:3], flush=True)
"""


def test_two_processes_saving_into_one_folder_get_no_spurious_error(tmp_path):
    """Two processes saving into one folder as fast as they can for 4 s: each save is
    either done or refused because the other holds the lock; none fails because it looked
    at the folder between the other's two renames (the check is made under the lock)."""
    out = tmp_path / "run"
    savers = [
        subprocess.Popen(
            [sys.executable, "-c", SAVE_REPEATEDLY, str(out), "4"],
            text=True,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=dict(os.environ, PYTHONPATH=str(REPO)),
        )
        for _ in range(2)
    ]
    for saver in savers:
        assert saver.stdout.readline().strip() == "ready"
    for saver in savers:  # both start together
        saver.stdin.write("\n")
        saver.stdin.flush()
    reports = [saver.communicate(timeout=120)[0].split(maxsplit=3) for saver in savers]
    saved = [int(r[0]) for r in reports]
    refused = [int(r[1]) for r in reports]
    assert all(n > 5 for n in saved), reports  # both saved, again and again
    assert sum(refused) > 0, reports  # and met each other's lock
    assert [int(r[2]) for r in reports] == [0, 0], reports
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary is left


STAGE_AND_HOLD = """
import sys
from stewart_drake.experiments.results import folder_lock, staging_folder
with folder_lock(sys.argv[1]):
    staging_folder(sys.argv[1])
    print("locked", flush=True)
    sys.stdin.readline()
"""


def test_a_killed_writers_lock_and_staging_folder_are_removed_once_it_is_gone(tmp_path):
    """What reproduce's parent does for a worker stopped mid-save: while the writer
    lives nothing is removed; once it is killed (SIGKILL: no cleanup of its own) the lock and
    the staging folder go, and nothing else beside the folder is touched."""
    out = tmp_path / "runs" / "four_axis_RNTC"
    neighbour = tmp_path / "runs" / ".four_axis_NCFFC.abcd1234"  # another run's
    neighbour.mkdir(parents=True)
    writer = subprocess.Popen(
        [sys.executable, "-c", STAGE_AND_HOLD, str(out)],
        text=True,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    assert writer.stdout.readline().strip() == "locked"
    staged = [
        p for p in out.parent.iterdir() if p.name.startswith(".four_axis_RNTC.") and p.is_dir()
    ]
    assert len(staged) == 1 and results.lock_path(out).exists()
    assert remove_leftovers(out) == []  # the lock is held: the writer owns them
    assert staged[0].is_dir() and results.lock_path(out).exists()
    writer.kill()
    writer.wait(timeout=30)
    assert results.lock_path(out).exists()  # a killed writer removes nothing itself
    assert remove_leftovers(out) == [*staged, results.lock_path(out)]
    assert sorted(p.name for p in out.parent.iterdir()) == [neighbour.name]
    assert remove_leftovers(out) == []


# --------------------------------------------------------------------------------------
# Publishing: atomic, and interrupted runs keep previous/
# --------------------------------------------------------------------------------------
def publish_run(out: Path, status: str, value: str) -> Path:
    staged = staging_folder(out)
    (staged / "summary.json").write_text(json.dumps({"status": status, "value": value}))
    return publish(staged, out, interrupted=status == "interrupted")


def value(folder: Path) -> str:
    return json.loads((folder / "summary.json").read_text())["value"]


def test_interrupted_runs_keep_the_last_complete_results_in_previous(tmp_path):
    out = tmp_path / "run"
    publish_run(out, "completed", "A")
    publish_run(out, "interrupted", "B")  # A kept beside B
    assert (value(out), value(out / "previous")) == ("B", "A")
    publish_run(out, "interrupted", "C")  # still A: the last one not interrupted
    assert (value(out), value(out / "previous")) == ("C", "A")
    assert not (out / "previous" / "previous").exists()
    publish_run(out, "failed", "D")  # a run that ended replaces everything
    assert value(out) == "D" and not (out / "previous").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporaries


def test_a_failed_publish_puts_everything_back(tmp_path, monkeypatch):
    out = tmp_path / "run"
    publish_run(out, "completed", "A")
    staged = staging_folder(out)
    (staged / "summary.json").write_text('{"status": "interrupted", "value": "B"}')
    real = os.replace

    def refuse_the_last_move(src, dst):
        if Path(src) == staged:
            raise OSError("rename refused")
        real(src, dst)

    monkeypatch.setattr(os, "replace", refuse_the_last_move)
    with pytest.raises(OSError):
        publish(staged, out, interrupted=True)
    monkeypatch.undo()
    assert value(out) == "A" and not (staged / "previous").exists()


def test_write_atomically_keeps_the_old_file_when_writing_fails(tmp_path):
    target = write_atomically(tmp_path / "report.md", "old\n")
    with pytest.raises(TypeError):
        write_atomically(target, 42)  # not text: the write fails midway
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]
    write_atomically(target, b"new\n")
    assert target.read_bytes() == b"new\n" and oct(target.stat().st_mode & 0o777) == "0o644"


# --------------------------------------------------------------------------------------
# A Drake failure raised as SystemExit inside a run
# --------------------------------------------------------------------------------------
def test_system_exit_inside_a_run_is_recorded_as_a_failure(tmp_path, monkeypatch):
    step, calls = PoseEstimator.write_step, {"n": 0}

    def exiting_step(self, context, x, out):
        calls["n"] += 1
        if calls["n"] > 40:
            raise SystemExit("pydrake gave up")
        return step(self, context, x, out)

    monkeypatch.setattr(PoseEstimator, "write_step", exiting_step)
    result = run_scenario(short_scenario(0.5), tmp_path / "run")
    assert result.status == "failed" and "SystemExit" in result.message
    saved = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert saved["status"] == "failed" and "pydrake gave up" in saved["message"]
    with np.load(tmp_path / "run" / "logs.npz") as logs:
        assert 0.05 < logs["time"][-1] < 0.2  # what it logged until the failure
