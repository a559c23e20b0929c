"""Stopping ``simulate`` and ``reproduce`` as a terminal does: SIGINT or
SIGTERM to the whole process group. Each must exit with 130, keep the complete earlier
results in ``<out>/previous/`` byte for byte beside a partial run (job) marked
``interrupted``, and leave no process of its group and no temporary or lock file."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from stewart_drake import cli
from stewart_drake.reproduction.reproduce import plan

REPO = Path(__file__).resolve().parents[1]
SIGNALS = [signal.SIGINT, signal.SIGTERM]


#: ``python -m stewart_drake.cli`` with Ctrl-C's default handler, as a shell gives it: a
#: process started with SIGINT ignored (some test runners' workers, once a tool in them has
#: ignored it) passes that on, and Python then leaves SIGINT ignored.
TERMINAL_LAUNCH = (
    "import runpy, signal; "
    "signal.signal(signal.SIGINT, signal.default_int_handler); "
    "runpy.run_module('stewart_drake.cli', run_name='__main__', alter_sys=True)"
)


class Command:
    """``python -m stewart_drake.cli ARGS`` in a session (process group) of its own, its
    stderr read line by line as it comes."""

    def __init__(self, args, cwd: Path):
        env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
        self.process = subprocess.Popen(
            [sys.executable, "-c", TERMINAL_LAUNCH, *args],
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self.lines = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.process.stderr:
            self.lines.append(line)

    def wait_for(self, text: str, timeout: float = 300.0) -> None:
        deadline = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            if self.process.poll() is not None:
                pytest.fail(
                    f"exited {self.process.returncode} before {text!r}: {''.join(self.lines)}"
                )
            if time.monotonic() > deadline:
                self.kill()
                pytest.fail(f"no {text!r} within {timeout} s: {''.join(self.lines)}")
            time.sleep(0.05)

    def cpu_time(self) -> float:
        """CPU seconds (user + system) the command's own process has used so far."""
        fields = Path(f"/proc/{self.process.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # 14, 15

    def work_for(self, seconds: float, timeout: float = 300.0) -> None:
        """Let the command use ``seconds`` more of CPU time (not of wall time: under load,
        as with pytest -n, a wall-clock wait could stop it before it got anywhere)."""
        until, deadline = self.cpu_time() + seconds, time.monotonic() + timeout
        while self.cpu_time() < until:
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.kill()
                pytest.fail(f"did not run {seconds} s of CPU time: {''.join(self.lines)}")
            time.sleep(0.05)

    def stop(self, signum, timeout: float = 180.0) -> int:
        os.killpg(self.process.pid, signum)  # the whole group, as a terminal's Ctrl-C
        try:
            code = self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail("did not stop")
        self.reader.join(timeout=10)
        return code

    def kill(self):
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    def group_left(self, timeout: float = 20.0) -> list[int]:
        """Processes still in the command's session after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            left = session_processes(self.process.pid)
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(0.2)


def session_processes(sid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":  # field 6: session id
                found.append(int(entry.name))
    return found


def files(folder: Path) -> dict:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def hidden(folder: Path) -> list[str]:
    return sorted(str(p) for p in folder.rglob(".*"))


@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_simulate_stopped_keeps_the_earlier_run_beside_the_partial_one(signum, tmp_path, capsys):
    out = tmp_path / "run"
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
        == 0
    )
    capsys.readouterr()
    earlier = files(out)
    command = Command(
        ["simulate", "four_axis", "--duration", "60", "--metrics-start", "0.1", "--out", str(out)],
        tmp_path,
    )
    command.wait_for("running")
    command.work_for(0.5)
    code = command.stop(signum)
    assert code == 130, "".join(command.lines)
    assert "interrupted" in "".join(command.lines)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert 0.1 <= summary["simulated_time_s"] < 60
    with np.load(out / "logs.npz") as logs:
        t = logs["time"]
        assert t[0] == 0.0 and 0.0 < t[-1] <= summary["simulated_time_s"] + 1e-9
        assert all(len(logs[k]) == len(t) and np.all(np.isfinite(logs[k])) for k in logs)
    assert files(out / "previous") == earlier  # the complete earlier run, byte for byte
    assert json.loads(earlier["summary.json"])["status"] == "completed"
    assert command.group_left() == []
    assert hidden(tmp_path) == []  # no temporary folder, no lock file


def fake_earlier_job(out: Path) -> dict:
    """A complete earlier ``reproduce`` folder (its report and one run), as a previous job
    would have left it."""
    (out / "runs" / "four_axis_RNTC").mkdir(parents=True)
    (out / "report.json").write_text(json.dumps({"all_completed": True, "status": "completed"}))
    (out / "report.md").write_text("# the earlier report\n")
    (out / "runs" / "four_axis_RNTC" / "summary.json").write_text(
        json.dumps({"status": "completed", "simulated_time_s": 5.0})
    )
    return files(out)


@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_reproduce_stopped_stops_its_workers_and_reports_only_its_runs(signum, tmp_path):
    out = tmp_path / "reproduce"
    earlier = fake_earlier_job(out)
    duration = 5.0  # long enough that the signal lands while runs are going
    command = Command(
        [
            "reproduce",
            "--out",
            str(out),
            "--jobs",
            "2",
            "--duration",
            str(duration),
            "--metrics-start",
            "0.5",
            "--no-html",
        ],
        tmp_path,
    )
    command.wait_for(": completed")  # one run done, the other worker mid-run
    code = command.stop(signum)
    printed = "".join(command.lines)
    assert code == 130, printed
    assert command.group_left() == [], "worker processes outlived the job"
    assert hidden(tmp_path) == []
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "interrupted" and "interrupted" in report
    assert (out / "report.md").read_text().startswith("**Interrupted**")
    reported = {
        f"{e}_{c}": r for e, runs in report["experiments"].items() for c, r in runs.items()
    }
    saved = {p.name for p in (out / "runs").iterdir()}
    # Every planned run is reported: completed, interrupted, or not-run (never started;
    # under load, pytest -n, the signal can land once the last runs have started).
    assert set(reported) == {spec.key for spec in plan()}
    assert saved <= set(reported)  # no run folder the report does not describe
    assert report["all_completed"] is False
    statuses = {}
    for key, entry in reported.items():
        statuses[key] = entry["status"]
        assert entry["status"] in ("completed", "interrupted", "not-run"), (key, entry)
        if entry["status"] == "not-run":
            assert key not in saved and "run_dir" not in entry
            continue
        if key not in saved:  # stopped while its diagram was being built
            assert entry["status"] == "interrupted"
            continue
        summary = json.loads((out / "runs" / key / "summary.json").read_text())
        assert summary["status"] == entry["status"]
        with np.load(out / "runs" / key / "logs.npz") as logs:
            end = logs["time"][-1]
        if entry["status"] == "completed":
            assert summary["simulated_time_s"] == pytest.approx(duration)
        else:
            assert end < duration
    assert "completed" in statuses.values()
    print(f"{signal.Signals(signum).name}: runs reported {statuses}")
    assert files(out / "previous") == earlier  # the earlier job, byte for byte


def test_reproduce_workers_do_not_outlive_a_killed_parent(tmp_path):
    """SIGKILL to the parent alone (nothing can be saved then): its workers notice and
    stop within seconds instead of writing on; the earlier results stay untouched."""
    out = tmp_path / "reproduce"
    earlier = fake_earlier_job(out)
    command = Command(
        [
            "reproduce",
            "--out",
            str(out),
            "--jobs",
            "2",
            "--duration",
            "2.0",
            "--metrics-start",
            "0.5",
            "--no-html",
        ],
        tmp_path,
    )
    command.wait_for(": completed")
    os.kill(command.process.pid, signal.SIGKILL)
    command.process.wait(timeout=30)
    assert command.group_left(timeout=30) == [], "workers outlived their parent"
    assert files(out) == earlier
