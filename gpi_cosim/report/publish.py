"""Publishing a report's files into a result folder: everything or nothing.

A report is several files (``report.html``, its PNG figures, its CSV tables). They are
checked before anything is drawn (:func:`check_targets`), built in a staging folder
beside them (:func:`staging_folder`), then moved in by :func:`publish`: each file it
replaces is first set aside in the staging folder, and if any move fails, the files
already moved in are taken out again and the set-aside ones put back, so the folder is
as it was before. Each step of building a report is one line on stderr (:func:`step`).

Imports: errors.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

from gpi_cosim.errors import GpiCosimError

#: Name of the folder, inside the staging folder, that holds the replaced files.
REPLACED = ".replaced"


def step(text: str) -> None:
    """One step of building a report, as a line on stderr (stdout is for results):
    ``gpi-cosim: report: <text>``."""
    print(f"gpi-cosim: report: {text}", file=sys.stderr, flush=True)


def check_targets(folder: Path, names: list[str], again: str) -> None:
    """Refuse to start if any file the report writes cannot be replaced by a file.

    Parameters
    ----------
    folder : Path
        The result folder.
    names : list of str
        The file names the report writes into it.
    again : str
        The command that builds the report again, for the fix.

    Raises
    ------
    GpiCosimError
        Naming the first target that is a folder (or another non-file), and the fix.
    """
    for name in names:
        path = folder / name
        if os.path.isdir(path):
            raise GpiCosimError(f"{path}: is a folder, where the report writes a file; "
                                f"move or delete it, then run `{again}` again")
        if path.exists() and not path.is_file():
            raise GpiCosimError(f"{path}: is not a regular file, where the report writes "
                                f"one; move or delete it, then run `{again}` again")


def staging_folder(folder: Path) -> Path:
    """A new hidden folder inside ``folder`` (the same disk, so moves are renames).

    Raises
    ------
    GpiCosimError
        If ``folder`` cannot be written.
    """
    try:
        return Path(tempfile.mkdtemp(prefix=".report-", dir=folder))
    except OSError as error:
        raise GpiCosimError(f"{folder}: cannot write the report there "
                            f"({error.strerror or error}); make the folder writable") from None


def publish(staging: Path, folder: Path, names: list[str], again: str) -> None:
    """Move ``staging/<name>`` to ``folder/<name>`` for every name, in order, or none.

    Files at the targets are set aside in ``staging/.replaced`` first; after a failed
    move, the moved files are taken back out and the set-aside ones restored. The caller
    then calls :func:`remove_staging`, which keeps ``staging`` only if set-aside files
    could not be restored (the message says where they are).

    Raises
    ------
    GpiCosimError
        If a move failed; ``folder`` is as before, or the message says what to restore.
    """
    replaced = staging / REPLACED
    replaced.mkdir()
    done: list[tuple[str, bool]] = []  # (name, whether a file was set aside)
    failed = folder
    try:
        for name in names:
            failed = target = folder / name
            kept = os.path.lexists(target)
            if kept:
                os.replace(target, replaced / name)
            done.append((name, kept))
            os.replace(staging / name, target)
    except OSError as error:
        lost = _roll_back(staging, folder, done)
        if lost:
            raise GpiCosimError(
                f"{failed}: cannot be written ({error.strerror or error}), and the files it "
                f"replaced could not all be put back: they are in {replaced}; move them "
                f"back, then run `{again}` again") from None
        raise GpiCosimError(f"{failed}: cannot be written ({error.strerror or error}); "
                            f"nothing was changed; fix that path, then run `{again}` "
                            "again") from None
    shutil.rmtree(replaced, ignore_errors=True)  # published: the old files can go
    step(f"{len(names)} files written into {folder}")


def _roll_back(staging: Path, folder: Path, done: list[tuple[str, bool]]) -> list[str]:
    """Undo the moves of :func:`publish`; the names that could not be restored."""
    lost = []
    for name, kept in reversed(done):
        target = folder / name
        try:
            if (staging / name).exists() or not os.path.lexists(target):
                pass  # the new file never arrived
            else:
                os.replace(target, staging / name)
            if kept:
                os.replace(staging / REPLACED / name, target)
        except OSError:
            lost.append(name)
    return lost


def remove_staging(staging: Path) -> None:
    """Remove the staging folder, unless it still holds files set aside and not restored."""
    replaced = staging / REPLACED
    if replaced.is_dir() and any(replaced.iterdir()):
        return
    shutil.rmtree(staging, ignore_errors=True)
