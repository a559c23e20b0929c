"""Frequency-response estimation (stewart_drake.analysis.frequency_response), held to systems
whose response is known in closed form (docs/frequency_response.md):

- a mass-spring-damper built for the test as a Drake ``LinearSystem``, driven through the
  same sampled multisine source and estimated by the same code as the closed loop's
  runs, against the zero-order-hold discretisation of its transfer function by
  ``scipy.signal.cont2discrete``: within 1 dB and 5 deg wherever the coherence exceeds
  0.99, with measurement noise that pushes some lines below it;
- the linearised leg loop of PIDFFC at rest (stewart_drake.analysis.hold_oscillation), a
  36-state discrete loop with a lightly damped 100 Hz mode, from a force on one cylinder
  to that leg's displacement, against ``C (zI - A)^-1 B``;
- the metrics (bandwidth, peak, phase) on responses written in closed form, and the
  closed-loop instrument (``S_ry / S_ru``) against plain H1 inside a feedback loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LinearSystem, LogVectorOutput

from stewart_drake.analysis.frequency_response import (
    COHERENCE_THRESHOLD,
    FrequencyResponse,
    bandwidth,
    estimate_response,
    estimate_through_reference,
    phase_at,
    resonance_peak,
    response_metrics,
)
from stewart_drake.analysis.frequency_response_runs import (
    ExcitationPlan,
    SampledExcitation,
    signal_values,
)
from stewart_drake.analysis.hold_oscillation import critical_mode, hold_loop_matrix, leg_space_mass
from stewart_drake.digital.estimator import EstimatorConfig
from stewart_drake.digital.gains import JointPidGains
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.hardware.plant import PlantConfig
from stewart_drake.mechanism.geometry import PlatformGeometry

#: The validation's bounds: the estimate against the known response where the coherence
#: exceeds the threshold.
MAX_DB, MAX_DEG = 1.0, 5.0
#: A short plan: lines from 0.83 to 150 Hz over 1.2 s periods, 3 realizations of 2 periods.
PLAN = ExcitationPlan(
    band=(0.8, 150.0),
    lines=30,
    period=1.2,
    periods=2,
    realizations=3,
    settle=0.6,
    taper=0.3,
    corner_frequency=1000.0,  # flat: the mass-spring-damper has no friction to move
)


def errors(estimate: FrequencyResponse, exact: np.ndarray):
    """(dB error, phase error in deg, wrapped to +-180) at every line."""
    ratio = estimate.response / exact
    return 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))


def within_bounds(estimate: FrequencyResponse, exact: np.ndarray) -> bool:
    db, deg = errors(estimate, exact)
    good = estimate.reliable(COHERENCE_THRESHOLD)
    return bool(np.all(np.abs(db[good]) < MAX_DB) and np.all(np.abs(deg[good]) < MAX_DEG))


# -- a mass-spring-damper in Drake ---------------------------------------------------------
MASS, STIFFNESS, DAMPING_RATIO = 2.0, 2.0e5, 0.03  # kg, N/m: 50.3 Hz, lightly damped


def mass_spring_damper():
    c = 2 * DAMPING_RATIO * math.sqrt(STIFFNESS * MASS)
    A = np.array([[0.0, 1.0], [-STIFFNESS / MASS, -c / MASS]])
    B = np.zeros((2, 6))
    B[1, 0] = 1.0 / MASS  # the force is the source's first column
    C = np.array([[1.0, 0.0]])
    return A, B, C, np.zeros((1, 6))


@pytest.fixture(scope="module")
def mass_spring_damper_record():
    """The multisine force (N, held over each 3 ms sample) and the displacement at the
    samples, simulated by Drake; the force's realizations and the analysed rows."""
    builder = DiagramBuilder()
    multisines = PLAN.multisines("x", 1.0)
    source = builder.AddSystem(SampledExcitation([m.signal(m.amplitude) for m in multisines]))
    plant = builder.AddSystem(LinearSystem(*mass_spring_damper()))
    builder.Connect(source.get_output_port(), plant.get_input_port())
    logger = LogVectorOutput(plant.get_output_port(), builder, SAMPLE_PERIOD)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-9)
    simulator.AdvanceTo(PLAN.duration + SAMPLE_PERIOD)
    log = logger.FindLog(simulator.get_context())
    t, x = log.sample_times(), log.data()[0]
    n = int(round(PLAN.period / SAMPLE_PERIOD)) * PLAN.periods
    rows = np.concatenate(
        [
            np.arange(round(a / SAMPLE_PERIOD), round(a / SAMPLE_PERIOD) + n)
            for a, _ in PLAN.analysis_windows()
        ]
    )
    force = signal_values([m.signal(m.amplitude) for m in multisines], t[rows])[:, 0]
    return force, x[rows]


def zoh_response(frequencies) -> np.ndarray:
    """The mass-spring-damper's response from the held force to the sampled displacement:
    its zero-order-hold discretisation (scipy) on the unit circle."""
    A, B, C, D = mass_spring_damper()
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B[:, :1], C, D[:, :1]), SAMPLE_PERIOD)
    z = np.exp(2j * np.pi * np.asarray(frequencies) * SAMPLE_PERIOD)
    return np.array([(Cd @ np.linalg.solve(zk * np.eye(2) - Ad, Bd) + Dd)[0, 0] for zk in z])


def noisy(x: np.ndarray, share: float, seed: int = 1) -> np.ndarray:
    return x + share * np.std(x) * np.random.default_rng(seed).standard_normal(x.size)


def test_mass_spring_damper_estimate_within_1_db_and_5_deg_where_coherent(
    mass_spring_damper_record,
):
    force, x = mass_spring_damper_record
    f = PLAN.frequencies()
    estimate = estimate_response(
        force, noisy(x, 0.02), SAMPLE_PERIOD, PLAN.period, f, input_unit="N", output_unit="m"
    )
    exact = zoh_response(f)
    db, deg = errors(estimate, exact)
    good = estimate.reliable()
    # the noise leaves the resonance coherent and drowns the lines far above it
    assert 15 <= good.sum() < f.size
    near = np.argmin(np.abs(f - 50.3))
    assert good[near] and estimate.magnitude[near] > 10 / STIFFNESS  # the peak is measured
    assert np.max(np.abs(db[good])) < MAX_DB and np.max(np.abs(deg[good])) < MAX_DEG
    # without noise every line is coherent and within a hundredth of the bounds
    clean = estimate_response(force, x, SAMPLE_PERIOD, PLAN.period, f)
    assert clean.reliable().all()
    db, deg = errors(clean, exact)
    assert np.max(np.abs(db)) < 0.01 * MAX_DB and np.max(np.abs(deg)) < 0.01 * MAX_DEG


def test_the_validation_fails_on_a_conjugated_a_shifted_or_a_continuous_response(
    mass_spring_damper_record,
):
    """Plausible bugs each break the bounds: the spectra's conjugate taken on the wrong
    side (the phase's sign flipped), the output one sample late (a log misaligned by a
    row), and the continuous-time response taken for the sampled one (the hold's half
    sample of delay left out)."""
    force, x = mass_spring_damper_record
    f = PLAN.frequencies()
    estimate = estimate_response(force, x, SAMPLE_PERIOD, PLAN.period, f)
    exact = zoh_response(f)
    assert within_bounds(estimate, exact)
    assert not within_bounds(estimate.at(np.conj(estimate.response)), exact)
    late = estimate_response(force, np.roll(x, 1), SAMPLE_PERIOD, PLAN.period, f)
    assert not within_bounds(late, exact)
    A, B, C, D = mass_spring_damper()
    s = 2j * np.pi * f
    continuous = np.array([(C @ np.linalg.solve(si * np.eye(2) - A, B[:, :1]))[0, 0] for si in s])
    assert not within_bounds(estimate, continuous)


# -- the linearised leg loop of PIDFFC at rest -------------------------------------------
def test_hold_loop_estimate_within_1_db_and_5_deg_where_coherent():
    """The stuck-friction regime of the hold loop (stable, its critical mode at about
    100 Hz): a force on cylinder 1 added to the loop's, to leg 1's displacement."""
    geometry, plant = PlatformGeometry(), PlantConfig()
    friction = plant.friction
    mass = leg_space_mass(geometry, plant_config=plant)
    stiffness = friction.bristle_stiffness * np.eye(6)
    damping = friction.bristle_damping * np.eye(6) + np.diag(friction.viscous_array)
    pid = JointPidGains()
    T, U = hold_loop_matrix(
        mass,
        stiffness,
        damping,
        pid,
        geometry.cylinder.amplifier_gain,
        EstimatorConfig().length_tracker.gains(),
    )
    mode = critical_mode(T)  # the regime of stuck bristles (analyse_hold's `stuck`)
    assert mode.radius < 1  # the regime is stable
    # The integral's column of the transition is Gam (A ki): the held force's effect on
    # the plant over one sample (hold_loop_matrix's u = U w, w = [x, xdot, s, I]).
    n = 6
    B = np.zeros(T.shape[0])
    B[: 2 * n] = T[: 2 * n, 5 * n] / U[0, 5 * n]
    plan = ExcitationPlan(
        band=(2.0, 160.0),
        lines=40,
        period=0.6,
        periods=4,
        realizations=2,
        settle=0.6,
        taper=0.3,
        corner_frequency=1000.0,
    )
    t = np.arange(int(round(plan.duration / SAMPLE_PERIOD))) * SAMPLE_PERIOD
    signals = [m.signal(m.amplitude) for m in plan.multisines("x", 1.0)]
    d = signal_values(signals, t)[:, 0]
    w, y = np.zeros(T.shape[0]), np.zeros(t.size)
    for k in range(t.size):
        y[k] = w[0]
        w = T @ w + B * d[k]
    count = plan.periods * int(round(plan.period / SAMPLE_PERIOD))
    rows = np.concatenate(
        [
            np.arange(round(a / SAMPLE_PERIOD), round(a / SAMPLE_PERIOD) + count)
            for a, _ in plan.analysis_windows()
        ]
    )
    f = plan.frequencies()
    estimate = estimate_response(d[rows], noisy(y[rows], 0.05), SAMPLE_PERIOD, plan.period, f)
    z = np.exp(2j * np.pi * f * SAMPLE_PERIOD)
    exact = np.array([np.linalg.solve(zk * np.eye(T.shape[0]) - T, B)[0] for zk in z])
    good = estimate.reliable()
    assert 0.5 * f.size <= good.sum() < f.size  # the noise drowns the highest lines
    near = np.argmin(np.abs(f - mode.frequency_hz))  # the lightly damped mode
    assert good[near] and abs(exact[near]) > abs(exact[near + 1])
    assert within_bounds(estimate, exact)
    assert not within_bounds(estimate.at(np.conj(estimate.response)), exact)


# -- the metrics ----------------------------------------------------------------------------
def first_order(f, corner):
    return 1.0 / (1.0 + 1j * np.asarray(f) / corner)


def response_of(f, h, coherence=None) -> FrequencyResponse:
    f = np.asarray(f, dtype=float)
    coherence = np.ones(f.size) if coherence is None else np.asarray(coherence)
    return FrequencyResponse(f, np.asarray(h), coherence, 4)


def test_bandwidth_of_a_first_order_lag_is_its_corner():
    """|H| = 1 / sqrt(1 + (f/fc)^2) crosses -3.0103 dB at fc; -3 dB a little before,
    at fc sqrt(10^0.3 - 1)."""
    f = np.geomspace(0.1, 100.0, 400)
    bw = bandwidth(response_of(f, first_order(f, 7.0)))
    assert bw["bound"] == "within"
    assert bw["hz"] == pytest.approx(7.0 * math.sqrt(10**0.3 - 1), rel=1e-3)
    assert bandwidth(response_of(f, first_order(f, 500.0)))["bound"] == "above"
    assert bandwidth(response_of(f, 0.5 * first_order(f, 7.0)))["bound"] == "below"


def test_bandwidth_skips_lines_below_the_coherence_threshold():
    f = np.geomspace(0.1, 100.0, 50)
    h = first_order(f, 7.0)
    h[10] = 0.01  # a line far below -3 dB, but not coherent
    coherence = np.ones(f.size)
    coherence[10] = 0.5
    bw = bandwidth(response_of(f, h, coherence))
    assert bw["hz"] == pytest.approx(7.0 * math.sqrt(10**0.3 - 1), rel=0.02)


def test_resonance_peak_and_phase_of_a_second_order_system():
    """H = wn^2 / (s^2 + 2 zeta wn s + wn^2): peak 1 / (2 zeta sqrt(1 - zeta^2)) at
    wn sqrt(1 - 2 zeta^2); phase -90 deg at wn."""
    fn, zeta = 12.0, 0.1
    f = np.linspace(0.5, 40.0, 3901)  # 0.01 Hz lines
    s = 2j * np.pi * f
    wn = 2 * np.pi * fn
    h = wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)
    response = response_of(f, h)
    peak = resonance_peak(response)
    assert peak["magnitude"] == pytest.approx(1 / (2 * zeta * math.sqrt(1 - zeta**2)), rel=1e-4)
    assert peak["hz"] == pytest.approx(fn * math.sqrt(1 - 2 * zeta**2), abs=0.01)
    assert phase_at(response, fn) == pytest.approx(-90.0, abs=0.05)
    assert phase_at(response, 100.0) is None  # outside the lines
    metrics = response_metrics(response, phase_frequency=fn)
    assert metrics["low_frequency_db"] == pytest.approx(20 * np.log10(abs(h[0])))
    assert metrics["reliable_lines"] == f.size


def test_phase_is_unwrapped_past_minus_180_deg():
    """A pure delay of 10 ms: phase -360 f (10 ms) deg, past -180 deg above 50 Hz."""
    f = np.arange(1.0, 150.0, 1.0)
    response = response_of(f, np.exp(-2j * np.pi * f * 0.01))
    assert np.allclose(response.phase_deg, -3.6 * f)


# -- H1 and the instrument inside a loop -----------------------------------------------------
def test_in_a_feedback_loop_h1_is_biased_and_the_reference_instrument_is_not():
    """y = G u + v, u = r - K y with noise v: H1 from u to y tends to
    (G S_rr - K S_vv ...) / (...), pulled towards -1/K; S_ry / S_ru is G."""
    G, K = 2.0, 0.4
    rng = np.random.default_rng(3)
    period, n_per, periods = 1.2, 400, 200
    f = np.arange(1, 40) / period
    t = np.arange(n_per * periods) * SAMPLE_PERIOD
    phases = rng.uniform(0, 2 * np.pi, f.size)
    r = np.sin(2 * np.pi * np.outer(t, f) + phases).sum(axis=1)
    v = 10.0 * rng.standard_normal(t.size)  # as strong as the reference at the lines
    y = (G * r + v) / (1 + G * K)  # the loop solved sample by sample (static)
    u = r - K * y
    direct = estimate_response(u, y, SAMPLE_PERIOD, period, f)
    through = estimate_through_reference(r, u, y, SAMPLE_PERIOD, period, f)
    assert np.median(np.abs(through.response - G)) < 0.15
    assert np.median(np.abs(direct.response - G)) > 0.45
    assert np.median(direct.response.real) < G  # pulled towards -1/K


def test_records_must_hold_whole_periods_and_lines_on_the_grid():
    x = np.zeros(1000)
    with pytest.raises(ConfigurationError, match="record length"):
        estimate_response(x, x, SAMPLE_PERIOD, 1.2, [1 / 1.2])
    with pytest.raises(ConfigurationError, match="excited frequencies"):
        estimate_response(x[:800], x[:800], SAMPLE_PERIOD, 1.2, [1.0])
    with pytest.raises(ConfigurationError, match="excitation period"):
        estimate_response(x, x, SAMPLE_PERIOD, 1.2001, [1 / 1.2])


# -- the excitation ----------------------------------------------------------------------
def test_the_plans_multisines_have_the_stated_lines_amplitudes_and_peak():
    """Over one whole period at full amplitude, each line's DFT is ``A w_k N / 2`` with the
    realization's phase (``sin(wt + phi)``: ``phi - 90 deg``) and nothing lies between the
    lines; the largest peak of the realizations is the one asked for; the quintic windows
    of consecutive realizations add up to one."""
    plan = ExcitationPlan(band=(0.5, 100.0), lines=25, period=1.2, realizations=3)
    multisines = plan.multisines("roll", 0.8)
    f, weights = plan.frequencies(), plan.weights()
    assert weights[0] == 1.0 and weights[-1] == pytest.approx(plan.corner_frequency / f[-1])
    n = int(round(plan.period / SAMPLE_PERIOD))
    for m, (start, _) in zip(multisines, plan.analysis_windows()):
        t = start + np.arange(n) * SAMPLE_PERIOD
        x = m.signal(m.amplitude).evaluate(t)[0][:, 3]
        spectrum = np.fft.rfft(x)
        k = np.round(f * plan.period).astype(int)
        assert np.allclose(np.abs(spectrum[k]), m.amplitude * weights * n / 2, rtol=1e-9)
        expected = np.exp(
            1j * (np.radians(m.phases) + 2 * np.pi * f * (start - m.start) - np.pi / 2)
        )
        assert np.allclose(spectrum[k] / np.abs(spectrum[k]), expected, atol=1e-8)
        others = np.setdiff1d(np.arange(1, spectrum.size), k)
        assert np.max(np.abs(spectrum[others])) < 1e-9 * np.max(np.abs(spectrum))
    peaks = [m.peak() for m in multisines]
    assert max(peaks) == pytest.approx(0.8)
    # the sum of the realizations on a line of constant amplitude: windows adding up to one
    t = np.arange(0.0, plan.duration, SAMPLE_PERIOD)
    line = 1.0 / plan.period
    unit = [  # cos(2 pi line t) in each realization's own time, t - start
        m.__class__(
            m.axis, 1.0, [line], [90.0 + 360.0 * line * m.start], m.start, m.duration, m.taper
        )
        for m in multisines
    ]
    total = signal_values([u.signal(1.0) for u in unit], t)[:, 3]
    late = t >= plan.taper
    assert np.allclose(total[late], np.cos(2 * np.pi * t[late] / plan.period), atol=1e-12)
