"""Robustness studies end to end: a study without uncertainty is the nominal run,
seeds fix everything, a killed study resumes without rerunning a finished pair, a diverging
sample is a stored row, a real Dask scheduler and two workers give the local rows, and bad
input is one line naming the key before any run. Runs are short (0.3 s, 2-3 samples)."""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.studies import ResultStore, draw_samples, load_study, run_study
from stewart_drake.studies.execution import PARAMETER_PREFIX, flatten

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
TIMING = ("wall_time_s", "task_wall_time_s", "realtime_factor", "realtime.achieved_rate")

BASE = """
study: {{name: {name}, base: four_axis, controllers: [RNTC, PIDFFC], samples: {samples},
        seed: {seed}}}
scenario:
  duration: 0.3
  logging: {{metrics_start: 0.1}}
{uncertainty}
"""
FRICTION = """  uncertainty:
    resample_noise_seeds: true
    parameters:
      - {key: plant.friction.coulomb, kind: uniform, low: 0.7, high: 1.3, apply: scale}
      - {key: plant.calibration.top_point_errors, kind: normal, std: 2.0e-4}
      - {key: actuators.gain_errors, kind: uniform, low: -0.05, high: 0.05}
"""


def study_file(tmp_path, name="s", samples=2, seed=1, uncertainty=FRICTION) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(BASE.format(name=name, samples=samples, seed=seed, uncertainty=uncertainty))
    return path


@pytest.fixture(scope="module")
def client():
    """One LocalCluster for the module, like run_study's default (2 single-threaded
    worker processes on 127.0.0.1)."""
    from stewart_drake.experiments.batch import dask_client

    with dask_client(workers=2) as c:
        yield c


def rows(out_dir) -> list[dict]:
    from stewart_drake.studies.store import ResultStore

    info = json.loads((Path(out_dir) / "study.json").read_text())
    study = load_study(info["source"])
    return ResultStore(out_dir, study).read().to_pylist()


def without_timing(row_list):
    return [
        {k: v for k, v in r.items() if k not in TIMING and not k.endswith("wall_time_s")}
        for r in row_list
    ]


def test_zero_uncertainty_reproduces_the_nominal_run_exactly(tmp_path, client):
    path = study_file(tmp_path, uncertainty="")
    result = run_study(path, tmp_path / "out", client=client, report=False)
    assert result.statuses == {"completed": 4}
    scenario = load_study(path).scenario
    for controller in ("RNTC", "PIDFFC"):
        scenario.controller.kind = controller
        nominal = flatten(run_scenario(scenario).summary)
        for row in rows(tmp_path / "out"):
            if row["controller"] != controller:
                continue
            for key, value in nominal.items():
                if key not in TIMING:
                    assert row[key] == value, (controller, key)
    assert not [k for k in rows(tmp_path / "out")[0] if k.startswith(PARAMETER_PREFIX)]


@pytest.fixture(scope="module")
def friction_study(tmp_path_factory, client):
    """2 samples x (RNTC, PIDFFC) of the friction + calibration + gain study, with its
    report: shared by the seed, report and distributed tests."""
    folder = tmp_path_factory.mktemp("friction")
    path = study_file(folder, "a")
    return path, run_study(path, folder / "a_out", client=client)


def test_seed_fixes_samples_and_results_and_another_seed_differs(tmp_path, client, friction_study):
    _, a = friction_study
    b = run_study(study_file(tmp_path, "b"), tmp_path / "b", client=client, report=False)
    ra, rb = (without_timing(rows(r.out_dir)) for r in (a, b))
    assert ra == rb
    other = draw_samples(load_study(study_file(tmp_path, "c", seed=2)))
    for x, y in zip(draw_samples(load_study(study_file(tmp_path, "d"))), other):
        assert (
            x.parameters["plant.friction.coulomb[0]"] != y.parameters["plant.friction.coulomb[0]"]
        )
    assert ra[0]["max_translation_mm"] != ra[2]["max_translation_mm"]  # samples 0, 1 differ
    # common random numbers: one plant per sample, the same under both controllers
    for k in (0, 1):
        pair = [r for r in ra if r["sample"] == k]
        params = [{n: v for n, v in r.items() if n.startswith(PARAMETER_PREFIX)} for r in pair]
        assert params[0] == params[1] and len(params[0]) == 6 + 18 + 6 + 2


def test_a_killed_study_resumes_without_rerunning_a_finished_pair(tmp_path, client):
    path = study_file(tmp_path, samples=3)
    seen = []

    def stop_after_two(done, total, row):
        seen.append((row["sample"], row["controller"]))
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(path, tmp_path / "out", client=client, progress=stop_after_two)
    # what finished is kept, the two before the stop and any that completed during it
    # (a run it cut short is not stored: it runs again)
    first = {(r["sample"], r["controller"]): r for r in rows(tmp_path / "out")}
    assert set(first) == set(seen) and 2 <= len(first) < 6
    assert all(r["status"] == "completed" for r in first.values())
    ran = []
    result = run_study(
        path,
        tmp_path / "out",
        client=client,
        report=False,
        progress=lambda d, t, row: ran.append((row["sample"], row["controller"])),
    )
    assert result.runs_done_before == len(first) and result.runs_new == 6 - len(first)
    assert not set(ran) & set(first)
    final = rows(tmp_path / "out")
    assert [(r["sample"], r["controller"]) for r in final] == [
        (k, c) for k in range(3) for c in ("RNTC", "PIDFFC")
    ]
    for r in final:  # the finished rows were kept as they were, not run again
        key = (r["sample"], r["controller"])
        if key in first:
            assert r["task_wall_time_s"] == first[key]["task_wall_time_s"]


# Without the supervisor, which would stop both samples for their dead drives
# ("cylinder not following its force"): this test is about a run that diverges.
DEAD_DRIVES = """  supervisor: {enabled: false}
  uncertainty:
    parameters:  # dead drives: the friction holds a light payload, not a heavy one
      - {key: actuators.gain_errors, kind: fixed, value: -1.0}
      - {key: plant.payload_mass, kind: uniform, low: 0.0, high: 200.0}
"""  # seed 832: sample 0 draws 198 kg (falls), sample 1 0.8 kg (held)


def test_a_diverging_sample_is_stored_with_its_status_and_the_study_completes(tmp_path, client):
    path = study_file(tmp_path, seed=832, uncertainty=DEAD_DRIVES)
    result = run_study(path, tmp_path / "out", client=client)
    table = {(r["sample"], r["controller"]): r for r in rows(tmp_path / "out")}
    assert len(table) == 4
    for controller in ("RNTC", "PIDFFC"):
        assert table[(0, controller)]["status"] == "diverged"
        assert "diverged at t" in table[(0, controller)]["message"]
        assert table[(1, controller)]["status"] == "completed"
    assert result.statuses == {"diverged": 2, "completed": 2}
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["statuses"]["RNTC"] == {"completed": 1, "diverged": 1}
    assert report["distributions"]["RNTC"]["max_translation_mm"]["max"] == float("inf")
    assert (tmp_path / "out" / "distributions_ecdf.png").stat().st_size > 1000


def test_the_report_and_a_sample_rerun_as_one_simulate(friction_study):
    path, result = friction_study
    out = result.out_dir
    report = json.loads((out / "report.json").read_text())
    verdict = report["verdict"]["max_translation_mm"]
    assert verdict["samples"] == 2 and 0 <= verdict["ci95"][0] <= verdict["ci95"][1] <= 1
    assert "RNTC < PIDFFC" in (out / "report.md").read_text()
    for name in report["figures"]:
        assert (out / name).stat().st_size > 1000, name
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "stewart_drake.cli",
            "study",
            str(path),
            "--out",
            str(out),
            "--write-sample",
            "1",
        ],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    sample = out / "samples" / "sample_00001.yaml"
    assert f"simulate {sample} --controller RNTC" in done.stdout
    scenario = load_scenario(sample)
    assert scenario.uncertainty.is_empty
    summary = flatten(run_scenario(scenario).summary)
    row = next(r for r in rows(out) if (r["sample"], r["controller"]) == (1, "RNTC"))
    for key, value in summary.items():
        if key not in TIMING:
            assert row[key] == value, key


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_real_scheduler_and_two_workers_give_the_local_rows(tmp_path, friction_study):
    path, local = friction_study
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask", "scheduler"]
    procs = [
        subprocess.Popen(
            dask
            + ["--host", "127.0.0.1", "--port", str(port), "--dashboard-address", "127.0.0.1:0"],
            env=ENV,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "dask",
                        "worker",
                        address,
                        "--nthreads",
                        "1",
                        "--host",
                        "127.0.0.1",
                        "--dashboard-address",
                        "127.0.0.1:0",
                    ],
                    env=ENV,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        from distributed import Client

        deadline = time.time() + 120
        with Client(address, timeout="60s") as probe:
            while len(probe.scheduler_info()["workers"]) < 2:
                assert time.time() < deadline, "the two dask workers did not connect"
                time.sleep(0.5)
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "stewart_drake.cli",
                "study",
                str(path),
                "--out",
                str(tmp_path / "remote"),
                "--scheduler",
                address,
            ],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, done.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    assert without_timing(rows(tmp_path / "remote")) == without_timing(rows(local.out_dir))


@pytest.mark.parametrize(
    "text, key",
    [
        ("study: {name: s, base: four_axis\n", "YAML syntax error"),
        ("study: {samplez: 3}\n", "study.samplez"),
        ("study: {samples: -3}\n", "study.samples"),
        ("study: {controllers: [RNTC, LQR]}\n", "study.controllers[1]"),
        ("study: {base: no_such_scenario}\n", "study.base"),
        (
            "scenario: {uncertainty: {parameters: [{key: plant.payload_mass, kind: uniform, "
            "low: 5, high: 1}]}}\n",
            "uncertainty.parameters[0].low",
        ),
        (
            "scenario: {uncertainty: {parameters: [{key: plant.model_errors.rod_mass, "
            "kind: normal, mean: 0.8, std: -0.1}]}}\n",
            "uncertainty.parameters[0].std",
        ),
        (
            "scenario: {uncertainty: {parameters: [{key: plant.payload_height, kind: uniform, "
            "low: 0.1, high: 0.8}]}}\n",
            "plant.payload_height",
        ),
        (
            "scenario: {uncertainty: {parameters: [{key: plant.payload_mass, kndi: fixed}]}}\n",
            "scenario.uncertainty.parameters[0].kndi",
        ),
        ("scenario: {durration: 1.0}\n", "scenario.durration"),
    ],
)
def test_bad_input_is_one_line_naming_the_key_before_any_run(tmp_path, text, key):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigurationError) as error:
        load_study(path)
    assert key in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize(
    "text, key",
    [
        ("study: {name: s, base: four_axis\n", "YAML syntax error"),
        (
            "scenario: {uncertainty: {parameters: [{key: plant.payload_mass, kind: uniform, "
            "low: 5, high: 1}]}}\n",
            "uncertainty.parameters[0].low",
        ),
    ],
)
def test_the_cli_refuses_bad_input_with_exit_2_and_writes_nothing(tmp_path, text, key):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "stewart_drake.cli",
            "study",
            str(path),
            "--out",
            str(tmp_path / "out"),
        ],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and key in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_the_store_refuses_a_folder_holding_anything_else(tmp_path):
    study = load_study(study_file(tmp_path))
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigurationError, match="notes.txt"):
        ResultStore(tmp_path / "busy", study)
    ResultStore(tmp_path / "own", study)
    other = load_study(study_file(tmp_path, "other", seed=9))
    with pytest.raises(ConfigurationError, match="another study"):
        ResultStore(tmp_path / "own", other)


def test_samples_are_drawn_from_seed_and_index_alone(tmp_path):
    study = load_study(study_file(tmp_path, samples=3))
    three = draw_samples(study)
    again = draw_samples(load_study(study_file(tmp_path, "t", samples=5)), [2])
    assert three[2].parameters == again[0].parameters
    assert three[0].parameters != three[1].parameters
    assert np.isfinite(list(three[0].parameters.values())).all()
