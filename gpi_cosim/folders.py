"""Output folders, checked before any work: a run never computes what it cannot write.

Imports: errors.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from gpi_cosim.errors import GpiCosimError


def output_folder(path: str | Path, flag: str = "--out") -> tuple[Path, Path]:
    """Check that ``path`` is, or can be made, a folder this process can write in.

    Nothing is created: a probe folder is made and removed in the nearest folder that
    exists, so a path on a read-only or virtual file system (``/proc``, ``/sys``) is
    refused before any work, not after it.

    Parameters
    ----------
    path : path-like
        The folder named on the command line.
    flag : str
        How errors name it, e.g. ``"--out"``.

    Returns
    -------
    out : Path
        ``path``.
    anchor : Path
        The nearest existing folder at or above it, where a staging folder can go.

    Raises
    ------
    GpiCosimError
        One line naming ``flag`` and the fix: an empty path, a file (or a path under
        one), or a folder that cannot be written.
    """
    if not str(path).strip():
        raise GpiCosimError(f"{flag}: the path is empty; name a folder, e.g. {flag} out/run")
    out = Path(path)
    anchor = Path.cwd()
    for part in (out, *out.parents):
        if part.exists():
            if not part.is_dir():
                where = "is a file" if part == out else f"is under {part}, which is a file"
                raise GpiCosimError(f"{flag} {path}: {where}, not a folder; name a folder")
            anchor = part
            break
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".gpi-cosim-probe-", dir=anchor))
    except OSError as error:
        raise GpiCosimError(f"{flag} {path}: cannot write in {anchor} "
                            f"({error.strerror or error}); name a folder on a writable "
                            "disk") from None
    return out, anchor
