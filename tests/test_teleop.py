"""Moving the platform by hand (stewart_drake/experiments/teleop.py, digital/reference_filter.py,
docs/teleoperation.md): the reference filter against its closed forms, the workspace clamp
against the stroke's closed form, and a session driven through Meshcat's sliders with the page
open in headless Chromium."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from stewart_drake.digital.reference_filter import (
    ReferenceFilter,
    ReferenceFilterConfig,
    filter_step,
)
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.framework.sampled import SAMPLE_PERIOD as T
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics
from stewart_drake.mechanism.workspace import WorkspaceLimits, reach_toward

CONFIG = ReferenceFilterConfig()


def response(request, samples, config=CONFIG, start=None):
    state = np.zeros(18) if start is None else start
    out = [state]
    for k in range(samples):
        r = request(k * T) if callable(request) else request
        state = filter_step(state, np.asarray(r, dtype=float), config, T)
        out.append(state)
    return np.array(out)


def test_a_small_step_settles_without_overshoot_and_a_ramp_lags_by_one_over_omega():
    """Unsaturated, the cascade is the triple pole (s + 3 w)^3: a 0.1 mm step settles to it
    with no overshoot (2e-6 of it: the jerk held over each sample) and, at t = 1 / w, where
    the continuous system is; a ramp of slope c is followed c / w behind (the sum of the
    three time constants 1 / (3 w))."""
    w = CONFIG.omega
    size = 1e-4  # m or rad: the jerk 9 w a* stays below its limit
    step = response(np.full(6, size), 1000)
    assert np.all(step[:, 0:6] <= size * (1 + 1e-5))  # no overshoot
    np.testing.assert_allclose(step[-1, 0:6], size, rtol=1e-6)
    # the continuous triple pole's step response at t = 1 / w: 1 - e^-3 (1 + 3 + 9/2)
    k = int(round(1 / w / T))
    expected = 1 - math.exp(-3 * k * T * w) * (1 + 3 * k * T * w + (3 * k * T * w) ** 2 / 2)
    assert step[k, 0] / size == pytest.approx(expected, abs=0.02)
    c = 1e-3  # m/s, far below the limits
    ramp = response(lambda t: np.full(6, c * t), 2000)
    lag = c * (len(ramp) - 1) * T - ramp[-1, 0:6]
    np.testing.assert_allclose(lag, c / w, rtol=0.03)


def test_a_large_step_keeps_to_the_limits_and_the_reference_is_twice_differentiable():
    """A 40 mm / 20 deg step: speed, acceleration and jerk within the limits (the jerk by
    construction, the others within a sample's worth of the next), and position, speed and
    acceleration consistent: each increment is the integral of the next derivative over
    the sample, exactly as for a cubic of constant jerk."""
    target = np.array([0.04, -0.04, 0.04, 0.35, -0.35, 0.35])
    out = response(target, 1500)
    q, v, a = out[:, 0:6], out[:, 6:12], out[:, 12:18]
    limits = [np.asarray(getattr(CONFIG, n)) for n in ("max_speed", "max_acceleration")]
    assert np.all(np.abs(v) <= limits[0] * 1.02)
    assert np.all(np.abs(a) <= limits[1] + np.asarray(CONFIG.max_jerk) * T)
    j = np.diff(a, axis=0) / T
    assert np.all(np.abs(j) <= np.asarray(CONFIG.max_jerk) * (1 + 1e-9))
    np.testing.assert_allclose(np.diff(v, axis=0), a[:-1] * T + j * T**2 / 2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        np.diff(q, axis=0), v[:-1] * T + a[:-1] * T**2 / 2 + j * T**3 / 6, rtol=0, atol=1e-15
    )
    assert np.max(np.abs(v)) > 0.9 * limits[0].min()  # the limit was reached
    np.testing.assert_allclose(q[-1], target, atol=1e-6)


def test_the_filter_system_steps_as_its_function_and_a_bad_bandwidth_is_refused():
    from pydrake.systems.analysis import Simulator

    system = ReferenceFilter(CONFIG, np.zeros(6))
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.GetInputPort("pose_request").FixValue(context, np.full(6, 0.01))
    simulator.AdvanceTo(30 * T)
    expected = response(np.full(6, 0.01), 30)
    # the update at t_k sets the value held during [t_k, t_k+1): after t = 30 T, 30 updates
    # have run (those at 0, T, ..., 29 T)
    np.testing.assert_allclose(system.GetOutputPort("reference").Eval(context), expected[30])
    with pytest.raises(ConfigurationError, match="teleop.filter.bandwidth"):
        ReferenceFilter(ReferenceFilterConfig(bandwidth=20.0), np.zeros(6))


def test_the_request_is_kept_inside_the_stroke_along_pure_heave():
    """Asked for 150 mm of heave from home, the clamp stops where the first leg reaches
    its stroke less the margin: there, by the closed form of pure heave, l = sqrt(r^2 + z^2)
    for each leg's horizontal offset r, the longest leg is at l_max - margin."""
    g = PlatformGeometry()
    margin = 0.005
    limits = WorkspaceLimits.of(g, stroke=(g.stroke_min + margin, g.stroke_max - margin))
    home = g.home_pose
    reached = reach_toward(g, limits, home, home + np.array([0, 0, 0.15, 0, 0, 0]))
    lengths = inverse_kinematics(g, reached)
    assert reached[2] - home[2] < 0.15 and np.allclose(reached[[0, 1, 3, 4, 5]], 0.0)
    assert lengths.max() <= g.stroke_max - margin
    assert lengths.max() == pytest.approx(g.stroke_max - margin, abs=0.15 / 1024 + 1e-9)
    offsets = g.top_points[:, 0:2] - g.base_points[:, 0:2]
    z_closed = math.sqrt((g.stroke_max - margin) ** 2 - np.max(np.sum(offsets**2, axis=1)))
    assert reached[2] + g.top_points[0, 2] - g.base_points[0, 2] == pytest.approx(
        z_closed, abs=0.15 / 1024
    )
    inside = home + np.array([0.01, 0, 0.01, 0, 0, 0.05])
    np.testing.assert_array_equal(reach_toward(g, limits, home, inside), inside)


CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture
def browser_on():
    """Opens a URL in headless Chromium (the page stays open until the test ends)."""
    processes = []

    def open_page(url: str):
        if not (CHROMIUM.is_file() and os.access(CHROMIUM, os.X_OK)):
            if os.environ.get("CI") == "true":
                pytest.fail(f"{CHROMIUM} is required under CI=true")
            pytest.skip(f"{CHROMIUM} is absent")
        profile = tempfile.mkdtemp(prefix="chromium-")
        processes.append(
            subprocess.Popen(
                [
                    str(CHROMIUM),
                    "--headless",
                    "--no-sandbox",
                    "--disable-gpu",
                    "--enable-unsafe-swiftshader",
                    "--no-first-run",
                    "--disable-background-networking",
                    f"--user-data-dir={profile}",
                    "--remote-debugging-port=0",
                    url,
                ],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )

    yield open_page
    for process in processes:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


@pytest.mark.slow
def test_a_person_moves_the_platform_with_the_sliders_in_a_real_browser(browser_on, tmp_path):
    """The session's Meshcat open in headless Chromium; 0.3 s in, the z slider is set 10 mm
    up and the x slider 5 mm forward (Meshcat's SetSliderValue, as the page's sliders do).
    The reference is the filter's response to that request, sample for sample; the true
    plate follows it within 0.4 mm (RNTC), is within 0.3 mm of the request at the end, the
    margin sliders show the stroke margin at the reference, and Stop ends in the
    supervisor's controlled stop, reported as the operator's."""
    from stewart_drake.experiments.teleop import MARGIN_SLIDERS, run_teleop
    from stewart_drake.experiments.visualization import start_meshcat

    scenario = load_paper_scenario("four_axis")
    meshcat = start_meshcat(verbose=False)
    browser_on(meshcat.web_url())
    deadline = time.monotonic() + 60
    while meshcat.GetNumActiveConnections() < 1:
        assert time.monotonic() < deadline, "the browser never connected"
        time.sleep(0.1)
    q0 = scenario.geometry.home_pose
    moved, stopped, seen = {}, {}, {}

    def operator(session, t):
        if t >= 0.3 and not moved:
            meshcat.SetSliderValue("z", q0[2] + 0.010)
            meshcat.SetSliderValue("x", q0[0] + 0.005)
            moved["t"] = t
            # what the sliders hold: the values rounded to their step
            moved["request"] = np.array(
                [meshcat.GetSliderValue(n) for n in ("x", "y", "z", "roll", "pitch", "yaw")]
            )
        if t >= 2.5 and not seen:
            seen["margin"] = meshcat.GetSliderValue(MARGIN_SLIDERS[0])
            seen["reference"] = session.filter.GetOutputPort("reference").Eval(
                session.filter.GetMyContextFromRoot(session.context)
            )[0:6]
        if t >= 2.7 and not stopped:
            stopped["ok"] = session.request_stop()

    result = run_teleop(scenario, meshcat, tmp_path / "session", duration=3.0, on_chunk=operator)
    assert meshcat.GetNumActiveConnections() >= 1
    logs = result.logs
    t, ref, pose = logs["time"], logs["reference"], logs["pose"]
    request = moved["request"]
    assert np.abs(request - q0 - [0.005, 0, 0.010, 0, 0, 0]).max() < 1e-4
    first = int(np.argmax(np.any(np.abs(ref[:, 0:6] - q0) > 1e-12, axis=1)))
    assert 0.3 <= t[first] <= 0.4
    expected = response(request, len(t) - first, start=np.concatenate((q0, np.zeros(12))))
    before_stop = t < 2.7
    np.testing.assert_allclose(
        ref[first - 1 : len(t)][before_stop[first - 1 :]],
        expected[: len(t) - first + 1][before_stop[first - 1 :]],
        rtol=0,
        atol=1e-12,
    )
    tracking = np.abs(pose[before_stop] - ref[before_stop, 0:6])
    assert tracking[:, 0:3].max() < 0.4e-3
    assert np.abs(pose[t < 2.7][-1] - request)[0:3].max() < 0.3e-3
    lengths = inverse_kinematics(scenario.geometry, seen["reference"])
    lo, hi = scenario.geometry.stroke
    assert seen["margin"] == pytest.approx(1e3 * min(lengths[0] - lo, hi - lengths[0]), abs=0.02)
    assert stopped["ok"] and result.status == "completed"
    assert "stopped by the operator" in result.message
    assert logs["supervisor_status"][-1, 0] != 0  # holding, lowering or stopped
    assert (tmp_path / "session" / "replay.html").stat().st_size > 1e5


def test_a_gamepad_stick_moves_the_request_at_its_speed_and_the_sliders_follow():
    """A left stick held at +0.5 on x for 10 input periods moves the request by
    0.5 x gamepad_speed x 10 / input_rate along x, and the sliders show it."""
    from pydrake.systems.framework import DiagramBuilder

    from stewart_drake.experiments.teleop import OperatorInput, pose_sliders, slider_pose_to_task
    from stewart_drake.experiments.visualization import start_meshcat

    class Pad:
        index, axes, button_values = 0, [0.5, 0.0, 0.0, 0.0], []

    class Meshcat:  # the real server, with a gamepad held by the test
        def __init__(self, real):
            self.real = real

        def __getattr__(self, name):
            return getattr(self.real, name)

        def GetGamepad(self):
            return Pad()

    scenario = load_paper_scenario("four_axis")
    q0 = scenario.geometry.home_pose
    real = start_meshcat(verbose=False)
    builder = DiagramBuilder()
    sliders = builder.AddSystem(pose_sliders(scenario, real, q0))
    operator = builder.AddSystem(OperatorInput(scenario, Meshcat(real), sliders, q0))
    builder.Connect(sliders.get_output_port(), operator.GetInputPort("slider_pose"))
    from stewart_drake.experiments.teleop import MARGIN_SLIDERS

    for name in MARGIN_SLIDERS:
        real.AddSlider(name, 0, 100, 0.01, 0)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    operator_context = operator.GetMyMutableContextFromRoot(context)
    reference = np.concatenate((q0, np.zeros(12)))
    operator.GetInputPort("reference").FixValue(operator_context, reference)
    for k in range(10):
        context.SetTime(k * operator.period)  # the sliders' output is read anew
        update = operator.EvalUniquePeriodicDiscreteUpdate(operator_context)
        operator_context.SetDiscreteState(update)
        operator.ForcedPublish(operator_context)  # the sliders follow
    request = operator.GetOutputPort("pose_request").Eval(operator_context)
    speed = scenario.teleop.gamepad_speed[0] * 1e-3
    step = 0.5 * speed * 10 / scenario.teleop.input_rate
    assert request[0] - q0[0] == pytest.approx(step, rel=1e-9)
    np.testing.assert_allclose(request[1:], q0[1:], atol=1e-12)
    shown = slider_pose_to_task(
        sliders.get_output_port().Eval(sliders.GetMyContextFromRoot(context))
    )
    assert shown[0] == pytest.approx(request[0], abs=1e-4)  # the slider's step
