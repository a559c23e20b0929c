"""Moving the platform by hand: Meshcat pose sliders and a gamepad drive the closed loop at
real time (``stewart-drake teleop``; docs/teleoperation.md).

The diagram is the rig and the controller stack (:mod:`.rig`, :mod:`.controller_stack`) with
the stack's ``reference`` input fed by a person instead of the scenario's command::

    MeshcatPoseSliders -> OperatorInput -> ReferenceFilter -> controller_stack.reference

* Drake's ``MeshcatPoseSliders`` gives the pose the sliders ask for (roll, pitch, yaw, x, y,
  z; the keyboard moves them too: Q/E, W/S, A/D, J/L, I/K, U/O).
* :class:`OperatorInput` reads them ``teleop.input_rate`` times a second, adds the
  gamepad's sticks (``Meshcat.GetGamepad``: left stick x, y; right stick z and yaw; the
  sliders follow), and keeps the request inside the reachable workspace
  (:func:`~stewart_drake.mechanism.workspace.reach_toward` from the current reference,
  with ``teleop.stroke_margin`` of stroke kept free). It shows the margins live: the least
  stroke margin per leg and cond(J) at the reference, as read-only sliders.
* :class:`~stewart_drake.digital.reference_filter.ReferenceFilter` makes the request a
  rate-, acceleration- and jerk-limited reference with ``qdot_d`` and ``qddot_d``.

The loop runs paced at real time with the supervisor on. The **Stop** button (or the space
bar) starts the supervisor's controlled stop; **Quit** (or Escape, Ctrl-C, or the session's
``duration``) ends the session, which is saved like a run: logs, summary, scenario and the
Meshcat recording (``replay.html``, also left in Meshcat to scrub).
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.visualization import MeshcatPoseSliders

from stewart_drake.digital.commands import trajectory
from stewart_drake.digital.reference_filter import ReferenceFilter
from stewart_drake.experiments import controller_stack as stack_ports
from stewart_drake.experiments import rig as rig_ports
from stewart_drake.experiments.closed_loop import (
    controller_site_for,
    log_sources_of,
    supervisor_limits_for,
    wire_rig_and_stack,
)
from stewart_drake.experiments.controller_stack import build_controller_stack
from stewart_drake.experiments.metrics import per_dof_errors
from stewart_drake.experiments.rig import build_rig
from stewart_drake.experiments.runner import RunResult, supervisor_verdict
from stewart_drake.experiments.scenarios import Scenario
from stewart_drake.experiments.visualization import (
    add_visualizer,
    finish_recording,
    start_recording,
)
from stewart_drake.experiments.wiring import add_logger, aligned_logs
from stewart_drake.mechanism.geometry import AXES
from stewart_drake.mechanism.workspace import (
    WorkspaceLimits,
    condition_numbers,
    evaluate_poses,
    reach_toward,
)

STOP_BUTTON, QUIT_BUTTON = "Stop", "Quit"
#: The read-only sliders that show the margins at the reference.
MARGIN_SLIDERS = tuple(f"stroke margin leg{i} (mm)" for i in range(6)) + ("cond(J)",)
#: Gamepad axes (the W3C standard mapping) -> task axes they move, and the sign.
GAMEPAD_AXES = ((0, 0, 1.0), (1, 1, -1.0), (3, 2, -1.0), (2, 5, -1.0))
GAMEPAD_DEADZONE = 0.1
#: Simulated seconds between two looks at the buttons and the clock.
CHUNK = 0.03


def slider_pose_to_task(pose: RigidTransform) -> np.ndarray:
    """The task coordinates ``[x, y, z, roll, pitch, yaw]`` (docs/paper.md, "Conventions":
    Drake's RollPitchYaw) of a slider pose."""
    return np.concatenate((pose.translation(), RollPitchYaw(pose.rotation()).vector()))


def task_to_slider_pose(q) -> RigidTransform:
    return RigidTransform(RollPitchYaw(np.asarray(q[3:6])), np.asarray(q[0:3]))


#: The pose sliders' step: 0.1 mm and 0.1 mrad (0.006 deg).
SLIDER_STEP = 1e-4


def pose_sliders(scenario: Scenario, meshcat, q0) -> MeshcatPoseSliders:
    """Drake's pose sliders at ``q0``, reaching ``teleop.slider_range`` from it."""
    reach = np.asarray(scenario.teleop.slider_range) * np.repeat([1e-3, math.pi / 180], 3)
    q0 = np.asarray(q0, dtype=float)
    rpy_xyz = lambda q: np.concatenate((q[3:6], q[0:3]))  # noqa: E731 - the sliders' order
    return MeshcatPoseSliders(
        meshcat,
        initial_pose=task_to_slider_pose(q0),
        lower_limit=rpy_xyz(q0 - reach),
        upper_limit=rpy_xyz(q0 + reach),
        step=np.full(6, SLIDER_STEP),
    )


class OperatorInput(LeafSystem):
    """The pose a person asks for (see the module docstring). Inputs ``slider_pose``
    (RigidTransform) and ``reference`` (18, the filter's); output ``pose_request`` (6),
    held between its updates at ``teleop.input_rate`` Hz.

    The update is a function of its inputs, the gamepad it reads and its state
    ``[request, the sliders' last reading, 1 once read]``: an axis whose slider a person
    moved asks for the slider's value, a stick moves the request on. What it shows (the
    sliders following the stick, the margins) is done by a publish event at the same rate.
    """

    def __init__(self, scenario: Scenario, meshcat, sliders, initial_pose):
        super().__init__()
        config = scenario.teleop
        self.geometry, self.meshcat, self.sliders = scenario.geometry, meshcat, sliders
        lo, hi = scenario.geometry.stroke
        margin = config.stroke_margin * 1e-3
        self.limits = WorkspaceLimits.of(scenario.geometry, stroke=(lo + margin, hi - margin))
        self.speed = np.asarray(config.gamepad_speed) * np.repeat([1e-3, math.pi / 180], 3)
        self.period = 1.0 / config.input_rate
        self._slider = self.DeclareAbstractInputPort(
            "slider_pose", AbstractValue.Make(RigidTransform())
        )
        self._reference = self.DeclareVectorInputPort("reference", 18)
        initial = np.concatenate((np.asarray(initial_pose, float), np.zeros(7)))
        self._state = self.DeclareDiscreteState(BasicVector(initial))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._show)
        self.DeclareForcedPublishEvent(self._show)
        self.DeclareVectorOutputPort(
            "pose_request",
            6,
            lambda context, out: out.SetFromVector(self.request(context)),
            {self.xd_ticket()},
        )

    def request(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state).get_value()[0:6].copy()

    def _stick_rate(self) -> np.ndarray:
        pad = self.meshcat.GetGamepad()
        rate = np.zeros(6)
        if pad.index is None or not pad.axes:
            return rate
        for axis, task, sign in GAMEPAD_AXES:
            if axis < len(pad.axes) and abs(pad.axes[axis]) > GAMEPAD_DEADZONE:
                rate[task] = sign * pad.axes[axis]
        return rate

    def _update(self, context, discrete_state) -> None:
        x = context.get_discrete_state(self._state).get_value()
        request, last_slider, read = x[0:6], x[6:12], x[12] > 0.5
        slider = slider_pose_to_task(self._slider.Eval(context))
        # an axis whose slider a person moved (not the echo of the sliders following the
        # request, which they hold rounded to their step) asks for the slider's value
        half = SLIDER_STEP / 2 + 1e-12
        moved = read & (np.abs(slider - last_slider) > half) & (np.abs(slider - request) > half)
        wanted = np.where(moved, slider, request)
        wanted = wanted + self._stick_rate() * self.speed * self.period
        current = self._reference.Eval(context)[0:6]
        request = reach_toward(self.geometry, self.limits, current, wanted)
        discrete_state.set_value(self._state, np.concatenate((request, slider, [1.0])))

    def _show(self, context) -> None:
        x = context.get_discrete_state(self._state).get_value()
        request, read_at_update = x[0:6], x[6:12]
        slider = slider_pose_to_task(self._slider.Eval(context))
        # the stick (or the clamp) moved the request away from the sliders, and nobody
        # has moved them since: they follow it
        half = SLIDER_STEP / 2 + 1e-12
        if np.any(np.abs(request - read_at_update) > half) and np.all(slider == read_at_update):
            self.sliders.SetPose(task_to_slider_pose(request))
        q = self._reference.Eval(context)[0:6]
        evaluation = evaluate_poses(self.geometry, q, WorkspaceLimits.of(self.geometry))
        values = list(1e3 * evaluation.stroke_margin[0])
        values.append(float(condition_numbers(self.geometry, q)[0]))
        for name, value in zip(MARGIN_SLIDERS, values):
            self.meshcat.SetSliderValue(name, float(value))


class TeleopSession:
    """The diagram of a teleoperation session of ``scenario`` in ``meshcat`` (see the module
    docstring), built and initialised at the scenario's initial pose."""

    def __init__(self, scenario: Scenario, meshcat):
        scenario.validate()
        self.scenario, self.meshcat = scenario, meshcat
        g, offset = scenario.geometry, scenario.plant.sample_offset
        q0 = trajectory(scenario.command, g).evaluate(0.0)[0]
        self.initial_pose = q0
        self.rig = build_rig(scenario, initial_pose=q0, live=True)
        self.stack = build_controller_stack(
            scenario,
            initial_pose=q0,
            trajectory=None,
            site=controller_site_for(scenario),
            supervisor_limits=supervisor_limits_for(scenario),
        )
        builder = DiagramBuilder()
        wire_rig_and_stack(builder, self.rig, self.stack)
        meshcat.DeleteAddedControls()
        self.sliders = builder.AddNamedSystem("pose_sliders", pose_sliders(scenario, meshcat, q0))
        self.operator = builder.AddNamedSystem(
            "operator", OperatorInput(scenario, meshcat, self.sliders, q0)
        )
        self.filter = builder.AddNamedSystem(
            "reference_filter",
            ReferenceFilter(scenario.teleop.filter, q0, offset=offset),
        )
        builder.Connect(self.sliders.get_output_port(), self.operator.GetInputPort("slider_pose"))
        builder.Connect(
            self.filter.GetOutputPort("reference"), self.operator.GetInputPort("reference")
        )
        builder.Connect(
            self.operator.GetOutputPort("pose_request"),
            self.filter.GetInputPort("pose_request"),
        )
        builder.Connect(
            self.filter.GetOutputPort("reference"),
            self.stack.diagram.GetInputPort(stack_ports.REFERENCE),
        )
        self._logger, self._columns = add_logger(
            builder, log_sources_of(self.rig, self.stack), scenario.logging.period
        )
        self.visualizer = add_visualizer(
            builder, self.rig.diagram.GetOutputPort(rig_ports.QUERY_OBJECT), meshcat
        )
        self.diagram = builder.Build()
        self.diagram.set_name("stewart_teleoperation")
        for name in MARGIN_SLIDERS:
            high = 1e3 * (g.stroke_max - g.stroke_min) / 2 if "leg" in name else 100.0
            meshcat.AddSlider(name, 0.0, high, 0.01, 0.0)
        meshcat.AddButton(STOP_BUTTON, "Space")
        meshcat.AddButton(QUIT_BUTTON, "Escape")
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(scenario.simulator, self.simulator)
        self.simulator.set_target_realtime_rate(scenario.simulator.target_realtime_rate or 1.0)
        self.context = self.simulator.get_mutable_context()
        self.rig.set_initial_state(self.context, q0, np.zeros(6))
        self.stack.set_initial_pose(self.context, q0)
        self.stop_requested_at = None
        self.replay_html = None

    def run(self, *, duration: float | None = None, on_chunk=None) -> RunResult:
        """Run until Quit, Ctrl-C or ``duration`` s of simulated time (None: until Quit).
        ``on_chunk(session, t)`` is called every 30 ms of simulated time (a test drives
        the sliders from it). Returns the session as a run (not yet saved)."""
        status, message = "completed", "ended by Quit"
        start_recording(self.visualizer, live=True)
        start = time.perf_counter()
        try:
            self.simulator.Initialize()
            while True:
                t = self.context.get_time()
                if duration is not None and t >= duration - 1e-9:
                    message = f"ended at the session's duration, {duration:g} s"
                    break
                if self.meshcat.GetButtonClicks(QUIT_BUTTON) > 0:
                    break
                if self.stop_requested_at is None and self.meshcat.GetButtonClicks(STOP_BUTTON):
                    self.request_stop()
                if on_chunk is not None:
                    on_chunk(self, t)
                target = t + CHUNK if duration is None else min(duration, t + CHUNK)
                self.simulator.AdvanceTo(target)
                x = self.rig.platform.plant.GetPositions(
                    self.rig.platform.plant.GetMyContextFromRoot(self.context)
                )
                if not np.isfinite(x).all():
                    status, message = (
                        "diverged",
                        f"the plant state became NaN by t = {target:.4g} s",
                    )
                    break
        except KeyboardInterrupt:
            status, message = "interrupted", f"interrupted at t = {self.context.get_time():.4g} s"
        wall = time.perf_counter() - start
        self.replay_html = finish_recording(self.visualizer, self.meshcat)
        return self.result(status, message, wall)

    def request_stop(self) -> bool:
        """The Stop button: the supervisor's controlled stop."""
        supervisor = self.stack.supervisor
        started = supervisor.request_stop(
            supervisor.GetMyMutableContextFromRoot(self.context), "stop_requested"
        )
        if started:
            self.stop_requested_at = self.context.get_time()
        return started

    def result(self, status: str, message: str, wall: float) -> RunResult:
        logs = aligned_logs(
            self._logger.FindLog(self.context),
            self._columns,
            sample_offset=self.scenario.plant.sample_offset,
        )
        summary = {"status": status, "message": message, "process": "teleoperation"}
        if len(logs["time"]):
            tracking = per_dof_errors(logs["pose"] - logs["reference"][:, 0:6])
            summary.update(
                samples=len(logs["time"]),
                # against the filtered reference the controller was given
                max_translation_mm=max(tracking[d]["max"] for d in AXES[:3]),
                max_rotation_deg=max(tracking[d]["max"] for d in AXES[3:]),
                tracking=tracking,
                max_closure_gap_mm=float(np.max(logs["closure_gap"]) * 1e3),
            )
        status, message = supervisor_verdict(summary, logs, self.scenario, status, message)
        first = summary["supervisor"].get("first_fault", {})
        if status == "faulted" and first.get("fault") == "stop_requested":
            status = "completed"  # the person asked for it: not a fault
            message = f"stopped by the operator at t = {first['time_s']:.4g} s"
        simulated = float(self.context.get_time())
        summary.update(
            status=status,
            message=message,
            controller=self.stack.controller.get_name(),
            scenario=self.scenario.name,
            simulated_time_s=simulated,
            wall_time_s=wall,
            realtime={
                "target_rate": float(self.simulator.get_target_realtime_rate()),
                "achieved_rate": simulated / wall if wall > 0 else math.nan,
            },
            stop_requested_at_s=self.stop_requested_at,
        )
        return RunResult(self.scenario, status, message, logs, summary, wall, simulated)


def run_teleop(scenario: Scenario, meshcat, out_dir=None, *, duration=None, on_chunk=None):
    """A teleoperation session of ``scenario`` in ``meshcat``, saved into ``out_dir``
    (logs, summary, scenario, replay.html) when given. Returns the :class:`RunResult`."""
    from stewart_drake.experiments.runner import check_output_dir, save_results

    if out_dir is not None:
        check_output_dir(out_dir)
    session = TeleopSession(scenario, meshcat)
    result = session.run(duration=duration, on_chunk=on_chunk)
    if out_dir is not None:
        result.out_dir = save_results(result, out_dir, session.replay_html)
    return result
