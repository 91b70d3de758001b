"""The FMU archive: checked from its zip directory, then unpacked into a folder of its own.

An FMU is a zip archive that gpi-cosim unpacks before loading its binary. Before anything
is written, :func:`check_archive` reads the archive's directory and refuses

- a member whose path is not a plain relative path with forward slashes: absolute
  (``/etc/x``), climbing out (``../x``), a drive or device (``C:/x``), a backslash or a
  NUL (fmpy refuses the same, as a bare ``Exception``);
- a member compressed by a method :mod:`zipfile` cannot unpack (Deflate64, which
  Windows writes for large files; Zstandard; AES encryption);
- members whose declared sizes add up to more than the limit, 1 GiB by default
  (:data:`DEFAULT_MAX_UNPACKED_SIZE`; a scenario raises it with
  ``plant.max_unpacked_size`` [bytes]). A member cannot unpack to more than it declares:
  :mod:`zipfile` stops reading it there and fails its CRC check.

:func:`extract_archive` unpacks with fmpy into a fresh folder of ``$TMPDIR`` and removes
that folder when anything fails or is interrupted; every failure is one
:class:`~gpi_cosim.errors.FmuError` line naming the FMU file and the fix.

Imports: errors, and fmpy (on first extraction).
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from pathlib import Path

from gpi_cosim.errors import FmuError, one_line

__all__ = ["DEFAULT_MAX_UNPACKED_SIZE", "check_archive", "check_archive_file", "extract_archive",
           "unpacked_size_limit"]

#: The most bytes an FMU's members may unpack to, unless ``plant.max_unpacked_size``
#: raises it: 1 GiB.
DEFAULT_MAX_UNPACKED_SIZE = 1 << 30

#: The prefix of extraction folders in ``$TMPDIR``.
FOLDER_PREFIX = "gpi-cosim-fmu-"


#: The zip compression methods :mod:`zipfile` unpacks: stored, Deflate, bzip2, LZMA.
_READABLE_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2,
                     zipfile.ZIP_LZMA)
#: Names of the others for messages: Deflate64 is what Windows' own zipping writes for
#: large files.
_METHODS = {9: "9 (Deflate64)", 6: "6 (Implode)", 93: "93 (Zstandard)", 98: "98 (PPMd)",
            99: "99 (AES encryption)"}


def unreadable_member(info: zipfile.ZipInfo) -> str | None:
    """Why Python's zipfile cannot unpack an archive's member (its compression method),
    or None if it can: an FMU's, or an SSP's."""
    if info.compress_type in _READABLE_METHODS:
        return None
    return (f"the archive's member {info.filename!r} is compressed with method "
            f"{_METHODS.get(info.compress_type, info.compress_type)}, which Python's "
            "zipfile cannot unpack")


def unpacked_size_limit(max_unpacked_size: int | None) -> int:
    """The limit in bytes: ``max_unpacked_size``, or the default for None."""
    return DEFAULT_MAX_UNPACKED_SIZE if max_unpacked_size is None else int(max_unpacked_size)


def _unsafe(name: str) -> bool:
    """Whether a member path could land outside the folder, or is not portable."""
    parts = name.split("/")
    return (name.startswith("/") or "\\" in name or ":" in name or "\x00" in name
            or ".." in parts)


def _mib(size: int) -> str:
    return f"{size / (1 << 20):.1f} MiB"


def check_archive(path: Path, archive: zipfile.ZipFile,
                  max_unpacked_size: int | None = None) -> int:
    """Check an open FMU archive's directory; return the bytes its members unpack to.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file, for messages.
    archive : zipfile.ZipFile
        The same file, open.
    max_unpacked_size : int, optional
        The most bytes the members may unpack to; the default (1 GiB) for None.

    Raises
    ------
    FmuError
        For an unsafe member path, a member compressed by a method zipfile cannot unpack,
        or members beyond the limit.
    """
    limit = unpacked_size_limit(max_unpacked_size)
    total = 0
    for info in archive.infolist():
        if _unsafe(info.filename):
            raise FmuError(f"the archive holds a member with an unsafe path "
                           f"{info.filename!r} (absolute, '..', a drive letter, a backslash "
                           "or a NUL)", source=path, fix="export the FMU again, with every "
                           "member a relative path with forward slashes")
        if (problem := unreadable_member(info)) is not None:
            raise FmuError(problem, source=path, fix="zip the FMU's files again with Deflate "
                           "(`zip -r`, or the exporter)")
        total += info.file_size
    if total > limit:
        raise FmuError(f"its members unpack to {_mib(total)} ({total} bytes), more than the "
                       f"limit of {_mib(limit)} ({limit} bytes)", source=path,
                       fix="if you trust this FMU, raise plant.max_unpacked_size [bytes] in "
                       "the scenario, else export a smaller FMU")
    return total


def check_archive_file(path, max_unpacked_size: int | None = None) -> None:
    """:func:`check_archive` on the file ``path``, if it is a zip archive at all.

    Raises
    ------
    FmuError
        For an unsafe member path, or members beyond the limit.
    """
    path = Path(path)
    if zipfile.is_zipfile(path):
        with open_archive(path) as archive:
            check_archive(path, archive, max_unpacked_size)


def open_archive(path: Path) -> zipfile.ZipFile:
    """``path`` open as a zip archive.

    Raises
    ------
    FmuError
        If it cannot be read as one.
    """
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError) as error:
        raise FmuError(f"cannot read the archive ({_detail(error)})", source=path,
                       fix="export the FMU again") from None


def _detail(error: BaseException) -> str:
    return one_line(error, 300)


def extract_archive(path, max_unpacked_size: int | None = None) -> str:
    """Check an FMU archive, then unpack it into a new folder of ``$TMPDIR``.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.
    max_unpacked_size : int, optional
        The most bytes its members may unpack to; the default (1 GiB) for None.

    Returns
    -------
    str
        The folder; the caller removes it (:meth:`gpi_cosim.fmi.plant.Plant.close`).

    Raises
    ------
    FmuError
        For an unsafe member, members beyond the limit (both before anything is written),
        or any failure to unpack (a corrupt member, a full disk); the folder is removed.
    """
    import fmpy

    path = Path(path)
    with open_archive(path) as archive:
        size = check_archive(path, archive, max_unpacked_size)
    folder = tempfile.mkdtemp(prefix=FOLDER_PREFIX)
    try:
        fmpy.extract(str(path), unzipdir=folder)
    except BaseException as error:
        shutil.rmtree(folder, ignore_errors=True)
        if not isinstance(error, Exception):
            raise  # KeyboardInterrupt, SystemExit: the folder is gone, the signal goes on
        if isinstance(error, OSError):
            raise FmuError(f"cannot unpack the archive ({_detail(error)}) into "
                           f"{tempfile.gettempdir()}", source=path, fix=f"it needs "
                           f"{_mib(size)}: free space there or set TMPDIR to a folder with "
                           "room") from None
        raise FmuError(f"cannot unpack the archive ({_detail(error)})", source=path,
                       fix="export the FMU again") from None
    return folder
