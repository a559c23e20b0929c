"""Speed of the 3 ms digital stages and of the whole closed loop.

``python benchmarks/control_benchmark.py [--json] [--duration 10]``

1. Simulates ``duration`` s of the paper's four-axis command (docs/paper.md, "Experiments") under
   RNTC on the full plant with the default scenario settings, and reports its realtime factor
   (simulated time / wall time of ``Simulator.AdvanceTo``, diagram building excluded).
2. Replays that run's recorded signals through a standalone estimator and each controller:
   per sample, the inputs are set to the recorded values, the stage's ``sampled.BLOCK``
   (its step ``[y, x_next]``: what the loop's ``stage_outputs`` Selector and logger read)
   is evaluated (timed), and the step is committed with
   ``EvalUniquePeriodicDiscreteUpdate`` (not timed), so the warm starts and trackers see
   what they saw in the loop. The mean wall time of one update is reported in us (each
   stage replayed ``--repeats`` times, the stages in turn, the replay of the lowest mean
   kept).
3. The same realtime factor for PIDFFC.
4. In the same run, the three advanced in interleaved 0.09 s chunks (so a drift
   of the shared machine's speed falls on all three alike; ``--repeats`` times, the best
   kept): ``baseline_realtime_factor``, the closed loop
   of the baseline (1e7 / 3e6 N/m closure, semi-explicit Euler at 0.5 ms, the
   numpy stages: benchmarks/baseline.py); ``speedup`` = closed loop / baseline;
   ``plant_only_realtime_factor``, the default plant under constant forces (its static
   balance) with no Python system; ``digital_share_ratio`` = closed loop / plant only; and
   the simulator's counts per simulated second (steps, derivative evaluations, discrete
   updates) of each.

Targets (docs/performance.md): ``estimator_us + controller_us <= 60``, and with the legs'
stiff closure ``speedup >= 1.5`` and ``digital_share_ratio >= 0.6``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import time

import numpy as np
from baseline import baseline_scenario, baseline_stages
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from stewart_drake.digital.commands import four_axis_command
from stewart_drake.digital.controllers import make_controller
from stewart_drake.digital.estimator import PoseEstimator
from stewart_drake.digital.gains import PAPER_CONTROLLERS, ControllerConfig
from stewart_drake.experiments.closed_loop import build_closed_loop
from stewart_drake.experiments.numerics import NonFiniteMonitor
from stewart_drake.experiments.runner import (
    PROGRESS_INTERVAL,
    _divergence_monitor,
    advance_monitored,
    run_scenario,
)
from stewart_drake.experiments.scenarios import Scenario
from stewart_drake.framework.sampled import BLOCK
from stewart_drake.hardware.plant import build_platform_diagram, default_simulator_config

#: Recorded signal feeding each input port of the stages.
INPUT_SIGNALS = {
    "measured_lengths": "measured_lengths",
    "q_hat": "q_hat",
    "qdot_hat": "qdot_hat",
    "lengths_hat": "lengths_hat",
    "length_rates_hat": "length_rates_hat",
    "reference": "reference",
}


def four_axis_scenario(kind: str, duration: float) -> Scenario:
    return Scenario(
        name=f"benchmark_{kind}",
        duration=duration,
        command=four_axis_command(fade_in=1.0),
        controller=ControllerConfig(kind=kind),
    )


def counts(simulator, duration: float) -> dict:
    """The simulator's work per simulated second."""
    return {
        "steps_per_s": simulator.get_num_steps_taken() / duration,
        "derivative_evaluations_per_s": simulator.get_integrator().get_num_derivative_evaluations()
        / duration,
        "discrete_updates_per_s": simulator.get_num_discrete_updates() / duration,
    }


class TimedRun:
    """A simulation advanced chunk by chunk (``PROGRESS_INTERVAL``, as ``run_scenario``
    does), its wall and CPU time summed over the chunks; ``patches``: a context manager
    entered around each chunk (the baseline's stages)."""

    def __init__(self, simulator, duration: float, advance, patches=contextlib.nullcontext):
        self.simulator, self.duration, self.advance = simulator, duration, advance
        self.patches = patches
        self.wall = self.cpu = 0.0
        self.time = None  # not yet initialised

    def chunk(self) -> None:
        with self.patches():
            start, cpu = time.perf_counter(), time.process_time()
            if self.time is None:
                self.simulator.Initialize()
                self.time = 0.0
            self.time = min(self.duration, self.time + PROGRESS_INTERVAL)
            self.advance(self.time)
            self.wall += time.perf_counter() - start
            self.cpu += time.process_time() - cpu

    @property
    def done(self) -> bool:
        return self.time is not None and self.time >= self.duration

    def result(self) -> dict:
        return {
            "realtime_factor": self.duration / self.wall,
            "wall_s": self.wall,
            "cpu_realtime_factor": self.duration / self.cpu,
            **counts(self.simulator, self.duration),
        }


def closed_loop_run(
    scenario: Scenario, per_step_monitor: bool = False, patches=contextlib.nullcontext
) -> TimedRun:
    """``run_scenario``'s simulation (same diagram, monitor, 0.09 s chunks), built inside
    ``patches``. ``per_step_monitor``: the divergence check as a Simulator monitor called at
    every integrator step, as the baseline loop did."""
    with patches():
        loop = build_closed_loop(scenario)
        simulator = Simulator(loop.diagram)
        ApplySimulatorConfig(scenario.simulator, simulator)
        context = simulator.get_mutable_context()
        loop.initialize(context)
    monitor = _divergence_monitor(loop, [])
    if per_step_monitor:
        simulator.set_monitor(monitor)
        advance = simulator.AdvanceTo
    else:
        NonFiniteMonitor(loop, []).attach(simulator)  # as run_scenario: one sum per step

        def advance(t):
            advance_monitored(simulator, t, monitor)

    return TimedRun(simulator, scenario.duration, advance, patches)


def plant_only_run(duration: float) -> TimedRun:
    """The default plant under its static-balance forces, no Python system in the loop."""
    scenario = Scenario()
    diagram, platform = build_platform_diagram(scenario.geometry, scenario.plant)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(default_simulator_config(scenario.plant), simulator)
    context = simulator.get_mutable_context()
    plant_context = platform.plant.GetMyMutableContextFromRoot(context)
    forces = platform.static_balance(plant_context, scenario.geometry.home_pose)
    diagram.GetInputPort("cylinder_forces").FixValue(context, forces)
    return TimedRun(simulator, duration, simulator.AdvanceTo)


def speed_comparison(duration: float, repeats: int) -> dict:
    """Baseline, current closed loop and plant only, their 0.09 s chunks interleaved (so a
    drift of the shared machine's speed falls on all three alike); best of ``repeats``."""
    scenario = four_axis_scenario("RNTC", duration)
    runs = {"baseline": [], "closed_loop": [], "plant_only": []}
    for _ in range(repeats):
        timed = {
            "baseline": closed_loop_run(
                baseline_scenario(scenario), per_step_monitor=True, patches=baseline_stages
            ),
            "closed_loop": closed_loop_run(scenario),
            "plant_only": plant_only_run(duration),
        }
        while not all(run.done for run in timed.values()):
            for run in timed.values():
                run.chunk()
        for name, run in timed.items():
            runs[name].append(run.result())
    best = {name: max(r, key=lambda x: x["realtime_factor"]) for name, r in runs.items()}
    closed, base = best["closed_loop"], best["baseline"]
    plant = best["plant_only"]
    return {
        "baseline_realtime_factor": base["realtime_factor"],
        "speed_closed_loop_realtime_factor": closed["realtime_factor"],
        "speedup": closed["realtime_factor"] / base["realtime_factor"],
        "plant_only_realtime_factor": plant["realtime_factor"],
        "digital_share_ratio": closed["realtime_factor"] / plant["realtime_factor"],
        # The same from CPU time (time.process_time): robust to other processes sharing
        # the cores, which stretch wall time.
        "cpu_speedup": closed["cpu_realtime_factor"] / base["cpu_realtime_factor"],
        "cpu_digital_share_ratio": closed["cpu_realtime_factor"] / plant["cpu_realtime_factor"],
        "speed_runs": {
            name: [
                (round(r["realtime_factor"], 3), round(r["cpu_realtime_factor"], 3)) for r in rs
            ]
            for name, rs in runs.items()
        },
        "counts": {
            name: {k: v for k, v in r.items() if k.endswith("_per_s")} for name, r in best.items()
        },
    }


def four_axis_run(kind: str, duration: float):
    result = run_scenario(four_axis_scenario(kind, duration))
    if not result.ok:
        raise SystemExit(f"the {kind} benchmark run did not complete: {result.message}")
    return result


def time_updates(system, logs: dict, output: str, initialize=None, repeats: int = 1) -> dict:
    """Mean and median wall time (us) of one update of ``system`` replaying ``logs``."""
    context = system.CreateDefaultContext()
    if initialize is not None:
        initialize(context)
    ports = [
        (system.GetInputPort(name), logs[INPUT_SIGNALS[name]])
        for name in INPUT_SIGNALS
        if system.HasInputPort(name)
    ]
    out = system.GetOutputPort(output)
    samples = []
    clock = time.perf_counter
    for _ in range(repeats):
        for k in range(len(logs["time"])):
            for port, signal in ports:
                port.FixValue(context, signal[k])
            start = clock()
            out.Eval(context)
            samples.append(clock() - start)
            context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
    samples = np.array(samples) * 1e6
    return {
        "mean_us": float(samples.mean()),
        "median_us": float(np.median(samples)),
        "p99_us": float(np.percentile(samples, 99)),
        "updates": int(samples.size),
    }


def benchmark(duration: float, repeats: int = 2) -> dict:
    speed = speed_comparison(duration, repeats)
    rntc = four_axis_run("RNTC", duration)
    scenario, logs = rntc.scenario, rntc.logs
    q0 = rntc.loop.initial_pose()
    stages = {
        "estimator": (PoseEstimator(scenario.geometry, scenario.estimator, initial_pose=q0), BLOCK)
    }
    for kind in PAPER_CONTROLLERS:
        stages[kind] = (make_controller(ControllerConfig(kind=kind), scenario.geometry), BLOCK)
    # each stage's replay ``repeats`` times, the stages in turn (a slow spell of the shared
    # machine then falls on every stage alike); the replay of the lowest mean is kept
    replays = {name: [] for name in stages}
    for _ in range(repeats):
        for name, (system, output) in stages.items():
            replays[name].append(time_updates(system, logs, output))
    best = {name: min(r, key=lambda x: x["mean_us"]) for name, r in replays.items()}
    est = best.pop("estimator")
    controllers = best
    pidffc = four_axis_run("PIDFFC", duration)
    fk = logs["fk_status"]
    return {
        **speed,
        "estimator_us": est["mean_us"],
        "controller_us": controllers["RNTC"]["mean_us"],
        "estimator_plus_controller_us": est["mean_us"] + controllers["RNTC"]["mean_us"],
        # Medians next to the means: on shared cores a few preempted updates (p99 in
        # "estimator" / "controllers") dominate a mean; the median is the update's own cost.
        "estimator_median_us": est["median_us"],
        "controller_median_us": controllers["RNTC"]["median_us"],
        "estimator_plus_controller_median_us": est["median_us"] + controllers["RNTC"]["median_us"],
        "closed_loop_realtime_factor": rntc.summary["realtime_factor"],
        "closed_loop_wall_time_s": rntc.wall_time,
        "closed_loop_simulated_s": rntc.simulated_time,
        "pidffc_realtime_factor": pidffc.summary["realtime_factor"],
        "estimator": est,
        "controllers_us": {kind: stats["mean_us"] for kind, stats in controllers.items()},
        "controllers_median_us": {kind: stats["median_us"] for kind, stats in controllers.items()},
        "controllers": controllers,
        "fk_mean_iterations": float(np.mean(fk[:, 1])),
        "rntc_max_translation_mm": rntc.summary["max_translation_mm"],
        "rntc_max_rotation_deg": rntc.summary["max_rotation_deg"],
        "duration_s": duration,
        "integrator": f"{scenario.simulator.integration_scheme} "
        f"{scenario.simulator.max_step_size * 1e3:g} ms",
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description="Time one 3 ms estimator and controller update (replayed from a "
        "recorded run) and the closed loop's realtime factor."
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--duration",
        type=float,
        default=10.0,
        help="simulated seconds of the four-axis command (default 10)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=2,
        help="interleaved repetitions of the speed comparison (default 2)",
    )
    args = parser.parse_args(argv)
    if not args.duration > 1.0:
        parser.error(f"--duration = {args.duration!r} is invalid: allowed > 1 s")
    if not args.repeats >= 1:
        parser.error(f"--repeats = {args.repeats!r} is invalid: allowed >= 1")
    result = benchmark(args.duration, args.repeats)
    if args.json:
        print(json.dumps(result))
        return
    print(
        f"estimator update      {result['estimator_us']:8.1f} us mean, "
        f"{result['estimator_median_us']:6.1f} us median "
        f"(FK {result['fk_mean_iterations']:.2f} Newton steps on average)"
    )
    for kind, us in result["controllers_us"].items():
        print(
            f"{kind:6s} update         {us:8.1f} us mean, "
            f"{result['controllers_median_us'][kind]:6.1f} us median"
        )
    print(
        f"estimator + RNTC      {result['estimator_plus_controller_us']:8.1f} us mean, "
        f"{result['estimator_plus_controller_median_us']:6.1f} us median (target <= 60)"
    )
    print(
        f"RNTC closed loop      {result['closed_loop_realtime_factor']:8.2f} x realtime "
        f"({result['closed_loop_simulated_s']:.1f} s in "
        f"{result['closed_loop_wall_time_s']:.2f} s)"
    )
    print(f"PIDFFC closed loop    {result['pidffc_realtime_factor']:8.2f} x realtime")
    for key in (
        "baseline_realtime_factor",
        "speed_closed_loop_realtime_factor",
        "speedup",
        "plant_only_realtime_factor",
        "digital_share_ratio",
    ):
        print(f"{key:34s} {result[key]:8.3f}")
    for name, per_s in result["counts"].items():
        print(f"{name:12s} " + ", ".join(f"{k} {v:.0f}" for k, v in per_s.items()))


if __name__ == "__main__":
    main()
