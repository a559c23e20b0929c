"""Kinematic calibration's mathematics (stewart_drake/mechanism/calibration.py and
calibration_design.py; docs/calibration.md): the reading model's derivatives against finite
differences, identification on synthetic data against the truth (exact data to 1e-9 m;
noisy data within the predicted covariance, a chi-square test over 200 draws), the null
space against rigid motions built by hand, the refusals, and the D-optimal design."""

import math

import numpy as np
import pytest
from scipy import stats

from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.mechanism import calibration as cal
from stewart_drake.mechanism import calibration_design as design
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import forward_kinematics, inverse_kinematics
from stewart_drake.mechanism.rotations import (
    rotation_from_vector,
    rotation_matrix,
    rpy_from_rotation,
)

GEOMETRY = PlatformGeometry()
KNOWN = cal.KinematicParameters.of_geometry(GEOMETRY)
#: Encoder noise of a pose's average over 130 samples (2 um noise, 2.5 um counts).
READING_STD = math.sqrt(2e-6**2 + 2.5e-6**2 / 12) / math.sqrt(130)
BOX = np.array([0.04, 0.04, 0.04, math.radians(10), math.radians(10), math.radians(10)])


def random_truth(rng, scale_errors=False) -> cal.KinematicParameters:
    """A plant drawn from the robustness study's ranges: joints 0.2 mm, zeros 50 um."""
    return cal.KinematicParameters(
        GEOMETRY.base_points + rng.normal(0.0, 2e-4, (6, 3)),
        GEOMETRY.top_points + rng.normal(0.0, 2e-4, (6, 3)),
        np.full(6, GEOMETRY.home_length),
        rng.normal(0.0, 5e-5, 6),
        rng.normal(0.0, 1e-4, 6) if scale_errors else np.zeros(6),
    )


def random_poses(rng, count):
    return GEOMETRY.home_pose + rng.uniform(-1.0, 1.0, (count, 6)) * BOX


def central_difference(f, x, h):
    columns = []
    for k in range(len(x)):
        step = np.zeros(len(x))
        step[k] = h
        columns.append((f(x + step) - f(x - step)) / (2 * h))
    return np.stack(columns, axis=-1)


# -- the model --------------------------------------------------------------------------
def test_the_reading_model_is_the_sensor_s_on_the_inverse_kinematics():
    """With the instrument's frames L and U, the model is IK (paper Sec. 2) through the
    length sensor's reading model (LengthSensorConfig)."""
    rng = np.random.default_rng(3)
    truth = random_truth(rng, scale_errors=True)
    q = random_poses(rng, 5)
    geometry = PlatformGeometry(
        base_point_corrections=(truth.base_points - GEOMETRY.base_points).tolist(),
        top_point_corrections=(truth.top_points - GEOMETRY.top_points).tolist(),
    )
    lengths = inverse_kinematics(geometry, q)
    L0 = GEOMETRY.home_length
    expected = L0 + (1 + truth.scale_errors) * (lengths - L0) + truth.zero_offsets
    np.testing.assert_allclose(cal.predicted_readings(truth, q), expected, atol=1e-15)


def test_parameter_and_pose_derivatives_match_finite_differences():
    rng = np.random.default_rng(4)
    truth = random_truth(rng, scale_errors=True)
    truth.base_frame = np.r_[1e-3, -2e-3, 3e-3, 0.02, -0.03, 0.01]
    truth.top_frame = np.r_[-2e-3, 1e-3, 2e-3, -0.01, 0.02, 0.03]
    q = random_poses(rng, 4)
    every = tuple(cal.BLOCKS)
    x = truth.vector(every)
    analytic = cal.model_terms(truth, q).jacobian(every)
    numeric = central_difference(
        lambda y: cal.predicted_readings(truth.with_vector(y, every), q), x, 1e-7
    )
    np.testing.assert_allclose(analytic, numeric, rtol=0, atol=1e-8)

    def measured(perturbation):  # the pose the instrument reports, moved by [dp, dtheta]
        out = q.copy()
        out[:, :3] += perturbation[:3]
        turn = rotation_from_vector(perturbation[3:])
        out[:, 3:] = [rpy_from_rotation(turn @ R) for R in rotation_matrix(q[:, 3:])]
        return cal.predicted_readings(truth, out)

    numeric_pose = central_difference(measured, np.zeros(6), 1e-7)
    np.testing.assert_allclose(cal.model_terms(truth, q).pose, numeric_pose, atol=1e-8)


def test_estimated_poses_are_the_forward_kinematics_of_the_known_geometry():
    rng = np.random.default_rng(5)
    truth = random_truth(rng, scale_errors=True)
    geometry = PlatformGeometry(
        base_point_corrections=(truth.base_points - GEOMETRY.base_points).tolist(),
        top_point_corrections=(truth.top_points - GEOMETRY.top_points).tolist(),
    )
    q = random_poses(rng, 6)
    readings = cal.predicted_readings(truth, q)
    lengths = GEOMETRY.home_length + (readings - GEOMETRY.home_length - truth.zero_offsets) / (
        1 + truth.scale_errors
    )
    fk = np.array([forward_kinematics(geometry, l, tol=1e-13).pose for l in lengths])
    estimated = cal.estimated_poses(truth, readings, GEOMETRY.home_pose)
    np.testing.assert_allclose(estimated, fk, atol=1e-12)
    np.testing.assert_allclose(estimated, q, atol=1e-12)


def test_each_label_names_its_element_of_the_vector():
    every = tuple(cal.BLOCKS)
    labels = cal.parameter_labels(every)
    x = KNOWN.vector(every)
    for label, where in [
        ("a3.y", ("base_points", (2, 1))),
        ("b6.z", ("top_points", (5, 2))),
        ("o2", ("zero_offsets", (1,))),
        ("s4", ("scale_errors", (3,))),
        ("L0_5", ("reference_lengths", (4,))),
        ("T.rx", ("base_frame", (3,))),
        ("P.tz", ("top_frame", (2,))),
    ]:
        y = x.copy()
        y[labels.index(label)] += 1e-3
        moved = KNOWN.with_vector(y, every)
        block, index = where
        assert getattr(moved, block)[index] - getattr(KNOWN, block)[index] == pytest.approx(1e-3)
    assert len(set(labels)) == len(labels) == cal.layout(every).size


# -- identification ---------------------------------------------------------------------
@pytest.mark.parametrize("free", [cal.DEFAULT_FREE, cal.DEFAULT_FREE + ("scale_errors",)])
def test_noise_free_data_give_the_truth_to_1e_9_m(free):
    rng = np.random.default_rng(6)
    truth = random_truth(rng, scale_errors="scale_errors" in free)
    q = random_poses(rng, 40)
    data = cal.Measurements(q, cal.predicted_readings(truth, q), READING_STD)
    result = cal.identify(data, KNOWN, free)
    error = result.parameters.vector(free) - truth.vector(free)
    assert np.max(np.abs(error)) < 1e-9
    assert np.max(np.abs(result.residuals_after)) < 1e-12
    assert np.max(np.abs(result.residuals_before)) > 1e-4  # there was something to find


def test_identified_parameters_match_the_truth_within_the_predicted_covariance():
    """200 draws of the instrument's and the encoders' noise on one design: the
    normalised errors (theta^ - theta)^T C^-1 (theta^ - theta) sum to a chi-square with
    200 x 42 degrees of freedom if the covariance C is right. The test fails when the sum
    leaves its central 99.8 % interval or a Kolmogorov-Smirnov test of the 200 draws against
    chi-square(42) gives p < 0.001: false-failure probability at most 0.003. Per parameter,
    the spread of the 200 estimates is the predicted standard deviation (a ratio outside
    [0.75, 1.3] has a probability below 1e-8 per parameter)."""
    rng = np.random.default_rng(7)
    truth = random_truth(rng)
    q = random_poses(rng, 24)
    exact = cal.predicted_readings(truth, q)
    instrument = cal.InstrumentNoise()
    p = len(truth.vector())
    normalised, fit, estimates = [], [], []
    for _ in range(200):
        data = cal.Measurements(
            instrument.draw(q, rng),
            exact + READING_STD * rng.standard_normal(exact.shape),
            READING_STD,
        )
        result = cal.identify(data, KNOWN)
        error = result.parameters.vector() - truth.vector()
        normalised.append(error @ np.linalg.solve(result.covariance, error))
        fit.append(result.chi_square / result.dof)
        estimates.append(result.parameters.vector())
    total, dof = float(np.sum(normalised)), 200 * p
    assert stats.chi2.ppf(0.001, dof) < total < stats.chi2.ppf(0.999, dof), total / dof
    assert stats.kstest(normalised, stats.chi2(p).cdf).pvalue > 1e-3
    assert np.mean(fit) == pytest.approx(1.0, abs=0.05)  # the residuals fit the noise model
    ratio = np.std(estimates, axis=0, ddof=1) / result.std
    assert np.all((ratio > 0.75) & (ratio < 1.3)), ratio
    # The bug this guards against: weights from the encoders' noise alone (the pose
    # measurement's 10 um ignored) predict a covariance far too small.
    naive = cal.identifiability(
        truth, cal.Measurements(q, exact, READING_STD, cal.InstrumentNoise(0.0, 0.0))
    )
    assert error @ np.linalg.solve(naive.covariance, error) > stats.chi2.ppf(0.999, p)


# -- what cannot be identified ------------------------------------------------------------
def rigid_motions_of_the_base(parameters, free):
    """The six rigid motions of every base point together with the instrument's frame
    (built here from their definition: a -> a + t + w x a, T -> T moved likewise)."""
    shape = cal.layout(free)
    out = []
    for k in range(6):
        t, w = np.zeros(3), np.zeros(3)
        (t if k < 3 else w)[k % 3] = 1.0
        x = np.zeros(shape.size)
        x[shape.slice("base_points")] = (t + np.cross(w, parameters.base_points)).ravel()
        x[shape.slice("base_frame")] = np.r_[t, w]
        out.append(x)
    return np.array(out)


def test_a_rigid_motion_of_the_base_points_with_the_base_frame_is_reported_not_absorbed():
    rng = np.random.default_rng(9)
    truth = random_truth(rng)
    q = random_poses(rng, 40)
    free = cal.DEFAULT_FREE + ("base_frame",)
    data = cal.Measurements(q, cal.predicted_readings(truth, q), READING_STD)
    motions = rigid_motions_of_the_base(KNOWN, free)
    # they change no reading (finite differences of the model, not its Jacobian)
    x = KNOWN.vector(free)
    for g in motions:
        change = cal.predicted_readings(KNOWN.with_vector(x + 1e-6 * g, free), q)
        assert np.max(np.abs(change - cal.predicted_readings(KNOWN, q))) < 1e-13
    report = cal.identifiability(KNOWN, data, free)
    assert report.rank == len(report.labels) - 6 and not report.identifiable
    names = [d.name for d in report.null_directions]
    assert names == [
        f"every base point with the instrument's frame, {how} {axis}"
        for axis in "xyz"
        for how in ("along", "about")
    ]
    null = np.array([d.vector for d in report.null_directions])
    # the reported directions span the rigid motions (principal angles ~ 0)
    q_null, _ = np.linalg.qr(null.T)
    residue = motions.T - q_null @ (q_null.T @ motions.T)
    assert np.max(np.linalg.norm(residue, axis=0) / np.linalg.norm(motions, axis=1)) < 1e-6
    with pytest.raises(ConfigurationError, match="6 parameter direction.*instrument's frame"):
        cal.identify(data, KNOWN, free)
    assert math.isinf(report.condition_number)


def test_a_design_without_rotations_cannot_tell_a_from_b_and_is_refused():
    rng = np.random.default_rng(10)
    q = random_poses(rng, 40)
    q[:, 3:] = 0.0
    data = cal.Measurements(q, cal.predicted_readings(KNOWN, q), READING_STD)
    report = cal.identifiability(KNOWN, data)
    assert len(report.null_directions) == 18
    assert report.null_directions[0].name == "a1 and b1 shifted together along x"
    with pytest.raises(ConfigurationError, match="18 parameter direction.*a1 and b1"):
        cal.identify(data, KNOWN)


def test_a_free_reference_length_is_the_zero_offset_s_twin():
    rng = np.random.default_rng(11)
    truth = random_truth(rng, scale_errors=True)
    q = random_poses(rng, 40)
    data = cal.Measurements(q, cal.predicted_readings(truth, q), READING_STD)
    free = cal.DEFAULT_FREE + ("scale_errors", "reference_lengths")
    report = cal.identifiability(truth, data, free)
    assert [d.name for d in report.null_directions] == [
        f"reference length L0_{i} with zero offset o{i}" for i in range(1, 7)
    ]
    # without the reference lengths the same data determine everything
    assert cal.identifiability(truth, data, free[:-1]).identifiable


@pytest.mark.parametrize(
    "poses, readings, match",
    [
        (np.zeros((6, 6)), np.zeros((6, 6)), "calibration poses = 6 is invalid: allowed >= 7"),
        (np.zeros((10, 6)), np.zeros((9, 6)), "same shape"),
        (np.full((10, 6), np.nan), np.zeros((10, 6)), "finite"),
    ],
)
def test_bad_measurements_are_refused_in_one_line(poses, readings, match):
    with pytest.raises(ConfigurationError, match=match) as error:
        cal.identify(cal.Measurements(poses, readings), KNOWN)
    assert "\n" not in str(error.value)


def test_unknown_blocks_and_zero_noise_are_refused():
    q = random_poses(np.random.default_rng(12), 10)
    data = cal.Measurements(q, cal.predicted_readings(KNOWN, q), 0.0, cal.InstrumentNoise(0, 0))
    with pytest.raises(ConfigurationError, match="calibration parameters"):
        cal.identify(data, KNOWN, ("base_points", "joints"))
    with pytest.raises(ConfigurationError, match="covariance is singular"):
        cal.identify(data, KNOWN)


# -- pose selection ---------------------------------------------------------------------
def test_candidates_are_inside_the_stroke_by_the_margin():
    box = design.CandidateBox(margin=0.005)
    poses = design.candidate_poses(GEOMETRY, 500, np.random.default_rng(13), box)
    lengths = inverse_kinematics(GEOMETRY, poses)
    assert poses.shape == (500, 6)
    assert lengths.min() >= GEOMETRY.stroke_min + 0.005
    assert lengths.max() <= GEOMETRY.stroke_max - 0.005
    assert np.max(np.abs(poses - GEOMETRY.home_pose), axis=0) == pytest.approx(
        [0.05] * 3 + [math.radians(12)] * 3, rel=0.05
    )  # the box is used to its edges


def test_the_d_optimal_design_beats_random_poses_and_its_greedy_gain_is_exact():
    rng = np.random.default_rng(14)
    candidates = design.candidate_poses(GEOMETRY, 600, rng)
    chosen = design.select_poses(KNOWN, candidates, 30, reading_std=READING_STD)
    # its log det, computed here directly from the whitened Jacobian of the chosen poses
    data = cal.Measurements(chosen.poses, cal.predicted_readings(KNOWN, chosen.poses), READING_STD)
    J = cal.whitened_jacobian(KNOWN, data)
    assert chosen.log_det == pytest.approx(np.linalg.slogdet(J.T @ J)[1], abs=1e-6)
    assert len(set(chosen.indices.tolist())) == 30
    for seed in range(5):
        random = design.select_poses(
            KNOWN,
            candidates,
            30,
            reading_std=READING_STD,
            method="random",
            rng=np.random.default_rng(seed),
        )
        assert chosen.log_det > random.log_det + 10.0  # det larger by e^10
        assert chosen.identifiability.condition_number < random.identifiability.condition_number
    # no single exchange improves it (a local optimum of the exchange search)
    A = design.whitened_rows(KNOWN, candidates, READING_STD, cal.InstrumentNoise())
    M = sum(A[k].T @ A[k] for k in chosen.indices)
    for out in chosen.indices[:5]:
        reduced = M - A[out].T @ A[out]
        for k in rng.choice(len(candidates), 20, replace=False):
            if k not in chosen.indices:
                swapped = np.linalg.slogdet(reduced + A[k].T @ A[k])[1]
                assert swapped <= chosen.log_det + 1e-5


def test_too_few_poses_and_a_singular_candidate_set_are_refused_before_any_run():
    candidates = design.candidate_poses(GEOMETRY, 100, np.random.default_rng(15))
    with pytest.raises(ConfigurationError, match="calibration poses = 5"):
        design.select_poses(KNOWN, candidates, 5, reading_std=READING_STD)
    flat = candidates.copy()
    flat[:, 3:] = 0.0
    with pytest.raises(ConfigurationError, match="unidentifiable.*shifted together"):
        design.select_poses(KNOWN, flat, 30, reading_std=READING_STD)
    with pytest.raises(ConfigurationError, match="calibration design"):
        design.select_poses(KNOWN, candidates, 30, reading_std=READING_STD, method="e-optimal")


def test_the_travel_order_visits_every_pose_once_nearest_first():
    poses = GEOMETRY.home_pose + np.array(
        [[0.03, 0, 0, 0, 0, 0], [0.01, 0, 0, 0, 0, 0], [0.02, 0, 0, 0, 0, 0]]
    )
    assert design.travel_order(poses, GEOMETRY.home_pose).tolist() == [1, 2, 0]


# -- what the geometry knows ------------------------------------------------------------
def test_known_joint_corrections_move_the_points_not_the_home_pose():
    from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

    from stewart_drake.hardware.plant_errors import CalibrationErrors, ModelErrors, plant_geometry

    rng = np.random.default_rng(16)
    base, top = rng.normal(0, 2e-4, (6, 3)), rng.normal(0, 2e-4, (6, 3))
    geometry = PlatformGeometry()
    home, J_home = geometry.home_pose, geometry.fast_kinematics.jacobian(geometry.home_pose)
    geometry.base_point_corrections = base.tolist()  # assigned: the cached points follow
    geometry.top_point_corrections = top.tolist()
    np.testing.assert_array_equal(geometry.base_points, GEOMETRY.layout_base_points + base)
    np.testing.assert_array_equal(geometry.top_points, GEOMETRY.layout_top_points + top)
    np.testing.assert_array_equal(geometry.home_pose, home)  # a pose in L: unmoved
    assert np.max(np.abs(geometry.fast_kinematics.jacobian(home) - J_home)) > 1e-5
    loaded = yaml_load_typed(schema=PlatformGeometry, data=yaml_dump_typed(geometry))
    np.testing.assert_array_equal(loaded.base_points, geometry.base_points)
    # the plant: what is known plus what it has on top
    errors = CalibrationErrors(
        rng.normal(0, 1e-4, (6, 3)).tolist(), rng.normal(0, 1e-4, (6, 3)).tolist()
    )
    real = plant_geometry(geometry, errors, ModelErrors())
    np.testing.assert_allclose(
        real.base_points, geometry.base_points + errors.base_point_errors, atol=1e-18
    )
    np.testing.assert_allclose(
        real.top_points, geometry.top_points + errors.top_point_errors, atol=1e-18
    )
    np.testing.assert_array_equal(real.home_pose, home)
    with pytest.raises(ConfigurationError, match=r"geometry.top_point_corrections\[2\]\[1\]"):
        bad = top.copy()
        bad[2, 1] = 0.02
        PlatformGeometry(top_point_corrections=bad.tolist())
