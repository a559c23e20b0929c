"""The compiled kernels of the 3 ms stages (the ``*_kernel.py`` modules) against their numpy
oracles (tests/oracles/): the estimator step, the four controllers' steps (the legs' nominal
model included), the plant truth, the forward kinematics, the gyro's body rates, the command
and the 6x6 solve. The oracles are built from the package's numpy pieces, which are
themselves held to closed forms, finite differences and Drake's plant by test_estimator,
test_controllers, test_kinematics and test_plant."""

import numpy as np
import pytest
from oracles import controllers as controller_oracle
from oracles import kinematics as kinematics_oracle
from oracles.estimator import estimator_step
from oracles.truth import evaluate as truth_oracle

from stewart_drake.digital.controllers import (
    CompiledController,
    JointSpacePidController,
    TaskSpaceController,
)
from stewart_drake.digital.controllers_kernel import JOINT_PID_PARAMETERS, TASK_SPACE_PARAMETERS
from stewart_drake.digital.estimator import EncoderCalibration, EstimatorConfig, PoseEstimator
from stewart_drake.digital.gains import ControllerConfig, RobustTermConfig, TaskSpaceGains
from stewart_drake.framework.layouts import Layout
from stewart_drake.hardware.plant import PlantConfig, build_platform_diagram
from stewart_drake.hardware.sensors_kernel import digitise
from stewart_drake.hardware.task_model import task_model_of
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import forward_kinematics, inverse_kinematics
from stewart_drake.mechanism.kinematics_kernel import body_rates
from stewart_drake.mechanism.linear_algebra_kernel import solve6
from stewart_drake.mechanism.rotations import body_angular_velocity

GEOMETRY = PlatformGeometry()
RNG = np.random.default_rng(71)
POSE_SCALE = np.array([0.02, 0.02, 0.02, 0.08, 0.08, 0.08])


def random_pose():
    return GEOMETRY.home_pose + RNG.uniform(-1, 1, 6) * POSE_SCALE


def test_solve6_matches_numpy_and_reports_singular():
    for _ in range(20):
        A, b = RNG.normal(size=(6, 6)), RNG.normal(size=6)
        x = np.empty(6)
        assert solve6(A, b, x) == 0
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)
    A[:, 3] = 0.0  # exactly singular (LAPACK dgesv reports the same)
    assert solve6(A, b, np.empty(6)) == 1
    A[0, 0] = np.nan
    assert solve6(A, b, np.empty(6)) == 1


@pytest.mark.parametrize("calibrated", [False, True])
def test_estimator_step_equals_the_numpy_step(calibrated):
    known = EncoderCalibration(
        zero_offsets=[3e-5, -1e-4, 0.0, 5e-5, 2e-5, -7e-5],
        scale_errors=[1e-4, 0.0, -2e-4, 3e-4, -1e-4, 5e-5],
    )
    estimator = PoseEstimator(
        GEOMETRY, EstimatorConfig(encoder_calibration=known) if calibrated else None
    )
    context = estimator.CreateDefaultContext()
    port = estimator.GetInputPort("measured_lengths")
    cases = []
    for _ in range(30):
        q0, q1 = random_pose(), random_pose()
        x = estimator.rest_state(q0)
        x[6:18] = RNG.normal(size=12) * 0.01  # tracker rates and accelerations
        cases.append((x, inverse_kinematics(GEOMETRY, q1)))
    x = estimator.rest_state(GEOMETRY.home_pose)
    cases.append((x, np.r_[np.nan, inverse_kinematics(GEOMETRY, GEOMETRY.home_pose)[1:]]))
    cases.append((x, np.full(6, 0.2)))  # unreachable lengths: FK fails, the tracker coasts
    for x, z in cases:
        port.FixValue(context, z)
        x_fast, y_fast = estimator.evaluate_step(context, x)
        x_ref, y_ref = estimator_step(estimator, x, z)
        assert y_fast[30] == y_ref[30] and y_fast[31] == y_ref[31]  # converged, iterations
        np.testing.assert_allclose(x_fast, x_ref, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(y_fast[:30], y_ref[:30], rtol=1e-9, atol=1e-11)
        if np.isfinite(y_ref[32]):
            assert y_fast[32] == pytest.approx(y_ref[32], rel=1e-6, abs=1e-15)
        else:
            assert y_fast[32] == y_ref[32]


def controller_cases(system, names):
    context = system.CreateDefaultContext()
    for k in range(40):
        q_d = random_pose()
        reference = np.r_[q_d, RNG.normal(size=6) * 0.05, RNG.normal(size=6) * 0.5]
        q = q_d + RNG.normal(size=6) * 1e-3 * (30.0 if k % 10 == 9 else 1.0)  # some saturate
        inputs = {
            "reference": reference,
            "q_hat": q,
            "qdot_hat": RNG.normal(size=6) * 0.05,
            "lengths_hat": inverse_kinematics(GEOMETRY, q),
            "length_rates_hat": RNG.normal(size=6) * 0.01,
        }
        for name in names + ("reference",):
            system.GetInputPort(name).FixValue(context, inputs[name])
        x = system.get_state(context)
        x[6:] = RNG.normal(size=x.size - 6) * 1e-3
        x[:6] = RNG.normal(size=6) * 100.0
        yield context, x


@pytest.mark.parametrize("kind, ki", [("RNTC", 0.0), ("NCFFC", 0.0), ("RNTC", 3e4)])
def test_task_space_step_equals_the_numpy_step(kind, ki):
    config = ControllerConfig(kind=kind, task_space=TaskSpaceGains(Ki=[ki] * 6))
    robust = config.robust if kind == "RNTC" else None
    system = TaskSpaceController(
        GEOMETRY, config.task_space, robust=robust, feed_forward=config.feed_forward
    )
    saturated = 0
    for context, x in controller_cases(system, ("q_hat", "qdot_hat")):
        x_fast, y_fast = system.evaluate_step(context, x)
        x_ref, y_ref = controller_oracle.task_space_step(system, context, x)
        np.testing.assert_allclose(y_fast, y_ref, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(x_fast, x_ref, rtol=1e-9, atol=1e-9)
        saturated += int(y_ref[6:12].any())
    assert saturated > 0  # the saturation and anti-windup branch was exercised


@pytest.mark.parametrize("kind", ["PIDFFC", "PID"])
def test_joint_space_step_equals_the_numpy_step(kind):
    config = ControllerConfig(kind=kind)
    system = JointSpacePidController(
        GEOMETRY,
        config.pid,
        feed_forward=config.feed_forward if config.uses_feed_forward else None,
    )
    for context, x in controller_cases(system, ("lengths_hat", "length_rates_hat")):
        x_fast, y_fast = system.evaluate_step(context, x)
        x_ref, y_ref = controller_oracle.joint_pid_step(system, context, x)
        np.testing.assert_allclose(y_fast, y_ref, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(x_fast, x_ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("kind", ["RNTC", "NCFFC"])
def test_the_legs_nominal_model_enters_the_kernel_as_the_oracle_adds_it(kind):
    """controller.nominal_model: plate_and_legs: the legs' inertia and weight at q_hat (the
    plant's model) added to M0 and G0 inside the kernel, as the oracle adds them."""
    config = ControllerConfig(kind=kind)
    legs = task_model_of(GEOMETRY).legs_mass_and_gravity
    assert legs(GEOMETRY.home_pose)[1][2] > 40.0  # the legs' weight in heave: it matters
    system = TaskSpaceController(
        GEOMETRY,
        config.task_space,
        robust=config.robust if kind == "RNTC" else None,
        feed_forward=config.feed_forward,
        legs=legs,
    )
    for context, x in controller_cases(system, ("q_hat", "qdot_hat")):
        x_fast, y_fast = system.evaluate_step(context, x)
        x_ref, y_ref = controller_oracle.task_space_step(system, context, x, legs=legs)
        np.testing.assert_allclose(y_fast, y_ref, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(x_fast, x_ref, rtol=1e-9, atol=1e-9)


def test_a_law_cannot_be_changed_by_deriving_from_a_compiled_controller():
    """Its kernel never calls the Python hooks: an override would be silently ignored, so
    it is refused when the class is defined, naming what to derive from instead."""
    with pytest.raises(TypeError, match="derive from ForceController"):

        class Tweaked(TaskSpaceController):
            def compute_law(self, context, reference, state):
                return None

    assert issubclass(TaskSpaceController, CompiledController)


def test_forward_kinematics_equals_the_numpy_newton_raphson():
    """One pose's FK (the compiled solver the estimator runs) against the numpy oracle:
    the same status and iterations, the pose to 1e-12 m; and the statuses of the invalid,
    unreachable and mirror cases."""
    for _ in range(30):
        q = random_pose()
        lengths = inverse_kinematics(GEOMETRY, q)
        guess = q + RNG.normal(size=6) * 0.01
        fast = forward_kinematics(GEOMETRY, lengths, guess)
        ref = kinematics_oracle.forward_kinematics(GEOMETRY, lengths, guess)
        assert fast.status == ref.status and fast.iterations == ref.iterations
        np.testing.assert_allclose(fast.pose, ref.pose, atol=1e-12)
        assert fast.residual == pytest.approx(ref.residual, rel=1e-3, abs=1e-15)
    for lengths in (np.full(6, np.nan), np.full(6, 0.2), -np.ones(6)):
        fast = forward_kinematics(GEOMETRY, lengths)
        ref = kinematics_oracle.forward_kinematics(GEOMETRY, lengths)
        assert fast.status == ref.status
        np.testing.assert_allclose(fast.pose, ref.pose, atol=1e-9)


def test_truth_equals_the_numpy_truth():
    diagram, platform = build_platform_diagram(GEOMETRY, PlantConfig())
    plant = platform.plant
    context = plant.CreateDefaultContext()
    for _ in range(10):
        platform.set_task_state(context, random_pose(), RNG.normal(size=6) * 0.1)
        x = plant.GetPositionsAndVelocities(context)
        x[plant.num_positions() :] += RNG.normal(size=plant.num_velocities()) * 0.01
        x[: plant.num_positions()] += RNG.normal(size=plant.num_positions()) * 1e-5
        np.testing.assert_allclose(
            platform.truth.evaluate(x), truth_oracle(platform.truth, x), rtol=1e-10, atol=1e-13
        )


def test_body_rates_equal_the_rotation_formula():
    for _ in range(20):
        eta, eta_dot = RNG.normal(size=3) * 0.3, RNG.normal(size=3)
        out = np.empty(3)
        body_rates(eta, eta_dot, out)
        np.testing.assert_allclose(out, body_angular_velocity(eta, eta_dot), atol=1e-13)


def test_sinusoid_reference_equals_the_trajectory():
    from stewart_drake.digital.commands import four_axis_command, trajectory

    traj = trajectory(four_axis_command(fade_in=1.0), GEOMETRY)
    for t in (0.0, 0.25, 0.999, 1.0, 2.7):
        np.testing.assert_allclose(
            traj.reference_vector(t), np.concatenate(traj.evaluate(np.array(t))), atol=1e-14
        )


def test_digitise_rounds_to_the_step_and_clips():
    value, noise = RNG.normal(size=6) * 1e-3, RNG.normal(size=6) * 1e-5
    out = np.empty(6)
    digitise(value, noise, 2.5e-6, -np.inf, np.inf, out)
    np.testing.assert_array_equal(out, np.round((value + noise) / 2.5e-6) * 2.5e-6)
    digitise(np.array([5.0, -5.0, 0.3]), np.zeros(3), 0.1, -20.0, 19.0, out[:3])
    np.testing.assert_allclose(out[:3], [1.9, -2.0, 0.3])
    digitise(value, noise, 0.0, -np.inf, np.inf, out)
    np.testing.assert_array_equal(out, value + noise)


#: The pairs of same-sized blocks a packing by position could swap unseen, per law.
SAME_SIZED_PAIRS = {
    "task_space": [("Kp", "Kv"), ("S", "Ki"), ("r0", "r1"), ("v2_scale", "eps2"), ("a", "b")],
    "joint_pid": [("kp", "ki"), ("kp", "kd"), ("coulomb", "viscous"), ("a", "b")],
}


def _distinct_laws():
    """RNTC with every same-sized pair of blocks holding different values (an integral
    term, r1 > 0), and PIDFFC with its feed-forward on."""
    rntc = ControllerConfig(
        kind="RNTC",
        task_space=TaskSpaceGains(Ki=[3e4] * 6),
        robust=RobustTermConfig(r0=7.0, r1=400.0),
    )
    task = TaskSpaceController(
        GEOMETRY, rntc.task_space, robust=rntc.robust, feed_forward=rntc.feed_forward
    )
    pidffc = ControllerConfig(kind="PIDFFC")
    joint = JointSpacePidController(GEOMETRY, pidffc.pid, feed_forward=pidffc.feed_forward)
    return {
        "task_space": (
            task,
            TASK_SPACE_PARAMETERS,
            ("q_hat", "qdot_hat"),
            controller_oracle.task_space_step,
        ),
        "joint_pid": (
            joint,
            JOINT_PID_PARAMETERS,
            ("lengths_hat", "length_rates_hat"),
            controller_oracle.joint_pid_step,
        ),
    }


@pytest.mark.parametrize("law", sorted(SAME_SIZED_PAIRS))
def test_a_swap_of_two_same_sized_parameter_blocks_cannot_pass_the_oracle(law):
    """The kernel reads each block where ``Layout.pack`` wrote it by name: the compiled law
    equals its oracle (which takes the gains from the configuration, not from the vector);
    the same vector with any two same-sized blocks exchanged does not."""
    system, layout, names, oracle = _distinct_laws()[law]
    packed = system._parameters.copy()
    cases = list(controller_cases(system, names))
    for context, x in cases:
        np.testing.assert_allclose(
            system.evaluate_step(context, x)[1], oracle(system, context, x)[1], 1e-9, 1e-7
        )
    for first, second in SAME_SIZED_PAIRS[law]:
        swapped = packed.copy()
        swapped[layout.slice(first)] = packed[layout.slice(second)]
        swapped[layout.slice(second)] = packed[layout.slice(first)]
        assert not np.array_equal(swapped, packed), (first, second)
        system._parameters = swapped
        try:
            worst = max(
                np.max(np.abs(system.evaluate_step(c, x)[1] - oracle(system, c, x)[1]))
                for c, x in cases
            )
        finally:
            system._parameters = packed
        assert worst > 1e-3, f"{first} and {second} exchanged went unseen"


def test_a_layout_packs_by_name_only_and_each_block_at_its_shape():
    layout = Layout(("K", (2, 2)), ("s", 2), ("limit", 1))
    vector = layout.pack(s=[5.0, 6.0], K=[[1.0, 2.0], [3.0, 4.0]], limit=7.0)
    np.testing.assert_array_equal(vector, [1, 2, 3, 4, 5, 6, 7])
    assert (layout.start.s, layout.stop.s, layout.size) == (4, 6, 7)
    np.testing.assert_array_equal(layout.unpack(vector)["K"], [[1, 2], [3, 4]])
    with pytest.raises(TypeError, match=r"missing \['limit'\]"):
        layout.pack(K=np.eye(2), s=[1, 2])
    with pytest.raises(TypeError, match=r"unknown \['gain'\]"):
        layout.pack(K=np.eye(2), s=[1, 2], limit=1, gain=3)
    with pytest.raises(ValueError, match=r"block 'K' has shape \(4,\)"):
        layout.pack(K=[1, 2, 3, 4], s=[1, 2], limit=1)
    with pytest.raises(ValueError, match="a new identifier"):
        Layout(("K", 2), ("K", 3))
