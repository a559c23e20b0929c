"""The result store of a study: one row per run, in Parquet files written as results arrive.

A study's folder holds ``study.json`` (what the study is: its fingerprint, its file, the
resolved base scenario), ``runs/`` (Parquet: one file per arriving row, compacted into one
file at the end) and, once written, the report and any scenario files asked for. Every file
is written to a temporary name and renamed into place, so a killed study loses at most its
runs in flight; reopening the folder with the same study reads what is there and the study
runs only the (sample, controller) pairs that are missing. A folder that holds anything else,
or another study, is refused before any run.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from stewart_drake.experiments.scenarios import dump_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.studies.spec import Study

MANIFEST = "study.json"
RUNS = "runs"
KIND = "stewart_drake study"
#: Entries a study's folder may hold besides the figures of its report (a calibration
#: study's too: the store after calibration, its samples' calibrations and the comparison's
#: report).
OWN_ENTRIES = {MANIFEST, RUNS, "scenario.yaml", "report.md", "report.json", "samples"} | {
    "calibrated",
    "calibrations",
    "calibration.md",
    "calibration.json",
}
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")
KEY = ("sample", "controller")
STRING_COLUMNS = ("controller", "status", "message")


def _own(name: str) -> bool:
    return name in OWN_ENTRIES or name.endswith(FIGURE_SUFFIXES) or name.startswith(".")


class ResultStore:
    """Open (or create) the store of ``study`` in ``folder`` (see the module docstring)."""

    def __init__(self, folder, study: Study):
        self.folder = Path(folder)
        self.study = study
        self.runs = self.folder / RUNS
        self._check_folder()
        self.runs.mkdir(parents=True, exist_ok=True)
        self._next = 1 + max(
            (int(p.stem.split("-")[1]) for p in self.runs.glob("*.parquet")), default=0
        )

    def _check_folder(self) -> None:
        folder = self.folder
        if folder.exists() and not folder.is_dir():
            raise ConfigurationError(
                f"--out = {str(folder)!r} is invalid: allowed a folder (this path is a file)"
            )
        manifest = folder / MANIFEST
        if folder.is_dir() and any(folder.iterdir()):
            foreign = sorted(p.name for p in folder.iterdir() if not _own(p.name))
            if not manifest.is_file() or foreign:
                what = f"holds {foreign[0]!r}" if foreign else f"has no {MANIFEST}"
                raise ConfigurationError(
                    f"--out = {str(folder)!r} is invalid: it {what} (a study writes only into "
                    "an empty folder or its own)"
                )
            try:
                info = json.loads(manifest.read_text())
            except (OSError, ValueError):
                info = {}
            if info.get("kind") != KIND:
                raise ConfigurationError(
                    f"--out = {str(folder)!r} is invalid: its {MANIFEST} is not a study's"
                )
            if info.get("fingerprint") != self.study.fingerprint:
                raise ConfigurationError(
                    f"--out = {str(folder)!r} is invalid: it holds another study "
                    f"({info.get('name')!r}, fingerprint {info.get('fingerprint')}; this one "
                    f"is {self.study.fingerprint}): choose another folder"
                )
            return
        folder.mkdir(parents=True, exist_ok=True)
        c = self.study.config
        info = {
            "kind": KIND,
            "name": c.name,
            "fingerprint": self.study.fingerprint,
            "base": c.base,
            "controllers": c.controllers,
            "seed": c.seed,
            "source": self.study.source,
            "study_file": Path(self.study.source).read_text() if self.study.source else "",
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        if self.study.variant:
            info["variant"] = self.study.variant
        write_text(folder / "scenario.yaml", dump_scenario(self.study.scenario))
        write_text(manifest, json.dumps(info, indent=2) + "\n")

    # -- writing ----------------------------------------------------------------------
    def append(self, rows: list[dict]) -> None:
        """Write ``rows`` as one new Parquet file (renamed into place when complete)."""
        if not rows:
            return
        table = _table(rows)
        path = self.runs / f"part-{self._next:07d}.parquet"
        self._next += 1
        tmp = path.with_name(f".{path.name}.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)

    def compact(self) -> None:
        """Fold every part into one file (the parts it replaces are removed after)."""
        parts = sorted(self.runs.glob("part-*.parquet"))
        if len(parts) <= 1:
            return
        table = self.read(parts)
        path = self.runs / f"part-{self._next:07d}.parquet"
        self._next += 1
        tmp = path.with_name(f".{path.name}.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        for part in parts:
            part.unlink()

    # -- reading ----------------------------------------------------------------------
    def read(self, parts=None) -> pa.Table:
        """Every row, each (sample, controller) pair once, sorted by sample then
        controller (in the study's order)."""
        parts = sorted(self.runs.glob("part-*.parquet")) if parts is None else parts
        tables = [pq.read_table(p) for p in parts]
        if not tables:
            return _table([])
        table = pa.concat_tables(tables, promote_options="permissive")
        samples = table.column("sample").to_pylist()
        controllers = table.column("controller").to_pylist()
        order = {c: i for i, c in enumerate(self.study.config.controllers)}
        seen, keep = set(), []
        for i, key in enumerate(zip(samples, controllers)):
            if key not in seen:
                seen.add(key)
                keep.append(i)
        keep.sort(
            key=lambda i: (samples[i], order.get(controllers[i], len(order)), controllers[i])
        )
        return table.take(pa.array(keep, type=pa.int64()))

    def done_pairs(self) -> set[tuple[int, str]]:
        table = self.read()
        return set(zip(table.column("sample").to_pylist(), table.column("controller").to_pylist()))


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to a temporary name beside ``path`` and rename it into place."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _table(rows: list[dict]) -> pa.Table:
    """Rows -> a table: ``sample`` int64, the string columns, every other column float64
    (NaN where a run has no value)."""
    names = list(KEY) + [c for c in STRING_COLUMNS if c not in KEY]
    for row in rows:
        names += [k for k in row if k not in names]
    columns = {}
    for name in names:
        values = [row.get(name) for row in rows]
        if name == "sample":
            columns[name] = pa.array(values, type=pa.int64())
        elif name in STRING_COLUMNS:
            columns[name] = pa.array(
                ["" if v is None else str(v) for v in values], type=pa.string()
            )
        else:
            columns[name] = pa.array(
                [math.nan if v is None else float(v) for v in values], type=pa.float64()
            )
    return (
        pa.table(columns)
        if rows
        else pa.table(
            {
                "sample": pa.array([], pa.int64()),
                "controller": pa.array([], pa.string()),
                "status": pa.array([], pa.string()),
                "message": pa.array([], pa.string()),
            }
        )
    )


def column(table: pa.Table, name: str) -> np.ndarray:
    """A numeric column as a float array."""
    return np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)
