"""The command terms (stewart_drake/digital/trajectories.py): each is consistent with its own
derivatives (finite differences) and twice continuously differentiable, keeps its limits,
reaches its closed-form values (the jerk-limited trapezoid's duration, scipy's chirp, the
multisine's sum), loads from a scenario by its YAML tag, and leaves the paper's commands on
their compiled path; pose tables state their units."""

import math

import numpy as np
import pytest
import scipy.signal
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from stewart_drake import cli
from stewart_drake.digital.commands import (
    CommandConfig,
    Sinusoid,
    excitation_command,
    four_axis_command,
    trajectory,
)
from stewart_drake.digital.commands_kernel import sinusoid_reference
from stewart_drake.digital.trajectories import (
    Chirp,
    Multisine,
    Offset,
    Ramp,
    Step,
    Waypoints,
    double_s,
)
from stewart_drake.experiments.scenarios import load_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.mechanism.geometry import PlatformGeometry

G = PlatformGeometry()
DEG = math.pi / 180

STEP = Step("z", 8.0, start=0.4, max_velocity=30.0, max_acceleration=300.0, max_jerk=6000.0)
RAMP = Ramp("x", rate=-6.0, start=0.2, duration=1.5, max_acceleration=60.0, max_jerk=2000.0)
WAYPOINTS_MJ = Waypoints(
    times=[0.2, 0.9, 1.8],
    poses=[[0, 0, 0, 0, 0, 0], [2, -1, 3, 1, 0, 0.5], [0, 0, 1, 0, -1, 0]],
)
WAYPOINTS_TRAP = Waypoints(
    times=[0.1, 1.0, 2.0],
    poses=[[0, 0, 0, 0, 0, 0], [4, 0, -3, 2, 1, 0], [0, 2, 0, 0, 0, -2]],
    profile="trapezoidal",
    max_velocity=[20, 20, 20, 10, 10, 10],
    max_acceleration=[200, 200, 200, 100, 100, 100],
    max_jerk=[5000, 5000, 5000, 2000, 2000, 2000],
)
CHIRP = Chirp("roll", 0.5, 0.5, 6.0, start=0.3, duration=2.0, sweep="logarithmic", taper=0.3)
CHIRP_LIN = Chirp("y", 1.0, 1.0, 5.0, start=0.0, duration=2.0, sweep="linear", taper=0.4)
MULTISINE = Multisine("pitch", 0.2, [0.5, 1.5, 3.5, 7.0], start=0.2, duration=2.2, taper=0.5)
TERMS = {
    "step": STEP,
    "ramp": RAMP,
    "min_jerk waypoints": WAYPOINTS_MJ,
    "trapezoidal waypoints": WAYPOINTS_TRAP,
    "log chirp": CHIRP,
    "linear chirp": CHIRP_LIN,
    "multisine": MULTISINE,
    "offset": Offset([1, 2, 3, 0.1, 0.2, 0.3]),
}


def _reference(term, fade_in=0.0):
    return trajectory(CommandConfig(terms=[term], fade_in=fade_in), G)


@pytest.mark.parametrize("name", TERMS)
@pytest.mark.parametrize("fade_in", [0.0, 0.5])
def test_each_term_is_consistent_with_its_derivatives_and_twice_continuous(name, fade_in):
    traj = _reference(TERMS[name], fade_in)
    h = 1e-4
    t = np.arange(0.0, 2.6, h)
    q, qd, qdd = traj.evaluate(t)
    # qdot and qddot are the derivatives of q and qdot (trapezoid rule over each step) ...
    np.testing.assert_allclose(np.diff(q, axis=0), h * (qd[1:] + qd[:-1]) / 2, atol=1e-9)
    np.testing.assert_allclose(np.diff(qd, axis=0), h * (qdd[1:] + qdd[:-1]) / 2, atol=1e-7)
    # ... and qddot is continuous: its largest change over a step shrinks with the step.
    assert (
        _largest_acceleration_change(traj, 1e-5)
        < 0.2 * _largest_acceleration_change(traj, 1e-4) + 1e-12
    )
    # At rest at t = 0 unless the term holds an offset from the start.
    if name != "offset" and fade_in == 0.0 and name != "min_jerk waypoints":
        np.testing.assert_allclose(qd[0], 0.0, atol=1e-12)


def _largest_acceleration_change(traj, h: float) -> float:
    qdd = traj.evaluate(np.arange(0.0, 2.6, h))[2]
    return float(np.abs(np.diff(qdd, axis=0)).max())


def test_a_jump_in_acceleration_would_be_caught():
    """The check above fails on a velocity trapezoid without jerk limit (a plausible bug)."""
    jerky = _reference(
        Step("z", 8.0, 0.4, max_velocity=30.0, max_acceleration=300.0, max_jerk=1e9)
    )
    assert _largest_acceleration_change(jerky, 1e-5) > 0.8 * _largest_acceleration_change(
        jerky, 1e-4
    )


def test_step_keeps_its_limits_ends_at_its_amplitude_and_takes_the_closed_form_time():
    t = np.arange(0.0, 2.0, 1e-5)
    q, qd, qdd = _reference(STEP).evaluate(t)
    z, v, a = q[:, 2] - G.home_pose[2], qd[:, 2], qdd[:, 2]
    assert z[-1] == pytest.approx(8e-3, abs=1e-15)
    assert np.abs(v).max() <= 30e-3 * (1 + 1e-12)
    assert np.abs(a).max() <= 300e-3 * (1 + 1e-12)
    assert np.abs(np.diff(a)).max() / 1e-5 <= 6000e-3 * (1 + 1e-6)
    # v and a limits both reached: T = h/v + a/j + v/a (Biagiotti and Melchiorri, Sec. 3.4).
    expected = 8 / 30 + 300 / 6000 + 30 / 300
    moving = t[np.abs(v) > 0]
    assert moving[-1] - moving[0] == pytest.approx(expected, abs=2e-5)
    assert moving[0] == pytest.approx(0.4, abs=2e-5)
    # A short move never reaches v or a: four pieces of Tj = (h / 2j)^(1/3).
    short = double_s(1e-4, 1.0, 10.0, 100.0)
    assert short.duration == pytest.approx(4 * (1e-4 / 200) ** (1 / 3), rel=1e-12)


def test_ramp_moves_at_its_rate_and_ends_rate_times_duration_away():
    t = np.arange(0.0, 2.5, 1e-4)
    q, qd, _ = _reference(RAMP).evaluate(t)
    assert q[-1, 0] - G.home_pose[0] == pytest.approx(-6e-3 * 1.5, abs=1e-15)
    assert qd[:, 0].min() == pytest.approx(-6e-3, rel=1e-12)
    cruising = np.isclose(qd[:, 0], -6e-3, rtol=1e-9)
    assert t[cruising][-1] - t[cruising][0] == pytest.approx(1.5 - (60 / 2000 + 6 / 60), abs=2e-4)
    with pytest.raises(ConfigurationError, match=r"ramp.duration"):
        Ramp("x", 6.0, 0.0, 0.05, 60.0, 2000.0).validate()


def test_waypoints_pass_through_their_poses_at_rest():
    for term in (WAYPOINTS_MJ, WAYPOINTS_TRAP):
        traj = _reference(term)
        expected = np.array(term.poses) * np.array([1e-3] * 3 + [DEG] * 3)
        q, qd, qdd = traj.evaluate(np.array(term.times))
        np.testing.assert_allclose(q - G.home_pose, expected, atol=1e-15)
        np.testing.assert_allclose(qd, 0.0, atol=1e-15)
        np.testing.assert_allclose(qdd, 0.0, atol=1e-12)
    # The minimum-jerk move is the quintic: half-way at the segment's middle.
    q = _reference(WAYPOINTS_MJ).evaluate(np.array([0.55]))[0][0] - G.home_pose
    np.testing.assert_allclose(q[2], 1.5e-3, atol=1e-15)


def test_trapezoidal_waypoints_keep_each_axis_within_its_limits():
    t = np.arange(0.0, 2.5, 1e-5)
    _, qd, qdd = _reference(WAYPOINTS_TRAP).evaluate(t)
    scale = np.array([1e-3] * 3 + [DEG] * 3)
    assert np.all(np.abs(qd).max(axis=0) <= np.array(WAYPOINTS_TRAP.max_velocity) * scale * 1.0001)
    assert np.all(
        np.abs(qdd).max(axis=0) <= np.array(WAYPOINTS_TRAP.max_acceleration) * scale * 1.0001
    )
    jerk = np.abs(np.diff(qdd, axis=0)).max(axis=0) / 1e-5
    assert np.all(jerk <= np.array(WAYPOINTS_TRAP.max_jerk) * scale * 1.0001)
    # Every axis of a segment moves for as long as the slowest one (synchronised).
    moving = np.abs(qd[(t > 0.1) & (t < 1.0)]) > 1e-12
    spans = [np.ptp(np.flatnonzero(m)) for m in moving.T if m.any()]
    assert max(spans) - min(spans) <= 2
    tight = Waypoints(**{**WAYPOINTS_TRAP.__dict__, "times": [0.1, 0.3, 2.0]})
    with pytest.raises(ConfigurationError, match=r"times\[1\] = 0.3 is invalid: allowed >= "):
        tight.validate("waypoints")


@pytest.mark.parametrize("chirp", [CHIRP, CHIRP_LIN], ids=["logarithmic", "linear"])
def test_chirp_is_scipys_chirp_inside_its_taper(chirp):
    axis = ("x", "y", "z", "roll", "pitch", "yaw").index(chirp.axis)
    scale = 1e-3 if axis < 3 else DEG
    tau = np.linspace(chirp.taper, chirp.duration - chirp.taper, 500)
    q = _reference(chirp).evaluate(chirp.start + tau)[0][:, axis] - G.home_pose[axis]
    expected = scipy.signal.chirp(
        tau, chirp.start_frequency, chirp.duration, chirp.end_frequency, chirp.sweep, phi=-90
    )
    np.testing.assert_allclose(q, chirp.amplitude * scale * expected, atol=1e-12)
    assert chirp.frequency(chirp.duration) == pytest.approx(chirp.end_frequency)


def test_multisine_is_its_sum_of_schroeder_phased_sines():
    tau = np.linspace(MULTISINE.taper, MULTISINE.duration - MULTISINE.taper, 300)
    q = _reference(MULTISINE).evaluate(MULTISINE.start + tau)[0][:, 4]
    K = len(MULTISINE.frequencies)
    phases = [-math.pi * k * (k - 1) / K for k in range(1, K + 1)]
    expected = sum(
        math.radians(0.2) * np.sin(2 * math.pi * f * tau + p)
        for f, p in zip(MULTISINE.frequencies, phases)
    )
    np.testing.assert_allclose(q, expected, atol=1e-15)


def test_multisine_over_a_band_is_periodic_in_its_period():
    m = Multisine.over_band("z", 0.1, (0.3, 12.0), count=15, period=5.0)
    multiples = np.array(m.frequencies) * 5.0
    np.testing.assert_allclose(multiples, np.round(multiples), atol=1e-12)
    assert len(set(np.round(multiples))) == len(multiples) and 0.3 <= min(m.frequencies) <= 0.4
    traj = _reference(m)
    t = m.start + m.taper + np.linspace(0, 2.0, 50)
    np.testing.assert_allclose(traj.evaluate(t)[0], traj.evaluate(t + 5.0)[0], atol=1e-14)
    assert 0.1 <= m.peak() <= 0.1 * len(m.frequencies)
    command = excitation_command(m, operating_point=[0, 0, 5, 0, 0, 0])
    q0 = trajectory(command, G).evaluate(0.0)[0]
    np.testing.assert_allclose(q0 - G.home_pose, [0, 0, 5e-3, 0, 0, 0], atol=1e-15)


# -- configuration -----------------------------------------------------------------------------
def test_terms_load_from_yaml_by_their_tags_and_dump_back():
    text = """
terms:
  - !Step {axis: z, amplitude: 3.0, start: 0.5, max_velocity: 10, max_acceleration: 100,
           max_jerk: 2000}
  - !Chirp {axis: roll, amplitude: 0.2, start_frequency: 0.5, end_frequency: 4.0}
  - !Offset {pose: [0, 0, 1, 0, 0, 0]}
  - {axis: x, amplitude: 1.0, max_velocity: 10, max_acceleration: 100, max_jerk: 2000}
"""
    config = yaml_load_typed(schema=CommandConfig, data=text)
    assert [type(t) for t in config.terms] == [Step, Chirp, Offset, Step]  # untagged: a Step
    config.validate()
    again = yaml_load_typed(schema=CommandConfig, data=yaml_dump_typed(config))
    assert again == config
    with pytest.raises(ConfigurationError, match=r"command.terms\[0\].max_jerk"):
        CommandConfig(terms=[Step("z", 1.0, 0.0, 1.0, 1.0, 0.0)])


def test_a_scenario_refuses_a_bad_term_naming_its_key(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text(
        "duration: 1.0\nlogging: {metrics_start: 0.5}\ncommand:\n  terms:\n"
        "    - !Chirp {axis: roll, amplitude: 0.2, start_frequency: 0.5, end_frequency: 4,"
        " duration: 1.0, taper: 0.6}\n"
    )
    assert cli.main(["validate", str(path)]) == 2
    assert "command.terms[0].taper = 0.6 is invalid" in capsys.readouterr().err
    path.write_text("command:\n  terms:\n    - !Sine {axis: roll}\n")
    assert cli.main(["validate", str(path)]) == 2
    assert "'command.terms[0]': the tag !Sine names no type" in capsys.readouterr().err


def test_set_takes_a_tagged_term(tmp_path):
    item = "command.terms=[!Offset {pose: [0, 0, 2, 0, 0, 0]}]"
    scenario = load_scenario(text="{}", overrides=[item])
    assert scenario.command.terms == [Offset([0, 0, 2, 0, 0, 0])]


def test_the_papers_commands_keep_their_compiled_sample():
    """No terms, no table: one sample is the compiled sinusoid kernel's, bit for bit."""
    traj = trajectory(four_axis_command(1.0), G)
    for t in (0.0, 0.3, 1.7, 4.2):
        expected = np.empty(18)
        s = four_axis_command().sinusoids
        sinusoid_reference(
            t,
            np.array([x.axis_index for x in s], dtype=np.int64),
            np.array([x.amplitude_si for x in s]),
            np.array([2 * math.pi * x.frequency for x in s]),
            np.radians([x.phase for x in s]),
            1.0,
            G.home_pose,
            expected,
        )
        np.testing.assert_array_equal(traj.reference_vector(t), expected)
    library = load_scenario(text="{}", overrides=[])
    assert library.command.terms == [] and library.command.csv_units == "m/rad"


def test_terms_add_to_the_sinusoids():
    both = trajectory(CommandConfig(sinusoids=[Sinusoid("z", 2.0, 1.0)], terms=[STEP]), G)
    t = np.linspace(0, 2, 41)
    alone = trajectory(CommandConfig(terms=[STEP]), G).evaluate(t)[0]
    sine = trajectory(CommandConfig(sinusoids=[Sinusoid("z", 2.0, 1.0)]), G).evaluate(t)[0]
    np.testing.assert_allclose(both.evaluate(t)[0], alone + sine - G.home_pose, atol=1e-15)
    for k, tk in enumerate(t):  # the scalar path (the 3 ms source's) agrees
        np.testing.assert_allclose(both.reference_vector(float(tk))[:6], both.evaluate(t)[0][k])


# -- pose tables' units ------------------------------------------------------------------------
def _table(path, scale):
    t = np.linspace(0, 1, 11)
    poses = G.home_pose + np.outer(np.sin(np.pi * t), [0.002, 0, 0.003, 0.01, 0, 0.02])
    rows = ["t,x,y,z,roll,pitch,yaw"] + [
        ",".join(f"{v:.17g}" for v in (ti, *(p * scale))) for ti, p in zip(t, poses)
    ]
    path.write_text("\n".join(rows) + "\n")
    return poses


def test_a_table_in_mm_and_deg_is_the_same_command_as_in_m_and_rad(tmp_path):
    scale = np.array([1e3, 1e3, 1e3, 180 / math.pi, 180 / math.pi, 180 / math.pi])
    poses = _table(tmp_path / "si.csv", np.ones(6))
    _table(tmp_path / "mm.csv", scale)
    si = trajectory(CommandConfig(csv_file=str(tmp_path / "si.csv")), G)
    mm = trajectory(CommandConfig(csv_file=str(tmp_path / "mm.csv"), csv_units="mm/deg"), G)
    t = np.linspace(0, 1, 11)
    np.testing.assert_allclose(si.evaluate(t)[0], poses, atol=1e-15)
    for a, b in zip(si.evaluate(t), mm.evaluate(t)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    # Read as m/rad (the default) the mm table is 1000x too far: the workspace check says so.
    wrong = CommandConfig(csv_file=str(tmp_path / "mm.csv"))
    from stewart_drake.digital.commands import check_command_in_workspace

    with pytest.raises(ConfigurationError, match="leg 1 length at t = 0.000 s"):
        check_command_in_workspace(G, trajectory(wrong, G), 1.0)
    with pytest.raises(ConfigurationError, match="command.csv_units"):
        CommandConfig(csv_units="cm/deg")
