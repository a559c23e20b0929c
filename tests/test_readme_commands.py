"""The README's commands are tests: every command in its fenced shell blocks (parsed here,
so a command added to the README is run by this file without a change to it) runs from a
folder of its own and ends as the README says: its exit code and the files it writes.

Runs are shortened only through options the commands already take (``--duration 0.3``,
``--samples 1``, ``--poses``, ``--calibrate``), outputs stay in the test's folder (``--out``
of ``diagram``, which otherwise writes into the checkout), a fixed Meshcat port becomes a
free one; nothing else of a command is changed. The commands that are not run are listed
in :data:`NOT_RUN`, each with the reason. ``my_scenario.yaml`` is the README's scenario
(the ``yaml`` block of the section the command is in, else the first one: "Writing a
scenario"), ``my_controller.py`` the README's controller file (``docs/examples``)."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
ENV = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
PROGRAM = "stewart-drake"

#: Commands (or parts of a `a && b` line) that are not run, and why.
NOT_RUN = {
    "pip install -e .": "installs software (into the interpreter running the tests)",
    'pip install -e ".[test]"': "installs software (into the interpreter running the tests)",
    "python -m pytest": "the test suite itself: run from inside it, it would recurse",
    "stewart-drake teleop": "needs a browser: it runs until Quit is pressed in the Meshcat page",
    "stewart-drake rig four_axis &": "needs a network: LCM over UDP multicast (the pair runs in "
    "a private network namespace in tests/test_hil.py)",
    "stewart-drake control four_axis": "needs a network: LCM over UDP multicast (the pair runs "
    "in a private network namespace in tests/test_hil.py)",
    "stewart-drake study diagrams/robustness.yaml --scheduler tcp://scheduler-host:8786": (
        "needs a network: a Dask scheduler on another host"
    ),
}

#: Options that shorten a command of each subcommand (set, or replaced where given).
SHORTER = {
    "simulate": {"--duration": "0.3", "--metrics-start": "0.1"},
    "reproduce": {"--duration": "0.3", "--metrics-start": "0.1", "--jobs": "2"},
    "study": {"--samples": "1"},
    "calibrate": {"--poses": "8"},
    # one scenario of the library's nine: its 40 cells (the whole matrix is 360)
    "false-alarms": {"--scenarios": "four_axis"},
    "freqresp": {
        "--axes": "z",
        "--controllers": "RNTC",
        "--period": "0.6",
        "--realizations": "2",
        "--lines": "10",
        "--workers": "1",
    },
}
#: Where the README's scenario injects a fault, a run must reach it: its frozen encoder
#: starts at 2.0 s (a fault must start inside the run) and is caught at 2.016 s.
SHORTER_WITH_FAULTS = {"--duration": "2.05", "--metrics-start": "0.5"}
#: A calibration study calibrates each sample with fewer poses (its --calibrate option;
#: 10 poses still determine the 48 parameters it identifies).
SHORTER_FOR_FILE = {"diagrams/calibration.yaml": {"--calibrate": "10"}}
#: A study whose samples the README picks by index keeps enough of them.
KEEP = {"--write-sample": ("--samples",)}

#: What the README says a command ends with: exit code and files (relative to its folder),
#: for the commands where it says more than "exit 0 and its --out written".
EXPECTED = {
    "stewart-drake simulate": (
        0,
        [f"results/four_axis_RNTC/{f}" for f in ("logs.npz", "signals.json", "summary.json")]
        + ["results/four_axis_RNTC/scenario.yaml"],
    ),
    "stewart-drake simulate four_axis --meshcat": (0, ["results/four_axis_RNTC/replay.html"]),
    "stewart-drake simulate single_axis_roll --meshcat": (
        0,
        ["results/single_axis_roll_RNTC/replay.html"],
    ),
    # a frozen encoder at 2.0 s: the supervisor stops the platform, status faulted, exit 1
    "stewart-drake simulate my_scenario.yaml --set command.sinusoids[0].amplitude=3": (
        1,
        ["results/fast_heave_NCFFC/summary.json"],
    ),
    "stewart-drake diagram": (0, ["diagrams/closed_loop.svg"]),
    "stewart-drake export results/four_axis_RNTC": (0, ["results/four_axis_RNTC/logs.csv"]),
    "stewart-drake export results/four_axis_RNTC --format parquet": (
        0,
        ["results/four_axis_RNTC/logs.parquet"],
    ),
    "stewart-drake trajectory four_axis --plot --out results/preview": (
        0,
        ["results/preview/trajectory.png"],
    ),
    "stewart-drake workspace": (0, ["results/four_axis_workspace/workspace.json"]),
    "stewart-drake reproduce": (
        0,
        [f"results/reproduce/{f}" for f in ("report.md", "report.json", "fig14_max_errors.png")]
        + ["results/reproduce/runs/four_axis_RNTC/replay.html"],
    ),
    "stewart-drake reproduce --figure-format svg": (
        0,
        ["results/reproduce/fig14_max_errors.svg"],
    ),
    "stewart-drake study diagrams/robustness.yaml --samples 200 "
    "--out results/studies/robustness": (
        0,
        [f"results/studies/robustness/{f}" for f in ("study.json", "report.md", "report.json")],
    ),
    "stewart-drake study diagrams/robustness.yaml --out results/studies/robustness "
    "--write-sample 17": (0, ["results/studies/robustness/samples/sample_00017.yaml"]),
    "stewart-drake calibrate my_plant.yaml --poses 30 --out results/my_plant_calibration": (
        0,
        ["results/my_plant_calibration/calibrated.yaml"],
    ),
    "stewart-drake study diagrams/calibration.yaml --samples 32 "
    "--out results/studies/calibration": (
        0,
        [f"results/studies/calibration/{f}" for f in ("report.md", "calibration.md")],
    ),
}

#: The README's example with friction off and a larger robust term r0 runs as shown (5 s):
#: the supervisor's friction model is the controller's feed-forward friction with its band
#: (docs/supervisor.md), so the frictionless plant's free motion raises no fault over the
#: whole command, and the plant's state stays finite (docs/integration.md).
FRICTIONLESS = (
    "stewart-drake simulate four_axis --set plant.friction.enabled=false "
    "--set controller.robust.r0=5"
)
#: Commands that do not yet end as the README says, each with the reason (none now).
KNOWN_TO_FAIL: dict[str, str] = {}
AS_SHOWN = {FRICTIONLESS}
#: Cheap commands (no simulation; export's run of 0.3 s once): the quick loop runs them.
QUICK = {"validate", "export", "trajectory"}
#: Files a command reads that an earlier README command writes: that command first.
NEEDS = {"results/four_axis_RNTC": "stewart-drake simulate"}


@dataclass(frozen=True)
class Command:
    text: str  # as the README shows it, without its comment
    section: str  # the ### heading it is under
    line: int  # its line in README.md

    @property
    def words(self) -> list[str]:
        return shlex.split(self.text)

    @property
    def subcommand(self) -> str:
        return self.words[1] if len(self.words) > 1 else ""


def readme_blocks() -> tuple[list[Command], list[tuple[str, int, str]]]:
    """The shell commands of README.md's fenced ``bash``/``sh``/``shell`` blocks (a line
    ``a && b`` gives both) and its ``yaml`` blocks as (section, line, text)."""
    commands, yamls, section = [], [], ""
    lines = README.read_text().splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("### ") or line.startswith("## "):
            section = line.lstrip("#").strip()
        fence = re.match(r"^```(\w*)\s*$", line)
        if fence is None:
            i += 1
            continue
        end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
        body = lines[i + 1 : end]
        if fence.group(1) in ("bash", "sh", "shell", "console"):
            joined = []  # (line, text): a line ending in a backslash continues on the next
            for k, text in enumerate(body, start=i + 2):
                if joined and joined[-1][1].endswith("\\"):
                    joined[-1] = (joined[-1][0], joined[-1][1][:-1] + " " + text.strip())
                else:
                    joined.append((k, text.rstrip()))
            for k, text in joined:
                text = re.sub(r"\s+#\s.*$", "", text).strip()
                if text and not text.startswith("#"):
                    commands += [Command(part.strip(), section, k) for part in text.split("&&")]
        elif fence.group(1) == "yaml":
            yamls.append((section, i + 2, "\n".join(body) + "\n"))
        i = end + 1
    return commands, yamls


COMMANDS, YAMLS = readme_blocks()


def scenario_text_for(command: Command) -> str:
    """``my_scenario.yaml`` of a command: its section's yaml block, else the first one."""
    own = [text for section, _, text in YAMLS if section == command.section]
    return own[-1] if own else YAMLS[0][2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shortened(command: Command) -> list[str]:
    """The command's argv (``python -m stewart_drake ...``) with the shortening options."""
    words = command.words
    assert words[0] == PROGRAM, command
    options = dict(SHORTER.get(command.subcommand, {}))
    for name, values in SHORTER_FOR_FILE.items():
        if name in words:
            options.update(values)
    if command.subcommand == "simulate" and "my_scenario.yaml" in words:
        if "faults:" in scenario_text_for(command):
            options.update(SHORTER_WITH_FAULTS)
    for present, kept in KEEP.items():
        if present in words:
            for name in kept:
                options.pop(name, None)
    args = list(words[1:])
    if command.text in AS_SHOWN:
        options = {}
    for name, value in options.items():
        if name in args:
            args[args.index(name) + 1] = value
        else:
            args += [name, value]
    if "--meshcat-port" in args:
        args[args.index("--meshcat-port") + 1] = str(free_port())
    if command.subcommand == "diagram" and "--out" not in args:
        args += ["--out", "diagrams/closed_loop.svg"]  # not into the checkout's diagrams/
    return [sys.executable, "-m", "stewart_drake", *args]


def expected(command: Command) -> tuple[int, list[str]]:
    if command.text in EXPECTED:
        return EXPECTED[command.text]
    words = command.words
    files = [words[words.index("--out") + 1]] if "--out" in words else []
    return 0, files


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """The folder the commands run in: the README's scenario and controller files, and
    copies of the checkout's diagrams/ and docs/examples/ (commands name them relatively)."""
    root = tmp_path_factory.mktemp("readme")
    shutil.copytree(REPO / "diagrams", root / "diagrams")
    shutil.copytree(REPO / "docs" / "examples", root / "docs" / "examples")
    shutil.copy(REPO / "docs" / "examples" / "custom_controller.py", root / "my_controller.py")
    # The README names a user's plant file; the paper's platform stands in for it.
    (root / "my_plant.yaml").write_text("name: my_plant\n")
    return root


def run(command: Command, cwd: Path) -> subprocess.CompletedProcess:
    if "my_scenario.yaml" in command.words:
        (cwd / "my_scenario.yaml").write_text(scenario_text_for(command))
    for needed, producer in NEEDS.items():
        if needed in command.words and not (cwd / needed).is_dir():
            (first,) = [c for c in COMMANDS if c.text == producer]
            assert run(first, cwd).returncode == 0
    return subprocess.run(
        shortened(command), cwd=cwd, env=ENV, capture_output=True, text=True, timeout=900
    )


def cases():
    for command in COMMANDS:
        marks = []
        if command.text in NOT_RUN:
            marks.append(pytest.mark.skip(reason=NOT_RUN[command.text]))
        if command.subcommand not in QUICK:
            marks.append(pytest.mark.slow)
        if command.text in KNOWN_TO_FAIL:
            marks.append(pytest.mark.xfail(strict=True, reason=KNOWN_TO_FAIL[command.text]))
        yield pytest.param(command, marks=marks, id=f"README.md:{command.line} {command.text}")


def test_the_readme_shows_commands_and_every_skip_is_one_of_them():
    assert len(COMMANDS) >= 25
    shown = {c.text for c in COMMANDS}
    assert set(NOT_RUN) <= shown, set(NOT_RUN) - shown  # no stale reason
    assert set(EXPECTED) <= shown, set(EXPECTED) - shown
    assert set(KNOWN_TO_FAIL) <= shown
    run_ones = [c for c in COMMANDS if c.text not in NOT_RUN]
    assert all(c.words[0] == PROGRAM for c in run_ones), [c.text for c in run_ones]


@pytest.mark.parametrize("command", list(cases()))
def test_the_readme_command_ends_as_the_readme_says(command, folder):
    code, files = expected(command)
    done = run(command, folder)
    said = f"{shlex.join(shortened(command))}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    assert done.returncode == code, said
    for name in files:
        assert (folder / name).exists(), f"{name} not written\n{said}"
    for out in re.findall(r"^results: (\S+)$", done.stdout, re.M):  # a run's folder
        summary = json.loads((folder / out / "summary.json").read_text())
        assert summary["status"] == ("completed" if code == 0 else "faulted"), said
