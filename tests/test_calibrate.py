"""Calibration in the twin (stewart_drake/experiments/calibration.py; docs/calibration.md):
the calibrated scenario keeps the plant's true joints, the move-and-hold run is measured
where it holds, bad input is refused in one line before any run, and (slow) a whole
``stewart-drake calibrate`` run on a miscalibrated plant."""

import json
import math

import numpy as np
import pytest

from stewart_drake import cli
from stewart_drake.experiments import calibration as twin
from stewart_drake.experiments.scenarios import dump_scenario, load_paper_scenario, load_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.mechanism import calibration as cal
from stewart_drake.mechanism.kinematics import inverse_kinematics


def miscalibrated(seed: int = 0, known_corrections: bool = False):
    """The four-axis scenario on a plant with the robustness study's calibration and
    encoder errors (joints 0.2 mm, zeros 50 um, lead 1e-4, one count of bias)."""
    rng = np.random.default_rng(seed)
    scenario = load_paper_scenario("four_axis")
    scenario.name = "miscalibrated"
    scenario.duration = 2.0
    if known_corrections:  # an earlier calibration's knowledge
        scenario.geometry.base_point_corrections = rng.normal(0, 1e-4, (6, 3)).tolist()
        scenario.geometry.top_point_corrections = rng.normal(0, 1e-4, (6, 3)).tolist()
    scenario.plant.calibration.base_point_errors = rng.normal(0, 2e-4, (6, 3)).tolist()
    scenario.plant.calibration.top_point_errors = rng.normal(0, 2e-4, (6, 3)).tolist()
    scenario.length_sensor.zero_offsets = rng.normal(0, 5e-5, 6).tolist()
    scenario.length_sensor.scale_errors = rng.normal(0, 1e-4, 6).tolist()
    scenario.length_sensor.biases = rng.normal(0, 2.5e-6, 6).tolist()
    scenario.validate()
    return scenario


@pytest.mark.parametrize("known_corrections", [False, True])
def test_the_calibrated_scenario_keeps_the_plant_s_true_joints(known_corrections, tmp_path):
    scenario = miscalibrated(1, known_corrections)
    truth = twin.true_parameters(scenario)
    rng = np.random.default_rng(2)
    identified = cal.KinematicParameters(
        truth.base_points + rng.normal(0, 2e-5, (6, 3)),
        truth.top_points + rng.normal(0, 2e-5, (6, 3)),
        truth.reference_lengths,
        truth.zero_offsets + rng.normal(0, 1e-5, 6),
        truth.scale_errors,
    )
    calibrated = twin.calibrated_scenario(scenario, identified)
    path = tmp_path / "calibrated.yaml"
    path.write_text(dump_scenario(calibrated))
    loaded = load_scenario(path)  # calibrated.yaml loads
    for s in (calibrated, loaded):
        real, original = s.plant_geometry, scenario.plant_geometry
        np.testing.assert_allclose(real.base_points, original.base_points, rtol=0, atol=1e-12)
        np.testing.assert_allclose(real.top_points, original.top_points, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(real.home_pose, original.home_pose)
        assert s.length_sensor == scenario.length_sensor  # the plant's encoders as they were
        # what the controllers and the estimator know is what was identified
        np.testing.assert_allclose(s.geometry.base_points, identified.base_points, atol=1e-15)
        np.testing.assert_allclose(s.geometry.top_points, identified.top_points, atol=1e-15)
        known = twin.known_parameters(s)
        np.testing.assert_allclose(known.zero_offsets, identified.zero_offsets, atol=1e-18)
        np.testing.assert_allclose(known.scale_errors, identified.scale_errors, atol=1e-18)
    # the command, as the known geometry's home pose, is the same poses in L
    np.testing.assert_array_equal(calibrated.geometry.home_pose, scenario.geometry.home_pose)
    # knowing the truth exactly, the estimate carries no static error any more
    exact = twin.calibrated_scenario(scenario, truth)
    q = scenario.geometry.home_pose + np.array([[0.01, -0.02, 0.02, 0.05, -0.03, 0.04]])
    before = twin.static_pose_errors(truth, twin.known_parameters(scenario), q)
    after = twin.static_pose_errors(truth, twin.known_parameters(exact), q)
    assert before[0, 0] > 1e-4 and after[0, 0] < 1e-12


def test_the_run_visits_the_poses_and_is_measured_where_it_holds():
    scenario = miscalibrated(3)
    settings = twin.CalibrationSettings(poses=2, move_time=0.5, hold_time=0.4, measure_time=0.2)
    home = scenario.geometry.home_pose
    poses = home + np.array([[0.01, 0, 0.02, 0, 0.05, 0], [0, -0.01, -0.01, 0.04, 0, 0.02]])
    plan = twin.calibration_scenario(scenario, poses, settings)
    assert plan.duration == pytest.approx(1.8) and not plan.faults and not plan.bounds.enabled
    # logs made up: the plate at each pose from its hold's start, a reading per leg
    t = np.arange(0.0, 1.8, 0.003)
    at = np.searchsorted([0.5, 1.4], t, side="right")  # 0 before pose 1 is reached
    pose = np.vstack([home, poses])[at]
    pose[:, 0] += 1e-6 * np.sin(2 * math.pi * 50 * t)  # a small jitter
    readings = inverse_kinematics(scenario.plant_geometry, pose) + 1e-4
    logs = {"time": t, "pose": pose, "encoder_readings": readings}
    measured = twin.measure(logs, 2, settings, np.random.default_rng(0))
    assert measured.samples in (66, 67)  # 0.2 s of 3 ms samples
    np.testing.assert_allclose(measured.true_poses, poses, atol=1e-7)
    np.testing.assert_allclose(
        measured.readings, inverse_kinematics(scenario.plant_geometry, poses) + 1e-4, atol=1e-7
    )
    assert 1e-6 < np.max(np.abs(measured.measured_poses - measured.true_poses)[:, :3]) < 1e-4
    assert measured.motion_translation.max() == pytest.approx(2e-6, rel=0.05)


def test_the_reading_std_is_the_encoders_noise_and_quantisation_averaged():
    scenario = load_paper_scenario("four_axis")
    expected = math.sqrt(2e-6**2 + 2.5e-6**2 / 12) / 10.0
    assert twin.reading_std(scenario, 100) == pytest.approx(expected, rel=1e-12)


# -- refused before any run ---------------------------------------------------------------
def write(tmp_path, text, name):
    path = tmp_path / name
    path.write_text(text)
    return path


def pose_file(tmp_path, poses, name="poses.csv"):
    rows = "\n".join(",".join(f"{v:.9g}" for v in pose) for pose in poses)
    return write(tmp_path, "x,y,z,roll,pitch,yaw\n" + rows + "\n", name)


def test_bad_calibrations_are_refused_in_one_line_before_any_run(tmp_path, capsys):
    scenario = write(tmp_path, dump_scenario(miscalibrated(4)), "scenario.yaml")
    home = load_paper_scenario("four_axis").geometry.home_pose
    rng = np.random.default_rng(5)
    good = home + rng.uniform(-1, 1, (12, 6)) * [0.02, 0.02, 0.02, 0.1, 0.1, 0.1]
    outside = good.copy()
    outside[3, 2] += 0.09  # 9 cm up: past the stroke
    flat = good.copy()
    flat[:, 3:] = 0.0  # no rotation: a_i and b_i cannot be told apart
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    cases = {
        "too few poses": (["--poses", "4"], "calibration poses = 4 is invalid: allowed >= 7"),
        "outside the workspace": (
            ["--pose-file", str(pose_file(tmp_path, outside, "outside.csv"))],
            "calibration pose 4",
        ),
        "a singular design": (
            ["--pose-file", str(pose_file(tmp_path, flat, "flat.csv"))],
            "unidentifiable (a1 and b1 shifted together along x",
        ),
        "a foreign folder": (["--out", str(foreign)], "holds no calibration.json"),
        "a bad pose file": (
            ["--pose-file", str(write(tmp_path, "a,b\n1,2\n", "bad.csv"))],
            "header",
        ),
    }
    for case, (options, message) in cases.items():
        out = ["--out", str(tmp_path / f"out_{len(case)}")] if "--out" not in options else []
        code = cli.main(["calibrate", str(scenario), *options, *out])
        err = capsys.readouterr().err
        assert code == 2, case
        assert message in err and err.count("\n") == 1, (case, err)
        assert not (tmp_path / f"out_{len(case)}").exists(), case
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]


def test_settings_out_of_range_are_refused():
    with pytest.raises(ConfigurationError, match="measure_time"):
        twin.CalibrationSettings(hold_time=0.2, measure_time=0.4).validate()
    with pytest.raises(ConfigurationError, match="--design"):
        twin.CalibrationSettings(design="clever").validate()


# -- the whole run --------------------------------------------------------------------------
@pytest.mark.slow
def test_calibrate_identifies_a_miscalibrated_plant_in_the_twin(tmp_path, capsys):
    """12 poses, 0.5 s moves and holds (12 s simulated): the estimate's static error falls
    tenfold, the residuals fit the noise model once the scale errors are identified too, the
    identified joints are within their predicted covariance of the truth, and
    calibrated.yaml loads with the plant's true joints unchanged."""
    original = miscalibrated(6)
    scenario = write(tmp_path, dump_scenario(original), "scenario.yaml")
    out = tmp_path / "calibration"
    code = cli.main(
        [
            "calibrate",
            str(scenario),
            "--poses",
            "12",
            "--out",
            str(out),
            "--scale-errors",
            "--move-time",
            "0.5",
            "--hold-time",
            "0.5",
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert {p.name for p in out.iterdir()} == set(twin.OUTPUT_FILES) | {twin.RUN_FOLDER}
    report = json.loads((out / "calibration.json").read_text())
    static = report["truth"]["static_pose_error"]
    assert (
        static["after"]["translation_mm"]["max"] < 0.1 * static["before"]["translation_mm"]["max"]
    )
    assert static["after"]["rotation_deg"]["max"] < 0.1 * static["before"]["rotation_deg"]["max"]
    assert report["identification"]["p_value"] > 1e-4
    from scipy.stats import chi2

    truth = report["truth"]
    assert truth["normalised_error"] < chi2.ppf(0.9999, truth["parameters"])
    calibrated = load_scenario(out / "calibrated.yaml")
    np.testing.assert_allclose(
        calibrated.plant_geometry.base_points, original.plant_geometry.base_points, atol=1e-12
    )
    np.testing.assert_allclose(
        calibrated.plant_geometry.top_points, original.plant_geometry.top_points, atol=1e-12
    )
    assert (
        report["design"]["chosen"]["condition_number"]
        < report["design"]["random"]["condition_number"]
    )
    # a second calibration into the same folder is allowed (it is a calibration's)
    twin.check_calibration_folder(out)
