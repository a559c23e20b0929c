"""The PIDFFC hold oscillation (docs/hold_oscillation.md): the linearised
discrete-time leg loop of stewart_drake.analysis.hold_oscillation against the project's own tracker
and PID, and against simulations of the whole closed loop (a fine reference integration and
the default integrator)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from pydrake.systems.analysis import SimulatorConfig

from stewart_drake.analysis.hold_oscillation import (
    analyse_hold,
    hold_loop_matrix,
    leg_space_mass,
    measure_oscillation,
)
from stewart_drake.digital.estimator import EstimatorConfig
from stewart_drake.digital.gains import JointPidGains
from stewart_drake.digital.tracker import AlphaBetaGammaTracker
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_scenario
from stewart_drake.mechanism.geometry import PlatformGeometry

#: The reference integration: second-order Runge-Kutta at a fixed 0.1 ms (on the hold it
#: agrees with runge_kutta3 at accuracy 1e-7 to 1 % in force RMS and 0.5 Hz, at a tenth of
#: its cost; docs/hold_oscillation.md).
REFERENCE = SimulatorConfig(
    integration_scheme="runge_kutta2",
    max_step_size=1e-4,
    use_error_control=False,
    target_realtime_rate=0.0,
    publish_every_time_step=False,
)
#: The hold: 0.8 s at home, the oscillation measured from 0.3 s on (it saturates by 0.25 s).
DURATION, START = 0.8, 0.3


def hold(simulator=None, extra: str = "", kind: str = "PIDFFC"):
    controller = "" if "controller:" in extra else f"controller: {{kind: {kind}}}\n"
    scenario = load_scenario(
        text=(  # (a key given twice is refused: one controller line)
            f"name: hold\nduration: {DURATION}\ncommand: {{sinusoids: []}}\n"
            f"{controller}logging: {{metrics_start: {START}}}\n{extra}"
        )
    )
    if simulator is not None:
        scenario.simulator = simulator
    run = run_scenario(scenario, None)
    assert run.status == "completed"
    return measure_oscillation(run.logs, START)


# -- the linear model against the project's own stages -------------------------------------
def test_hold_loop_matrix_is_the_sampled_loop_of_the_tracker_and_pid():
    """Step the same linear plant by its matrix exponential, the project's tracker
    (tracker.AlphaBetaGammaTracker) and the PID law of controllers.JointSpacePidController
    written out, and compare with powers of hold_loop_matrix."""
    geometry = PlatformGeometry()
    M = leg_space_mass(geometry)
    K, C = 1e6 * np.eye(6), np.diag(np.linspace(500.0, 800.0, 6))
    pid, T = JointPidGains(), 0.003
    gains = EstimatorConfig().length_tracker.gains()
    A = geometry.cylinder.amplifier_gain
    transition, force_map = hold_loop_matrix(M, K, C, pid, A, gains, T)
    rng = np.random.default_rng(4)
    x, v = rng.normal(scale=1e-5, size=6), rng.normal(scale=1e-3, size=6)
    s = np.zeros((3, 6))
    integral = np.zeros(6)
    w = np.concatenate([x, v, s.ravel(), integral])
    tracker = AlphaBetaGammaTracker(gains, T)
    Z = np.zeros((18, 18))
    Z[0:6, 6:12] = np.eye(6)
    Z[6:12, 0:6] = -np.linalg.solve(M, K)
    Z[6:12, 6:12] = -np.linalg.solve(M, C)
    Z[6:12, 12:18] = np.linalg.inv(M)
    E = scipy.linalg.expm(Z * T)
    for _ in range(40):
        s = tracker.step(s, x)
        e, edot = -s[0], -s[1]
        u = A * (pid.kp * e + pid.ki * integral + pid.kd * edot)
        assert np.allclose(force_map @ w, u, rtol=1e-9, atol=1e-9 * np.abs(u).max())
        integral = integral + T * e
        nxt = E @ np.concatenate([x, v, u])
        x, v = nxt[0:6], nxt[6:12]
        w = transition @ w
        assert np.allclose(
            w[0:12],
            np.concatenate([x, v]),
            rtol=1e-8,
            atol=1e-9 * np.abs(np.concatenate([x, v])).max(),
        )


def test_leg_space_mass_includes_the_rotor_and_the_plate():
    geometry = PlatformGeometry()
    M = leg_space_mass(geometry)
    cyl = geometry.cylinder
    # each leg carries at least its rod and rotor, and the plate's 24 kg is shared
    assert np.all(np.diag(M) > cyl.rod_mass + cyl.reflected_mass)
    ones = np.ones(6) / np.sqrt(6)  # all legs together: heave-like
    assert ones @ M @ ones > geometry.plate_mass / 6


# -- against simulation ----------------------------------------------------------------
@pytest.fixture(scope="module")
def analysis():
    return analyse_hold(amplitudes=np.geomspace(2e-6, 5e-3, 28))


@pytest.fixture(scope="module")
def reference_hold():
    return hold(REFERENCE)


@pytest.mark.slow
@pytest.mark.xfail(
    reason="with the legs' 5e7 N/m closure the reference "
    "hold's force RMS is 186 N (1e7 N/m: 273 N; 5e7 N/m with 500 N s/m: "
    "155 N), below the rigid-loop harmonic balance's 276-315 N; the "
    "closure's share in the limit cycle is not yet in the analysis",
    strict=False,
)
def test_linearised_analysis_predicts_the_simulated_frequency(analysis, reference_hold):
    f_sim = reference_hold.frequency_hz
    assert 80.0 < f_sim < 110.0  # the oscillation is there: tens of newtons and more
    assert np.mean(reference_hold.force_rms) > 100.0
    # growth while presliding with the micro-damping faded, limited by sliding
    assert analysis.stuck.radius < 1.0 < analysis.faded.radius
    assert analysis.faded.frequency_hz == pytest.approx(f_sim, rel=0.08)
    assert analysis.limit_frequency_hz == pytest.approx(f_sim, rel=0.05)
    # the harmonic balance's amplitude, per cylinder
    predicted = analysis.limit_force_amplitude / np.sqrt(2)
    assert np.allclose(predicted, reference_hold.force_rms, rtol=0.25)


@pytest.mark.slow
def test_analysis_predicts_friction_off_unstable_and_small_kd_quiet(analysis):
    """Two predictions of the linear loop: friction off (no presliding, no viscous) it is
    unstable near 83 Hz and grows to saturation; with kd = 10 V s/m every regime is
    stable and the hold is quiet."""
    from stewart_drake.hardware.plant import PlantConfig
    from stewart_drake.mechanism.friction import FrictionConfig

    off = analyse_hold(
        plant_config=PlantConfig(friction=FrictionConfig(enabled=False)), amplitudes=[1e-5]
    )
    assert off.sliding.radius > 1.03
    # the supervisor would stop the growing oscillation as force_chattering (a true alarm,
    # docs/supervisor.md): off here, to measure the open loop's growth
    grown = hold(REFERENCE, "plant: {friction: {enabled: false}}\nsupervisor: {enabled: false}")
    assert np.mean(grown.force_rms) > 1000.0
    assert grown.frequency_hz == pytest.approx(off.sliding.frequency_hz, rel=0.05)
    low = analyse_hold(pid=JointPidGains(kd=10.0), amplitudes=[1e-5])
    assert max(low.stuck.radius, low.faded.radius, low.sliding.radius) < 1.0
    quiet = hold(REFERENCE, "controller: {kind: PIDFFC, pid: {kd: 10.0}}")
    assert np.mean(quiet.force_rms) < 20.0


@pytest.mark.slow
def test_default_integrator_keeps_the_hold_oscillation_of_a_fine_reference(reference_hold):
    """The default (semi-explicit Euler at 0.3 ms: the bristles stepped at
    lambda h = 0.6) keeps the PIDFFC hold oscillation of the fine reference within 20 %
    (at 0.5 ms, lambda h = 1, it halved it)."""
    default = hold()
    ratio = np.mean(default.force_rms) / np.mean(reference_hold.force_rms)
    assert ratio == pytest.approx(1.0, abs=0.2)
    ratio = np.mean(default.length_rms) / np.mean(reference_hold.length_rms)
    assert ratio == pytest.approx(1.0, abs=0.2)
