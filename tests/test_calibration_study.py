"""Calibration studies (stewart_drake/studies/calibration.py, calibration_report.py;
docs/calibration.md): the study file's ``calibration:`` section, the stores' fingerprints,
the comparison's statistics against scipy, and (slow) a two-sample study end to end."""

import json
import math

import numpy as np
import pytest
from scipy import stats

from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.studies import load_study, run_study
from stewart_drake.studies.calibration import (
    CALIBRATED,
    CALIBRATIONS,
    CalibrationRecords,
    calibrated_study,
    sample_settings,
)
from stewart_drake.studies.calibration_report import (
    paired_improvement,
)
from stewart_drake.studies.statistics import mean_interval, median_interval

STUDY = """
study: {{name: cal, base: four_axis, controllers: [RNTC, PIDFFC], samples: 2, seed: 3}}
scenario:
  duration: {duration}
  logging: {{metrics_start: 0.1}}
  uncertainty:
    parameters:
      - {{key: plant.calibration.base_point_errors, kind: normal, std: 2.0e-4}}
      - {{key: length_sensor.zero_offsets, kind: normal, std: 5.0e-5}}
{calibration}
"""
SHORT_CALIBRATION = (
    "calibration: {poses: 8, move_time: 0.4, hold_time: 0.3, measure_time: 0.15, "
    "candidates: 300, test_poses: 50}"
)


def study_file(tmp_path, calibration=SHORT_CALIBRATION, duration=0.3, name="s.yaml"):
    path = tmp_path / name
    path.write_text(STUDY.format(duration=duration, calibration=calibration))
    return path


def test_the_calibration_section_and_the_stores_fingerprints(tmp_path):
    plain = load_study(study_file(tmp_path, calibration="", name="plain.yaml"))
    calibrating = load_study(study_file(tmp_path))
    assert plain.calibration is None and calibrating.calibration.poses == 8
    # the runs before calibration are the plain study's: the same store
    assert calibrating.fingerprint == plain.fingerprint
    after = calibrated_study(calibrating)
    assert after.fingerprint != plain.fingerprint and after.config.name == "cal_calibrated"
    other = load_study(study_file(tmp_path, name="other.yaml"), calibrate=12)
    assert other.calibration.poses == 12  # --calibrate N
    assert calibrated_study(other).fingerprint != after.fingerprint
    assert load_study(
        study_file(tmp_path, calibration="", name="p2.yaml"), calibrate=9
    ).calibration
    # each sample its own instrument noise, the same design
    a, b = sample_settings(calibrating, 0), sample_settings(calibrating, 1)
    assert a.instrument_seed != b.instrument_seed and a.seed == b.seed


@pytest.mark.parametrize(
    "section, key",
    [
        ("calibration: {poses: 8, design: clever}", "--design"),
        ("calibration: {pose: 8}", "calibration.pose"),
        ("calibration: {poses: 8, hold_time: 0.2}", "measure_time"),
        ("calibration: [8]", "key 'calibration'"),
    ],
)
def test_a_bad_calibration_section_is_refused_naming_the_key(tmp_path, section, key):
    with pytest.raises(ConfigurationError, match=key) as error:
        load_study(study_file(tmp_path, calibration=section))
    assert "\n" not in str(error.value)


def test_the_median_interval_is_the_sign_test_s_and_the_mean_s_is_student_s():
    rng = np.random.default_rng(1)
    for n in (8, 20, 32, 101):
        x = rng.normal(size=n)
        got = median_interval(x)
        # coverage computed here by brute force over the binomial
        j = max(k for k in range(1, n // 2 + 1) if 1 - 2 * stats.binom.cdf(k - 1, n, 0.5) >= 0.95)
        order = np.sort(x)
        assert got["ci95"] == [order[j - 1], order[n - j]]
        assert got["coverage"] >= 0.95 and got["median"] == np.median(x)
        lo, hi = stats.t.interval(0.95, n - 1, loc=np.mean(x), scale=stats.sem(x))
        assert mean_interval(x)["ci95"] == pytest.approx([lo, hi], rel=1e-12)
    # its coverage, estimated: the true median 0 inside in about 95 % or more of 2000 draws
    inside = [
        (lambda c: c[0] <= 0 <= c[1])(median_interval(rng.normal(size=32))["ci95"])
        for _ in range(2000)
    ]
    assert np.mean(inside) > 0.95 - 3 * math.sqrt(0.95 * 0.05 / 2000)
    assert median_interval(np.ones(3))["ci95"] == [-math.inf, math.inf]  # too few for 95 %


def test_a_run_that_fails_after_calibration_improves_nothing():
    rows = {
        "sample": np.array([0, 1, 2]),
        "controller": np.array(["RNTC"] * 3, dtype=object),
        "status": np.array(["completed"] * 3, dtype=object),
        "max_translation_mm": np.array([0.7, 0.8, 0.6]),
    }
    after = dict(rows, max_translation_mm=np.array([0.2, 0.25, 0.3]))
    after["status"] = np.array(["completed", "completed", "failed"], dtype=object)
    result = paired_improvement(rows, after, "RNTC", "max_translation_mm", np.array([0, 1, 2]))
    assert result["improved"]["count"] == 2  # the failed one is not an improvement
    assert result["difference"]["median"]["median"] == pytest.approx(0.5)
    assert math.isnan(result["difference"]["mean"]["mean"])  # an infinite difference: no mean
    # the two intervals are each their own (the median's from order statistics)
    finite = paired_improvement(
        rows, dict(after, status=rows["status"]), "RNTC", "max_translation_mm", np.array([0, 1, 2])
    )
    assert finite["difference"]["median"]["ci95"] != finite["difference"]["mean"]["ci95"]
    assert result["after"]["max"] == math.inf


@pytest.mark.slow
def test_a_calibration_study_runs_before_and_after_and_resumes(tmp_path):
    """2 samples x (RNTC, PIDFFC), 8-pose calibrations: both stores complete, each sample's
    runs after calibration are runs of its calibrated scenario, and a second call runs
    nothing."""
    from stewart_drake.experiments.batch import dask_client
    from stewart_drake.experiments.controller_registry import with_controller
    from stewart_drake.experiments.runner import run_scenario
    from stewart_drake.experiments.scenarios import load_scenario
    from stewart_drake.studies.store import ResultStore

    path = study_file(tmp_path)
    out = tmp_path / "out"
    with dask_client(workers=2) as client:
        result = run_study(path, out, client=client)
        assert result.statuses == {"before: completed": 4, "after: completed": 4}
        again = run_study(path, out, client=client, report=False)
    assert again.runs_new == 0 and again.runs_done_before == 8
    study = load_study(path)
    records = CalibrationRecords(out / CALIBRATED / CALIBRATIONS).all()
    assert sorted(records) == [0, 1] and all(r["status"] == "completed" for r in records.values())
    after = {
        (r["sample"], r["controller"]): r
        for r in ResultStore(out / CALIBRATED, calibrated_study(study)).read().to_pylist()
    }
    scenario = with_controller(load_scenario(text=records[1]["calibrated"]), "PIDFFC")
    direct = run_scenario(scenario).summary
    assert after[(1, "PIDFFC")]["max_translation_mm"] == direct["max_translation_mm"]
    report = json.loads((out / "calibration.json").read_text())
    assert report["samples"] == 2 and set(report["meeting_bounds"]) == {"RNTC", "PIDFFC"}
    assert (out / "calibration_paired.png").is_file() and (
        out / CALIBRATED / "report.md"
    ).is_file()
    static = report["calibration"]
    assert (
        static["static_translation_after_mm"]["max"]
        < static["static_translation_before_mm"]["min"]
    )
    assert result.calibration["improvement"]["RNTC"]["max_translation_mm"]["before"]["p50"] > 0
