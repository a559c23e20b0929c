"""Calibration studies (docs/calibration.md, "What calibration buys"): every sample of a study
run as it is, then calibrated in the twin (:func:`stewart_drake.experiments.calibration
.calibrate`, on the sample's own plant, under the base scenario's controller) and run again
under every controller with what the calibration found.

The study's folder holds:

* the study's own store (the runs before calibration: the same store as the study's without
  calibration, so a study run earlier can be calibrated later and keeps its runs);
* ``calibrated/``: the store of the runs after calibration (its fingerprint includes the
  calibration's settings) and ``calibrated/calibrations/``, per sample its calibrated
  scenario (``sample_KKKKK.yaml``) and its calibration's report (``sample_KKKKK.json``);
* ``calibration.md``, ``calibration.json``, ``calibration_*.png``: the comparison
  (:mod:`.calibration_report`), besides each store's own report.

Each calibration and each run is one Dask task; the runs after calibration of a sample
wait for its calibration (two rounds). Interrupted, the same command runs only what is
missing; a sample whose calibration failed has its runs after calibration stored as failed.
"""

from __future__ import annotations

import contextlib
import copy
import json
import time
import uuid
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from stewart_drake.experiments.batch import StopRequest, dask_client, run_tasks
from stewart_drake.experiments.calibration import (
    CalibrationRunError,
    CalibrationSettings,
    calibrate,
)
from stewart_drake.experiments.scenarios import dump_scenario, load_scenario
from stewart_drake.studies.execution import PARAMETER_PREFIX, failed_row, run_row
from stewart_drake.studies.spec import Study
from stewart_drake.studies.store import ResultStore, write_text

CALIBRATED = "calibrated"
CALIBRATIONS = "calibrations"
VARIANT = "calibrated"


def calibrated_study(study: Study) -> Study:
    """The study of the runs after calibration: its own name and fingerprint."""
    config = copy.deepcopy(study.config)
    config.name = f"{study.config.name}_{VARIANT}"
    return Study(config, study.scenario, study.source, study.calibration, VARIANT)


def sample_settings(study: Study, index: int) -> CalibrationSettings:
    """The calibration of sample ``index``: the study's settings, its own instrument noise
    (drawn from the study's seed and the sample); the same candidates and design for all."""
    settings = copy.deepcopy(study.calibration)
    settings.instrument_seed = int(
        np.random.SeedSequence([study.config.seed, index, 1]).generate_state(1)[0]
    )
    return settings


def calibrate_sample(
    scenario_text: str, sample: int, settings_text: str, stop: StopRequest | None = None
) -> dict | None:
    """Calibrate one sample in this process (a worker): ``{sample, status, message,
    calibrated (the calibrated scenario's YAML), report, wall_time_s}``; never raises for
    a bad calibration (its status says); None if the study was stopped before it began."""
    stop = StopRequest(None) if stop is None else stop
    if stop.requested():
        return None
    start = time.perf_counter()
    out = {"sample": sample, "status": "completed", "message": ""}
    try:
        settings = yaml_load_typed(schema=CalibrationSettings, data=settings_text)
        outcome = calibrate(load_scenario(text=scenario_text), settings, progress=stop.check)
        out.update(calibrated=dump_scenario(outcome.calibrated), report=outcome.report)
    except CalibrationRunError as error:
        out.update(status=error.status, message=str(error))
    except Exception as error:  # noqa: BLE001 - a sample's failure is a record, not a crash
        out.update(
            status="failed", message=f"{type(error).__name__}: {' '.join(str(error).split())}"
        )
    out["wall_time_s"] = time.perf_counter() - start
    return out


def study_task(kind: str, *args, stop: StopRequest | None = None):
    """One task of a calibration study: ``("calibrate", ...)`` -> :func:`calibrate_sample`,
    ``("run", ...)`` -> :func:`.execution.run_row` (the phase, last, is the caller's)."""
    if kind == "calibrate":
        return calibrate_sample(*args, stop=stop)
    return run_row(*args[:4], stop=stop)


class CalibrationRecords:
    """Per sample, its calibration as stored in ``folder`` (YAML and JSON, renamed into
    place as they arrive)."""

    def __init__(self, folder: Path):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)

    def _json(self, sample: int) -> Path:
        return self.folder / f"sample_{sample:05d}.json"

    def get(self, sample: int) -> dict | None:
        try:
            record = json.loads(self._json(sample).read_text())
        except (OSError, ValueError):
            return None
        if record.get("status") == "completed":
            path = self.folder / f"sample_{sample:05d}.yaml"
            if not path.is_file():
                return None
            record["calibrated"] = path.read_text()
        return record

    def put(self, record: dict) -> None:
        record = dict(record)
        text = record.pop("calibrated", None)
        if text is not None:
            write_text(self.folder / f"sample_{record['sample']:05d}.yaml", text)
        write_text(self._json(record["sample"]), json.dumps(record, indent=2) + "\n")

    def all(self) -> dict[int, dict]:
        out = {}
        for path in sorted(self.folder.glob("sample_*.json")):
            record = self.get(int(path.stem.split("_")[1]))
            if record is not None:
                out[record["sample"]] = record
        return out


class _CalibrationStudyRun:
    """The bookkeeping of one call of :func:`run_calibration_study`."""

    def __init__(self, study: Study, drawn, out_dir: Path, progress):
        self.study, self.drawn, self.progress = study, drawn, progress
        self.stores = {
            "before": ResultStore(out_dir, study),
            "after": ResultStore(out_dir / CALIBRATED, calibrated_study(study)),
        }
        self.records = CalibrationRecords(out_dir / CALIBRATED / CALIBRATIONS)
        self.done = {phase: store.done_pairs() for phase, store in self.stores.items()}
        self.controllers = study.config.controllers
        self.total = 2 * len(drawn) * len(self.controllers)
        self.done_before = sum(len(d) for d in self.done.values())
        self.count, self.runs, self.calibrations = self.done_before, 0, 0

    def missing(self, phase: str, sample) -> list[str]:
        return [c for c in self.controllers if (sample.index, c) not in self.done[phase]]

    def store_row(self, phase: str, row) -> None:
        if row is None or row["status"] == "interrupted":
            return  # cut short by a stop: the next call runs it again
        self.stores[phase].append([row])
        self.count += 1
        self.runs += 1
        if self.progress is not None:
            self.progress(self.count, self.total, row)

    def store_calibration(self, record) -> None:
        if record is None or record["status"] == "interrupted":
            return
        self.records.put(record)
        self.calibrations += 1
        if self.progress is not None:
            row = {"sample": record["sample"], "controller": "calibration"}
            self.progress(self.count, self.total, dict(row, status=record["status"]))

    def on_done(self, args, result) -> None:
        if args[0] == "calibrate":
            self.store_calibration(result)
        else:
            self.store_row(args[-1], result)

    def on_failed(self, args, error) -> None:
        if args[0] == "calibrate":
            message = f"{type(error).__name__}: {error}"
            self.store_calibration({"sample": args[2], "status": "failed", "message": message})
        else:
            self.store_row(args[-1], failed_row(args[1:5], error))

    def first_round(self) -> list:
        """The missing calibrations and the missing runs before calibration."""
        tasks = []
        for s in self.drawn:
            missing, calibrated = self.missing("before", s), self.records.get(s.index) is not None
            text = s.scenario_text() if missing or not calibrated else ""
            if not calibrated:
                settings = yaml_dump_typed(sample_settings(self.study, s.index))
                tasks.append((f"{s.index}-calibrate", ("calibrate", text, s.index, settings)))
            tasks += [
                (f"{s.index}-{c}", ("run", text, s.index, c, s.parameters, "before"))
                for c in missing
            ]
        return tasks

    def second_round(self) -> list:
        """The missing runs after calibration; a sample whose calibration failed has them
        stored as failed at once."""
        tasks = []
        for s in self.drawn:
            missing, record = self.missing("after", s), self.records.get(s.index)
            if not missing or record is None:
                continue
            if record["status"] == "completed":
                text = record["calibrated"]
                tasks += [
                    (f"{s.index}-{c}-after", ("run", text, s.index, c, s.parameters, "after"))
                    for c in missing
                ]
                continue
            for c in missing:
                row = {"sample": s.index, "controller": c, "status": "failed"}
                row["message"] = f"calibration {record['status']}: {record.get('message', '')}"
                row.update({PARAMETER_PREFIX + k: v for k, v in s.parameters.items()})
                self.store_row("after", row)
        return tasks

    def statuses(self) -> dict:
        out = {}
        for phase, store in self.stores.items():
            store.compact()
            for status in store.read().column("status").to_pylist():
                out[f"{phase}: {status}"] = out.get(f"{phase}: {status}", 0) + 1
        return out


def run_calibration_study(
    study: Study,
    drawn,
    out_dir: Path,
    *,
    scheduler=None,
    workers=None,
    progress=None,
    client=None,
) -> dict:
    """Run what is missing of a calibration study (see the module docstring); returns
    ``{runs_total, runs_done_before, runs_new, calibrations_new, statuses}``."""
    job = _CalibrationStudyRun(study, drawn, out_dir, progress)
    prefix = f"{study.config.name}-{study.fingerprint}-{uuid.uuid4().hex[:8]}"
    with contextlib.ExitStack() as stack:
        active = client
        for round_number, plan in enumerate((job.first_round, job.second_round), 1):
            tasks = plan()
            if not tasks:
                continue
            if active is None:  # a cluster only when there is something to run
                active = stack.enter_context(dask_client(scheduler, workers))
            run_tasks(
                active, study_task, tasks, job.on_done, job.on_failed, f"{prefix}-{round_number}"
            )
    return {
        "runs_total": job.total,
        "runs_done_before": job.done_before,
        "runs_new": job.runs,
        "calibrations_new": job.calibrations,
        "statuses": job.statuses(),
    }
