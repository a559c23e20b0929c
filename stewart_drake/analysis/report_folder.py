"""An output folder of a report command (``workspace``, ``trajectory``): it is new, empty,
or a folder the same command wrote before (its manifest, a JSON file naming the files it
wrote), so that nothing of the user's is replaced; it is locked while it is written, and
each file is written atomically (:mod:`stewart_drake.experiments.results`)."""

import json
from contextlib import contextmanager
from pathlib import Path

from stewart_drake.experiments.results import check_results_folder, folder_lock, write_atomically
from stewart_drake.framework.errors import ConfigurationError


def _ours(folder: Path, manifest: str) -> set[str]:
    """The files the command wrote into ``folder`` before, by its manifest."""
    try:
        data = json.loads((folder / manifest).read_text())
    except (OSError, ValueError):
        return set()
    files = data.get("files") if isinstance(data, dict) else None
    return {manifest, *files} if isinstance(files, list) else set()


@contextmanager
def report_folder(out_dir, manifest: str, option: str = "--out"):
    """Hold ``out_dir`` for writing a report whose manifest is ``manifest``; yields a
    function ``write(name, data)`` (str or bytes) that writes one file atomically. Refused,
    naming the files, when the folder holds anything the command did not write."""
    out_dir = Path(out_dir)
    if out_dir.is_dir() and any(out_dir.iterdir()):
        ours = _ours(out_dir, manifest)
        foreign = sorted(p.name for p in out_dir.iterdir() if p.name not in ours)
        if foreign:
            shown = ", ".join(foreign[:5]) + (" ..." if len(foreign) > 5 else "")
            raise ConfigurationError(
                f"{option} = {str(out_dir)!r} is invalid: it holds files this command did not "
                f"write ({shown}); choose a new or empty folder"
            )
    else:
        check_results_folder(out_dir, option)  # a file in the way, an unwritable parent
    with folder_lock(out_dir, option):
        out_dir.mkdir(parents=True, exist_ok=True)

        def write(name: str, data) -> Path:
            return write_atomically(out_dir / name, data)

        yield write
