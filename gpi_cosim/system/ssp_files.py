"""The files of an SSP: an ``.ssp`` archive's members or an ``.ssd``'s folder, read safely.

:class:`Files` opens either and reads its resources within :class:`SspLimits`:

- **Paths.** A ``source`` must name a resource inside the system's folder or archive: a
  relative URI path (``resources/x.fmu``, or ``file:`` with one), refused when it is
  absolute (``/etc/x``, ``file:///x``, a drive ``C:/x``), has a host, climbs out with
  ``..`` (after normalization: ``a/../../x``), or holds a backslash or a NUL (percent-
  encoded too; a literal backslash in an SSD's ``source``, a Windows path, is read as '/'
  with a warning first, :mod:`gpi_cosim.system.ssp`). The same rules as FMU archives
  (:mod:`gpi_cosim.fmi.archive`), and inside an FMU for ``sourceBase="component"``
  (:meth:`Files.inside`).
- **Sizes.** An archive whose members declare more than ``max_unpacked_size`` bytes in
  all (``plant.max_unpacked_size``, the FMU archives' key and default) is refused from
  its directory; a member is unpacked by streaming, never read whole, and no further
  than it declares (:mod:`zipfile` stops there and fails its CRC check). An SSD, SSV or
  SSM larger than ``max_document_size`` (``plant.max_document_size``, 64 MiB) is refused
  before it is read.
- **Depth.** Systems nested deeper than ``max_depth`` (32) are refused by the reader,
  and XML deeper than :data:`MAX_XML_DEPTH` elements by :func:`~gpi_cosim.system.ssp_xml.parse`.

Every refusal is one :class:`~gpi_cosim.errors.ScenarioError` line naming the file, the
limit and the fix.

Imports: errors, fmi.archive (the unpacked-size default).
"""

from __future__ import annotations

import os
import posixpath
import shutil
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlsplit

from gpi_cosim.errors import ScenarioError
from gpi_cosim.fmi.archive import DEFAULT_MAX_UNPACKED_SIZE, unreadable_member

#: The largest SSD, SSV or SSM file read, unless ``plant.max_document_size`` says: 64 MiB.
DEFAULT_MAX_DOCUMENT_SIZE = 64 << 20
#: The deepest nesting of systems read (the top-level system is depth 1).
DEFAULT_MAX_DEPTH = 32
#: The deepest nesting of XML elements parsed: more than any SSP file of
#: ``DEFAULT_MAX_DEPTH`` systems needs, fewer than the schema validator can recurse into.
MAX_XML_DEPTH = 256
#: Bytes copied at a time when a member is unpacked.
CHUNK = 1 << 20


@dataclass(frozen=True)
class SspLimits:
    """What reading an SSP may cost.

    Attributes
    ----------
    max_unpacked_size : int
        The most bytes an ``.ssp``'s members may declare in all [bytes]
        (``plant.max_unpacked_size``; 1 GiB).
    max_document_size : int
        The largest SSD, SSV or SSM file [bytes] (``plant.max_document_size``; 64 MiB).
    max_depth : int
        The deepest nesting of systems [count], the top-level system being 1.
    """

    max_unpacked_size: int = DEFAULT_MAX_UNPACKED_SIZE
    max_document_size: int = DEFAULT_MAX_DOCUMENT_SIZE
    max_depth: int = DEFAULT_MAX_DEPTH


def _mib(size: int) -> str:
    return f"{size / (1 << 20):.1f} MiB ({size} bytes)"


class Files:
    """The SSD and its resources: in an ``.ssp`` archive, or in the ``.ssd``'s folder."""

    def __init__(self, path: Path, limits: SspLimits | None = None):
        self.path, self.zip, self.limits = path, None, limits or SspLimits()
        suffix = path.suffix.lower()
        if suffix not in (".ssp", ".ssd"):
            raise ScenarioError(f"{path}: not an .ssp archive or .ssd file; name one of those")
        if not path.is_file():
            raise ScenarioError(f"{path}: no such file; fix the path")
        if suffix == ".ssd":
            self.ssd = path.name
            return
        self.ssd = "SystemStructure.ssd"
        self._open_archive("SSP", "an .ssp is a zip file with SystemStructure.ssd at its root")

    @classmethod
    def inside(cls, fmu: Path, limits: SspLimits) -> Files:
        """The members of the FMU archive ``fmu``: where a ``sourceBase="component"``
        source is (SSP: resolved against the component's source)."""
        files = cls.__new__(cls)
        files.path, files.limits, files.ssd = Path(fmu), limits, ""
        files._open_archive("FMU", "export the FMU again")
        return files

    def _open_archive(self, kind: str, fix: str) -> None:
        """Open :attr:`path` as a zip; refuse it if its members declare more than the limit."""
        try:
            self.zip = zipfile.ZipFile(self.path)
            self.members = {info.filename: info for info in self.zip.infolist()}
        except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError) as error:
            raise ScenarioError(f"{self.path}: not an {kind} archive ({error}); {fix}") \
                from None
        for info in self.members.values():
            if (problem := unreadable_member(info)) is not None:
                raise ScenarioError(f"{self.path}: {problem}; zip the {kind}'s files again "
                                    "with Deflate (`zip -r`, or the exporter)")
        total, limit = sum(i.file_size for i in self.members.values()), \
            self.limits.max_unpacked_size
        if total > limit:
            raise ScenarioError(f"{self.path}: its members unpack to {_mib(total)}, more than "
                                f"the limit of {_mib(limit)}; if you trust this {kind}, raise "
                                "plant.max_unpacked_size [bytes], else export a smaller one")

    def close(self) -> None:
        """Close the archive, if one is open."""
        if self.zip is not None:
            self.zip.close()

    def __enter__(self) -> Files:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def label(self, rel: str) -> str:  # how messages name the resource rel
        return f"{self.path}/{rel}" if self.zip else str(self.path.parent / rel)

    def exists(self, rel: str) -> bool:
        return rel in self.members if self.zip else (self.path.parent / rel).is_file()

    def check(self, rel: str, what: str, where: str = "") -> None:
        """ScenarioError naming ``where`` if the resource ``rel`` is missing."""
        if not self.exists(rel):
            place = f"the archive {self.path}" if self.zip else f"the folder {self.path.parent}"
            raise ScenarioError(f"{where or self.path}: {what} {rel!r} is not in {place}; "
                                "add the file there or fix the source attribute")

    def size(self, rel: str) -> int:
        """The bytes ``rel`` holds (an archive member: as its directory declares)."""
        return self.members[rel].file_size if self.zip else (self.path.parent / rel).stat().st_size

    def read(self, rel: str, what: str, where: str = "") -> bytes:
        """The bytes of the document ``rel``, at most ``max_document_size`` of them.

        Raises
        ------
        ScenarioError
            Naming ``where``: the file is missing, larger than the limit, or unreadable.
        """
        self.check(rel, what, where)
        limit = self.limits.max_document_size
        if (size := self.size(rel)) > limit:
            raise ScenarioError(f"{self.label(rel)}: {what} is {_mib(size)}, larger than "
                                f"the limit of {_mib(limit)}; raise plant.max_document_size "
                                "[bytes] if you trust it")
        try:  # one byte past the size it states: a file that lies or grew is caught
            with self._open(rel) as stream:
                data = stream.read(size + 1)
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as error:
            raise ScenarioError(f"{self.label(rel)}: cannot read {what} ({error}); export "
                                "the SSP again") from None
        if len(data) > size:
            raise ScenarioError(f"{self.label(rel)}: {what} holds more than the {size} bytes "
                                "its archive directory or file system states; export the SSP "
                                "again")
        return data

    def _open(self, rel: str):
        return self.zip.open(rel) if self.zip else open(self.path.parent / rel, "rb")

    def resolve(self, source: str, where: str) -> str:
        """The resource a ``source`` URI names, relative to the SSD; refused outside it.

        Raises
        ------
        ScenarioError
            For an absolute path or URI, a host, ``..`` climbing out of the folder or
            archive, a backslash or a NUL.
        """
        parts = urlsplit(source)
        rel = unquote(parts.path)
        place = f"the archive {self.path}" if self.zip else f"the folder {self.path.parent}"
        if "\\" in source + rel or "\x00" in source + rel:
            raise ScenarioError(f"{where}: source '{source}' holds a backslash or a NUL; "
                                "write the path relative to the SSD with forward slashes")
        if parts.scheme not in ("", "file") or parts.netloc or rel.startswith("/") or not rel:
            raise ScenarioError(f"{where}: source {source!r} is not a relative path; give "
                                "the resource's path relative to the SSD (resources/x.fmu)")
        if len(rel) > 1 and rel[1] == ":" and rel[0].isalpha():  # file:C:/x, a drive
            raise ScenarioError(f"{where}: source {source!r} names a drive; give the "
                                "resource's path relative to the SSD (resources/x.fmu)")
        rel = posixpath.normpath(rel)
        outside = rel in (".", "..") or rel.startswith("../")
        if not outside and self.zip is None:  # a link inside the folder may lead out of it
            folder = self.path.parent.resolve()
            outside = not (folder / rel).resolve().is_relative_to(folder)
        if outside:
            raise ScenarioError(f"{where}: source {source!r} points outside {place}; put "
                                "the resource inside it and name it relative to the SSD")
        return rel

    def unpack(self, rel: str, folder: Path) -> Path:
        """Stream the archive member ``rel`` to ``folder / rel`` (once); return that path.

        Raises
        ------
        ScenarioError
            If the member is corrupt or cannot be written; nothing partial is left.
        """
        target = folder / rel
        if target.exists():  # only ever complete: written beside it, then renamed
            return target
        partial = target.with_name(f".{target.name}.{os.getpid()}.partial")
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            with self.zip.open(rel) as source, open(partial, "wb") as out:
                shutil.copyfileobj(source, out, CHUNK)  # zipfile stops at the declared size
            os.replace(partial, target)
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as error:
            partial.unlink(missing_ok=True)
            raise ScenarioError(f"{self.label(rel)}: cannot unpack it into {folder} "
                                f"({error}); export the SSP again, or free space there") \
                from None
        return target
