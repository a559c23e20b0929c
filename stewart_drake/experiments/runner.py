"""Run a scenario: build the closed loop, simulate it with Drake's Simulator, and keep the
results even when the run fails midway.

``run_scenario(scenario, out_dir)`` writes, atomically (a temporary folder renamed into
place), ``logs.npz`` (every logged signal, aligned in time), ``summary.json`` (metrics,
run status, wall time) and ``scenario.yaml`` (the scenario as run). It only writes into an
empty folder or one holding earlier results, locks it while it runs, and an interrupted
run (Ctrl-C or SIGTERM) keeps the results it replaces in ``<out>/previous/`` (see
:mod:`.results`).
"""

import contextlib
import dataclasses
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus

from stewart_drake.experiments.closed_loop import ClosedLoop, build_closed_loop
from stewart_drake.experiments.margins import scenario_margins
from stewart_drake.experiments.metrics import final_state, summarize
from stewart_drake.experiments.numerics import NonFiniteMonitor, plan_loop
from stewart_drake.experiments.results import (
    check_results_folder,
    locked_results_folder,
    publish,
    staging_folder,
)
from stewart_drake.experiments.scenarios import Scenario, dump_scenario
from stewart_drake.experiments.signals import SIGNALS_FILE, signals_json
from stewart_drake.experiments.visualization import (
    finish_recording,
    start_meshcat,
    start_recording,
)
from stewart_drake.framework.stopping import signals_deferred

#: The run is stopped as diverged past these tracking errors (m, rad) or on a NaN.
DIVERGENCE_LIMITS = np.array([0.05, 0.05, 0.05, 0.35, 0.35, 0.35])
#: s of simulated time between progress callbacks: 30 samples, so that the chunks end on
#: every fixed integrator grid that divides 3 ms (an AdvanceTo off the grid would cut a
#: step short, which the force lag's explicit-Euler form, actuators.force_lag, is not
#: exact for).
PROGRESS_INTERVAL = 0.09
MONITOR_PERIOD = 0.03  # s of simulated time between divergence checks


@dataclass
class RunResult:
    """What a run produced. ``status``: ``completed``, ``faulted`` (the supervisor detected
    a fault and reacted; the run went on to its end), ``diverged``, ``failed`` or
    ``interrupted`` (Ctrl-C); all keep what was logged. ``ok``: completed and within the
    scenario's ``bounds`` (``summary["bounds"]``)."""

    scenario: Scenario
    status: str
    message: str
    logs: dict
    summary: dict
    wall_time: float
    simulated_time: float
    out_dir: Path | None = None
    loop: ClosedLoop | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.status == "completed" and not self.summary.get("bounds", {}).get("violations")


def _divergence_monitor(loop: ClosedLoop, tripped: list):
    """A monitor that stops the run on a tracking error past DIVERGENCE_LIMITS; it appends
    its reason to ``tripped`` so the run is marked diverged. (A state that stops being
    finite is caught at its integrator step by :class:`.numerics.NonFiniteMonitor`.)

    :func:`advance_monitored` calls it every ``MONITOR_PERIOD`` (30 ms: a diverging 3 ms
    loop grows far slower than that), soon enough and off the integrator's hot path.
    """
    plant, truth = loop.platform.plant, loop.platform.truth
    period, next_check = MONITOR_PERIOD, [0.0]
    supervisor = loop.supervisor

    def fail(reason: str):
        tripped.append(reason)
        return EventStatus.Failed(plant, reason)

    def monitor(root_context):
        t = root_context.get_time()
        if t < next_check[0]:
            return EventStatus.DidNothing()
        next_check[0] = t + period
        x = plant.GetOutputPort("state").Eval(plant.GetMyContextFromRoot(root_context))
        if supervisor is not None and supervisor_tripped(
            supervisor.get_state(supervisor.GetMyContextFromRoot(root_context))
        ):
            return EventStatus.Succeeded()  # the supervisor stops the platform, not the command
        pose = truth.task_pose(x)
        error = np.abs(pose - loop.trajectory.evaluate(t)[0])
        if np.any(error > DIVERGENCE_LIMITS):
            axis = int(np.argmax(error / DIVERGENCE_LIMITS))
            return fail(
                f"tracking error on axis {axis} reached "
                f"{error[axis]:.4g} (limit {DIVERGENCE_LIMITS[axis]})"
            )
        return EventStatus.Succeeded()

    return monitor


def advance_monitored(simulator, t_end: float, monitor) -> None:
    """``simulator.AdvanceTo(t_end)`` in chunks ending on multiples of MONITOR_PERIOD,
    calling ``monitor(root_context)`` after each; a failed status raises RuntimeError. (A
    ``Simulator.set_monitor`` callback would cost a Python call at every integrator step.)
    """
    context = simulator.get_context()
    while context.get_time() < t_end:
        chunk = (math.floor(context.get_time() / MONITOR_PERIOD + 1e-9) + 1) * MONITOR_PERIOD
        simulator.AdvanceTo(min(t_end, chunk))
        status = monitor(context)
        if status.severity() == EventStatus.Severity.kFailed:
            raise RuntimeError(status.message())


def run_scenario(
    scenario: Scenario,
    out_dir=None,
    *,
    meshcat=None,
    progress=None,
    html_replay: bool | None = None,
    controller=None,
) -> RunResult:
    """Simulate ``scenario`` (validated first: a ConfigurationError leaves nothing written).

    ``controller`` replaces the scenario's controller (see :func:`.build_closed_loop`).

    ``progress(t, duration)`` is called every 0.09 s of simulated time. ``meshcat`` shows
    the run live and records it: at the end the recording is published into that Meshcat
    (its animation controls scrub it) and written as ``replay.html`` into ``out_dir``;
    ``html_replay`` (default: ``scenario.logging.save_html_replay``) records a run that
    is not shown live the same way. ``simulator.target_realtime_rate`` paces the run;
    ``summary["realtime"]`` holds the rate asked for and the rate achieved.
    """
    html_replay = scenario.logging.save_html_replay if html_replay is None else html_replay
    with contextlib.ExitStack() as stack:
        if out_dir is not None:
            stack.enter_context(locked_results_folder(out_dir))
        return _run(scenario, out_dir, meshcat, progress, html_replay, controller)


def _build(scenario, meshcat, controller):
    """The loop, its simulator and the integration plan (docs/integration.md): the loop is
    built again on the step the plan chose when that is not the scenario's."""
    loop = build_closed_loop(scenario, meshcat=meshcat, controller=controller)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.initialize(context)
    plan = plan_loop(loop, context)  # ConfigurationError: refused before the run starts
    chosen = plan.simulator_config(scenario.simulator)
    if chosen is not scenario.simulator:
        if chosen.max_step_size != scenario.simulator.max_step_size:
            scenario = dataclasses.replace(scenario, simulator=chosen)
            loop = build_closed_loop(scenario, meshcat=meshcat, controller=controller)
            simulator = Simulator(loop.diagram)
            context = simulator.get_mutable_context()
            loop.initialize(context)
    ApplySimulatorConfig(scenario.simulator, simulator)
    return scenario, loop, simulator, context, plan


def _simulate(scenario, simulator, context, monitor, tripped, progress) -> tuple[str, str]:
    """Advance the run to its end in progress chunks: ``(status, message)``, the run's
    status if nothing else (the supervisor, the bounds) changes it."""
    status, message = "completed", ""
    try:
        simulator.Initialize()
        t, chunks = 0.0, 0
        while t < scenario.duration:
            chunks += 1
            t = min(scenario.duration, chunks * PROGRESS_INTERVAL)
            advance_monitored(simulator, t, monitor)
            if progress is not None:
                progress(t, scenario.duration)
    except KeyboardInterrupt:  # SIGINT, or SIGTERM under stopping.sigterm_interrupts
        status, message = "interrupted", f"interrupted at t = {context.get_time():.4g} s"
    except (Exception, SystemExit) as error:  # noqa: BLE001 - whatever stops it, keep its logs
        # (pydrake reports some failures by raising SystemExit)
        text = " ".join(str(error).split())
        status = "diverged" if tripped or "NaN" in text else "failed"
        message = (
            f"diverged at t = {context.get_time():.4g} s: {tripped[0]}"
            if tripped
            else f"{type(error).__name__} at t = {context.get_time():.4g} s: {text}"
        )
    return status, message


def _run(scenario, out_dir, meshcat, progress, html_replay, controller) -> RunResult:
    live = meshcat is not None
    html_replay = html_replay or live  # a live run keeps its recording
    if html_replay and not live:
        scenario.validate()  # a bad scenario starts no server
        meshcat = start_meshcat(verbose=False)
    scenario, loop, simulator, context, plan = _build(scenario, meshcat, controller)
    margins = scenario_margins(scenario)  # the command's, before it runs (docs/workspace.md)
    tripped = []
    monitor = _divergence_monitor(loop, tripped)
    non_finite = NonFiniteMonitor(loop, tripped)
    non_finite.attach(simulator)
    if html_replay:
        start_recording(loop.visualizer, live=live)
    start = time.perf_counter()
    status, message = _simulate(scenario, simulator, context, monitor, tripped, progress)
    with signals_deferred():  # a second Ctrl-C waits until the results are saved
        wall = time.perf_counter() - start
        logs = loop.logs(context)
        summary = summarize(
            logs, loop.trajectory, scenario.geometry, scenario.logging.metrics_start
        )
        status, message = supervisor_verdict(summary, logs, scenario, status, message)
        summary.update(integration=plan.as_dict(), final=final_state(logs))
        if non_finite.report is not None:
            summary["non_finite"] = non_finite.report
        summary.update(
            status=status,
            message=message,
            controller=loop.controller.get_name(),
            custom_controller=controller is not None,
            scenario=scenario.name,
            simulated_time_s=float(context.get_time()),
            wall_time_s=wall,
            realtime_factor=float(context.get_time() / wall) if wall > 0 else math.nan,
            realtime={
                "target_rate": float(scenario.simulator.target_realtime_rate),
                "achieved_rate": float(simulator.get_actual_realtime_rate()),
            },
            command_margins=margins,
        )
        result = RunResult(
            scenario, status, message, logs, summary, wall, context.get_time(), loop=loop
        )
        replay = finish_recording(loop.visualizer, meshcat) if html_replay else None
        if out_dir is not None:
            result.out_dir = save_results(result, out_dir, replay)
    return result


def supervisor_tripped(state) -> bool:
    """Whether a supervisor's discrete state has left ``normal``."""
    return state[0] != 0


def supervisor_verdict(
    summary: dict, logs: dict, scenario: Scenario, status: str, message: str
) -> tuple[str, str]:
    """Add ``supervisor`` (the first fault and the reaction) and ``bounds`` (the
    violated bounds) to ``summary``; a completed run whose supervisor tripped is
    ``faulted``."""
    from stewart_drake.digital.supervisor import describe_status
    from stewart_drake.experiments.bounds import check_bounds

    rows = logs.get("supervisor_status")
    report = {
        "enabled": scenario.supervisor.enabled,
        "reaction": scenario.supervisor.reaction,
        "faulted": False,
    }
    if rows is not None and len(rows):
        tripped = np.flatnonzero(rows[:, 0] != 0)
        last = describe_status(rows[-1])
        report.update(final_state=last["state"])
        if len(tripped):
            first = describe_status(rows[tripped[0]])
            report.update(reaction="forces_off" if first["state"] == "off" else "controlled_stop")
            report.update(
                faulted=True,
                first_fault={
                    "fault": first["fault"],
                    "code": first["fault_code"],
                    "leg": first["leg"],
                    "time_s": first["time_s"],
                    "reaction_state": first["state"],
                },
            )
    summary["supervisor"] = report
    summary["injected_faults"] = [
        {
            "kind": f.kind,
            "start_s": f.start,
            "duration_s": f.duration,
            "legs": f.legs,
            "magnitude": f.magnitude,
        }
        for f in scenario.faults
    ]
    if "applied_force" in logs and len(logs["applied_force"]):
        summary["max_applied_force_n"] = float(np.max(np.abs(logs["applied_force"])))
    # while the supervisor stops the platform the command no longer applies: the bounds
    # are for runs that tracked it
    violations = [] if report["faulted"] else check_bounds(summary, scenario.bounds)
    summary["bounds"] = {
        "enabled": scenario.bounds.enabled,
        "violations": violations,
        "within_bounds": not violations,
    }
    if report["faulted"] and status == "completed":
        f = report["first_fault"]
        leg = f" on leg {f['leg']}" if f["leg"] >= 0 else ""
        status = "faulted"
        message = (
            f"supervisor: {f['fault']}{leg} at t = {f['time_s']:.4g} s, reaction "
            f"{report['reaction']} (final state {report['final_state']})"
        )
    elif violations and status == "completed":
        message = "out of bounds: " + "; ".join(violations)
    return status, message


def check_output_dir(out_dir) -> Path:
    """Refuse, before any simulation, an output path that is a file, lies under a file,
    cannot be created or holds files that no run wrote (:func:`.results.check_results_folder`)."""
    return check_results_folder(out_dir)


def save_results(result: RunResult, out_dir, replay_html: str | None = None) -> Path:
    """Write ``logs.npz``, ``signals.json`` (every logged column's name, unit and meaning:
    :mod:`.signals`), ``summary.json``, ``scenario.yaml`` (and ``replay.html``) into
    ``out_dir``: everything is written into a temporary folder beside it that then takes
    its name, so a reader sees the old results or the complete new ones, never a part (the
    old folder is moved aside first and put back if the move fails; an interrupted run
    keeps it as ``previous/``, see :func:`.results.publish`)."""
    with locked_results_folder(out_dir) as out_dir:  # checked under the lock
        tmp = staging_folder(out_dir)
        try:
            np.savez_compressed(tmp / "logs.npz", **result.logs)
            controller = result.summary.get("controller")
            (tmp / SIGNALS_FILE).write_text(signals_json(result.logs, controller))
            (tmp / "scenario.yaml").write_text(dump_scenario(result.scenario))
            if replay_html is not None:
                (tmp / "replay.html").write_text(replay_html)
            files = sorted({p.name for p in tmp.iterdir()} | {"summary.json"})
            (tmp / "summary.json").write_text(
                json.dumps(dict(result.summary, files=files), indent=2) + "\n"
            )
            publish(tmp, out_dir, interrupted=result.status == "interrupted")
        finally:
            shutil.rmtree(tmp, ignore_errors=True)  # gone once published
    return out_dir
