"""The supervisor (supervisor.py) with fixed inputs: every detector stays quiet on a
platform at rest and trips on a crafted input, at the sample its definition says; the
thresholds are checked against the plant (Drake's MultibodyPlant) rather than against
themselves; the reactions do what they say."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from stewart_drake.digital.supervisor import (
    HOLD,
    LOWER,
    OFF,
    RAMP,
    STOPPED,
    Supervisor,
    SupervisorConfig,
    fault_code,
    supervisor_limits,
)
from stewart_drake.experiments.scenarios import load_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.hardware.plant import PlantConfig, build_platform_diagram
from stewart_drake.hardware.task_model import task_model_of
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics, jacobian
from tests.sampled_steps import Stepper

T = 0.003
GEOMETRY = PlatformGeometry()
HOME = GEOMETRY.home_pose
L_HOME = inverse_kinematics(GEOMETRY, HOME)
#: The legs' task-space inertia and weight at home, from the plant's model (what the loop's
#: assembly passes the supervisor in a run).
LEGS_INERTIA, LEGS_GRAVITY = task_model_of(GEOMETRY).legs_mass_and_gravity(HOME)


def legs_limits(config, **kwargs):
    """The supervisor's limits with the legs' model, as a run builds them."""
    return supervisor_limits(
        GEOMETRY, config, legs_inertia=LEGS_INERTIA, legs_gravity=LEGS_GRAVITY, **kwargs
    )


@pytest.fixture(scope="module")
def rest_force():
    """The cylinder forces that hold the whole mechanism at rest at home, from Drake's
    inverse dynamics (plant.static_balance): independent of the supervisor's model."""
    diagram, platform = build_platform_diagram(GEOMETRY, PlantConfig())
    context = diagram.CreateDefaultContext()
    return platform.static_balance(platform.plant.GetMyMutableContextFromRoot(context), HOME)


def make(**fields):
    config = SupervisorConfig(**fields)
    return Stepper(Supervisor(GEOMETRY, config, limits=legs_limits(config)))


def nominal(k, rest, **changes):
    """Inputs of a platform at rest at home under ``force``; the readings alternate by
    one encoder step (2.5 um), as a noisy encoder at rest does, and the controller's force
    with them by a micronewton (a live controller's output follows its inputs: a force
    bit-identical while they change is a stale one)."""
    inputs = dict(
        measured_lengths=L_HOME + 2.5e-6 * (k % 2),
        q_hat=HOME,
        qdot_hat=np.zeros(6),
        qddot_hat=np.zeros(6),
        fk_status=[1.0, 2.0, 1e-9],
        reference=np.concatenate([HOME, np.zeros(12)]),
        force=rest + 1e-6 * (k % 2),
        saturated=np.zeros(6),
    )
    inputs.update(changes)
    return inputs


def run(stepper, samples, force, change=None, start=10):
    """Step ``samples`` samples; from sample ``start`` on, ``change(k)`` (a dict) replaces
    inputs. Returns the outputs of every sample."""
    out = []
    for k in range(samples):
        extra = change(k) if (change is not None and k >= start) else {}
        out.append(stepper.step(**nominal(k, force, **extra)))
    return out


def first_trip(out):
    for k, o in enumerate(out):
        if o["status"][1] != 0:
            return k, int(o["status"][1]), int(o["status"][2])
    return None


def test_quiet_at_rest_and_passes_the_force_through_bit_for_bit(rest_force):
    stepper = make()
    for k, o in enumerate(run(stepper, 200, rest_force)):
        assert o["status"].tolist() == [0.0, 0.0, -1.0, -1.0], k
        np.testing.assert_array_equal(o["force"], nominal(k, rest_force)["force"])


def test_quiet_with_a_reading_exactly_constant_under_the_holding_force(rest_force):
    """A noiseless encoder at rest reads the same count for ever: not frozen, since the
    force does not exceed the static load + friction."""
    out = run(make(), 100, rest_force, lambda k: dict(measured_lengths=L_HOME), start=0)
    assert first_trip(out) is None


def test_force_residual_of_the_rest_force_is_zero(rest_force):
    """The mechanism at rest under Drake's balance forces: the residual (sent minus what
    the motion shows) is below 1 N per leg (the legs' weight is taken at home)."""
    sup = make().system
    residual = sup.force_residual(rest_force, HOME, np.zeros(6), np.zeros(6))
    assert np.max(np.abs(residual)) < 1.0


@pytest.mark.parametrize("leg", [0, 3])
def test_nan_readings_trip_after_max_invalid_samples(rest_force, leg):
    def nan(k):
        z = L_HOME.copy()
        z[leg] = math.nan
        return dict(measured_lengths=z)

    k, code, blamed = first_trip(run(make(max_invalid_samples=3), 40, rest_force, nan))
    assert (k, code, blamed) == (12, fault_code("encoder_not_finite"), leg)


def test_two_nan_samples_are_tolerated(rest_force):
    out = run(
        make(max_invalid_samples=3),
        40,
        rest_force,
        lambda k: (
            dict(measured_lengths=np.where(np.arange(6) == 1, math.nan, L_HOME)) if k < 12 else {}
        ),
    )
    assert first_trip(out) is None


def test_out_of_stroke_reading_trips_at_once(rest_force):
    lim = make().system.limits
    above = lim.stroke[1] + lim.stroke_margin + 1e-4
    z = L_HOME.copy()
    z[5] = above
    # a jump that large would trip too: put the reading there from the start
    k, code, leg = first_trip(
        run(make(), 5, rest_force, lambda k: dict(measured_lengths=z), start=0)
    )
    assert (k, code, leg) == (0, fault_code("encoder_out_of_stroke"), 5)
    z[5] = lim.stroke[1] + 0.5 * lim.stroke_margin  # on the stop, compressed: plausible
    assert (
        first_trip(run(make(), 5, rest_force, lambda k: dict(measured_lengths=z), start=0)) is None
    )


def test_jump_limit_bounds_what_the_plant_does_under_full_force():
    """The plant (MultibodyPlant, bushings, friction) from rest at home under the worst
    pattern of +/- effort_limit: the second difference of its leg lengths over two samples
    stays below jump_limit, and above half of a_max T^2 (the bound is not loose)."""
    config = SupervisorConfig()
    lim = legs_limits(config)
    diagram, platform = build_platform_diagram(GEOMETRY, PlantConfig())
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    platform.static_balance(platform.plant.GetMyMutableContextFromRoot(context), HOME)
    J = jacobian(GEOMETRY, HOME)
    from stewart_drake.mechanism.nominal_model import NominalPlateModel

    M = NominalPlateModel(GEOMETRY).mass_matrix(HOME) + LEGS_INERTIA
    mobility = J @ np.linalg.solve(M, J.T)
    worst = int(np.argmax(np.abs(mobility).sum(axis=1)))
    force = lim.force_limit * np.sign(mobility[worst])
    diagram.get_input_port(0).FixValue(context, force)
    lengths = []
    for t in (0.0, T, 2 * T):
        simulator.AdvanceTo(t)
        lengths.append(diagram.GetOutputPort("leg_lengths").Eval(context).copy())
    second = lengths[2] - 2 * lengths[1] + lengths[0]
    assert np.max(np.abs(second)) < lim.jump_limit
    assert abs(second[worst]) > 0.5 * lim.max_acceleration * T**2


def test_jump_trips_above_the_limit_and_not_below(rest_force):
    """A step in one reading at sample 20: its second difference is the step at 20 and
    minus the step at 21."""
    lim = make().system.limits
    for factor, tripped in ((1.2, True), (0.8, False)):

        def step(k, factor=factor):
            z = L_HOME.copy()
            z[4] += factor * lim.jump_limit if k >= 20 else 0.0
            return dict(measured_lengths=z)

        found = first_trip(run(make(), 30, rest_force, step))
        assert (found == (20, fault_code("encoder_jump"), 4)) if tripped else found is None


def test_frozen_reading_trips_when_the_force_says_the_leg_must_move(rest_force):
    stepper = make(frozen_samples=5)
    lim = stepper.system.limits
    push = rest_force.copy()
    push[2] = lim.static_force[2] + lim.breakaway[2] + 30.0 + 10.0
    frozen = dict(measured_lengths=L_HOME)
    # the force pushes from sample 10 on (it acts from the next sample: f_prev)
    out = run(stepper, 40, rest_force, lambda k: dict(frozen, force=push), start=10)
    assert first_trip(out) == (15, fault_code("encoder_frozen"), 2)
    # the same force while the reading changes: the leg moves, all is well
    out = run(make(frozen_samples=5), 40, rest_force, lambda k: dict(force=push))
    assert first_trip(out)[1] != fault_code("encoder_frozen") if first_trip(out) else True


def test_fk_detectors(rest_force):
    not_closing = dict(fk_status=[0.0, 20.0, 5e-3])
    assert first_trip(run(make(), 20, rest_force, lambda k: not_closing)) == (
        10,
        fault_code("lengths_inconsistent"),
        -1,
    )
    failing = dict(fk_status=[0.0, 20.0, 1e-6])
    assert first_trip(run(make(max_fk_failures=3), 20, rest_force, lambda k: failing)) == (
        12,
        fault_code("fk_failures"),
        -1,
    )
    twice = run(make(max_fk_failures=3), 30, rest_force, lambda k: failing if k < 12 else {})
    assert first_trip(twice) is None


def test_coasting_trips_after_max_coast_time(rest_force):
    def lost(k):  # one encoder lost (tolerated by the NaN detector here): FK not attempted
        return dict(
            measured_lengths=np.where(np.arange(6) == 0, math.nan, L_HOME),
            fk_status=[0.0, 0.0, math.inf],
        )

    stepper = make(max_invalid_samples=10, max_coast_time=0.015)
    k, code, leg = first_trip(run(stepper, 30, rest_force, lost))
    assert (k, code, leg) == (15, fault_code("estimator_coasting"), 0)


def test_tracking_envelope(rest_force):
    envelope = SupervisorConfig().tracking_envelope
    for factor, tripped in ((1.05, True), (0.95, False)):
        q = HOME.copy()
        q[5] += factor * envelope[5]
        found = first_trip(run(make(), 15, rest_force, lambda k, q=q: dict(q_hat=q)))
        assert (found == (10, fault_code("tracking_envelope"), -1)) if tripped else found is None


def test_saturation_longer_than_allowed(rest_force):
    flags = np.zeros(6)
    flags[1] = 1.0
    limit = int(round(0.1 / T))
    found = first_trip(
        run(make(max_saturation_time=0.1), 60, rest_force, lambda k: dict(saturated=flags))
    )
    assert found == (10 + limit, fault_code("force_saturated"), 1)
    brief = run(
        make(max_saturation_time=0.1),
        60,
        rest_force,
        lambda k: dict(saturated=flags) if k < 10 + limit else {},
    )
    assert first_trip(brief) is None


def test_cylinder_not_following(rest_force):
    """Leg 3 is sent 150 N more than the rest force while the plate stays at rest: a
    cylinder that does not deliver it (the residual filter's step response crosses the
    band at rest, the whole static friction range allowed (friction_range's 1.25 x the
    breakaway, 99 N) + margin = 129 N, after ln(150 / 21) * 60 ms = 118 ms, 40 samples,
    and must stay above for half of follow_time, 10 samples)."""
    stepper = make(follow_time=0.06, follow_force_margin=30.0)
    lim = stepper.system.limits
    extra = np.zeros(6)
    extra[3] = 150.0
    # the force sent at sample k enters the residual at k + 1 (f_prev)
    k, code, leg = first_trip(
        run(stepper, 80, rest_force, lambda k: dict(force=nominal(k, rest_force)["force"] + extra))
    )
    threshold = 1.25 * lim.breakaway[3] + 30.0
    expected = (
        11 + 9 + math.ceil(math.log(150.0 / (150.0 - threshold)) / -math.log(math.exp(-T / 0.06)))
    )
    assert code == fault_code("cylinder_not_following") and leg == 3
    assert abs(k - expected) <= 1
    out = stepper.step(**nominal(90, rest_force))
    assert out["status"][0] == OFF and np.all(out["force"] == 0.0)  # actuator_reaction
    small = run(
        make(), 80, rest_force, lambda k: dict(force=nominal(k, rest_force)["force"] + 0.5 * extra)
    )
    assert first_trip(small) is None


def test_controlled_stop_holds_lowers_ramps_and_stops(rest_force):
    stepper = make(hold_time=0.03, lower_speed=0.5, ramp_time=0.03)
    sup = stepper.system
    lim = sup.limits
    z_hold = L_HOME.copy()
    states, forces = [], []
    for k in range(400):
        if k < 10:
            inputs = nominal(k, rest_force)
        elif k == 10:
            inputs = nominal(k, rest_force, q_hat=HOME + [0, 0, 0, 0, 0, 1.0])  # trip
        else:  # the platform follows the set points exactly
            inputs = nominal(k, rest_force, measured_lengths=z_hold)
        o = stepper.step(**inputs)
        states.append(int(o["status"][0]))
        forces.append(o["force"])
        if states[-1] in (LOWER, RAMP):
            z_hold = np.maximum(z_hold - 0.5 * T, lim.stroke[0])
    states = np.array(states)
    assert states[10] == HOLD and states[9] == 0
    # HOLD at the readings: the weight only
    np.testing.assert_allclose(forces[11], lim.static_force, rtol=1e-12)
    order = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert order == [0, HOLD, LOWER, RAMP, STOPPED]
    assert np.all(np.array(forces)[states == STOPPED] == 0.0)
    ramp = np.array(forces)[states == RAMP]
    assert np.all(np.diff(np.abs(ramp).sum(axis=1)) < 0)  # ramps down


def test_forces_off_reaction(rest_force):
    stepper = make(reaction="forces_off")
    out = run(stepper, 20, rest_force, lambda k: dict(q_hat=HOME + [0.05, 0, 0, 0, 0, 0]))
    sent = nominal(9, rest_force)["force"]
    assert out[9]["status"][0] == 0 and np.all(out[9]["force"] == sent)
    for o in out[10:]:
        assert o["status"][0] == OFF and np.all(o["force"] == 0.0)
    assert out[-1]["status"][3] == pytest.approx(10 * T)


def test_pose_fit_to_five_good_encoders():
    """A pose 1 mm / 0.2 deg away from the prior: the fit to five encoders reproduces
    their readings (to 2 um: the prior's small weight pulls) and moves from the prior only
    across the direction the five cannot see (the null space of their Jacobian rows), as
    the minimum-norm solution does (numpy's pseudo-inverse)."""
    sup = make().system
    q_true = HOME + np.array([1e-3, -5e-4, 1e-3, 0.0, np.radians(0.2), 0.0])
    z = inverse_kinematics(GEOMETRY, q_true)
    good = np.arange(6) != 2
    q_fit = sup._fit_pose(HOME, z, good)
    fitted = inverse_kinematics(GEOMETRY, q_fit)
    np.testing.assert_allclose(fitted[good], z[good], atol=2e-6)
    J = jacobian(GEOMETRY, HOME)[good]
    null = np.linalg.svd(J)[2][-1]
    assert abs(null @ (q_fit - HOME)) < 1e-3 * np.linalg.norm(q_fit - HOME)
    expected = HOME + np.linalg.pinv(J) @ (z[good] - L_HOME[good])
    np.testing.assert_allclose(q_fit, expected, atol=2e-5)


def test_disabled_supervisor_passes_anything(rest_force):
    out = run(
        make(enabled=False), 20, rest_force, lambda k: dict(q_hat=HOME + 1.0, saturated=np.ones(6))
    )
    assert first_trip(out) is None
    assert all(np.all(o["force"] == nominal(k, rest_force)["force"]) for k, o in enumerate(out))


@pytest.mark.parametrize(
    "text, key",
    [
        ("supervisor: {reaction: pray}", "supervisor.reaction"),
        ("supervisor: {max_invalid_samples: 0}", "supervisor.max_invalid_samples"),
        ("supervisor: {max_invalid_samples: 2.5}", "supervisor.max_invalid_samples"),
        ("supervisor: {hold_time: .nan}", "supervisor.hold_time"),
        ("supervisor: {max_coast_time: 1.0}", "supervisor.max_coast_time"),
        ("supervisor: {tracking_envelope: [0.01, 0.01]}", "supervisor.tracking_envelope"),
        (
            "supervisor: {tracking_envelope: [0.01, 0.01, 0.01, 0.05, 0.05, -1]}",
            "supervisor.tracking_envelope",
        ),
        ("supervisor: {lower_speed: 0}", "supervisor.lower_speed"),
        ("bounds: {max_translation_mm: -1}", "bounds.max_translation_mm"),
        ("bounds: {max_saturated_fraction: 2}", "bounds.max_saturated_fraction"),
    ],
)
def test_bad_supervisor_fields_are_refused(text, key):
    with pytest.raises(ConfigurationError, match=key.replace("[", r"\[")):
        load_scenario(text=text)
