"""The rig and the controller stack as two processes talking LCM, as a controller would
talk to a real machine (docs/hardware_in_the_loop.md).

* :class:`RigProcess` (``stewart-drake rig``) simulates the rig (:mod:`.rig`) paced at real
  time. At each sample t_k it publishes a ``status_t`` (the encoders, the gyro as they
  read at t_k) and the drives take the ``command_t`` answering it when it arrives: from
  t_k plus its measured wall-clock delay (times the real-time rate), rounded up to the
  integrator's step; a command later than the sample applies from the next one. The rig
  waits at t_0 for the controller's first command. A watchdog removes the forces (for
  good) when no new command has come for ``hil.command_watchdog_samples`` samples.
* :class:`ControllerProcess` (``stewart-drake control``) runs the controller stack
  (:mod:`.controller_stack`) on the status stream: each status advances the stack to the
  status's sample and its command answers it. A watchdog on the stream starts the
  supervisor's controlled stop when no status has come for
  ``hil.status_watchdog_samples`` sample periods, and ends the run if none comes back for
  ``hil.stale_exit_time``.

Both save their logs and summary like a run (:func:`.runner.save_results`). The rig's
summary holds the tracking errors of the true pose, the command latency (status
published -> its command received, on one host's monotonic clock) and the jitter of the
3 ms period; the controller's the errors of its estimate, as a real controller measures
them, and the supervisor's verdict.

Both also step without a clock for tests: :func:`run_in_one_process` runs the pair over
one ``memq://`` bus, sample by sample.
"""

from __future__ import annotations

import math
import select
import time
from dataclasses import dataclass, field

import lcm
import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from stewart_drake.digital.commands import trajectory
from stewart_drake.digital.supervisor import STATES, describe_status
from stewart_drake.experiments import controller_stack as stack_ports
from stewart_drake.experiments import rig as rig_ports
from stewart_drake.experiments.closed_loop import controller_site_for, supervisor_limits_for
from stewart_drake.experiments.controller_stack import build_controller_stack
from stewart_drake.experiments.messages import command_t, status_t
from stewart_drake.experiments.metrics import per_dof_errors
from stewart_drake.experiments.rig import build_rig
from stewart_drake.experiments.runner import RunResult, supervisor_verdict
from stewart_drake.experiments.scenarios import Scenario
from stewart_drake.experiments.wiring import add_logger, aligned_logs
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.mechanism.geometry import AXES
from stewart_drake.mechanism.kinematics import inverse_kinematics

#: The supervisor's states in which it sends no force and engages the brakes.
_BRAKED_STATES = (STATES.index("stopped"), STATES.index("off"))

#: The rig's statuses carry the sample's time in microseconds.
MICROSECONDS = 1e6


class Bus:
    """An LCM bus (``lcm.LCM``) with a wait that has sub-millisecond resolution: a
    ``select`` on the bus's file descriptor, then one ``handle`` per message ready."""

    def __init__(self, url: str):
        self.url = url
        self.lcm = lcm.LCM(url)

    def publish(self, channel: str, message) -> None:
        self.lcm.publish(channel, message.encode())

    def subscribe(self, channel: str, handler) -> None:
        self.lcm.subscribe(channel, lambda _channel, data: handler(data))

    def handle_ready(self, timeout: float = 0.0) -> int:
        """Handle every message that is ready, waiting up to ``timeout`` s for the first;
        returns how many were handled."""
        handled = 0
        fd = self.lcm.fileno()
        while True:
            ready, _, _ = select.select([fd], [], [], max(timeout, 0.0) if not handled else 0)
            if not ready:
                return handled
            self.lcm.handle()
            handled += 1


def _percentiles(values, scale=1.0) -> dict:
    values = np.asarray(values, dtype=float) * scale
    if values.size == 0:
        return {"count": 0}
    return {
        "count": int(values.size),
        "p50": float(np.percentile(values, 50)),
        "p99": float(np.percentile(values, 99)),
        "max": float(np.max(values)),
    }


@dataclass
class HilTiming:
    """What a process measured of the traffic (s; monotonic clock)."""

    publish_times: list = field(default_factory=list)  # the rig: each status's publication
    latencies: list = field(default_factory=list)  # the rig: status published -> command in
    late_commands: int = 0  # the rig: commands that came after their sample's slot
    overruns: int = 0  # the rig: samples it fell more than a sample behind its clock
    step_cpu: list = field(default_factory=list)  # CPU time of each sample's work

    def summary(self, rig: bool) -> dict:
        """ms: p50, p99 and max of the command latency, of the 3 ms period's jitter
        (|period - 3 ms|) and of the CPU per sample; the rig's counts."""
        out = {"cpu_per_sample_ms": _percentiles(self.step_cpu, 1e3)}
        if rig:
            periods = np.diff(self.publish_times) if len(self.publish_times) > 1 else []
            out.update(
                command_latency_ms=_percentiles(self.latencies, 1e3),
                period_jitter_ms=_percentiles(np.abs(np.asarray(periods) - SAMPLE_PERIOD), 1e3),
                period_ms=_percentiles(periods, 1e3),
                late_commands=int(self.late_commands),
                overruns=int(self.overruns),
            )
        return out


class RigProcess:
    """The rig of ``scenario`` on ``bus`` (see the module docstring). ``realtime_rate``:
    pace at that many times real time (0: unpaced, for tests that step it)."""

    def __init__(
        self,
        scenario: Scenario,
        bus: Bus,
        *,
        realtime_rate: float = 1.0,
        command_delay: float | None = None,
    ):
        scenario.validate()
        self.scenario, self.bus, self.config = scenario, bus, scenario.hil
        #: a fixed delay (s of simulated time) after t_k at which each command applies,
        #: instead of the measured one: to study what a latency costs without a clock
        self.command_delay = command_delay
        self.trajectory = trajectory(scenario.command, scenario.geometry)
        q0, qdot0, _ = self.trajectory.evaluate(0.0)
        self.rig = build_rig(scenario, initial_pose=q0)
        builder = DiagramBuilder()
        builder.AddSystem(self.rig.diagram)
        self._drive = builder.AddNamedSystem("drive_command", ConstantVectorSource(np.zeros(6)))
        builder.Connect(
            self._drive.get_output_port(), self.rig.diagram.GetInputPort(rig_ports.FORCE_COMMAND)
        )
        self._brake = None
        if self.rig.diagram.HasInputPort(rig_ports.BRAKE_COMMAND):
            # the holding brakes (hardware/brakes.py) engage whenever the drives send no
            # force: the supervisor stopped or off (its state in the command), or the
            # command watchdog removed the forces
            self._brake = builder.AddNamedSystem("brake_command", ConstantVectorSource([0.0]))
            builder.Connect(
                self._brake.get_output_port(),
                self.rig.diagram.GetInputPort(rig_ports.BRAKE_COMMAND),
            )
        sources = [(self.rig.diagram, self.rig.log_sources)]
        sources.append((None, {"applied_force": (self._drive.get_output_port(), 0, 6)}))
        self._logger, self._columns = add_logger(builder, sources, scenario.logging.period)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(scenario.simulator, self.simulator)
        self.simulator.set_target_realtime_rate(0.0)  # paced by run() itself
        self.context = self.simulator.get_mutable_context()
        self.rig.set_initial_state(self.context, q0, qdot0)
        # the drives hold the initial static balance until the first command applies
        self._set_drive(
            self.rig.platform.static_balance(self.rig.platform.plant.CreateDefaultContext(), q0)
        )
        self.realtime_rate = float(realtime_rate)
        self.offset = scenario.plant.sample_offset
        self.samples = int(math.floor((scenario.duration - self.offset) / SAMPLE_PERIOD + 1e-9))
        self.k = 0
        self.timing = HilTiming()
        self.forces_enabled = True
        self.watchdog_tripped_at = None
        self._arrived = None  # (the newest command received, its arrival s) not yet applied
        self._next_command = None  # a command that missed its sample: from the next one
        self._applied_sequence = -1
        self._last_new_command_sample = 0
        self._status = None
        sim = scenario.simulator
        #: the interval a command's arrival is rounded up to: the integrator's fixed step
        #: (a stop off its grid would cut a step short), the discrete plant's step
        self.quantum = (
            scenario.plant.time_step
            if scenario.plant.time_step > 0
            else (1e-6 if sim.use_error_control else float(sim.max_step_size))
        )
        bus.subscribe(self.config.command_channel, self._on_command)
        self.simulator.Initialize()
        self.sample()

    def _set_brake(self, engaged: bool) -> None:
        if self._brake is not None:
            self._brake.get_mutable_source_value(
                self._brake.GetMyMutableContextFromRoot(self.context)
            ).set_value([float(engaged)])

    def _set_drive(self, force) -> None:
        self._drive.get_mutable_source_value(
            self._drive.GetMyMutableContextFromRoot(self.context)
        ).set_value(np.asarray(force, dtype=float))

    def _on_command(self, data: bytes) -> None:
        message = command_t.decode(data)
        if message.status_sequence <= self._applied_sequence:
            return  # a repeated or an old command
        arrived = time.monotonic_ns()
        self.timing.latencies.append((arrived - message.status_publish_ns) * 1e-9)
        self._arrived = (message, arrived * 1e-9)

    def sample_time(self, k: int) -> float:
        return self.offset + k * SAMPLE_PERIOD

    def sample(self) -> None:
        """Sample k: the updates due at t_k (the encoders sample), and the status they
        give, to publish."""
        self.simulator.AdvancePendingEvents()
        rig_context = self.rig.diagram.GetMyContextFromRoot(self.context)
        status = status_t()
        status.utime = int(round(self.sample_time(self.k) * MICROSECONDS))
        status.sequence = self.k
        status.lengths = list(
            self.rig.diagram.GetOutputPort(rig_ports.MEASURED_LENGTHS).Eval(rig_context)
        )
        status.angular_velocity = list(
            self.rig.diagram.GetOutputPort(rig_ports.ANGULAR_VELOCITY).Eval(rig_context)
        )
        status.forces_enabled = int(self.forces_enabled)
        status.applied_sequence = self._applied_sequence
        status.final_sample = int(self.k >= self.samples)
        self._status = status

    def publish_status(self) -> None:
        self._status.publish_ns = time.monotonic_ns()
        self.bus.publish(self.config.status_channel, self._status)
        self.timing.publish_times.append(self._status.publish_ns * 1e-9)

    def take_command(self) -> bool:
        """Apply the newest command received, if any, to sample k. ``sample_start``
        (``hil.command_timing``): from t_k, as the direct loop does. ``on_arrival``: from
        t_k plus its wall-clock delay since status k was published, times the real-time
        rate, rounded up to :attr:`quantum` (no delay unpaced); one that misses sample
        k's interval applies from t_{k+1}. Returns whether one was taken."""
        if self._arrived is None:
            return False
        message, arrived = self._arrived
        self._arrived = None
        if message.status_sequence < self.k:
            self.timing.late_commands += 1
        delay = 0.0
        if self.command_delay is not None:
            delay = self.command_delay
        elif self.config.command_timing == "on_arrival" and self.realtime_rate > 0:
            delay = (arrived - self._status.publish_ns * 1e-9) * self.realtime_rate
            delay = math.ceil(max(delay, 0.0) / self.quantum - 1e-9) * self.quantum
        if delay >= SAMPLE_PERIOD - 1e-12:
            self._next_command = message  # it applies from t_{k+1}
            return True
        at = self.sample_time(self.k) + delay
        if at > self.context.get_time():
            self.simulator.AdvanceTo(at)
        self._apply(message)
        return True

    def _apply(self, message) -> None:
        self._applied_sequence = message.status_sequence
        self._last_new_command_sample = self.k
        if self.forces_enabled:
            self._set_drive(message.force)
            self._set_brake(message.supervisor_state in _BRAKED_STATES)

    def integrate(self) -> None:
        """The rest of sample k's interval, to t_{k+1}."""
        self.simulator.AdvanceTo(self.sample_time(self.k + 1))

    def next_sample(self) -> None:
        """Sample k+1: a command that missed sample k applies now; the command watchdog
        removes the forces (for good) after ``command_watchdog_samples`` samples without
        a new command; the encoders sample and the status is published."""
        self.integrate()  # nothing left when it ran already
        self.k += 1
        if self._next_command is not None:
            self._apply(self._next_command)
            self._next_command = None
        if (
            self.forces_enabled
            and self.k - self._last_new_command_sample > self.config.command_watchdog_samples
        ):
            self.forces_enabled = False
            self.watchdog_tripped_at = self.sample_time(self.k)
            self._set_drive(np.zeros(6))
            self._set_brake(True)
        self.sample()
        self.publish_status()

    def finished(self) -> bool:
        return self.k >= self.samples

    def _answered(self) -> bool:
        return self._arrived is not None and self._arrived[0].status_sequence >= self.k

    def wait_for_controller(self) -> None:
        """Publish status 0 (again every 0.2 s) until a command answers it."""
        deadline = time.monotonic() + self.config.start_timeout
        self.publish_status()
        while not self._answered():
            self.bus.handle_ready(0.2)
            if not self._answered():
                if time.monotonic() > deadline:
                    raise TimeoutError(
                        f"no command on {self.config.command_channel!r} within "
                        f"hil.start_timeout = {self.config.start_timeout:g} s"
                    )
                self.publish_status()
        self._arrived = (self._arrived[0], self._status.publish_ns * 1e-9)  # applies at t_0

    def run(self, progress=None) -> RunResult:
        """Wait for the controller, then run paced at ``realtime_rate`` until the
        scenario's duration; returns the run (not yet saved).

        Each sample: wait for the command answering its status (``sample_start``: until
        ``hil.command_deadline`` after the status; ``on_arrival``: the whole sample),
        apply it, integrate to the next sample, wait for its time, publish its status.
        More than a sample behind its clock (the machine was busy), the rig starts the
        clock again from now (``overruns``), so that the controller keeps a whole sample."""
        status, message = "completed", ""
        start = time.perf_counter()
        period = SAMPLE_PERIOD / self.realtime_rate  # s of wall time per sample
        wait = self.config.command_deadline / self.realtime_rate
        if self.config.command_timing == "on_arrival":
            wait = period
        try:
            self.wait_for_controller()
            self.timing.publish_times = self.timing.publish_times[-1:]  # from the start on
            due = time.monotonic()  # when the current sample's status was due
            cpu = time.process_time()
            while True:
                self.bus.handle_ready(0.0)
                while not self._answered() and (remaining := due + wait - time.monotonic()) > 0:
                    self.bus.handle_ready(remaining)
                self.take_command()
                if self.finished():
                    break
                self.integrate()
                due += period
                while (remaining := due - time.monotonic()) > 0:
                    self.bus.handle_ready(remaining)
                late = time.monotonic() - due
                if late > period:
                    self.timing.overruns += 1
                    due += late
                self.next_sample()
                now = time.process_time()  # waiting in select costs no CPU
                self.timing.step_cpu.append(now - cpu)
                cpu = now
                if progress is not None and self.k % 30 == 0:
                    progress(self.sample_time(self.k), self.scenario.duration)
        except KeyboardInterrupt:
            status, message = "interrupted", f"interrupted at t = {self.context.get_time():.4g} s"
        except TimeoutError as error:
            status, message = "failed", str(error)
        except (Exception, SystemExit) as error:  # noqa: BLE001 - keep the logs
            text = " ".join(str(error).split())
            status = "failed"
            message = f"{type(error).__name__} at t = {self.context.get_time():.4g} s: {text}"
        return self.result(status, message, time.perf_counter() - start)

    def result(self, status: str, message: str, wall: float) -> RunResult:
        """The run as far as it went: logs, summary (the true pose's errors, the traffic's
        timing), status (``faulted`` once the watchdog removed the forces)."""
        if status == "completed" and self.watchdog_tripped_at is not None:
            status = "faulted"
            message = (
                f"command watchdog: no new command for "
                f"{self.config.command_watchdog_samples} samples, forces removed at "
                f"t = {self.watchdog_tripped_at:.4g} s"
            )
        continuous = ("truth", "applied") if self.scenario.actuators.is_continuous else ("truth",)
        logs = aligned_logs(
            self._logger.FindLog(self.context),
            self._columns,
            continuous_parts=continuous,
            sample_offset=self.offset,
        )
        window = logs["time"] >= self.scenario.logging.metrics_start
        summary = {"status": status, "message": message, "process": "rig"}
        if np.any(window):
            error = logs["pose"][window] - self.trajectory.evaluate(logs["time"][window])[0]
            tracking = per_dof_errors(error)
            summary.update(
                samples=int(window.sum()),
                max_translation_mm=max(tracking[d]["max"] for d in AXES[:3]),
                max_rotation_deg=max(tracking[d]["max"] for d in AXES[3:]),
                tracking=tracking,
                max_closure_gap_mm=float(np.max(logs["closure_gap"]) * 1e3),
                max_applied_force_n=float(np.max(np.abs(logs["applied_force"]))),
            )
        simulated = float(self.context.get_time())
        summary.update(
            scenario=self.scenario.name,
            simulated_time_s=simulated,
            wall_time_s=wall,
            realtime={
                "target_rate": self.realtime_rate,
                "achieved_rate": simulated / wall if wall > 0 else math.nan,
            },
            hil={
                "lcm_url": self.bus.url,
                "command_timing": self.config.command_timing,
                "command_deadline_ms": self.config.command_deadline * 1e3,
                "arrival_quantum_ms": self.quantum * 1e3,
                "forces_enabled_at_end": self.forces_enabled,
                "command_watchdog_tripped_at_s": self.watchdog_tripped_at,
                "last_command_applied_at_s": self.sample_time(self._last_new_command_sample)
                if self._applied_sequence >= 0
                else None,
                **self.timing.summary(rig=True),
            },
        )
        return RunResult(self.scenario, status, message, logs, summary, wall, simulated)


class ControllerProcess:
    """The controller stack of ``scenario`` on ``bus``, answering each status (see the
    module docstring)."""

    def __init__(self, scenario: Scenario, bus: Bus, *, controller=None):
        scenario.validate()
        self.scenario, self.bus, self.config = scenario, bus, scenario.hil
        self.trajectory = trajectory(scenario.command, scenario.geometry)
        q0 = self.trajectory.evaluate(0.0)[0]
        self.stack = build_controller_stack(
            scenario,
            initial_pose=q0,
            trajectory=self.trajectory,
            site=controller_site_for(scenario),
            supervisor_limits=supervisor_limits_for(scenario),
            controller=controller,
        )
        builder = DiagramBuilder()
        builder.AddSystem(self.stack.diagram)
        self._logger, self._columns = add_logger(
            builder, [(self.stack.diagram, self.stack.log_sources)], scenario.logging.period
        )
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.stack.set_initial_pose(self.context, q0)
        self._stack_context = self.stack.diagram.GetMyMutableContextFromRoot(self.context)
        self._lengths = self.stack.diagram.GetInputPort(stack_ports.MEASURED_LENGTHS)
        self._force = self.stack.diagram.GetOutputPort(stack_ports.FORCE_COMMAND)
        self._status = self.stack.diagram.GetOutputPort(stack_ports.SUPERVISOR_STATUS)
        self._lengths.FixValue(self._stack_context, inverse_kinematics(scenario.geometry, q0))
        self.simulator.Initialize()
        self.timing = HilTiming()
        self.answered = -1
        self.final = False
        self.stale_at = None
        self.rig_forces_off_at = None
        self._pending = []
        bus.subscribe(self.config.status_channel, self._pending.append)

    def answer(self, data: bytes) -> bool:
        """Advance the stack to the status's sample, read it, and publish the command that
        answers it; False for a status already answered."""
        status = status_t.decode(data)
        if status.sequence <= self.answered:
            return False
        cpu = time.process_time()
        # the sample's time as the stack's periodic events compute it (offset + k T, the
        # float they fire at; utime is rounded to microseconds)
        t_k = self.scenario.plant.sample_offset + status.sequence * SAMPLE_PERIOD
        if t_k > self.context.get_time():
            # the samples before t_k, and t_k's own update, on the readings before it
            self.simulator.AdvanceTo(t_k)
            self.simulator.AdvancePendingEvents()
        self._lengths.FixValue(self._stack_context, np.asarray(status.lengths, dtype=float))
        command = command_t()
        command.utime = status.utime
        command.status_sequence = status.sequence
        command.status_publish_ns = status.publish_ns
        command.force = list(self._force.Eval(self._stack_context))
        state, code, _, _ = self._status.Eval(self._stack_context)
        command.supervisor_state, command.fault_code = int(state), int(code)
        self.bus.publish(self.config.command_channel, command)
        self.timing.step_cpu.append(time.process_time() - cpu)
        self.answered = status.sequence
        self.final = bool(status.final_sample)
        if not status.forces_enabled and self.rig_forces_off_at is None:
            self.rig_forces_off_at = t_k
        return True

    def handle_pending(self) -> int:
        answered = 0
        while self._pending:
            answered += int(self.answer(self._pending.pop(0)))
        return answered

    def request_stop(self, reason: str) -> bool:
        return self.stack.supervisor.request_stop(
            self.stack.supervisor.GetMyMutableContextFromRoot(self.context), reason
        )

    def run(self, progress=None) -> RunResult:
        """Answer statuses until the rig's last one, or until the stream stays stale for
        ``hil.stale_exit_time``; returns the run (not yet saved)."""
        status, message = "completed", ""
        start = time.perf_counter()
        try:
            deadline = time.monotonic() + self.config.start_timeout
            while self.answered < 0:
                self.bus.handle_ready(0.05)
                self.handle_pending()
                if time.monotonic() > deadline:
                    raise TimeoutError(
                        f"no status on {self.config.status_channel!r} within "
                        f"hil.start_timeout = {self.config.start_timeout:g} s"
                    )
            last = time.monotonic()
            while not self.final:
                self.bus.handle_ready(self.config.status_watchdog_time)
                if self.handle_pending():
                    last = time.monotonic()
                    if progress is not None and self.answered % 30 == 0:
                        progress(self.answered * SAMPLE_PERIOD, self.scenario.duration)
                    continue
                silent = time.monotonic() - last
                if silent >= self.config.status_watchdog_time and self.stale_at is None:
                    self.stale_at = self.context.get_time()
                    self.request_stop("status_stale")
                if silent >= self.config.status_watchdog_time + self.config.stale_exit_time:
                    status = "faulted"
                    message = (
                        f"status stream stale: no status on {self.config.status_channel!r} "
                        f"for {silent:.3g} s after t = {self.stale_at:.4g} s (the last "
                        f"answered, sample {self.answered}); controlled stop requested"
                    )
                    break
        except KeyboardInterrupt:
            status, message = "interrupted", f"interrupted at t = {self.context.get_time():.4g} s"
        except TimeoutError as error:
            status, message = "failed", str(error)
        return self.result(status, message, time.perf_counter() - start)

    def result(self, status: str, message: str, wall: float) -> RunResult:
        """The run as far as it went: logs, summary (the estimate's errors, the
        supervisor's verdict), status."""
        logs = aligned_logs(
            self._logger.FindLog(self.context),
            self._columns,
            sample_offset=self.scenario.plant.sample_offset,
        )
        window = logs["time"] >= self.scenario.logging.metrics_start
        summary = {"status": status, "message": message, "process": "controller"}
        if np.any(window):
            error = logs["q_hat"][window] - self.trajectory.evaluate(logs["time"][window])[0]
            estimated = per_dof_errors(error)
            summary.update(
                samples=int(window.sum()),
                # what a real controller measures: its estimate against the command
                max_translation_mm=max(estimated[d]["max"] for d in AXES[:3]),
                max_rotation_deg=max(estimated[d]["max"] for d in AXES[3:]),
                tracking_of_estimate=estimated,
                saturated_fraction=float(np.mean(logs["saturated"][window] > 0.5)),
                fk_failures=int(np.sum(logs["fk_status"][window, 0] < 0.5)),
            )
        status, message = supervisor_verdict(summary, logs, self.scenario, status, message)
        # the supervisor as it is now (a stop requested after the last logged sample too)
        now = describe_status(self._status.Eval(self._stack_context))
        summary["supervisor"]["now"] = now
        if self.stale_at is not None:
            summary["supervisor"]["stale_status_at_s"] = self.stale_at
        summary.update(
            status=status,
            message=message,
            controller=self.stack.controller.get_name(),
            scenario=self.scenario.name,
            simulated_time_s=float(self.context.get_time()),
            wall_time_s=wall,
            rig_forces_off_at_s=self.rig_forces_off_at,
            hil={"lcm_url": self.bus.url, **self.timing.summary(rig=False)},
        )
        return RunResult(
            self.scenario, status, message, logs, summary, wall, self.context.get_time()
        )


def run_in_one_process(
    scenario: Scenario, url: str = "memq://", *, controller=None, command_delay=None
):
    """The rig and the controller stack on one LCM bus in this process, sample by sample
    without a clock (a ``memq://`` bus delivers when asked; each command applies at its
    status's sample, as in the direct loop, or ``command_delay`` s after it): returns
    (the rig's run, the controller's run), not saved."""
    bus = Bus(url)
    rig = RigProcess(scenario, bus, realtime_rate=0.0, command_delay=command_delay)
    control = ControllerProcess(scenario, bus, controller=controller)
    rig.publish_status()
    while True:
        bus.handle_ready(0.0)  # the status to the controller
        control.handle_pending()
        bus.handle_ready(0.0)  # its command to the rig
        rig.take_command()
        if rig.finished():
            break
        rig.next_sample()
    return rig.result("completed", "", 0.0), control.result("completed", "", 0.0)
