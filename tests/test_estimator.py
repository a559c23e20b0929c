"""PoseEstimator (paper Sec. 4) against analytic trajectories, the paper's Fig. 5 bound and
the tracker's frequency response."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from stewart_drake.digital.estimator import EncoderCalibration, EstimatorConfig, PoseEstimator
from stewart_drake.digital.tracker import AlphaBetaGammaTracker, frequency_response
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.hardware.sensors import LengthSensor, LengthSensorConfig
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics, jacobian

GEOMETRY = PlatformGeometry()
T = 0.003
PORTS = ("lengths_hat", "length_rates_hat", "q_hat", "qdot_hat", "qddot_hat", "fk_status")
# The paper's four-axis command (Sec. 4.1, Fig. 5): amplitude and frequency per coordinate.
FOUR_AXIS = {
    2: (0.005, 0.5),
    3: (math.radians(2.0), 1.0),
    4: (math.radians(5.0), 0.5),
    5: (math.radians(2.5), 1.0),
}


def four_axis(t):
    """q(t) and qdot(t) of the four-axis command around home, t of shape (N,)."""
    q = np.tile(GEOMETRY.home_pose, (t.size, 1))
    qdot = np.zeros_like(q)
    for i, (amp, freq) in FOUR_AXIS.items():
        w = 2 * math.pi * freq
        q[:, i] += amp * np.sin(w * t)
        qdot[:, i] = amp * w * np.cos(w * t)
    return q, qdot


def run(estimator, lengths, q0):
    """Step the estimator sample by sample on fixed inputs; outputs per port, (N, size)."""
    context = estimator.CreateDefaultContext()
    estimator.set_initial_pose(context, q0)
    port = estimator.get_input_port(0)
    outputs = [estimator.GetOutputPort(name) for name in PORTS]
    log = {name: [] for name in PORTS}
    for sample in lengths:
        port.FixValue(context, sample)
        for name, output in zip(PORTS, outputs):
            log[name].append(output.Eval(context))
        context.SetDiscreteState(estimator.EvalUniquePeriodicDiscreteUpdate(context))
    return {name: np.array(values) for name, values in log.items()}


def impulse_response_l1(gains, steps=400):
    """l1 norms of the tracker's x and v impulse responses (bounded-input gains)."""
    tracker = AlphaBetaGammaTracker(gains, T)
    state = tracker.step(tracker.rest_state([0.0]), [1.0])
    total = np.abs(state[0:2, 0])
    for _ in range(steps):
        state = tracker.step(state, [0.0])
        total += np.abs(state[0:2, 0])
    return total


def test_exact_lengths_of_a_constant_acceleration_pose_are_estimated_exactly():
    # Each task coordinate moves with constant acceleration: the pose tracker follows it
    # without error; the lengths are not quadratic in time, but their jerk (< 0.2 m/s^3) is
    # small enough that the length tracker's lag (tracker.jerk_lag, ~1e-9 m per m/s^3) is
    # negligible. What is left is FK's tolerance: the solve stops once max |IK(q) - l| <=
    # tol, so each FK pose is off by up to |J^-1|_inf tol, and the pose tracker passes a
    # bounded error e through with gains |h_x|_1 and |h_v|_1.
    config = EstimatorConfig()
    t = np.arange(300) * T
    v = np.array([0.02, -0.01, 0.015, 0.05, -0.08, 0.1])
    a = np.array([-0.05, 0.1, 0.08, -0.3, 0.2, 0.4])
    q = GEOMETRY.home_pose + v * t[:, None] + 0.5 * a * t[:, None] ** 2
    out = run(PoseEstimator(GEOMETRY, config), inverse_kinematics(GEOMETRY, q), q[0])
    settled = slice(150, None)
    assert np.all(out["fk_status"][:, 0] == 1.0)
    fk_error = config.fk_tolerance * max(
        np.max(np.sum(np.abs(np.linalg.inv(jacobian(GEOMETRY, qi))), axis=1)) for qi in q
    )
    gain_x, gain_v = impulse_response_l1(config.pose_tracker.gains())
    q_error = np.max(np.abs(out["q_hat"][settled] - q[settled]))
    assert q_error < min(1e-6, 1.1 * gain_x * fk_error)
    qdot_error = np.max(np.abs(out["qdot_hat"][settled] - (v + a * t[:, None])[settled]))
    assert qdot_error < 1.1 * gain_v * fk_error
    # With a tolerance far below the lag, the same run is exact to the lag itself.
    tight = EstimatorConfig(fk_tolerance=1e-12)
    out = run(PoseEstimator(GEOMETRY, tight), inverse_kinematics(GEOMETRY, q), q[0])
    assert np.max(np.abs(out["q_hat"][settled] - q[settled])) < 1e-9
    assert np.max(np.abs(out["qdot_hat"][settled] - (v + a * t[:, None])[settled])) < 1e-6
    assert np.max(np.abs(out["qddot_hat"][settled] - a)) < 1e-3


def test_qdot_hat_on_the_four_axis_command_is_within_the_tracker_lag():
    # Linearised, the estimator is the length tracker's position filter followed by the pose
    # tracker's rate filter, per task coordinate: the rate error on A sin(w t) has amplitude
    # A |H_v,pose(w) H_x,length(w) - i w|. FK's tolerance is set far below that lag here;
    # its own contribution is bounded in the constant-acceleration test above.
    config = EstimatorConfig(fk_tolerance=1e-12)
    length_gains, pose_gains = config.length_tracker.gains(), config.pose_tracker.gains()
    t = np.arange(700) * T
    q, qdot = four_axis(t)
    out = run(PoseEstimator(GEOMETRY, config), inverse_kinematics(GEOMETRY, q), q[0])
    settled = slice(200, None)
    lag = np.zeros(6)
    for i, (amp, freq) in FOUR_AXIS.items():
        hx = frequency_response(length_gains, T, freq)[0]
        hv = frequency_response(pose_gains, T, freq)[1]
        lag[i] = amp * abs(hv * hx - 2j * math.pi * freq)
    error = np.max(np.abs(out["qdot_hat"][settled] - qdot[settled]), axis=0)
    assert np.all(error < 1.05 * lag + 1e-8), (error, lag)  # + the neglected nonlinear terms
    # The bound is tight: the lag is what is seen, not something much smaller.
    assert np.all(error[2:] > 0.9 * lag[2:])


def test_noisy_quantised_lengths_meet_the_paper_fig5_bound():
    rng = np.random.default_rng(2024)
    t = np.arange(700) * T  # the 0.5 Hz components over more than a full period
    q, _ = four_axis(t)
    true_lengths = inverse_kinematics(GEOMETRY, q)
    quantum = 2.5e-6
    measured = np.round((true_lengths + rng.normal(0.0, 5e-6, true_lengths.shape)) / quantum)
    measured *= quantum
    out = run(PoseEstimator(GEOMETRY), measured, q[0])
    assert np.all(out["fk_status"][:, 0] == 1.0)
    reconstructed = inverse_kinematics(GEOMETRY, out["q_hat"])
    assert np.max(np.abs(reconstructed - measured)) < 1e-3 * GEOMETRY.home_length
    # Filtering does not amplify the noise: IK(q_hat) is closer to the truth than the
    # measurement is (the trackers' position noise ratio is < 1, docs/tracker.md).
    settled = slice(100, None)
    rms_estimate = np.sqrt(np.mean((reconstructed - true_lengths)[settled] ** 2))
    rms_measured = np.sqrt(np.mean((measured - true_lengths)[settled] ** 2))
    assert rms_estimate < rms_measured


@pytest.mark.parametrize(
    "bad",
    [
        np.full(6, 0.05),  # shorter than the legs' horizontal offset: no pose reaches it
        np.array([0.435, 0.435, 0.435, 0.435, 0.435, 0.9]),  # one leg far beyond any pose
        np.array([0.435, math.nan, 0.435, 0.435, 0.435, 0.435]),
        np.full(6, math.inf),
    ],
)
def test_fk_failure_is_reported_and_the_pose_tracker_coasts(bad):
    q0 = GEOMETRY.home_pose + np.array([0.002, -0.001, 0.003, 0.01, -0.02, 0.015])
    good = inverse_kinematics(GEOMETRY, q0)
    out = run(PoseEstimator(GEOMETRY), [good] * 2 + [bad] * 2 + [good] * 100, q0)
    status = out["fk_status"]
    np.testing.assert_array_equal(status[:4, 0], [1, 1, 0, 0])
    for name in PORTS[:-1]:
        assert np.all(np.isfinite(out[name])), name
    assert not np.any(np.isnan(status))
    # At rest at q0 the pose tracker's prediction is q0 itself: coasting keeps it there.
    np.testing.assert_allclose(out["q_hat"][:4], np.tile(q0, (4, 1)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["qdot_hat"][:4], 0.0, atol=1e-9)
    # Once the lengths are good again, the estimate returns to q0.
    assert np.all(status[-20:, 0] == 1.0)
    np.testing.assert_allclose(out["q_hat"][-1], q0, rtol=0, atol=1e-6)  # FK tolerance


def test_nan_length_channel_coasts_and_others_update():
    q0 = GEOMETRY.home_pose
    lengths = inverse_kinematics(GEOMETRY, q0) + 1e-4
    lengths[1] = math.nan
    out = run(PoseEstimator(GEOMETRY), [lengths], q0)
    l0 = inverse_kinematics(GEOMETRY, q0)
    assert out["lengths_hat"][0, 1] == pytest.approx(l0[1], abs=1e-15)
    assert np.all(out["lengths_hat"][0, [0, 2, 3, 4, 5]] > l0[[0, 2, 3, 4, 5]])
    assert out["fk_status"][0, 0] == 0.0 and out["fk_status"][0, 1] == 0.0


def test_in_a_diagram_the_estimate_converges_to_a_held_pose():
    q1 = GEOMETRY.home_pose + np.array([0.004, 0.002, -0.006, 0.02, 0.01, -0.03])
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(inverse_kinematics(GEOMETRY, q1)))
    estimator = builder.AddSystem(PoseEstimator(GEOMETRY))
    builder.Connect(source.get_output_port(), estimator.GetInputPort("measured_lengths"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.3)
    context = estimator.GetMyContextFromRoot(simulator.get_context())
    # Within FK's tolerance: 1e-7 m on the lengths, |J^-1|_inf = 17.6 rad/m at home.
    np.testing.assert_allclose(estimator.GetOutputPort("q_hat").Eval(context), q1, atol=1e-6)
    np.testing.assert_allclose(estimator.GetOutputPort("qdot_hat").Eval(context), 0, atol=1e-4)
    assert estimator.GetOutputPort("fk_status").Eval(context)[0] == 1.0


def test_initial_pose_and_ports():
    q0 = GEOMETRY.home_pose + np.array([0.0, 0.0, 0.01, 0.0, 0.03, 0.0])
    estimator = PoseEstimator(GEOMETRY, initial_pose=q0)
    sizes = [estimator.GetOutputPort(name).size() for name in PORTS]
    assert sizes == [6, 6, 6, 6, 6, 3]
    assert estimator.GetInputPort("measured_lengths").size() == 6
    context = estimator.CreateDefaultContext()
    estimator.GetInputPort("measured_lengths").FixValue(context, inverse_kinematics(GEOMETRY, q0))
    np.testing.assert_allclose(estimator.GetOutputPort("q_hat").Eval(context), q0, atol=1e-12)
    with pytest.raises(ConfigurationError, match="initial pose"):
        PoseEstimator(GEOMETRY, initial_pose=[0.0, 0.0, math.nan, 0, 0, 0])


def test_config_validation_and_yaml():
    for kwargs, field in [
        ({"fk_tolerance": 0.0}, "fk_tolerance"),
        ({"fk_tolerance": 1.0}, "fk_tolerance"),
        ({"fk_max_iterations": 0}, "fk_max_iterations"),
        ({"fk_max_iterations": 2.5}, "fk_max_iterations"),
        ({"period": -0.003}, "period"),
    ]:
        with pytest.raises(ConfigurationError, match=field):
            EstimatorConfig(**kwargs)
    # the ends of the allowed ranges are allowed, just past them is not
    EstimatorConfig(fk_max_iterations=100, period=0.1, fk_tolerance=1e-3)
    for kwargs, field in [
        ({"fk_max_iterations": 101}, "fk_max_iterations"),
        ({"period": 0.1001}, "period"),
        ({"fk_tolerance": 1.01e-3}, "fk_tolerance"),
    ]:
        with pytest.raises(ConfigurationError, match=field):
            EstimatorConfig(**kwargs)
    config = yaml_load_typed(
        schema=EstimatorConfig,
        data="""
        length_tracker: {theta: 0.3}
        pose_tracker: {theta: 0.5, tracking_index: 0.1}
        fk_max_iterations: 10
    """,
    )
    assert config.length_tracker.theta == 0.3
    assert config.pose_tracker.tracking_index == 0.1
    assert config.fk_max_iterations == 10 and config.fk_tolerance == 1e-7


def test_while_fk_fails_the_pose_tracker_predicts_at_its_velocity():
    """Moving at a constant rate, a few samples without FK (NaN lengths) coast on the
    tracker's prediction: q_hat goes on at qdot_hat * T per sample; it neither freezes nor
    is pulled back to the last converged pose."""
    rate = np.array([0.01, -0.005, 0.02, 0.05, -0.03, 0.04])  # m/s, rad/s
    q0 = GEOMETRY.home_pose
    t = np.arange(250) * T
    lengths = inverse_kinematics(GEOMETRY, q0 + t[:, None] * rate)
    lengths[200:204] = math.nan
    out = run(PoseEstimator(GEOMETRY), lengths, q0)
    np.testing.assert_array_equal(out["fk_status"][199:205, 0], [1, 0, 0, 0, 0, 1])
    # Settled on the ramp (an alpha-beta-gamma tracker follows it without lag).
    np.testing.assert_allclose(out["qdot_hat"][199], rate, rtol=1e-3, atol=1e-6)
    steps = np.diff(out["q_hat"][199:204], axis=0)
    np.testing.assert_allclose(steps, np.tile(rate * T, (4, 1)), rtol=1e-2, atol=1e-9)
    np.testing.assert_allclose(out["q_hat"][203], q0 + t[203] * rate, atol=1e-6)


def test_fk_falls_back_to_the_last_converged_pose_as_warm_start():
    """When the pose tracker's prediction is a useless warm start (here the mirror pose
    below the base, from which Newton's method stays in the mirror mode), FK is tried
    again from the last converged pose and converges."""
    estimator = PoseEstimator(GEOMETRY)
    q0 = GEOMETRY.home_pose + np.array([0.001, 0.0, 0.002, 0.0, 0.01, 0.0])
    mirror = GEOMETRY.home_pose * np.array([1, 1, -1, 1, 1, 1])
    context = estimator.CreateDefaultContext()
    state = estimator.rest_state(q0)
    state[18:36] = estimator.pose_tracker.rest_state(mirror).ravel()  # prediction: mirror
    estimator.set_state(context, state)
    estimator.get_input_port(0).FixValue(context, inverse_kinematics(GEOMETRY, q0))
    status = estimator.GetOutputPort("fk_status").Eval(context)
    assert status[0] == 1.0 and status[2] <= estimator.config.fk_tolerance
    # ...and the correction moves the estimate from the prediction to the FK pose
    q_hat = estimator.GetOutputPort("q_hat").Eval(context)
    assert abs(q_hat[2] - q0[2]) < 0.1 * abs(mirror[2] - q0[2])


def test_the_estimator_samples_at_t_k_equal_k_times_3_ms():
    """SampledSystem's schedule: one periodic update every 3 ms from t = 0 (no offset)."""
    attribute = PoseEstimator(GEOMETRY).GetUniquePeriodicDiscreteUpdateAttribute()
    assert (attribute.period_sec(), attribute.offset_sec()) == (T, 0.0)


def test_a_known_encoder_calibration_undoes_the_sensor_s_reading_model():
    """Encoders with zero offsets, biases and scale errors (the sensor's reading model,
    noise-free): the estimator that knows them (offsets + biases, scales) recovers the
    held pose; the one that does not is off by the FK of the reading errors."""
    errors = dict(
        zero_offsets=[4e-5, -6e-5, 2e-5, 0.0, 8e-5, -3e-5],
        biases=[2.5e-6, 0.0, -2.5e-6, 5e-6, 0.0, 0.0],
        scale_errors=[1e-4, -2e-4, 0.0, 5e-5, 1.5e-4, -1e-4],
    )
    sensor_config = LengthSensorConfig(noise_std=0.0, resolution=0.0, **errors)
    q1 = GEOMETRY.home_pose + np.array([0.01, -0.004, 0.03, 0.05, -0.02, 0.04])
    sensor = LengthSensor(sensor_config, reference_length=GEOMETRY.home_length)
    context = sensor.CreateDefaultContext()
    sensor.GetInputPort("true_lengths").FixValue(context, inverse_kinematics(GEOMETRY, q1))
    readings = sensor.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).CopyToVector()
    known = EncoderCalibration(
        zero_offsets=list(np.add(errors["zero_offsets"], errors["biases"])),
        scale_errors=errors["scale_errors"],
    )
    np.testing.assert_allclose(
        known.lengths(readings, GEOMETRY.home_length), inverse_kinematics(GEOMETRY, q1), atol=1e-15
    )
    lengths = np.tile(readings, (400, 1))
    calibrated = run(
        PoseEstimator(GEOMETRY, EstimatorConfig(encoder_calibration=known)), lengths, q1
    )
    plain = run(PoseEstimator(GEOMETRY), lengths, q1)
    np.testing.assert_allclose(calibrated["q_hat"][-1], q1, atol=1e-7)
    assert np.max(np.abs(plain["q_hat"][-1] - q1)[:3]) > 1e-5  # 100x the tolerance


def test_the_encoder_calibration_is_validated_by_name():
    with pytest.raises(ConfigurationError, match=r"encoder_calibration.zero_offsets\[2\]"):
        EstimatorConfig(encoder_calibration=EncoderCalibration(zero_offsets=[0, 0, 0.02, 0, 0, 0]))
    with pytest.raises(ConfigurationError, match=r"encoder_calibration.scale_errors"):
        EstimatorConfig(encoder_calibration=EncoderCalibration(scale_errors=[0.0] * 5))
    config = yaml_load_typed(
        schema=EstimatorConfig,
        data="encoder_calibration: {zero_offsets: [1.0e-5, 0, 0, 0, 0, 0]}",
    )
    assert config.encoder_calibration.zero_offsets[0] == 1e-5
