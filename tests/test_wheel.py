"""A wheel built from the repository carries the scenario library and the model file as
regular files (no symbolic links), and once installed in a fresh venv outside the checkout
the command runs a paper scenario by name. The venv sees the packages of the interpreter
that runs the tests (a venv of its own, a system Python), not this checkout."""

import json
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _run(argv, cwd, env=None, timeout=600):
    done = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{argv}: {done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done


def dependency_paths() -> list[str]:
    """The site-packages folders of the interpreter running the tests, wherever it was
    installed (a venv, a system Python, the user site), without the checkout itself."""
    found = [*site.getsitepackages(), site.getusersitepackages()]
    found += [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages")]
    return [
        p
        for p in dict.fromkeys(found)
        if Path(p).is_dir() and not Path(p).resolve().is_relative_to(REPO)
    ]


def see_dependencies(venv: Path) -> None:
    """Let the fresh venv import the running interpreter's packages (drake, numpy, ...)
    without installing them again: a .pth file of their folders, after the venv's own
    site-packages (so the wheel installed there comes first). A .pth line is a plain path,
    so the folders' own .pth files (an editable install of this checkout's) are not run."""
    (own,) = (venv / "lib").glob("python*/site-packages")
    (own / "zz_dependencies_of_the_tests.pth").write_text("\n".join(dependency_paths()) + "\n")


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    root = tmp_path_factory.mktemp("wheel")
    # Build from a copy of the sources (the tracked files in a git checkout), so the
    # checkout itself gets no build/ folder.
    source = root / "source"
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True)
    if listed.returncode == 0 and listed.stdout:
        for name in filter(None, listed.stdout.split("\0")):
            if (REPO / name).is_file():
                (source / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(REPO / name, source / name)
    else:  # an exported tree (no .git)
        shutil.copytree(
            REPO,
            source,
            ignore=shutil.ignore_patterns(
                ".git", "build", "dist", "results", "*.egg-info", "__pycache__"
            ),
        )
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-q",
            "-w",
            str(root / "dist"),
            str(source),
        ],
        cwd=root,
    )
    (wheel,) = (root / "dist").glob("stewart_drake-*.whl")
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], cwd=root)
    see_dependencies(venv)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    _run(
        [
            str(venv / "bin" / "python"),
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-index",
            # into this venv even when the interpreter running the tests has the project
            # installed (pip install ".[test]"): seen through the .pth, pip would call the
            # wheel "already satisfied" and install nothing
            "--ignore-installed",
            "-q",
            str(wheel),
        ],
        cwd=root,
        env=env,
    )
    elsewhere = root / "elsewhere"
    elsewhere.mkdir()
    return wheel, venv, env, elsewhere


def test_wheel_carries_the_data_as_regular_files(installed):
    wheel = installed[0]
    with zipfile.ZipFile(wheel) as archive:
        infos = {i.filename: i for i in archive.infolist()}
        for name in ("diagrams/scenarios.yaml", "models/stewart_platform.sdf"):
            info = infos[f"stewart_drake/data/{name}"]
            assert (info.external_attr >> 16) & 0o170000 != 0o120000  # not a symlink
            assert archive.read(info) == (REPO / name).read_bytes()


def test_installed_command_runs_a_paper_scenario_outside_the_checkout(installed):
    _, venv, env, elsewhere = installed
    python = str(venv / "bin" / "python")
    where = _run(
        [
            python,
            "-c",
            "import stewart_drake.experiments.scenarios as s; "
            "print(s.__file__); print(s.SCENARIO_LIBRARY)",
        ],
        cwd=elsewhere,
        env=env,
    )
    module, library = where.stdout.split()
    assert module.startswith(str(venv)) and library.startswith(str(venv))
    exe = str(venv / "bin" / "stewart-drake")
    # `simulate four_axis --duration 0.5`: four_axis measures its errors from 1 s on, so a
    # 0.5 s run moves the window in too (or it is a user error).
    _run(
        [
            exe,
            "simulate",
            "four_axis",
            "--duration",
            "0.5",
            "--metrics-start",
            "0.25",
            "--out",
            "run",
        ],
        cwd=elsewhere,
        env=env,
    )
    summary = json.loads((elsewhere / "run" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["controller"] == "RNTC"
    assert (
        "usage: stewart-drake reproduce"
        in _run([exe, "reproduce", "--help"], cwd=elsewhere, env=env).stdout
    )
