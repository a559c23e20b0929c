"""``stewart-drake``: simulate a scenario, reproduce the paper, draw the diagram, validate.

Exit codes: 0 done; 1 a run failed or diverged (its results are still written) or the
diagram could not be rendered; 2 a user's error (bad scenario, option or file), reported on
one line ``stewart-drake: error: ...`` before anything is written; 130 interrupted (Ctrl-C
or SIGTERM: the partial results are saved with status ``interrupted``, the ones they
replace kept in ``<out>/previous/``).
"""

import argparse
import shutil
import signal
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import yaml

from stewart_drake.digital.gains import PAPER_CONTROLLERS
from stewart_drake.framework.errors import ConfigurationError

PROG = "stewart-drake"
#: The scenario ``simulate`` runs when none is named: the paper's headline experiment.
DEFAULT_SCENARIO = "four_axis"
USER_ERROR, RUN_FAILED, INTERRUPTED = 2, 1, 130
#: In a source checkout, the repository's diagrams/ folder; otherwise the current folder.
_REPO_DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
DIAGRAM_OUT = (_REPO_DIAGRAMS if _REPO_DIAGRAMS.is_dir() else Path.cwd()) / "closed_loop.svg"


class ProgressBar:
    """A one-line progress bar on ``stream`` (stderr). On a terminal it redraws in place;
    elsewhere (CI logs) it prints only the lines given a ``note``, so logs stay short."""

    def __init__(self, total: float, label: str, stream=None, width: int = 28):
        self.total, self.label, self.width = total, label, width
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()

    def update(self, done: float, note: str = "", count: str | None = None) -> None:
        fraction = min(1.0, done / self.total) if self.total > 0 else 1.0
        count = count if count is not None else f"{done:.1f}/{self.total:g}"
        elapsed = time.perf_counter() - self.start
        if self.tty:
            filled = int(round(fraction * self.width))
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(
                f"\r{self.label} [{bar}] {count} {elapsed:5.1f} s {note}".ljust(100)[:100].rstrip()
                + "\033[K"
            )
        elif note:
            self.stream.write(f"{self.label} {count} {elapsed:.1f} s {note}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _package_version() -> str:
    try:
        return version("stewart_drake")
    except PackageNotFoundError:
        return "unknown"


def _resolve_scenario(name: str) -> tuple[Path, str | None]:
    """``(file, child name)``: a scenario file, or the name of a paper scenario in the
    library diagrams/scenarios.yaml (e.g. ``four_axis``)."""
    from stewart_drake.experiments.scenarios import paper_scenarios

    path = Path(name)
    if path.is_file():
        return path, None
    known = paper_scenarios()
    if name in known:
        return known[name], name
    raise ConfigurationError(
        f"scenario file {name!r} is invalid: no such file (paper scenarios: {', '.join(known)})"
    )


def _number(text: str, lowest: float, strict: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > lowest if strict else value >= lowest) or value != value:
        raise argparse.ArgumentTypeError(f"{text!r} must be {'>' if strict else '>='} {lowest:g}")
    return value


def _positive(text: str) -> float:
    return _number(text, 0.0, strict=True)


def _non_negative(text: str) -> float:
    return _number(text, 0.0, strict=False)


def _integer(text: str, lowest: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < lowest:
        raise argparse.ArgumentTypeError(f"{value} is invalid: allowed an integer >= {lowest}")
    return value


def _add_figure_format(parser) -> None:
    parser.add_argument(
        "--figure-format",
        default="png",
        metavar="FORMAT",
        help="the report's figures as png (default), svg or pdf",
    )


def _count(text: str) -> int:
    return _integer(text, 1)


def _index(text: str) -> int:
    return _integer(text, 0)


def _port(text: str) -> int:
    port = _integer(text, 1)
    if port > 65535:
        raise argparse.ArgumentTypeError(f"{port} is invalid: allowed a port in [1, 65535]")
    return port


def _add_run_length(parser) -> None:
    parser.add_argument(
        "--duration",
        type=_positive,
        metavar="S",
        help="simulated time (s), instead of the scenario's",
    )
    parser.add_argument(
        "--metrics-start",
        type=_non_negative,
        metavar="S",
        help="measure errors from this time on (s), instead of the scenario's "
        "logging.metrics_start (must stay below the duration)",
    )


def _add_set(parser) -> None:
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="overrides",
        help="override one scenario field before validation (repeatable; "
        "dotted key, YAML value), e.g. --set controller.robust.r0=5 "
        "--set plant.friction.enabled=false "
        "--set command.sinusoids[0].amplitude=3",
    )


def _add_controller(parser) -> None:
    parser.add_argument(
        "--controller",
        metavar="NAME",
        help=f"the controller instead of the scenario's: one of the paper's "
        f"{', '.join(PAPER_CONTROLLERS)} (its gains are kept), or a "
        "registered controller's name (see --plugin)",
    )
    parser.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="FILE_OR_MODULE",
        dest="plugins",
        help="import a .py file or a module that registers controllers "
        "(stewart_drake.experiments.controller_registry."
        "register_controller) before the scenario is read; repeatable",
    )


def _error_table(summary: dict) -> str:
    from stewart_drake.mechanism.geometry import AXES

    tracking = summary.get("tracking")
    if not tracking:
        return "  (no samples in the metrics window)"
    lines = ["  DOF    unit     max       RMS"]
    for i, d in enumerate(AXES):
        unit = "mm" if i < 3 else "deg"
        lines.append(f"  {d:<6} {unit:<4} {tracking[d]['max']:9.4f} {tracking[d]['rms']:9.4f}")
    lines.append(
        f"  max translational error {summary['max_translation_mm']:.4f} mm, "
        f"max rotational error {summary['max_rotation_deg']:.4f} deg"
    )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# subcommands
# ------------------------------------------------------------------------------------------
def _convenience_overrides(args) -> list[str]:
    """--duration and --metrics-start as the --set items they stand for (applied after the
    explicit --set items)."""
    out = []
    for option, key in (
        ("duration", "duration"),
        ("metrics_start", "logging.metrics_start"),
        ("realtime", "simulator.target_realtime_rate"),
    ):
        value = getattr(args, option, None)
        if value is not None:
            out.append(f"{key}={value}")
    return out


def _load_plugins(args) -> None:
    """Import the controllers of installed packages and of every ``--plugin``."""
    from stewart_drake.experiments.controller_registry import (
        load_installed_plugins,
        load_plugin,
    )

    load_installed_plugins()
    for source in getattr(args, "plugins", None) or ():
        load_plugin(source)


def _load(args):
    """The scenario of the command line: the file or library name, its --set items, then
    --controller (a paper kind keeps the scenario's gains), validated."""
    from stewart_drake.experiments.controller_registry import with_controller
    from stewart_drake.experiments.scenarios import load_scenario

    _load_plugins(args)
    path, child = _resolve_scenario(args.scenario)
    overrides = list(getattr(args, "overrides", [])) + _convenience_overrides(args)
    scenario = load_scenario(path, child_name=child, overrides=overrides)
    if getattr(args, "controller", None) is not None:
        scenario = with_controller(scenario, args.controller, "--controller")
        scenario.validate()
    return path, scenario


def _controller(scenario) -> str:
    from stewart_drake.experiments.controller_registry import controller_name

    return controller_name(scenario.controller)


def cmd_validate(args) -> int:
    from stewart_drake.experiments.margins import margins_table, scenario_margins

    path, scenario = _load(args)
    print(
        f"OK: {path} (name {scenario.name!r}, controller {_controller(scenario)}, "
        f"{scenario.duration:g} s)"
    )
    print(margins_table(scenario_margins(scenario)))
    return 0


def cmd_simulate(args) -> int:
    from stewart_drake.experiments.runner import run_scenario

    _, scenario = _load(args)  # every check before anything is created
    out = (
        Path(args.out)
        if args.out
        else Path("results") / (f"{scenario.name}_{_controller(scenario)}")
    )
    meshcat = None
    if args.meshcat or args.meshcat_port is not None:
        from stewart_drake.experiments.visualization import start_meshcat

        meshcat = start_meshcat(args.meshcat_port)  # prints its URL
        if scenario.simulator.target_realtime_rate <= 0:
            scenario.simulator.target_realtime_rate = 1.0  # watchable
    bar = ProgressBar(scenario.duration, f"{scenario.name} {_controller(scenario)}")
    started = []

    def progress(t, total):  # the first update says, even in a log, that it is running
        bar.update(t, count=f"{t:.1f}/{total:g} s", note="" if started else "running")
        started.append(t)

    result = run_scenario(
        scenario, out, meshcat=meshcat, html_replay=args.html or None, progress=progress
    )
    bar.close()
    s = result.summary
    target = scenario.simulator.target_realtime_rate
    print(
        f"{scenario.name} / {_controller(scenario)}: {result.status} after "
        f"{result.simulated_time:.3f} s simulated in {result.wall_time:.2f} s wall "
        f"({s.get('realtime_factor', float('nan')):.2f}x real time"
        + (f", target {target:g}x)" if target > 0 else ")")
    )
    if result.message:
        print(f"  {result.message}")
    print(_error_table(s))
    print(f"results: {result.out_dir}")
    if result.status == "interrupted":
        kept = (
            " (the results it replaced: previous/)"
            if (result.out_dir / "previous").is_dir()
            else ""
        )
        sys.stderr.write(f"{PROG}: interrupted: partial run saved in {result.out_dir}{kept}\n")
        return INTERRUPTED
    if meshcat is not None and sys.stdin.isatty():
        input(
            f"Meshcat is still serving at {meshcat.web_url()} (the run's recording: its "
            "animation controls; also replay.html); press Enter to quit. "
        )
    return 0 if result.ok else RUN_FAILED


def cmd_reproduce(args) -> int:
    from stewart_drake.reproduction.reproduce import plan, reproduce

    total = len(plan())
    bar = ProgressBar(total, "reproduce")

    def done(n, total, outcome):
        s = outcome.summary
        wall = s.get("wall_time_s")
        note = f"{outcome.spec.key}: {outcome.status}" + (
            f" ({wall:.1f} s)" if isinstance(wall, float) else ""
        )
        bar.update(n, note=note, count=f"{n}/{total}")

    try:
        result = reproduce(
            args.out,
            jobs=args.jobs,
            duration=args.duration,
            metrics_start=args.metrics_start,
            html_replay=not args.no_html,
            on_run_done=done,
            overrides=tuple(args.overrides),
            figure_format=args.figure_format,
        )
    finally:
        bar.close()
    from stewart_drake.reproduction.report import results_table

    print(results_table(result.report))
    print(
        f"report: {result.out_dir / 'report.md'} ({len(result.figures)} figures, "
        f"runs {result.wall_time:.1f} s wall)"
    )
    for line in result.failed:
        print(f"failed: {line}", file=sys.stderr)
    return 0 if result.ok else RUN_FAILED


def cmd_diagram(args) -> int:
    import pydot

    from stewart_drake.experiments.closed_loop import build_closed_loop
    from stewart_drake.experiments.scenarios import load_scenario

    if args.scenario:
        path, child = _resolve_scenario(args.scenario)
        scenario = load_scenario(path, child_name=child)
    else:
        scenario = load_scenario(text="{}")
    targets = [Path(args.out)] if args.out else [DIAGRAM_OUT, DIAGRAM_OUT.with_suffix(".png")]
    for target in targets:
        if target.suffix not in (".svg", ".png", ".dot"):
            raise ConfigurationError(
                f"--out = {str(target)!r} is invalid: allowed a .svg, .png or .dot file"
            )
    dot_text = build_closed_loop(scenario).diagram.GetGraphvizString(max_depth=args.max_depth)
    for target in targets:
        target.parent.mkdir(parents=True, exist_ok=True)
    if all(t.suffix == ".dot" for t in targets) or shutil.which("dot") is None:
        dot_file = targets[0].with_suffix(".dot")
        dot_file.write_text(dot_text)
        if any(t.suffix != ".dot" for t in targets):
            print(
                f"{PROG}: Graphviz's 'dot' program is not installed: wrote {dot_file} only "
                "(install graphviz, e.g. apt-get install graphviz, to render it)",
                file=sys.stderr,
            )
            return RUN_FAILED
        print(f"wrote {dot_file}")
        return 0
    (graph,) = pydot.graph_from_dot_data(dot_text)
    for target in targets:
        if target.suffix == ".dot":
            target.write_text(dot_text)
        else:
            target.write_bytes(graph.create(format=target.suffix[1:]))
        print(f"wrote {target}")
    return 0


def cmd_export(args) -> int:
    from stewart_drake.experiments.export import export_run

    target, run = export_run(args.run, args.format, args.out)
    print(f"wrote {target}: {len(run.columns)} columns with their units, {len(run.time)} samples")
    if run.note:
        print(f"note: {run.note}", file=sys.stderr)
    return 0


# ------------------------------------------------------------------------------------------
def cmd_teleop(args) -> int:
    from stewart_drake.experiments.runner import check_output_dir
    from stewart_drake.experiments.teleop import run_teleop
    from stewart_drake.experiments.visualization import start_meshcat

    _, scenario = _load(args)
    out = (
        Path(args.out)
        if args.out
        else Path("results") / f"{scenario.name}_{_controller(scenario)}_teleop"
    )
    check_output_dir(out)
    meshcat = start_meshcat(args.meshcat_port)  # prints its URL
    print(
        "Move the platform with the pose sliders (or the keyboard: Q/E, W/S, A/D, J/L, I/K, "
        "U/O) or a gamepad; Stop (space) stops it under control; Quit (Escape) or Ctrl-C "
        "ends the session.",
        flush=True,
    )
    result = run_teleop(scenario, meshcat, out, duration=args.session_duration)
    s = result.summary
    print(f"teleoperation: {result.status} after {result.simulated_time:.3f} s simulated")
    if result.message:
        print(f"  {result.message}")
    if "max_translation_mm" in s:
        print(
            f"  largest error against the filtered reference: {s['max_translation_mm']:.4f} mm,"
            f" {s['max_rotation_deg']:.4f} deg"
        )
    print(f"results: {result.out_dir}")
    if result.status == "interrupted":
        return INTERRUPTED
    return 0 if result.status == "completed" else RUN_FAILED


# ------------------------------------------------------------------------------------------
def _hil_scenario(args):
    """The scenario of a ``rig`` or ``control`` command, its LCM URL from ``--lcm``."""
    _, scenario = _load(args)
    if args.lcm is not None:
        scenario.hil.lcm_url = args.lcm
        scenario.hil.validate()
    if scenario.hil.lcm_url.startswith("memq://"):
        raise ConfigurationError(
            f"--lcm = {scenario.hil.lcm_url!r} is invalid: memq:// reaches only its own "
            "process; allowed a bus two processes share, e.g. udpm://239.255.76.67:7667?ttl=0"
        )
    return scenario


def _save_process_run(result, out: Path, label: str) -> int:
    from stewart_drake.experiments.runner import save_results

    result.out_dir = save_results(result, out)
    s = result.summary
    print(f"{label}: {result.status} after {result.simulated_time:.3f} s simulated")
    if result.message:
        print(f"  {result.message}")
    hil = s.get("hil", {})
    for name in ("command_latency_ms", "period_jitter_ms", "cpu_per_sample_ms"):
        if hil.get(name, {}).get("count"):
            v = hil[name]
            print(f"  {name}: p50 {v['p50']:.3f}, p99 {v['p99']:.3f}, max {v['max']:.3f}")
    if "max_translation_mm" in s:
        print(
            f"  max translational error {s['max_translation_mm']:.4f} mm, max rotational "
            f"error {s['max_rotation_deg']:.4f} deg"
        )
    print(f"results: {result.out_dir}")
    if result.status == "interrupted":
        return INTERRUPTED
    return 0 if result.status == "completed" else RUN_FAILED


def cmd_rig(args) -> int:
    from stewart_drake.experiments.hil import Bus, RigProcess
    from stewart_drake.experiments.runner import check_output_dir

    scenario = _hil_scenario(args)
    out = Path(args.out) if args.out else Path("results") / f"{scenario.name}_rig"
    check_output_dir(out)
    rig = RigProcess(scenario, Bus(scenario.hil.lcm_url), realtime_rate=args.realtime)
    print(
        f"rig: {scenario.name} on {scenario.hil.lcm_url}, status on "
        f"{scenario.hil.status_channel!r}, commands on {scenario.hil.command_channel!r}; "
        "waiting for the controller",
        flush=True,
    )
    return _save_process_run(rig.run(), out, f"rig {scenario.name}")


def cmd_control(args) -> int:
    from stewart_drake.experiments.hil import Bus, ControllerProcess
    from stewart_drake.experiments.runner import check_output_dir

    scenario = _hil_scenario(args)
    out = (
        Path(args.out)
        if args.out
        else Path("results") / f"{scenario.name}_{_controller(scenario)}_control"
    )
    check_output_dir(out)
    control = ControllerProcess(scenario, Bus(scenario.hil.lcm_url))
    print(
        f"control: {scenario.name} / {_controller(scenario)} on {scenario.hil.lcm_url}; "
        "waiting for the rig's status",
        flush=True,
    )
    return _save_process_run(control.run(), out, f"control {scenario.name}")


def _numbers(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers")


def cmd_workspace(args) -> int:
    from stewart_drake.analysis.workspace_report import (
        default_out_dir,
        summary_table,
        write_workspace_report,
    )

    _, scenario = _load(args)
    out = Path(args.out) if args.out else default_out_dir(scenario.name)
    summary = write_workspace_report(
        scenario.geometry,
        out,
        scenario_name=scenario.name,
        points=args.points,
        heights_mm=args.heights,
        yaws_deg=args.yaws,
    )
    print(summary_table(summary))
    print(f"report: {out / 'workspace.json'} and {len(summary['files'])} figures in {out}")
    return 0


def cmd_trajectory(args) -> int:
    from stewart_drake.analysis.command_preview import preview_command

    _, scenario = _load(args)  # the workspace check included: a command out of reach is refused
    out = Path(args.out) if args.out else Path("results") / f"{scenario.name}_trajectory"
    preview = preview_command(scenario, out if args.plot else None)
    print(preview["text"])
    if args.plot:
        print(f"figure: {out / 'trajectory.png'}")
    return 0


def cmd_calibrate(args) -> int:
    from stewart_drake.experiments.calibration import (
        CalibrationRunError,
        CalibrationSettings,
        calibrate,
        load_poses,
    )
    from stewart_drake.experiments.calibration_report import console_summary

    _, scenario = _load(args)  # every check before anything is created
    settings = CalibrationSettings(
        poses=args.poses,
        design=args.design,
        seed=args.seed,
        instrument_seed=args.seed,
        scale_errors=args.scale_errors,
        move_time=args.move_time,
        hold_time=args.hold_time,
        measure_time=min(0.5 * args.hold_time, CalibrationSettings.measure_time),
    )
    poses = load_poses(args.pose_file) if args.pose_file else None
    if poses is not None:
        settings.poses = len(poses)
    out = Path(args.out) if args.out else Path("results") / f"{scenario.name}_calibration"
    bar = ProgressBar(1.0, f"calibrate {scenario.name}")

    def progress(t, total):
        bar.update(t / total, count=f"{t:.1f}/{total:.1f} s", note="" if t > 0.1 else "running")

    try:
        outcome = calibrate(scenario, settings, out, poses=poses, progress=progress)
    except CalibrationRunError as error:
        bar.close()
        sys.stderr.write(f"{PROG}: {error} ({out} untouched)\n")
        return INTERRUPTED if error.status == "interrupted" else RUN_FAILED
    bar.close()
    print(console_summary(outcome.report))
    print(f"calibrated scenario: {out / 'calibrated.yaml'}\nreport: {out / 'calibration.md'}")
    return 0


def _band(text: str) -> tuple[float, float]:
    low, sep, high = text.partition("-")
    try:
        band = (float(low), float(high))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not LOW-HIGH in Hz, e.g. 0.3-150")
    if not sep or not 0 < band[0] < band[1]:
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: allowed 0 < LOW < HIGH (Hz)")
    return band


def _pair(text: str) -> tuple[float, float]:
    values = _numbers(text)
    if len(values) != 2 or not all(v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: allowed two numbers > 0, A,B")
    return values[0], values[1]


def _names(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def cmd_freqresp(args) -> int:
    from dataclasses import replace

    from stewart_drake.analysis.frequency_response_report import (
        default_out_dir,
        summary_table,
        write_frequency_response,
    )
    from stewart_drake.analysis.frequency_response_runs import ExcitationPlan

    _, scenario = _load(args)
    options = {
        "band": args.band,
        "amplitude": args.amplitude,
        "wrench_amplitude": args.wrench_amplitude,
        "lines": args.lines,
        "period": args.period,
        "realizations": args.realizations,
        "coherence_threshold": args.coherence,
    }
    plan = replace(ExcitationPlan(), **{k: v for k, v in options.items() if v is not None})
    out = Path(args.out) if args.out else default_out_dir(scenario.name)
    total = len(args.axes) * len(args.controllers) * 2
    bar = ProgressBar(total, f"freqresp {scenario.name}")

    def done(n, total, result):
        note = f"{result.key}: {result.status} ({result.wall_time_s:.1f} s)"
        bar.update(n, note=note, count=f"{n}/{total} runs")

    try:
        summary = write_frequency_response(
            scenario,
            out,
            plan=plan,
            axes=args.axes,
            controllers=args.controllers,
            operating_point=args.operating_point,
            workers=args.workers,
            scheduler=args.scheduler,
            figure_format=args.figure_format,
            on_done=done,
        )
    finally:
        bar.close()
    print(summary_table(summary))
    print(f"report: {out / 'report.md'}; data: {out / 'frequency_response.json'}, CSV, figures")
    failed = [r for r in summary["runs"] if r["status"] != "completed"]
    for run in failed:
        print(
            f"{run['axis']} {run['controller']} {run['kind']}: {run['status']} {run['message']}",
            file=sys.stderr,
        )
    return RUN_FAILED if failed else 0


# ------------------------------------------------------------------------------------------
def cmd_false_alarms(args) -> int:
    from stewart_drake.analysis.false_alarms import (
        DURATION,
        false_alarm_matrix,
        table,
        write_report,
    )

    bar = [None]

    def progress(done, total):
        if bar[0] is None:
            bar[0] = ProgressBar(total, "false-alarm matrix")
        bar[0].update(done, count=f"{done}/{total} runs")

    rows = false_alarm_matrix(
        duration=args.duration or DURATION,
        workers=args.workers,
        scenarios=args.scenarios,
        progress=progress,
    )
    if bar[0] is not None:
        bar[0].close()
    total = write_report(rows, args.out)
    print(table(rows))
    print(", ".join(f"{k} {v}" for k, v in total.items()))
    print(f"report: {Path(args.out) / 'false_alarms.json'}")
    return 0 if total["false_alarms"] == 0 and total["other_status"] == 0 else 1


def cmd_study(args) -> int:
    from stewart_drake.studies import load_study, run_study
    from stewart_drake.studies.run import default_out_dir, write_sample_files

    study = load_study(args.study, samples=args.samples, calibrate=args.calibrate)
    out = Path(args.out) if args.out else default_out_dir(study)
    if args.write_sample:
        for path, command in write_sample_files(study, out, args.write_sample):
            print(f"wrote {path}\n  rerun: {command}")
        return 0
    runs = study.config.samples * len(study.config.controllers) * (2 if study.calibration else 1)
    bar = ProgressBar(runs, f"study {study.config.name}")
    first, step = [None], max(1, runs // 20)

    def progress(done, total, row):
        if first[0] is None:
            first[0] = (done - 1, time.perf_counter())
        start_done, start = first[0]
        rate = (done - start_done) / max(time.perf_counter() - start, 1e-9)
        eta = (total - done) / rate if rate > 0 else float("nan")
        note = (
            (f"ETA {eta:6.0f} s, last: sample {row['sample']} {row['controller']} {row['status']}")
            if bar.tty or done % step == 0 or done == total
            else ""
        )
        bar.update(done, note=note, count=f"{done}/{total} runs")

    def terminate(signum, frame):  # a kill (SIGTERM) stops like Ctrl-C: the store is kept
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        result = run_study(
            study,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=progress,
            report=not args.no_report,
            figure_format=args.figure_format,
        )
    except KeyboardInterrupt:
        bar.close()
        sys.stderr.write(
            f"{PROG}: interrupted; the finished runs are kept in {out}: run the "
            "same command again to finish the study\n"
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    bar.close()
    print(
        f"study {study.config.name}: {result.runs_new} runs now, {result.runs_done_before} "
        f"found in the store, {result.runs_total} in all, {result.wall_time_s:.1f} s; "
        f"status {result.statuses}"
    )
    if result.report:
        for m, v in result.report["verdict"].items():
            lo, hi = v["ci95"]
            print(
                f"  {v['order']} on {m}: {100 * v['fraction']:.1f} % of samples "
                f"(95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)"
            )
        print(f"report: {out / 'report.md'}")
    if result.calibration:
        from stewart_drake.studies.calibration_report import console_summary

        print(console_summary(result.calibration))
        print(f"before / after calibration: {out / 'calibration.md'}")
    failed = any(k.endswith("failed") and v for k, v in result.statuses.items())
    return RUN_FAILED if failed else 0


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (no usage block), like the others."""

    def error(self, message):
        self.exit(USER_ERROR, f"{PROG}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Drake digital twin of a 6-DOF Stewart platform (RNTC, "
        "NCFFC, PIDFFC, PID): simulate scenarios, reproduce the paper.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "simulate",
        help="run one scenario file and save its results",
        description="Run one scenario (a YAML file, or the name of a paper "
        "scenario of diagrams/scenarios.yaml) and write "
        "logs.npz, summary.json and scenario.yaml into the "
        "output folder.",
    )
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"scenario file or paper scenario name (default: {DEFAULT_SCENARIO}, the paper's "
        "four-axis command of Figs. 11-13 under RNTC)",
    )
    _add_controller(p)
    _add_run_length(p)
    _add_set(p)
    p.add_argument(
        "--meshcat",
        action="store_true",
        help="show the run live in Meshcat (paced at real time unless --realtime says "
        "otherwise); the recording stays in Meshcat to scrub and is saved as replay.html",
    )
    p.add_argument(
        "--meshcat-port",
        type=_port,
        metavar="PORT",
        help="the Meshcat server's port (implies --meshcat; default: the first free from 7000)",
    )
    p.add_argument(
        "--realtime",
        type=_positive,
        nargs="?",
        const=1.0,
        metavar="RATE",
        help="pace the run at RATE times real time (default 1; sets "
        "simulator.target_realtime_rate); the achieved rate is printed and stored in "
        "summary.json",
    )
    p.add_argument(
        "--html",
        action="store_true",
        help="also save a self-contained Meshcat replay (replay.html)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: results/<scenario name>_<controller>)",
    )
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "reproduce",
        help="the reproduction job: every paper experiment under the paper's four "
        "controllers, the figures and the report",
        description="Run single_axis_roll, four_axis and (beyond the "
        "paper) four_axis_payload under RNTC, NCFFC, PIDFFC and "
        "PID, and the payload run under RNTC with a task-space "
        "integral term, in parallel; write Figs. 5-13, a bar "
        "chart, report.md and report.json.",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default="results/reproduce",
        help="output folder (default: results/reproduce)",
    )
    p.add_argument(
        "--jobs", type=_count, metavar="N", help="parallel processes (default: the number of CPUs)"
    )
    _add_run_length(p)
    _add_set(p)
    p.add_argument(
        "--no-html", action="store_true", help="skip the Meshcat replay of the four-axis RNTC run"
    )
    _add_figure_format(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser(
        "teleop",
        help="move the platform by hand in Meshcat (pose sliders, keyboard, gamepad)",
        description="Teleoperation: Meshcat's pose sliders and a gamepad ask for a plate "
        "pose, kept inside the reachable workspace and passed through a rate-, "
        "acceleration- and jerk-limited reference filter to the controller; the closed loop "
        "runs at real time with the supervisor on. Stop: the controlled stop; Quit or Ctrl-C "
        "ends the session, saved like a run (logs, summary, replay.html). "
        "docs/teleoperation.md.",
    )
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"scenario file or paper scenario name (default: {DEFAULT_SCENARIO}; its "
        "platform, controller and teleop: section; the command gives the start pose only)",
    )
    _add_controller(p)
    _add_set(p)
    p.add_argument(
        "--duration",
        type=_positive,
        metavar="S",
        dest="session_duration",
        help="end the session after S s of simulated time (default: when you press Quit)",
    )
    p.add_argument(
        "--meshcat-port",
        type=_port,
        metavar="PORT",
        help="the Meshcat server's port (default: the first free from 7000)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: results/<name>_<controller>_teleop)",
    )
    p.set_defaults(func=cmd_teleop)

    hil_help = (
        "LCM URL of the bus (default: the scenario's hil.lcm_url, "
        "udpm://239.255.76.67:7667?ttl=0; memq:// in one process only)"
    )
    p = sub.add_parser(
        "rig",
        help="run the simulated rig as a process that talks LCM (hardware in the loop)",
        description="Run the rig (plant, drives, encoders, gyro, faults) paced at real time: "
        "every 3 ms it publishes a status_t on hil.status_channel and applies the "
        "command_t that answers it when it arrives; a watchdog removes the forces after "
        "hil.command_watchdog_samples samples without a new command. Waits for the "
        "controller (stewart-drake control) first. docs/hardware_in_the_loop.md.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file or paper scenario name")
    p.add_argument("--lcm", metavar="URL", help=hil_help)
    _add_run_length(p)
    _add_set(p)
    p.add_argument(
        "--realtime",
        type=_positive,
        default=1.0,
        metavar="RATE",
        help="pace at RATE times real time (default 1)",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<name>_rig)")
    p.set_defaults(func=cmd_rig)

    p = sub.add_parser(
        "control",
        help="run the controller stack as a process that talks LCM to a rig",
        description="Run the controller stack (command, estimator, controller, "
        "supervisor) on the rig's status stream: each status_t is answered by a command_t. "
        "A watchdog starts the controlled stop when no status has come for "
        "hil.status_watchdog_samples sample periods and ends the run after "
        "hil.stale_exit_time more. docs/hardware_in_the_loop.md.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file or paper scenario name")
    p.add_argument("--lcm", metavar="URL", help=hil_help)
    _add_controller(p)
    _add_run_length(p)
    _add_set(p)
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: results/<name>_<controller>_control)",
    )
    p.set_defaults(func=cmd_control)

    p = sub.add_parser(
        "diagram",
        help="render the closed-loop diagram with Graphviz",
        description="Render the closed loop's Graphviz picture (default: "
        "diagrams/closed_loop.svg and .png).",
    )
    p.add_argument("--out", metavar="FILE", help="a .svg, .png or .dot file")
    p.add_argument(
        "--scenario", metavar="SCENARIO", help="scenario to build (default: the defaults, RNTC)"
    )
    p.add_argument("--max-depth", type=int, default=2, help="subsystem depth drawn (2)")
    p.set_defaults(func=cmd_diagram)

    p = sub.add_parser(
        "study",
        help="a robustness study: many runs of one scenario, each "
        "plant drawn from its uncertainty, under every controller, on Dask",
        description="Run a study file (see diagrams/robustness.yaml) on a "
        "Dask LocalCluster (one single-threaded worker per core) or on a "
        "running scheduler; rows are stored as they arrive (Parquet), and "
        "running the same command again finishes an interrupted study.",
    )
    p.add_argument("study", metavar="STUDY", help="study file (YAML)")
    p.add_argument(
        "--samples", type=_count, metavar="N", help="number of samples, instead of the file's"
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="the study's folder (default: "
        "results/studies/<name>); must be empty or this study's own",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running Dask scheduler, e.g. tcp://127.0.0.1:8786 (default: a LocalCluster)",
    )
    p.add_argument(
        "--workers",
        type=_count,
        metavar="N",
        help="LocalCluster worker processes (default: one per core)",
    )
    p.add_argument(
        "--write-sample",
        type=_index,
        nargs="+",
        metavar="K",
        help="only write the scenario file of sample K (one plain scenario that "
        "`simulate` runs) into DIR/samples/ and print its rerun command",
    )
    p.add_argument(
        "--calibrate",
        type=_count,
        metavar="N",
        help="also calibrate each sample in the twin with N poses (stewart-drake calibrate) "
        "and run it again after: the report compares before and after (docs/calibration.md)",
    )
    p.add_argument("--no-report", action="store_true", help="store the runs only")
    _add_figure_format(p)
    p.set_defaults(func=cmd_study)

    p = sub.add_parser(
        "export",
        help="write a run's logs as CSV, Parquet or MCAP, every column named with its unit",
        description="Export the logs of a run folder (as `simulate --out` writes; "
        "logs.npz and signals.json) with every column named and its unit "
        "(a CSV header reads `pose.x [m]`). A run written before runs described "
        "their signals is named by this version's table, with a note.",
    )
    p.add_argument("run", metavar="RUN", help="a run's folder (or its logs.npz)")
    p.add_argument(
        "--format",
        default="csv",
        metavar="FORMAT",
        help="csv (default), parquet (units in the field metadata) or mcap (Foxglove, "
        "PlotJuggler: one JSON channel per signal)",
    )
    p.add_argument("--out", metavar="FILE", help="output file (default: RUN/logs.<format>)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "calibrate",
        help="kinematic calibration in the twin: identify the joints and encoder offsets, "
        "write the calibrated scenario",
        description="Choose poses (D-optimal), drive the simulated platform through them "
        "under the scenario's closed loop, measure each with a laser tracker model (10 um, "
        "2 arc-seconds), identify the 36 joint coordinates and six encoder zero offsets "
        "and write DIR/calibrated.yaml (what the controllers and the estimator know "
        "replaced, the plant unchanged) with a report (docs/calibration.md).",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file or paper scenario name")
    p.add_argument(
        "--poses", type=_count, default=30, metavar="N", help="poses to measure (default 30)"
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: results/<scenario name>_calibration); new, empty or "
        "an earlier calibration's",
    )
    p.add_argument(
        "--design",
        choices=("d-optimal", "random"),
        default="d-optimal",
        help="how the poses are chosen among workspace candidates (default d-optimal)",
    )
    p.add_argument(
        "--pose-file",
        metavar="CSV",
        help="measure these poses instead (header x,y,z,roll,pitch,yaw; m, rad)",
    )
    p.add_argument(
        "--scale-errors", action="store_true", help="identify the encoders' scale errors too"
    )
    p.add_argument(
        "--seed", type=_index, default=0, help="candidates and instrument noise (default 0)"
    )
    p.add_argument(
        "--move-time", type=_positive, default=0.8, metavar="S", help="per move (0.8 s)"
    )
    p.add_argument(
        "--hold-time",
        type=_positive,
        default=0.8,
        metavar="S",
        help="per hold (0.8 s; its last half, at most 0.4 s, is averaged)",
    )
    _add_controller(p)
    _add_set(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser(
        "false-alarms",
        help="the supervisor's false-alarm matrix: library x controllers x friction x payload",
        description="Every scenario of the library under RNTC, NCFFC, PIDFFC and PID, on "
        "plants with the friction as identified, off (plant and feed-forward), off in the "
        "plant only, or +-25 %, without a payload or with an unknown 12 kg one, on the Dask "
        "runner: the faults the supervisor raised and whether each is a true alarm "
        "(docs/supervisor.md). Exit 1 on a false alarm.",
    )
    p.add_argument("--out", metavar="DIR", default="results/false_alarms", help="report folder")
    p.add_argument("--workers", type=_count, metavar="N", help="LocalCluster workers")
    p.add_argument("--duration", type=_positive, metavar="S", help="run length, s (default: 2)")
    p.add_argument(
        "--scenarios", nargs="+", metavar="NAME", help="library scenarios (default: all)"
    )
    p.set_defaults(func=cmd_false_alarms)

    p = sub.add_parser(
        "validate",
        help="load and check a scenario file only",
        description="Load and validate a scenario; print OK or the error.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file or paper scenario name")
    _add_controller(p)
    _add_run_length(p)
    _add_set(p)
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser(
        "workspace",
        help="the reachable workspace, cond(J) and force capability of a scenario's platform",
        description="Ranges along each axis from home, x-y slices at several heights and "
        "roll-pitch slices at several yaws (limited by the stroke, the joints' angle limits, "
        "leg-leg clearance and singularity), maps of cond(J) and of the payload: "
        "workspace.json and PNGs (docs/workspace.md).",
    )
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"scenario file or paper scenario name whose geometry is mapped (default: "
        f"{DEFAULT_SCENARIO})",
    )
    _add_set(p)
    p.add_argument(
        "--out", metavar="DIR", help="output folder (default: results/<name>_workspace)"
    )
    p.add_argument(
        "--points", type=_count, default=81, metavar="N", help="grid points per side (81)"
    )
    p.add_argument(
        "--heights",
        type=_numbers,
        metavar="MM,MM,...",
        help="heights of the x-y slices, mm from home (default: five across the heave range)",
    )
    p.add_argument(
        "--yaws",
        type=_numbers,
        metavar="DEG,...",
        help="yaws of the roll-pitch slices, deg (default: -1/2, 0, +1/2 of the yaw range)",
    )
    p.set_defaults(func=cmd_workspace)

    p = sub.add_parser(
        "trajectory",
        help="preview a scenario's command, its leg lengths and margins, before any run",
        description="The command's range, peak rate and acceleration per axis, the legs' "
        "shortest and longest lengths and the command's margins (stroke, joints, clearance, "
        "cond(J), force); with --plot also trajectory.png (docs/trajectories.md).",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file or paper scenario name")
    _add_run_length(p)
    _add_set(p)
    p.add_argument("--plot", action="store_true", help="also write trajectory.png into --out")
    p.add_argument(
        "--out", metavar="DIR", help="folder for --plot (default: results/<name>_trajectory)"
    )
    p.set_defaults(func=cmd_trajectory)

    p = sub.add_parser(
        "freqresp",
        help="closed-loop frequency responses per task axis and controller, on Dask",
        description="Per task axis and controller, a multisine of stated small amplitude "
        "on the reference and, in a second run, as a wrench on the plate, around the "
        "scenario's operating point (its command's pose at t = 0), the other axes held: "
        "reference -> pose, plate wrench -> pose (compliance) and true -> estimated pose, "
        "with coherence; bandwidth, resonance peak and phase at 1 Hz; JSON, CSV, report.md "
        "and a Bode figure per axis (docs/frequency_response.md).",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file or paper scenario name")
    p.add_argument(
        "--axes",
        type=_names,
        default=["x", "y", "z", "roll", "pitch", "yaw"],
        metavar="AXIS,...",
        help="task axes to excite (default: all six)",
    )
    p.add_argument(
        "--controllers",
        type=_names,
        default=list(PAPER_CONTROLLERS),
        metavar="NAME,...",
        help=f"controllers, of the paper's {', '.join(PAPER_CONTROLLERS)} (default: all "
        "four, the scenario's gains kept)",
    )
    p.add_argument(
        "--band", type=_band, metavar="LOW-HIGH", help="frequency band, Hz (default 0.3-150)"
    )
    p.add_argument(
        "--amplitude",
        type=_pair,
        metavar="MM,DEG",
        help="peak of the reference multisine: mm on x, y, z and deg on roll, pitch, yaw "
        "(default 5,1.5; a small signal: a larger peak is refused, naming the range)",
    )
    p.add_argument(
        "--wrench-amplitude",
        type=_pair,
        metavar="N,NM",
        help="peak of the wrench on the plate: N on x, y, z and N m on roll, pitch, yaw "
        "(default 100,10; refused above its range, as --amplitude)",
    )
    p.add_argument(
        "--lines", type=_count, metavar="N", help="excited lines requested in the band (30)"
    )
    p.add_argument(
        "--period",
        type=_positive,
        metavar="S",
        help="multisine period, s: a whole number of 3 ms samples; its inverse is the line "
        "spacing (default 3)",
    )
    p.add_argument(
        "--realizations",
        type=_count,
        metavar="N",
        help="multisines of independent random phases per run, pooled (default 4)",
    )
    p.add_argument(
        "--coherence",
        type=_positive,
        metavar="C",
        help="coherence threshold of the lines the metrics use, in (0, 1) (default 0.99)",
    )
    p.add_argument(
        "--operating-point",
        type=_numbers,
        metavar="X,Y,Z,ROLL,PITCH,YAW",
        help="offset from home, mm and deg (default: the command's pose at t = 0)",
    )
    p.add_argument(
        "--workers",
        type=_count,
        metavar="N",
        help="LocalCluster worker processes (default: one per core)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running Dask scheduler, e.g. tcp://127.0.0.1:8786 (default: a LocalCluster)",
    )
    _add_set(p)
    _add_figure_format(p)
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<name>_freqresp)")
    p.set_defaults(func=cmd_freqresp)
    return parser


def main(argv=None) -> int:
    from stewart_drake.framework.stopping import sigterm_interrupts

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with sigterm_interrupts():  # SIGTERM stops a run as Ctrl-C does
            return args.func(args)
    except (ConfigurationError, OSError, yaml.YAMLError) as error:
        message = " ".join(str(error).split())
        sys.stderr.write(f"{PROG}: error: {message}\n")
        return USER_ERROR
    except KeyboardInterrupt as error:
        detail = str(error) if type(error) is not KeyboardInterrupt else ""
        sys.stderr.write(f"{PROG}: interrupted" + (f": {detail}" if detail else "") + "\n")
        return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
