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
        One line naming ``flag`` and the fix: an empty path, a name or path longer
        than the file system takes (:func:`check_lengths`), a file (or a path under one),
        or a folder that cannot be written.
    """
    if not str(path).strip():
        raise GpiCosimError(f"{flag}: the path is empty; name a folder, e.g. {flag} out/run")
    check_lengths(path, flag)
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


def output_file(path: str | Path, flag: str, example: str) -> Path:
    """Check that ``path`` names a file this process can write (its folder as
    :func:`output_folder` checks it), before any work.

    Raises
    ------
    GpiCosimError
        One line naming ``flag`` and the fix: an empty path, a folder, a path under a
        file, or a folder that cannot be written.
    """
    if not str(path).strip():
        raise GpiCosimError(f"{flag}: the path is empty; name a file, e.g. {flag} {example}")
    out = Path(path)
    check_lengths(out, flag)
    if out.is_dir():
        raise GpiCosimError(f"{flag} {path}: is a folder; name a file in it, e.g. "
                            f"{flag} {out / example}")
    for part in out.parents:
        if part.exists() and not part.is_dir():
            raise GpiCosimError(f"{flag} {path}: is under {part}, which is a file; name a "
                                "file in a folder")
    output_folder(out.parent, flag)
    return out


def write_whole(path: Path, text: str | None = None, write=None) -> None:
    """Write ``text`` (or call ``write(partial)``) to a partial file beside ``path``,
    renamed to it when whole; on failure (a full disk) the partial file is removed and
    the error raised."""
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        partial.write_text(text, encoding="utf-8") if write is None else write(partial)
        os.replace(partial, path)
    except BaseException:
        try:
            partial.unlink(missing_ok=True)
        except OSError:
            pass
        raise


def write_file(path: Path, text: str, flag: str) -> None:
    """:func:`write_whole` of ``text`` to a file named on the command line, its folder
    made if needed.

    Raises
    ------
    GpiCosimError
        One line naming ``flag``, if the disk refuses (full, or changed since the check).
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_whole(path, text)
    except OSError as error:
        raise GpiCosimError(f"{flag} {path}: cannot write it ({error.strerror or error}); "
                            "free space or name another file") from None


def _limit(name: str, default: int) -> int:
    try:
        return os.pathconf(".", name)
    except (OSError, ValueError, AttributeError):  # not POSIX
        return default


def check_lengths(path: str | Path, flag: str = "--out") -> None:
    """Refuse a path with a name longer than the file system takes (255 bytes on most),
    or longer as a whole (4096 bytes), before any file is looked at.

    Raises
    ------
    GpiCosimError
        One line naming ``flag``, the name's length and the limit.
    """
    longest_name, longest_path = _limit("PC_NAME_MAX", 255), _limit("PC_PATH_MAX", 4096)
    size = len(os.fsencode(str(path)))
    if size >= longest_path:
        raise GpiCosimError(f"{flag} {str(path)[:40]}...: the path is {size} bytes, more than "
                            f"the {longest_path} the system allows; name a shorter one")
    for name in Path(path).parts:
        size = len(os.fsencode(name))
        if size > longest_name:
            raise GpiCosimError(f"{flag} {str(path)[:40]}...: the name {name[:20]!r}... is "
                                f"{size} bytes, more than the {longest_name} the file system "
                                "allows; name a shorter one")
