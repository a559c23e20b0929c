"""Results folders that never lose anything.

- **Only our own folders are written.** An ``--out`` that exists must be empty or a results
  folder: a run's (``summary.json`` written by a run, a JSON object with ``status``) or the
  reproduction job's (``report.json`` with ``all_completed``), holding nothing but what they write
  (:data:`RUN_FILES`, :data:`REPORT_FILES`, ``fig*.{png,svg,pdf}``, ``runs/<run>/``,
  ``previous/``, and whatever the manifest's ``files`` list names). Anything else is
  refused, naming the files, so a user's folder is never replaced.
- **One writer at a time.** :func:`folder_lock` takes an ``fcntl`` lock on
  ``.<name>.lock`` beside the folder; a second run into the same folder is refused with a
  message naming the process that holds it. The lock file is removed on release.
- **Atomic.** Results are written into a temporary folder beside the target
  (:func:`staging_folder`) that then takes its name (:func:`publish`); single files go
  through :func:`write_atomically`. A reader sees the old results or the new ones, never
  a part, and no temporary survives an error or an interrupt.
- **Interrupted runs keep the previous results beside them.** An interrupted run (status
  ``interrupted``) still takes the folder's name, and the results it replaces move into
  ``<out>/previous/``: the last results that were *not* interrupted (an interrupted run
  over an interrupted one carries the older ``previous/`` over). A run that ends in any
  other way (completed, diverged, failed) replaces the folder, ``previous/`` included.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from stewart_drake.framework.errors import ConfigurationError

#: What a run writes into its folder, and what ``stewart-drake export`` writes there.
RUN_FILES = frozenset(
    {"logs.npz", "signals.json", "summary.json", "scenario.yaml", "replay.html"}
    | {"logs.csv", "logs.parquet", "logs.mcap"}
)
#: What the reproduction job writes into its folder (plus ``fig*.png`` and ``runs/``).
REPORT_FILES = frozenset({"report.json", "report.md"})
FIGURE_NAME = re.compile(r"^fig\d\d[A-Za-z0-9_]*\.(png|svg|pdf)$")
#: The folder, inside a results folder, that keeps the results an interrupted run replaced.
PREVIOUS = "previous"
RUNS = "runs"
#: Leftovers of a killed writer (write_atomically's and staging_folder's temporaries).
_TEMPORARY = re.compile(r"^\.[^/]+\.([A-Za-z0-9_]{8}|old-\d+|lock)$")


# ------------------------------------------------------------------------------------------
# Atomic writes
# ------------------------------------------------------------------------------------------
def write_atomically(path, data: str | bytes, mode: int = 0o644) -> Path:
    """Write ``data`` to ``path`` through a temporary file beside it renamed into place:
    a reader sees the old content or the new one, never a part."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, mode)  # mkstemp makes it private; results are for everyone to read
        with os.fdopen(fd, "wb" if isinstance(data, bytes) else "w") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def staging_folder(out_dir) -> Path:
    """A new, empty, world-readable temporary folder beside ``out_dir`` (same file system,
    so :func:`publish` is a rename)."""
    out_dir = Path(out_dir)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    tmp.chmod(0o755)  # mkdtemp makes it private
    return tmp


def remove_leftovers(out_dir) -> list[Path]:
    """Remove what a killed or interrupted writer of ``out_dir`` left beside it: its
    staging folders (:func:`staging_folder`) and its lock file. Nothing while a process
    still holds the lock (a live writer owns them). Returns what was removed (for a parent
    whose worker stopped mid-run)."""
    out_dir = Path(out_dir)
    lock = lock_path(out_dir)
    fd = None
    try:
        fd = os.open(lock, os.O_RDWR)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except FileNotFoundError:
        pass
    except OSError:  # held: its writer is alive (or the lock cannot be opened)
        if fd is not None:
            os.close(fd)
        return []
    try:
        staging = re.compile(rf"^\.{re.escape(out_dir.name)}\.[A-Za-z0-9_]{{8}}$")
        removed = [
            entry
            for entry in (sorted(out_dir.parent.iterdir()) if out_dir.parent.is_dir() else [])
            if entry.is_dir() and staging.match(entry.name)
        ]
        for entry in removed:
            shutil.rmtree(entry, ignore_errors=True)
        if fd is not None:
            lock.unlink(missing_ok=True)  # while locked: nobody else holds this inode
            removed.append(lock)
        return removed
    finally:
        if fd is not None:
            os.close(fd)


def publish(staged, out_dir, interrupted: bool = False) -> Path:
    """Move the complete folder ``staged`` to ``out_dir`` (see the module docstring for
    ``previous/``). On an error every move is undone and ``staged`` is left to the caller."""
    staged, out_dir = Path(staged), Path(out_dir)
    undo = []  # (moved to, moved from), undone in reverse on failure

    def move(src: Path, dst: Path) -> None:
        os.replace(src, dst)
        undo.append((dst, src))

    try:
        if out_dir.exists():
            if interrupted:
                keep = out_dir / PREVIOUS if is_interrupted(out_dir) else out_dir
                if keep.is_dir():
                    move(keep, staged / PREVIOUS)
            if out_dir.exists():
                move(out_dir, out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}"))
        move(staged, out_dir)
    except BaseException:
        for dst, src in reversed(undo):
            os.replace(dst, src)
        raise
    for dst, _ in undo[:-1]:
        if dst.name.startswith(f".{out_dir.name}.old-"):
            shutil.rmtree(dst, ignore_errors=True)
    return out_dir


# ------------------------------------------------------------------------------------------
# Which folders are ours
# ------------------------------------------------------------------------------------------
def _manifest(folder: Path, name: str, key: str) -> dict | None:
    try:
        data = json.loads((folder / name).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and key in data else None


def is_interrupted(folder) -> bool:
    """Whether the results in ``folder`` are those of an interrupted run or job."""
    folder = Path(folder)
    for name, key in (("summary.json", "status"), ("report.json", "status")):
        data = _manifest(folder, name, key)
        if data is not None:
            return data[key] == "interrupted"
    return False


def _runs_entries(runs: Path) -> list[str]:
    """The foreign entries under a job's ``runs/`` folder (each child a run's folder)."""
    foreign = []
    for child in sorted(runs.iterdir()):
        if not child.is_symlink() and _TEMPORARY.match(child.name):
            continue
        inner = foreign_entries(child) if child.is_dir() else [""]
        if child.is_dir() and not any(child.iterdir()):
            inner = []
        foreign += [f"{RUNS}/{child.name}" + (f"/{e}" if e else "") for e in inner]
    return foreign


def _foreign_folder(p: Path, job: dict | None) -> list[str]:
    """The foreign entries of a folder ``p`` in a results folder: the earlier results'
    (``previous/``), a job's runs (``runs/``), or the whole folder."""
    if p.name == PREVIOUS:
        return [f"{PREVIOUS}/{e}" for e in foreign_entries(p)]
    if p.name == RUNS and job is not None:
        return _runs_entries(p)
    return [p.name + "/"]


def _foreign_entry(p: Path, known: set, job: dict | None) -> list[str]:
    """The foreign entries that one entry ``p`` of a results folder stands for."""
    if p.is_symlink() or not (p.is_dir() or p.is_file()):
        return [p.name]
    if p.is_dir():
        return _foreign_folder(p, job)
    ours = (
        p.name in known
        or _TEMPORARY.match(p.name)
        or (job is not None and FIGURE_NAME.match(p.name))
    )
    return [] if ours else [p.name]


def foreign_entries(folder) -> list[str]:
    """The entries under ``folder`` (relative paths) that no run wrote; [] for a missing or
    empty folder or a results folder holding only what runs write."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    entries = sorted(folder.iterdir())
    if not entries:
        return []
    run = _manifest(folder, "summary.json", "status")
    job = _manifest(folder, "report.json", "all_completed")
    if run is None and job is None:
        return [p.name + ("/" if p.is_dir() else "") for p in entries]
    known = set((run or {}).get("files", ())) | set((job or {}).get("files", ()))
    known |= RUN_FILES if run is not None else REPORT_FILES
    return [e for p in entries for e in _foreign_entry(p, known, job)]


def check_results_folder(out_dir, option: str = "--out") -> Path:
    """Refuse, before any simulation, an output path that is a file, lies under a file,
    cannot be created, or holds files that no run wrote (naming them)."""
    out_dir = Path(out_dir)
    for ancestor in [out_dir, *out_dir.parents]:
        if ancestor.exists() or ancestor.is_symlink():
            if not ancestor.is_dir():
                what = "this path" if ancestor == out_dir else f"{str(ancestor)!r}"
                raise ConfigurationError(
                    f"{option} = {str(out_dir)!r} is invalid: {what} is a file, not a folder"
                )
            break
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigurationError(
            f"{option} = {str(out_dir)!r} is invalid: cannot create its "
            f"parent folder ({error.strerror})"
        ) from None
    if not os.access(out_dir.parent, os.W_OK) or (
        out_dir.is_dir() and not os.access(out_dir, os.W_OK)
    ):
        raise ConfigurationError(
            f"{option} = {str(out_dir)!r} is invalid: allowed a folder in a writable place"
        )
    foreign = foreign_entries(out_dir)
    if foreign:
        shown = ", ".join(foreign[:5]) + (
            f" and {len(foreign) - 5} more" if len(foreign) > 5 else ""
        )
        raise ConfigurationError(
            f"{option} = {str(out_dir)!r} is invalid: it holds files that no run wrote "
            f"({shown}); results only go into an empty folder, a new one, or one that "
            "holds earlier results (nothing of yours is replaced)"
        )
    return out_dir


# ------------------------------------------------------------------------------------------
# One writer per folder
# ------------------------------------------------------------------------------------------
_HELD: dict[Path, int] = {}  # folder -> nesting depth, for the locks this process holds


def lock_path(out_dir) -> Path:
    out_dir = Path(out_dir)
    return out_dir.with_name(f".{out_dir.name}.lock")


@contextmanager
def folder_lock(out_dir, option: str = "--out"):
    """Hold the lock of ``out_dir`` (reentrant in one process); refuse, with the holder's
    process id, when another process holds it."""
    key = Path(os.path.abspath(out_dir))
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
    path = lock_path(key)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            if error.errno in (errno.EAGAIN, errno.EACCES):
                raise ConfigurationError(
                    f"{option} = {str(out_dir)!r} is in use: another run (process {holder}) "
                    "is writing it; wait for it to finish or choose another folder"
                ) from None
            raise
        try:  # the holder before us may have removed the file we opened: then retry
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _HELD[key] = 1
    try:
        yield
    finally:
        del _HELD[key]
        try:
            path.unlink(missing_ok=True)  # while still locked: nobody else holds this inode
        finally:
            os.close(fd)
