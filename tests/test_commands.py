"""Task-space commands: configs, trajectories, the workspace check and the sampled source."""

import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from stewart_drake.digital.commands import (
    CommandConfig,
    Sinusoid,
    TaskSpaceCommand,
    check_command_in_workspace,
    command_chunks,
    command_margins,
    four_axis_command,
    roll_command,
    trajectory,
)
from stewart_drake.digital.trajectories import Step
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def geometry():
    return PlatformGeometry()


def _mixed_command(fade_in):
    return CommandConfig(
        sinusoids=[
            Sinusoid("roll", 2.0, 1.0, phase=30.0),
            Sinusoid("pitch", 5.0, 0.5),
            Sinusoid("x", 3.0, 0.7, 90.0),
            Sinusoid("z", 5.0, 0.5),
        ],
        fade_in=fade_in,
    )


# -- closed forms and derivatives --------------------------------------------------------
def test_roll_command_closed_form(geometry):
    traj = trajectory(roll_command(), geometry)
    home = geometry.home_pose
    q, qd, qdd = traj.evaluate(0.5)  # a quarter period of 0.5 Hz: the crest
    np.testing.assert_allclose(q, home + [0, 0, 0, 5 * DEG, 0, 0], atol=1e-15)
    np.testing.assert_allclose(qdd, [0, 0, 0, -(math.pi**2) * 5 * DEG, 0, 0], atol=1e-14)
    _, qd0, _ = traj.evaluate(0.0)
    np.testing.assert_allclose(qd0, [0, 0, 0, math.pi * 5 * DEG, 0, 0], atol=1e-15)


@pytest.mark.parametrize("fade_in", [0.0, 1.5])
def test_analytic_derivatives_match_finite_differences(geometry, fade_in):
    traj = trajectory(_mixed_command(fade_in), geometry)
    h = 1e-5
    t = np.linspace(0.01, 3.0, 67)  # inside and after the fade-in
    q_p, qd_p, _ = traj.evaluate(t + h)
    q_m, qd_m, _ = traj.evaluate(t - h)
    _, qd, qdd = traj.evaluate(t)
    # Central differences: error ~ h^2 |q'''| / 6 < 1e-9 here.
    np.testing.assert_allclose((q_p - q_m) / (2 * h), qd, rtol=0, atol=1e-8)
    np.testing.assert_allclose((qd_p - qd_m) / (2 * h), qdd, rtol=0, atol=1e-7)


def test_fade_in_starts_at_rest_and_ends_on_the_command(geometry):
    faded = trajectory(_mixed_command(1.5), geometry)
    plain = trajectory(_mixed_command(0.0), geometry)
    q, qd, qdd = faded.evaluate(0.0)
    np.testing.assert_array_equal(q, geometry.home_pose)
    np.testing.assert_array_equal(qd, 0.0)
    np.testing.assert_array_equal(qdd, 0.0)
    t = np.array([1.5, 2.0, 4.7])
    for a, b in zip(faded.evaluate(t), plain.evaluate(t)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    # C2 at the end of the envelope: no jump in qddot across t = fade_in.
    before, after = faded.evaluate(1.5 - 1e-7)[2], faded.evaluate(1.5 + 1e-7)[2]
    np.testing.assert_allclose(before, after, atol=1e-5)


def test_scalar_and_vector_evaluation_agree(geometry):
    """The scalar fast path (plain floats, the 3 ms source's) and the array path agree to
    rounding, inside and after the fade-in."""
    traj = trajectory(_mixed_command(0.4), geometry)
    t = np.array([0.0, 0.1, 0.35, 2.0])
    batch = traj.evaluate(t)
    for k, tk in enumerate(t):
        for a, b in zip(traj.evaluate(tk), batch):
            assert a.shape == (6,)
            np.testing.assert_allclose(a, b[k], rtol=1e-14, atol=1e-15)


def test_presets_in_si(geometry):
    traj = trajectory(four_axis_command(), geometry)
    crest = {  # t at which each term is at its crest, expected offset
        3: (0.25, 2 * DEG),
        4: (0.5, 5 * DEG),
        5: (0.25, 2.5 * DEG),
        2: (0.5, 0.005),
    }
    for axis, (t, value) in crest.items():
        assert traj.evaluate(t)[0][axis] - geometry.home_pose[axis] == pytest.approx(value)


# -- pose table ----------------------------------------------------------------------------
def _analytic_pose(geometry, t):
    """Absolute poses of a smooth reference motion, (N, 6)."""
    w = math.pi  # 0.5 Hz
    offset = np.column_stack(
        [
            0.01 * np.sin(w * t),
            0.004 * np.cos(w * t),
            0.005 * np.sin(w * t),
            0.05 * np.sin(w * t),
            0.03 * np.cos(w * t),
            0.02 * np.sin(w * t),
        ]
    )
    return geometry.home_pose + offset, w, 0.05  # poses, omega, largest amplitude


def _write_table(path, times, poses):
    rows = ["t,x,y,z,roll,pitch,yaw"] + [
        ",".join(f"{v:.17g}" for v in [t, *pose]) for t, pose in zip(times, poses)
    ]
    path.write_text("\n".join(rows) + "\n")


def test_csv_reproduces_a_known_trajectory(geometry, tmp_path):
    h = 0.01
    times = np.arange(0.0, 2.0 + h / 2, h)
    poses, w, amplitude = _analytic_pose(geometry, times)
    path = tmp_path / "pose.csv"
    _write_table(path, times, poses)
    traj = trajectory(CommandConfig(csv_file=str(path)), geometry)

    t = np.linspace(0.0, 2.0, 1001)
    exact = _analytic_pose(geometry, t)[0]
    q, qd, qdd = traj.evaluate(t)
    # Cubic-spline error bounds C_k h^(4-k) max|f''''|, |f''''| <= A w^4 (Hall & Meyer 1976,
    # clamped ends: C = 5/384, 1/24, 3/8; the not-a-knot ends allow a few times more).
    scale = amplitude * w**4
    assert np.abs(q - exact).max() < 0.05 * scale * h**4
    analytic_rate = np.column_stack(
        [
            0.01 * w * np.cos(w * t),
            -0.004 * w * np.sin(w * t),
            0.005 * w * np.cos(w * t),
            0.05 * w * np.cos(w * t),
            -0.03 * w * np.sin(w * t),
            0.02 * w * np.cos(w * t),
        ]
    )
    assert np.abs(qd - analytic_rate).max() < 0.25 * scale * h**3
    assert np.abs(qdd + w**2 * (exact - geometry.home_pose)).max() < 1.0 * scale * h**2
    # Held outside the table, at rest.
    q_end, qd_end, qdd_end = traj.evaluate(5.0)
    np.testing.assert_allclose(q_end, poses[-1], atol=1e-12)
    np.testing.assert_array_equal(qd_end, 0.0)
    np.testing.assert_array_equal(qdd_end, 0.0)


@pytest.mark.parametrize(
    "content, line",
    [
        ("t,x,y,z,roll,pitch\n0,0,0,0.4,0,0\n", ":1"),
        ("t,x,y,z,roll,pitch,yaw\n0,0,0,0.4,0,0,0\n0.1,0,0,0.4,0,zero,0\n", ":3"),
        ("t,x,y,z,roll,pitch,yaw\n0,0,0,0.4,0,0,0\n0.1,0,0,0.4,0,0\n", ":3"),
        ("t,x,y,z,roll,pitch,yaw\n0,0,0,0.4,0,0,0\n0.1,0,0,nan,0,0,0\n", ":3"),
        ("t,x,y,z,roll,pitch,yaw\n0,0,0,0.4,0,0,0\n0.2,0,0,0.4,0,0,0\n0.2,0,0,0.4,0,0,0\n", ":4"),
        ("t,x,y,z,roll,pitch,yaw\n0,0,0,0.4,0,0,0\n0.2,0,0,0.4,0,0,0\n", " rows"),
        ("", ":1"),
    ],
)
def test_malformed_csv_is_refused_naming_file_and_line(geometry, tmp_path, content, line):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(ConfigurationError) as error:
        trajectory(CommandConfig(csv_file=str(path)), geometry)
    assert f"{path}{line}" in str(error.value)


def test_missing_csv_is_refused(geometry, tmp_path):
    missing = str(tmp_path / "nowhere.csv")
    with pytest.raises(ConfigurationError, match="nowhere.csv"):
        trajectory(CommandConfig(csv_file=missing), geometry)


# -- validation ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(axis="heave", amplitude=1.0, frequency=1.0), "axis"),
        (dict(axis="z", amplitude=-1.0, frequency=1.0), "amplitude"),
        (dict(axis="z", amplitude=float("nan"), frequency=1.0), "amplitude"),
        (dict(axis="z", amplitude=1.0, frequency=-0.5), "frequency"),
        (dict(axis="z", amplitude=1.0, frequency=200.0), "frequency"),
        (dict(axis="z", amplitude=1.0, frequency=1.0, phase=float("inf")), "phase"),
    ],
)
def test_bad_sinusoid_is_refused(kwargs, field):
    with pytest.raises(ConfigurationError, match=field):
        Sinusoid(**kwargs)


def test_bad_fade_in_is_refused():
    with pytest.raises(ConfigurationError, match="fade_in"):
        CommandConfig(fade_in=-1.0)


def test_yaml_config_loads_and_is_validated_before_use(geometry):
    good = yaml_load_typed(
        schema=CommandConfig,
        data=("sinusoids:\n  - {axis: roll, amplitude: 5.0, frequency: 0.5}\nfade_in: 0.5\n"),
    )
    assert good.sinusoids[0].amplitude_si == pytest.approx(5 * DEG)
    bad = yaml_load_typed(
        schema=CommandConfig,
        data=("sinusoids:\n  - {axis: rol, amplitude: 5.0, frequency: 0.5}\n"),
    )
    with pytest.raises(ConfigurationError, match=r"command.sinusoids\[0\].axis"):
        trajectory(bad, geometry)


# -- workspace -----------------------------------------------------------------------------
def test_workspace_check_refuses_a_too_large_heave(geometry):
    big = trajectory(CommandConfig(sinusoids=[Sinusoid("z", 100.0, 0.5)]), geometry)
    with pytest.raises(ConfigurationError, match=r"leg \d length at t = ") as error:
        check_command_in_workspace(geometry, big, duration=2.0)
    # Independently: the reported leg really is outside at the reported time.
    message = str(error.value)
    leg = int(message.split("leg ")[1].split()[0])
    t = float(message.split("t = ")[1].split()[0])
    length = inverse_kinematics(geometry, big.evaluate(t)[0])[leg - 1]
    assert not (geometry.stroke_min + 0.002 <= length <= geometry.stroke_max - 0.002)


def test_workspace_check_passes_the_papers_commands(geometry):
    for config in (four_axis_command(), roll_command()):
        lo, hi = check_command_in_workspace(geometry, trajectory(config, geometry), 4.0)
        assert np.all(lo > geometry.stroke_min + 0.002)
        assert np.all(hi < geometry.stroke_max - 0.002)


# -- the sampled source --------------------------------------------------------------------
def test_source_holds_evaluate_at_the_samples(geometry):
    traj = trajectory(_mixed_command(0.2), geometry)
    builder = DiagramBuilder()
    source = builder.AddSystem(TaskSpaceCommand(traj))
    logger = LogVectorOutput(source.GetOutputPort("reference"), builder, 0.001)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.3)
    log = logger.FindLog(simulator.get_context())
    times, data = log.sample_times(), log.data().T
    assert data.shape == (times.size, 18) and times.size == 301
    # Drake publishes at t before the discrete update at t, so a sample logged at t shows
    # the value committed at the last sample time strictly before t (t = 0: the initial
    # state evaluate(0)).
    period = 0.003
    k = np.maximum(np.ceil(np.round(times / period, 9)) - 1, 0)
    expected = np.concatenate(traj.evaluate(k * period), axis=1)
    np.testing.assert_allclose(data, expected, rtol=0, atol=1e-12)
    # Held: exactly constant between two samples, and not constant across them.
    assert np.array_equal(data[1], data[3]) and not np.array_equal(data[3], data[4])


def test_source_update_uses_the_event_time_and_output_is_the_state(geometry):
    traj = trajectory(four_axis_command(), geometry)
    source = TaskSpaceCommand(traj)
    context = source.CreateDefaultContext()
    port = source.GetOutputPort("reference")
    np.testing.assert_array_equal(port.Eval(context), np.concatenate(traj.evaluate(0.0)))
    context.SetTime(0.0042)
    # Between updates the output is the state, whatever the time.
    np.testing.assert_array_equal(port.Eval(context), np.concatenate(traj.evaluate(0.0)))
    update = source.EvalUniquePeriodicDiscreteUpdate(context)
    np.testing.assert_array_equal(
        update.get_vector(0).CopyToVector(), np.concatenate(traj.evaluate(0.0042))
    )
    timing = source.GetUniquePeriodicDiscreteUpdateAttribute()
    assert (timing.period_sec(), timing.offset_sec()) == (0.003, 0.0)


# -- long commands: the check in bounded memory ------------------------------------------------
def _peak_bytes(function, *args) -> int:
    import tracemalloc

    tracemalloc.start()
    try:
        function(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_long_command_is_checked_in_memory_that_does_not_grow_with_its_duration(geometry):
    """Sampled every 1 ms, 300 s are 300 000 poses (the whole command at once held about
    0.6 MB per s, 175 MB here); the check holds one chunk of CHUNK_SAMPLES."""
    traj = trajectory(four_axis_command(1.0), geometry)
    short = _peak_bytes(check_command_in_workspace, geometry, traj, 30.0)
    long = _peak_bytes(check_command_in_workspace, geometry, traj, 300.0)
    assert long < 1.2 * short + 100_000
    assert long < 8e6


def test_the_margins_of_a_long_command_are_kept_in_bounded_memory(geometry):
    traj = trajectory(four_axis_command(1.0), geometry)
    short = _peak_bytes(command_margins, geometry, traj, 12.0)  # 4 000 samples of 3 ms
    long = _peak_bytes(command_margins, geometry, traj, 60.0)  # 20 000
    assert long < 1.2 * short + 100_000


def test_chunks_cover_the_command_as_one_array_would(geometry):
    traj = trajectory(_mixed_command(0.3), geometry)
    t = np.append(np.arange(0.0, 10.0, 1e-3), 10.0)
    lengths = inverse_kinematics(geometry, traj.evaluate(t)[0])
    lo, hi = check_command_in_workspace(geometry, traj, 10.0)
    np.testing.assert_array_equal(lo, lengths.min(axis=0))
    np.testing.assert_array_equal(hi, lengths.max(axis=0))
    pieces = list(command_chunks(traj, 10.0, 1e-3, chunk=777))
    np.testing.assert_array_equal(np.concatenate([p[0] for p in pieces]), t)


def test_a_command_that_leaves_the_stroke_late_is_refused_at_its_time(geometry):
    """Far into a long command, in a later chunk: a 77 mm step up at t = 250 s."""
    late = CommandConfig(
        sinusoids=[Sinusoid("roll", 2.0, 1.0)],
        terms=[Step("z", 77.0, 250.0, max_velocity=50.0, max_acceleration=500, max_jerk=1e4)],
    )
    traj = trajectory(late, geometry)
    with pytest.raises(ConfigurationError, match=r"leg \d length at t = 25\d\.\d+ s") as error:
        check_command_in_workspace(geometry, traj, 300.0)
    t = float(str(error.value).split("t = ")[1].split()[0])
    length = inverse_kinematics(geometry, traj.evaluate(t)[0]).max()
    assert length > geometry.stroke_max - 0.002
    assert inverse_kinematics(geometry, traj.evaluate(t - 0.002)[0]).max() < length
