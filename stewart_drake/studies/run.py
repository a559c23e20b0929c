"""``run_study``: the one entry point of a study: load and check it, open its
store, draw the samples, run what is missing on Dask, compact the store, write the report."""

from __future__ import annotations

import contextlib
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from stewart_drake.experiments.batch import dask_client, run_tasks
from stewart_drake.experiments.figure_files import check_figure_format
from stewart_drake.studies.execution import failed_row, run_row, study_tasks
from stewart_drake.studies.sampling import draw_sample, draw_samples
from stewart_drake.studies.spec import Study, load_study
from stewart_drake.studies.store import ResultStore, write_text


@dataclass
class StudyResult:
    """What a call of :func:`run_study` did."""

    study: Study = field(repr=False)
    out_dir: Path
    runs_total: int  # (sample, controller) pairs of the study
    runs_done_before: int  # found in the store when it started
    runs_new: int  # run by this call
    wall_time_s: float
    statuses: dict = field(default_factory=dict)  # status -> count, over the whole store
    report: dict | None = None
    # a calibration study's comparison before / after (studies/calibration_report.py)
    calibration: dict | None = None


def default_out_dir(study: Study) -> Path:
    return Path("results") / "studies" / study.config.name


def run_study(
    study,
    out_dir=None,
    *,
    samples: int | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress=None,
    report: bool = True,
    client=None,
    figure_format: str = "png",
) -> StudyResult:
    """Run ``study`` (a :class:`.spec.Study`, or the path of a study file) into ``out_dir``.

    ``samples`` overrides the study's count; ``scheduler`` is the address of a running
    Dask scheduler (default: a LocalCluster of ``workers`` single-threaded processes, one
    per core); ``client``, an existing ``distributed.Client``, is used as it is.
    ``progress(done, total, row)`` is called after each run is stored; the report's
    figures are drawn as ``figure_format`` (png, svg or pdf). Everything is
    checked before any run (ConfigurationError). Interrupted (KeyboardInterrupt), the store
    keeps every finished run and a new call with the same ``out_dir`` runs only the rest.
    """
    if not isinstance(study, Study):
        study = load_study(study, samples=samples)
    elif samples is not None:
        study.config.samples = samples
        study.config.validate()
    check_figure_format(figure_format)
    drawn = draw_samples(study)  # every sample checked before anything is written
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir(study)
    if study.calibration is not None:
        return _run_calibration_study(
            study, drawn, out_dir, scheduler, workers, progress, report, client
        )
    store = ResultStore(out_dir, study)
    done = store.done_pairs()
    controllers = study.config.controllers
    tasks = []
    for s in drawn:  # one YAML text per sample, shared by its controllers' runs
        missing = [c for c in controllers if (s.index, c) not in done]
        text = s.scenario_text() if missing else ""
        tasks += [(text, s.index, c, s.parameters) for c in missing]
    total = len(drawn) * len(controllers)
    before = total - len(tasks)
    start = time.perf_counter()
    count = [before]

    def on_row(row):
        if row is None or row["status"] == "interrupted":
            return  # a run the stop cut short: the next call runs it again
        store.append([row])
        count[0] += 1
        if progress is not None:
            progress(count[0], total, row)

    if tasks:
        prefix = f"{study.config.name}-{study.fingerprint}-{uuid.uuid4().hex[:8]}"
        with (
            contextlib.nullcontext(client)
            if client is not None
            else dask_client(scheduler, workers) as active
        ):
            run_tasks(
                active,
                run_row,
                study_tasks(tasks),
                lambda args, row: on_row(row),
                lambda args, error: on_row(failed_row(args, error)),
                prefix,
            )
    store.compact()
    table = store.read()
    statuses = {}
    for status in table.column("status").to_pylist():
        statuses[status] = statuses.get(status, 0) + 1
    result = StudyResult(
        study, out_dir, total, before, len(tasks), time.perf_counter() - start, statuses
    )
    if report:  # matplotlib only when a report is drawn
        from stewart_drake.studies.report import write_report

        result.report = write_report(out_dir, study=study, figure_format=figure_format)
    return result


def _run_calibration_study(study, drawn, out_dir, scheduler, workers, progress, report, client):
    from stewart_drake.studies.calibration import CALIBRATED, run_calibration_study

    start = time.perf_counter()
    counts = run_calibration_study(
        study,
        drawn,
        out_dir,
        scheduler=scheduler,
        workers=workers,
        progress=progress,
        client=client,
    )
    result = StudyResult(
        study,
        out_dir,
        counts["runs_total"],
        counts["runs_done_before"],
        counts["runs_new"],
        time.perf_counter() - start,
        counts["statuses"],
    )
    if report:
        from stewart_drake.studies.calibration import calibrated_study
        from stewart_drake.studies.calibration_report import write_calibration_report
        from stewart_drake.studies.report import write_report

        result.report = write_report(out_dir, study=study)
        write_report(out_dir / CALIBRATED, study=calibrated_study(study))
        result.calibration = write_calibration_report(out_dir)
    return result


def write_sample_files(study: Study, out_dir, indices) -> list[tuple[Path, str]]:
    """Write the scenario file of each sample of ``indices`` into ``out_dir/samples/``
    (the study's folder, created or checked like the store); returns ``(path, the command
    that reruns it)`` for each."""
    out_dir = Path(out_dir)
    ResultStore(out_dir, study)  # refuses a folder that is not this study's
    folder = out_dir / "samples"
    folder.mkdir(exist_ok=True)
    written = []
    for k in indices:
        sample = draw_sample(study, k)
        sample.scenario.validate()
        path = folder / f"sample_{k:05d}.yaml"
        controller = study.config.controllers[0]
        write_text(
            path,
            f"# Sample {k} of study {study.config.name!r} (seed "
            f"{study.config.seed}), uncertainty resolved: {sample.parameters}\n".replace(
                ", '", ",\n#   '"
            )
            + sample.scenario_text(controller),
        )
        written.append((path, f"stewart-drake simulate {path} --controller {controller}"))
    return written
