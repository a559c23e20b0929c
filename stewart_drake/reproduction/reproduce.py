"""The reproduction job (docs/paper.md, "Experiments"): every experiment of the paper's
Sec. 4 with its four controllers, run in parallel on the Dask runner
(:mod:`stewart_drake.experiments.batch`), then the figures (Figs. 5-14), ``report.json``
and ``report.md``.

Runs: ``single_axis_roll`` (roll 5 deg / 0.5 Hz, Figs. 8-10), ``four_axis`` (Figs. 11-13)
and, beyond the paper, ``four_axis_payload`` (the same command with a payload that only the
plant knows), each under RNTC, NCFFC, PIDFFC and PID, plus ``EXTENSION_RUNS`` (the
payload run under RNTC with a task-space integral term; the four-axis run under RNTC and
NCFFC with a nominal model that includes the legs and rotors). The checks reuse them where the
paper's command is the same: Fig. 5 (estimator) = four-axis RNTC, Fig. 6 (rate gyro) =
single-axis-roll RNTC, Fig. 7 (PID vs PIDFFC) = single-axis-roll PID and PIDFFC.

Everything is validated before anything is written. The job runs in a temporary folder
beside ``<out>`` (each run saved into ``runs/<experiment>_<controller>/``; a failed or
diverged run still leaves its logs and its status), which takes ``<out>``'s name once the
report is written: ``<out>`` holds one job's runs and the report of exactly those runs.
Stopped (Ctrl-C or SIGTERM), the job asks its runs to stop (each running one saves its run
as ``interrupted``; those not started do not start), reports the runs it made, marked
``interrupted``, closes its workers and keeps the results it replaces in
``<out>/previous/`` (see :mod:`stewart_drake.experiments.results`).
"""

import copy
import json
import os
import shutil
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stewart_drake.digital.commands import trajectory
from stewart_drake.digital.gains import PAPER_CONTROLLERS
from stewart_drake.experiments.batch import StopRequest, dask_client, run_tasks
from stewart_drake.experiments.figure_files import check_figure_format
from stewart_drake.experiments.metrics import tracking_error
from stewart_drake.experiments.results import (
    folder_lock,
    publish,
    remove_leftovers,
    staging_folder,
    write_atomically,
)
from stewart_drake.experiments.runner import check_output_dir, run_scenario
from stewart_drake.experiments.scenarios import Scenario, load_paper_scenario
from stewart_drake.framework.errors import require
from stewart_drake.framework.stopping import signals_deferred
from stewart_drake.mechanism.kinematics import inverse_kinematics
from stewart_drake.mechanism.rotations import body_angular_velocity
from stewart_drake.reproduction import figures, report

EXPERIMENTS = ("single_axis_roll", "four_axis", "four_axis_payload")
#: Beyond the paper: (scenario file, controller) runs that only one controller makes sense
#: for; the scenario file sets that controller's extra gains.
EXTENSION_RUNS = (
    ("four_axis_payload_integral", "RNTC"),
    ("four_axis_legs_model", "RNTC"),
    ("four_axis_legs_model", "NCFFC"),
)
#: The run whose Meshcat animation is saved as a self-contained replay.html.
HTML_REPLAY_RUN = ("four_axis", "RNTC")
DEFAULT_OUT = Path("results") / "reproduce"


def apply_overrides(
    scenario: Scenario,
    controller: str | None = None,
    duration: float | None = None,
    metrics_start: float | None = None,
) -> Scenario:
    """A validated copy of ``scenario`` with another controller kind (its gains kept), run
    length or start of the metrics window (s)."""
    scenario = copy.deepcopy(scenario)
    if controller is not None:
        scenario.controller.kind = controller
    if duration is not None:
        scenario.duration = float(duration)
    if metrics_start is not None:
        scenario.logging.metrics_start = float(metrics_start)
    scenario.validate()
    return scenario


@dataclass(frozen=True)
class RunSpec:
    """One run of the reproduction job: a paper scenario file under one controller."""

    experiment: str
    controller: str
    duration: float | None = None
    metrics_start: float | None = None
    html_replay: bool = False
    overrides: tuple = ()  # KEY=VALUE strings (stewart_drake.experiments.overrides), for every run

    @property
    def key(self) -> str:
        return f"{self.experiment}_{self.controller}"

    def scenario(self) -> Scenario:
        """The paper scenario with the run's overrides, its controller kind (gains kept) and
        run length applied, then validated."""
        items = [*self.overrides, f"controller.kind={self.controller}"]
        items += [f"duration={self.duration}"] if self.duration is not None else []
        items += (
            [f"logging.metrics_start={self.metrics_start}"]
            if self.metrics_start is not None
            else []
        )
        return load_paper_scenario(self.experiment, items)


@dataclass
class RunOutcome:
    """What a worker sends back: the run's status, summary and logs (picklable)."""

    spec: RunSpec
    status: str
    message: str
    summary: dict
    logs: dict
    out_dir: str = ""

    @property
    def ok(self) -> bool:
        """Completed and within the scenario's bounds (verdict.py)."""
        return self.status == "completed" and self.summary.get("bounds", {}).get(
            "within_bounds", True
        )


@dataclass
class Reproduction:
    """The reproduction job's products."""

    out_dir: Path
    outcomes: dict  # (experiment, controller) -> RunOutcome
    figures: list[Path]
    report: dict
    wall_time: float
    failed: list = field(default_factory=list)

    interrupted: bool = False

    @property
    def ok(self) -> bool:
        return not self.failed and not self.interrupted


class Interrupted(KeyboardInterrupt):
    """The reproduction job was stopped; ``reproduction`` is what it saved (its runs so far)."""

    def __init__(self, message: str, reproduction: "Reproduction | None" = None):
        super().__init__(message)
        self.reproduction = reproduction


def plan(
    duration: float | None = None,
    metrics_start: float | None = None,
    html_replay: bool = True,
    overrides: tuple = (),
) -> list[RunSpec]:
    """Every run of the reproduction job: the experiments (last first) under each controller, then
    the extension runs."""
    pairs = [(e, c) for e in reversed(EXPERIMENTS) for c in PAPER_CONTROLLERS]
    return [
        RunSpec(
            e,
            c,
            duration,
            metrics_start,
            html_replay and (e, c) == HTML_REPLAY_RUN,
            tuple(overrides),
        )
        for e, c in pairs + list(EXTENSION_RUNS)
    ]


def run_one(spec: RunSpec, runs_dir, stop: StopRequest | None = None) -> RunOutcome | None:
    """Build the diagram in this process, simulate, save the run; never raises for a run
    that goes wrong (its status says so). The run's logs stay on disk (the job reads them
    back). ``stop``: the job's stop request (None when it was asked to stop before this
    run started; ``interrupted`` when during it, with what it logged saved)."""
    stop = StopRequest(None) if stop is None else stop
    if stop.requested():
        return None
    out_dir = Path(runs_dir) / spec.key
    try:
        result = run_scenario(
            spec.scenario(), out_dir, html_replay=spec.html_replay, progress=stop.check
        )
    except (Exception, SystemExit) as error:  # noqa: BLE001 - the job goes on (pydrake
        # reports some failures as SystemExit); the report shows it
        text = " ".join(str(error).split()) or type(error).__name__
        return RunOutcome(
            spec,
            "failed",
            f"{type(error).__name__}: {text}",
            {"status": "failed", "traceback": traceback.format_exc()},
            {},
        )
    return RunOutcome(spec, result.status, result.message, result.summary, {}, str(result.out_dir))


def _load_logs(outcome: RunOutcome) -> RunOutcome:
    path = Path(outcome.out_dir) / "logs.npz" if outcome.out_dir else None
    if not outcome.logs and path is not None and path.is_file():
        with np.load(path) as data:
            outcome.logs = {k: data[k] for k in data.files}
    return outcome


def run_all(specs: list[RunSpec], runs_dir, jobs: int, on_run_done=None) -> list[RunOutcome]:
    """Run ``specs`` on a LocalCluster of ``jobs`` worker processes (each builds its own
    diagrams; pydrake and the kernels loaded once per worker), in the order they finish;
    ``on_run_done(done, total, outcome)`` after each. Returns the outcomes in the order of
    ``specs``.

    On KeyboardInterrupt (Ctrl-C, SIGTERM) the runs are asked to stop (each running one
    saves its run as ``interrupted``) and :class:`Interrupted` is raised with the outcomes
    of the runs made so far in ``error.outcomes``; the workers are gone when it is."""
    outcomes = {}

    def done(args, outcome):
        if outcome is None:  # asked to stop before it started
            return
        outcomes[outcome.spec.key] = _load_logs(outcome)
        if on_run_done is not None:
            on_run_done(len(outcomes), len(specs), outcome)

    def failed(args, error):
        spec = args[0]
        done(
            args,
            RunOutcome(
                spec,
                "failed",
                f"its worker failed: {type(error).__name__}: {' '.join(str(error).split())}",
                {"status": "failed"},
                {},
            ),
        )

    tasks = [(spec.key, (spec, str(runs_dir))) for spec in specs]
    try:
        with dask_client(workers=jobs) as client:
            run_tasks(client, run_one, tasks, done, failed, f"reproduce-{uuid.uuid4().hex[:8]}")
    except KeyboardInterrupt:
        error = Interrupted("stopped by a signal")
        error.outcomes = [outcomes[s.key] for s in specs if s.key in outcomes]
        raise error from None
    finally:
        for spec in specs:  # a run killed mid-save leaves its temporaries
            remove_leftovers(Path(runs_dir) / spec.key)
    return [outcomes[s.key] for s in specs if s.key in outcomes]


def _window(logs: dict, scenario: Scenario) -> np.ndarray:
    return logs["time"] >= scenario.logging.metrics_start


def checks(outcomes: dict, scenarios: dict) -> dict:
    """The numbers of Figs. 5-7 that summaries do not hold as such."""
    out = {}
    run = outcomes.get(("four_axis", "RNTC"))
    if run is not None and run.summary.get("samples"):
        ik = run.summary["ik_of_estimate_vs_measured"]
        out["estimator_check"] = {
            "figure": 5,
            "source_run": "four_axis/RNTC",
            "max_percent_of_home_length": ik["max_percent_of_home_length"],
            "max_mm": ik["max_mm"],
            "paper_limit_percent": report.PAPER_FIG5_LIMIT_PERCENT,
        }
    run = outcomes.get(("single_axis_roll", "RNTC"))
    if run is not None and run.summary.get("samples"):
        window = _window(run.logs, scenarios[run.spec.key])
        peak = float(np.degrees(np.max(np.abs(run.logs["gyro"][window, 0]))))
        out["angular_rate_check"] = {
            "figure": 6,
            "source_run": "single_axis_roll/RNTC",
            "error_deg_s": run.summary["angular_rate_vs_gyro_deg_s"],
            "peak_gyro_roll_rate_deg_s": peak,
        }
    pid, ffc = (outcomes.get(("single_axis_roll", c)) for c in ("PID", "PIDFFC"))
    if (
        pid is not None
        and ffc is not None
        and pid.summary.get("samples")
        and ffc.summary.get("samples")
    ):
        out["pid_vs_pidffc"] = {
            "figure": 7,
            "source_runs": ["single_axis_roll/PID", "single_axis_roll/PIDFFC"],
            **{
                c: {
                    "max_translation_mm": r.summary["max_translation_mm"],
                    "max_rotation_deg": r.summary["max_rotation_deg"],
                    "max_roll_deg": r.summary["tracking"]["roll"]["max"],
                    "rms_roll_deg": r.summary["tracking"]["roll"]["rms"],
                }
                for c, r in (("PID", pid), ("PIDFFC", ffc))
            },
        }
    return out


#: Figs. 8-13: (experiment, controller) -> (file name without its format, title).
ERROR_FIGURES = {
    ("single_axis_roll", "PIDFFC"): ("fig08_roll_PIDFFC", "Fig. 8"),
    ("single_axis_roll", "NCFFC"): ("fig09_roll_NCFFC", "Fig. 9"),
    ("single_axis_roll", "RNTC"): ("fig10_roll_RNTC", "Fig. 10"),
    ("four_axis", "PIDFFC"): ("fig11_four_axis_PIDFFC", "Fig. 11"),
    ("four_axis", "NCFFC"): ("fig12_four_axis_NCFFC", "Fig. 12"),
    ("four_axis", "RNTC"): ("fig13_four_axis_RNTC", "Fig. 13"),
}
COMMAND_TEXT = {
    "single_axis_roll": "roll 5 deg / 0.5 Hz",
    "four_axis": "roll 2/1, pitch 5/0.5, yaw 2.5/1 (deg/Hz), heave 5 mm/0.5 Hz",
}


def draw_figures(outcomes: dict, scenarios: dict, out_dir: Path, fmt: str = "png") -> list[Path]:
    """Figs. 5-13 and the bar chart of max errors, as ``fmt`` (png, svg, pdf); a run
    without logs is skipped."""
    drawn = []

    def usable(key):
        run = outcomes.get(key)
        return run if run is not None and len(run.logs.get("time", ())) > 1 else None

    def errors_of(run):
        return tracking_error(
            run.logs, trajectory(scenarios[run.spec.key].command, scenarios[run.spec.key].geometry)
        )

    if run := usable(("four_axis", "RNTC")):
        s = scenarios[run.spec.key]
        drawn.append(
            figures.length_errors(
                run.logs["time"],
                inverse_kinematics(s.geometry, run.logs["q_hat"]),
                run.logs["measured_lengths"],
                s.geometry.home_length,
                "Fig. 5: IK of the estimated pose - measured lengths (four-axis, RNTC)",
                out_dir / f"fig05_estimator_check.{fmt}",
                s.logging.metrics_start,
                report.PAPER_FIG5_LIMIT_PERCENT,
            )
        )
    if run := usable(("single_axis_roll", "RNTC")):
        s = scenarios[run.spec.key]
        drawn.append(
            figures.rate_check(
                run.logs["time"],
                body_angular_velocity(run.logs["q_hat"][:, 3:], run.logs["qdot_hat"][:, 3:]),
                run.logs["gyro"],
                "Fig. 6: estimated roll rate vs rate gyro (roll 5 deg / 0.5 Hz)",
                out_dir / f"fig06_angular_rate_check.{fmt}",
                0,
                s.logging.metrics_start,
            )
        )
    pair = [usable(("single_axis_roll", c)) for c in ("PID", "PIDFFC")]
    if all(pair):
        drawn.append(
            figures.six_dof_errors(
                pair[0].logs["time"],
                {r.spec.controller: errors_of(r) for r in pair},
                "Fig. 7: PID vs PIDFFC under roll 5 deg / 0.5 Hz",
                out_dir / f"fig07_pid_vs_pidffc.{fmt}",
                scenarios[pair[0].spec.key].logging.metrics_start,
            )
        )
    for key, (name, label) in ERROR_FIGURES.items():
        if run := usable(key):
            drawn.append(
                figures.six_dof_errors(
                    run.logs["time"],
                    {key[1]: errors_of(run)},
                    f"{label}: 6 DOF errors, {key[1]}, {COMMAND_TEXT[key[0]]}",
                    out_dir / f"{name}.{fmt}",
                    scenarios[run.spec.key].logging.metrics_start,
                )
            )
    table = {
        e: {
            c: tuple(
                _value(outcomes.get((e, c)), m) for m in ("max_translation_mm", "max_rotation_deg")
            )
            for c in PAPER_CONTROLLERS
        }
        for e in EXPERIMENTS
    }
    drawn.append(
        figures.max_error_bars(
            table, out_dir / f"fig14_max_errors.{fmt}", report.paper_bounds(), report.TITLES
        )
    )
    return drawn


def _value(run: RunOutcome | None, key: str) -> float:
    value = None if run is None else run.summary.get(key)
    return float("nan") if value is None else float(value)


def reproduce(
    out_dir=DEFAULT_OUT,
    *,
    jobs: int | None = None,
    duration: float | None = None,
    metrics_start: float | None = None,
    html_replay: bool = True,
    on_run_done=None,
    overrides: tuple = (),
    figure_format: str = "png",
) -> Reproduction:
    """Run the reproduction job into ``out_dir`` (see the module docstring), its figures
    drawn as ``figure_format`` (png, svg or pdf). Raises ConfigurationError before writing
    anything if an override, the format or ``out_dir`` is invalid, and
    :class:`Interrupted` (a KeyboardInterrupt) once the partial job is saved."""
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    require(isinstance(jobs, int) and jobs >= 1, "--jobs", jobs, "an integer >= 1")
    fmt = check_figure_format(figure_format)
    specs = plan(duration, metrics_start, html_replay, overrides)
    scenarios = {spec.key: spec.scenario() for spec in specs}  # validate every run first
    out_dir = check_output_dir(out_dir)
    with folder_lock(out_dir):
        staged = staging_folder(out_dir)
        try:
            return _reproduce_into(staged, out_dir, specs, scenarios, jobs, on_run_done, fmt)
        finally:
            shutil.rmtree(staged, ignore_errors=True)  # gone once published


def _reproduce_into(
    staged: Path, out_dir: Path, specs, scenarios, jobs: int, on_run_done, fmt: str = "png"
) -> Reproduction:
    start = time.perf_counter()
    stop = None
    try:
        results = run_all(specs, staged / "runs", min(jobs, len(specs)), on_run_done)
    except Interrupted as error:
        stop, results = error, error.outcomes
    with signals_deferred(discard=stop is not None):  # the report and the move, whole
        wall = time.perf_counter() - start
        outcomes = {(r.spec.experiment, r.spec.controller): r for r in results}
        data, drawn = _write_report(staged, outcomes, scenarios, jobs, wall, stop, fmt)
        publish(staged, out_dir, interrupted=stop is not None)
    for r in results:  # where the runs are now
        if r.out_dir:
            r.out_dir = str(out_dir / "runs" / Path(r.out_dir).name)
    failed = [
        f"{r.spec.key}: {r.status} ({r.message})"
        for r in results
        if not r.ok and r.status != "interrupted"
    ]
    done = Reproduction(
        out_dir,
        outcomes,
        [out_dir / p.name for p in drawn],
        data,
        wall,
        failed,
        interrupted=stop is not None,
    )
    if stop is not None:
        kept = " (the results it replaced: previous/)" if (out_dir / "previous").is_dir() else ""
        saved = sum(1 for r in results if r.out_dir)
        raise Interrupted(
            f"{saved} of {len(specs)} runs saved in {out_dir} (the report, "
            f"marked interrupted, lists the {len(results)} started){kept}",
            done,
        )
    return done


def _report_settings(outcomes: dict, scenarios: dict, jobs: int, wall: float) -> dict:
    """The settings the report states: durations and metric windows of the runs made (of
    every planned run when none was made), jobs, wall time, payload mass."""
    made = {r.spec.key for r in outcomes.values()} & set(scenarios) or set(scenarios)
    return {
        "duration_s": {k: s.duration for k, s in scenarios.items() if k in made},
        "metrics_start_s": {k: s.logging.metrics_start for k, s in scenarios.items() if k in made},
        "jobs": jobs,
        "runs_wall_time_s": wall,
        "payload_mass_kg": scenarios["four_axis_payload_RNTC"].plant.payload_mass,
    }


def _summaries(outcomes: dict, out_dir: Path) -> dict:
    """``{experiment: {controller: summary with status, message, run_dir}}`` in the
    report's order (the paper's experiments, then the extensions; controllers as listed)."""
    summaries = {}
    order = EXPERIMENTS + tuple(e for e, _ in EXTENSION_RUNS)
    for (e, c), outcome in sorted(
        outcomes.items(),
        key=lambda item: (order.index(item[0][0]), PAPER_CONTROLLERS.index(item[0][1])),
    ):
        summaries.setdefault(e, {})[c] = dict(
            outcome.summary,
            status=outcome.status,
            message=outcome.message,
            run_dir=os.path.relpath(outcome.out_dir or out_dir / "runs" / f"{e}_{c}", out_dir),
        )
    return summaries


def _write_report(
    out_dir: Path,
    outcomes: dict,
    scenarios: dict,
    jobs: int,
    wall: float,
    stop: "Interrupted | None",
    fmt: str = "png",
):
    """Figures, report.json and report.md of the runs in ``outcomes`` (only those)."""
    drawn = draw_figures(outcomes, scenarios, out_dir, fmt)
    controller_configs = {
        kind: scenarios[f"four_axis_{kind}"].controller for kind in PAPER_CONTROLLERS
    }
    data = report.build(
        _summaries(outcomes, out_dir),
        checks(outcomes, scenarios),
        controller_configs,
        _report_settings(outcomes, scenarios, jobs, wall),
        [p.name for p in drawn],
    )
    if (out_dir / "runs" / "four_axis_RNTC" / "replay.html").is_file():
        data["html_replay"] = "runs/four_axis_RNTC/replay.html"
    data["status"] = "interrupted" if stop is not None else "completed"
    text = report.markdown(data)
    if stop is not None:
        planned = len(scenarios)
        data["interrupted"] = (
            f"the job was stopped ({stop}): {len(outcomes)} of {planned} "
            "runs were started; this report describes only those"
        )
        text = f"**Interrupted**: {data['interrupted']}.\n\n" + text
    data["files"] = sorted(["report.json", "report.md"] + [p.name for p in drawn])
    write_atomically(out_dir / "report.json", json.dumps(data, indent=2, default=float) + "\n")
    write_atomically(out_dir / "report.md", text)
    return data, drawn
