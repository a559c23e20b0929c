"""A run's logs as named columns with units: :func:`load_run`, and :func:`export_run` to CSV,
Parquet or MCAP (``stewart-drake export RUN --format csv|parquet|mcap``).

A run's folder holds ``logs.npz`` (one array per logged signal, samples x width, and
``time``) and ``signals.json`` (each column's name, unit and meaning:
:mod:`stewart_drake.experiments.signals`). A run written before runs described their
signals has no ``signals.json``: its columns are then named by this version's table, the
widths checked against it, and :attr:`RunLogs.note` says so (a signal the table does not
know at that width gets neutral names ``<signal>.<i>`` with unit ``?``).

- **CSV**: one header line, ``name [unit]`` for every column (``time [s]`` first), then one
  row per logged sample, every number written so that it reads back to the same float
  (``%.17g``; NaN and infinities as ``nan``, ``inf``).
- **Parquet**: the same columns (named without the unit), each field's ``unit``,
  ``meaning`` (and enumeration ``levels``) in the Arrow field metadata, the whole
  description in the schema metadata (``stewart_drake.signals``).
- **MCAP** (opens in Foxglove and PlotJuggler): one channel per signal (topic
  ``/<signal>``), JSON messages with a JSON Schema whose properties carry the units, one
  message per sample at its simulated time; NaN and infinities as ``null`` (JSON has
  neither); the description as the MCAP metadata record ``stewart_drake.signals``.

Exports are written through a temporary file renamed into place; into the run's own folder
(the default, ``logs.<format>``) under the folder's lock, so that a run replacing the
folder meanwhile is refused (:func:`.results.folder_lock`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stewart_drake.experiments.results import folder_lock
from stewart_drake.experiments.signals import (
    FORMAT,
    SIGNALS_FILE,
    TIME,
    describe_signals,
    widths_of,
)
from stewart_drake.framework.errors import ConfigurationError, require

FORMATS = ("csv", "parquet", "mcap")
LOGS_FILE = "logs.npz"
#: What :func:`export_run` writes into a run's folder by default, per format.
EXPORT_FILES = {fmt: f"logs.{fmt}" for fmt in FORMATS}
OLD_RUN_NOTE = (
    "this run was written before runs described their signals (no signals.json): its "
    "columns are named by this version's table (stewart_drake/experiments/signals.py), "
    "checked against the logged widths only"
)


@dataclass
class RunLogs:
    """A run's logged signals with their description (see the module docstring)."""

    folder: Path
    time: np.ndarray  # s, (N,)
    signals: dict  # signal -> (N, width) array, in the logged order
    description: dict  # the signals description (signals.json's content)
    note: str | None = None  # how the description was obtained, when not from the run

    @property
    def column_specs(self) -> list[dict]:
        """Every column's ``{name, unit, meaning[, levels]}``, ``time`` first."""
        specs = [self.description["time"]]
        for name in self.signals:
            specs += self.description["signals"][name]["columns"]
        return specs

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """``{column name: (N,) array}``, ``time`` first, then each signal's columns."""
        out = {TIME.name: self.time}
        for name, values in self.signals.items():
            for i, column in enumerate(self.description["signals"][name]["columns"]):
                out[column["name"]] = values[:, i]
        return out

    @property
    def units(self) -> dict[str, str]:
        return {c["name"]: c["unit"] for c in self.column_specs}

    def signal(self, name: str) -> np.ndarray:
        """One signal's (N, width) array (e.g. ``"pose"``)."""
        require(name in self.signals, "signal", name, f"one of {', '.join(self.signals)}")
        return self.signals[name]

    def to_arrow(self):
        """The columns as a ``pyarrow.Table``, units and meanings in the field metadata."""
        import pyarrow as pa

        fields, arrays = [], []
        for spec, values in zip(self.column_specs, self.columns.values()):
            metadata = {"unit": spec["unit"], "meaning": spec["meaning"]}
            if spec.get("levels"):
                metadata["levels"] = json.dumps(spec["levels"])
            fields.append(pa.field(spec["name"], pa.float64(), metadata=metadata))
            arrays.append(pa.array(np.asarray(values, dtype=float)))
        metadata = {"stewart_drake.signals": json.dumps(self.description)}
        if self.note:
            metadata["note"] = self.note
        return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=metadata))


def load_run(path) -> RunLogs:
    """The logs of the run in folder ``path`` (or of the ``logs.npz`` file ``path``) as
    named columns with units; ConfigurationError, in one line, for a path that is not a
    run's or whose description does not match its logs."""
    path = Path(path)
    logs_file = path if path.suffix == ".npz" else path / LOGS_FILE
    folder = logs_file.parent
    if not logs_file.is_file():
        raise ConfigurationError(
            f"RUN = {str(path)!r} is invalid: allowed a run's folder (one holding "
            f"{LOGS_FILE}, as `stewart-drake simulate --out` writes) or its {LOGS_FILE}"
        )
    logs = _read_npz(logs_file)
    time = np.asarray(logs.pop(TIME.name, ()), dtype=float)
    signals = {name: np.asarray(v, dtype=float).reshape(len(v), -1) for name, v in logs.items()}
    description, note = _description(folder, signals)
    return RunLogs(folder, time, signals, description, note)


def _read_npz(logs_file: Path) -> dict:
    try:
        with np.load(logs_file, allow_pickle=False) as data:
            logs = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise ConfigurationError(
            f"RUN = {str(logs_file)!r} is invalid: {LOGS_FILE} cannot be read "
            f"({' '.join(str(error).split())})"
        ) from None
    rows = {len(v) for v in logs.values()}
    require(
        TIME.name in logs and len(rows) == 1,
        f"RUN = {str(logs_file)!r}: {LOGS_FILE}",
        sorted(logs),
        "a 'time' array and signals with one row per time",
    )
    return logs


def _description(folder: Path, signals: dict) -> tuple[dict, str | None]:
    """The run's own description (signals.json), or this version's table with a note."""
    widths = widths_of(signals)
    stored = folder / SIGNALS_FILE
    if stored.is_file():
        try:
            description = json.loads(stored.read_text())
        except (OSError, ValueError) as error:
            raise ConfigurationError(
                f"RUN = {str(folder)!r} is invalid: {SIGNALS_FILE} cannot be read ({error})"
            ) from None
        found = {
            name: len(entry.get("columns", ()))
            for name, entry in description.get("signals", {}).items()
        }
        require(
            description.get("format") == FORMAT and found == widths,
            f"RUN = {str(folder)!r}: {SIGNALS_FILE}",
            f"{description.get('format')} with widths {found}",
            f"{FORMAT} describing the logged signals {widths}",
        )
        return description, None
    description = describe_signals(widths, _controller_of(folder))
    note = OLD_RUN_NOTE
    if description["undescribed"]:
        note += "; not described at their logged width (neutral names, unit '?'): " + ", ".join(
            description["undescribed"]
        )
    return description, note


def _controller_of(folder: Path) -> str | None:
    try:
        return json.loads((folder / "summary.json").read_text()).get("controller")
    except (OSError, ValueError, AttributeError):
        return None


# ------------------------------------------------------------------------------------------
# Export
# ------------------------------------------------------------------------------------------
def export_run(path, fmt: str = "csv", out=None) -> tuple[Path, RunLogs]:
    """Write the run at ``path`` as ``fmt`` (one of :data:`FORMATS`) into ``out`` (default:
    ``logs.<fmt>`` in the run's folder); returns the file written and the logs."""
    require(fmt in FORMATS, "--format", fmt, f"one of {', '.join(FORMATS)}")
    run = load_run(path)
    target = Path(out) if out is not None else run.folder / EXPORT_FILES[fmt]
    require(not target.is_dir(), "--out", str(target), f"a file name (e.g. {EXPORT_FILES[fmt]})")
    inside = target.resolve().parent == run.folder.resolve()
    with folder_lock(run.folder, "RUN") if inside else contextlib.nullcontext():
        with _replaced_atomically(target) as tmp:
            WRITERS[fmt](run, tmp)
    return target, run


@contextlib.contextmanager
def _replaced_atomically(target: Path):
    """A temporary path beside ``target`` that takes its name once written (a reader sees
    the old file or the complete new one; no temporary survives an error)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)


def header(spec: dict) -> str:
    """A CSV header cell: ``name [unit]``."""
    return f"{spec['name']} [{spec['unit']}]"


def write_csv(run: RunLogs, path: Path) -> None:
    table = np.column_stack(list(run.columns.values())) if len(run.time) else None
    with open(path, "w", newline="") as f:
        f.write(",".join(header(c) for c in run.column_specs) + "\n")
        if table is not None:
            np.savetxt(f, table, fmt="%.17g", delimiter=",")


def write_parquet(run: RunLogs, path: Path) -> None:
    import pyarrow.parquet as pq

    pq.write_table(run.to_arrow(), path, compression="zstd")


def _field_path(signal: str, column: str) -> tuple[str, ...]:
    """Where a column sits in its signal's JSON message: ``pose.x`` -> ``("x",)``,
    ``q_d.x`` (of the reference) -> ``("q_d", "x")``, ``w2_norm`` -> ``("w2_norm",)``."""
    field = column[len(signal) + 1 :] if column.startswith(f"{signal}.") else column
    return tuple(field.split("."))


def _json_schema(signal: str, entry: dict) -> dict:
    properties: dict = {}
    for column in entry["columns"]:
        *parents, leaf = _field_path(signal, column["name"])
        node = properties
        for parent in parents:
            node = node.setdefault(parent, {"type": "object", "properties": {}})["properties"]
        node[leaf] = {
            "type": ["number", "null"],
            "description": f"{column['meaning']} [{column['unit']}]",
        }
    return {
        "type": "object",
        "title": signal,
        "description": entry["meaning"],
        "properties": properties,
    }


def _message(paths: list, row: np.ndarray) -> bytes:
    message: dict = {}
    for (*parents, leaf), value in zip(paths, row.tolist()):
        node = message
        for parent in parents:
            node = node.setdefault(parent, {})
        node[leaf] = value if math.isfinite(value) else None
    return json.dumps(message, separators=(",", ":")).encode()


def write_mcap(run: RunLogs, path: Path) -> None:
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="stewart_drake")
        channels = []
        for name, values in run.signals.items():
            entry = run.description["signals"][name]
            schema = writer.register_schema(
                name=f"stewart_drake.{name}",
                encoding=SchemaEncoding.JSONSchema,
                data=json.dumps(_json_schema(name, entry)).encode(),
            )
            units = {c["name"]: c["unit"] for c in entry["columns"]}
            channel = writer.register_channel(
                topic=f"/{name}",
                message_encoding=MessageEncoding.JSON,
                schema_id=schema,
                metadata={"units": json.dumps(units)},
            )
            paths = [_field_path(name, c["name"]) for c in entry["columns"]]
            channels.append((channel, paths, values))
        for k, t in enumerate(run.time):
            stamp = int(round(float(t) * 1e9))
            for channel, paths, values in channels:
                writer.add_message(
                    channel,
                    log_time=stamp,
                    publish_time=stamp,
                    sequence=k,
                    data=_message(paths, values[k]),
                )
        metadata = {"description": json.dumps(run.description), "note": run.note or ""}
        writer.add_metadata("stewart_drake.signals", metadata)
        writer.finish()


WRITERS = {"csv": write_csv, "parquet": write_parquet, "mcap": write_mcap}
