"""An FMU's model description, read by one policy: :func:`read_description`.

Every part of gpi-cosim that reads a model description (plants, system components,
``inspect``, ``check``, the export's verification, the report's units) reads it here:

1. the archive's directory is checked first (:func:`gpi_cosim.fmi.archive.check_archive`),
   so nothing of an unsafe or oversized archive is read;
2. the root element's ``fmiVersion`` is read alone and must be a supported version
   (:func:`gpi_cosim.fmi.versions.fmi_version_named`): FMI 1.0, ``"4.0"`` or none is
   one FmuError naming the file and the fix, whatever fmpy would make of it;
3. fmpy reads it strictly (``validate=True``: the FMI XSD, then fmpy's rules: variability
   allowed for the type, start values required, legal causality × variability ×
   initial, units defined, unique names);
4. if that fails, fmpy reads it leniently (``validate=False``). If that works, the
   violation does not stop the FMU from loading: one :class:`ModelDescriptionWarning`
   line names the file and the first rule broken, or with ``--strict`` an
   :class:`~gpi_cosim.errors.FmuError` does (:func:`gpi_cosim.errors.nonconformant`).
   If it fails too, the XML is unreadable: an FmuError names what stops it. Two
   variables of one name are refused either way, since a name would not say which.

Imports: errors, fmi.archive, fmi.units, fmi.versions, and fmpy.
"""

from __future__ import annotations

import io
import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import fmpy
from fmpy.model_description import ModelDescription

from gpi_cosim.errors import ConformanceWarning, FmuError, nonconformant
from gpi_cosim.fmi.archive import check_archive, open_archive
from gpi_cosim.fmi.units import declared_unit
from gpi_cosim.fmi.versions import FIX as VERSION_FIX
from gpi_cosim.fmi.versions import FmiVersion, fmi_version_named

__all__ = ["ModelDescriptionWarning", "fmu_version", "read_description", "trim_version_in",
           "validation_problems"]


class ModelDescriptionWarning(ConformanceWarning):
    """An FMU's modelDescription.xml breaks the FMI standard, yet can be read."""


#: The most characters of one problem quoted in a message.
_QUOTED = 300


def _one_line(text: str) -> str:
    return " ".join(str(text).split())[:_QUOTED]


def _problems(error: Exception) -> list[str]:
    """What fmpy's strict reader found: its ValidationError's problems, else
    :func:`_described` of the error."""
    problems = getattr(error, "problems", None) or [_described(error)]
    return [_one_line(p) for p in problems]


def _described(error: Exception) -> str:
    """An error raised inside fmpy's reader, as a reader of the file would say it: a
    lookup that failed is something the file refers to and does not define."""
    if isinstance(error, KeyError) and error.args:
        return (f"it refers to {error.args[0]!r}, which it does not define (a unit, a type, "
                "a valueReference or a variable's index)")
    if isinstance(error, IndexError):
        return "an index (a ModelStructure index or a derivative's) names no variable"
    if isinstance(error, TypeError | AttributeError | ValueError):
        return f"an element lacks what it needs or has a malformed value ({error})"
    return str(error)


def _unit_none(error: Exception) -> bool:
    """Whether fmpy's strict reader failed looking up the display units of the unit None:
    a failure it cannot put in words, which the lenient reading can
    (:func:`_display_units_without_unit`)."""
    return isinstance(error, KeyError) and error.args == (None,)


def _version_trimmed(path: Path):
    """``(source, padded)``: ``source()`` is what fmpy reads, the file itself or, when its
    ``fmiVersion`` has spaces around it (``padded``, which fmpy takes for an unknown
    version), a copy of its description with the attribute trimmed (and of its
    ``sources/buildDescription.xml``, which fmpy reads too); ``padded`` is None when the
    file states its version plainly."""
    build = "sources/buildDescription.xml"
    with open_archive(path) as archive:
        text = _root_attribute(path, archive, "fmiVersion")
        if text is None or text == text.strip():
            return (lambda: str(path)), None
        xml = archive.read("modelDescription.xml")
        sources = archive.read(build) if build in archive.namelist() else None
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as copy:
        copy.writestr("modelDescription.xml", _trimmed(xml))
        if sources is not None:
            copy.writestr(build, sources)
    return (lambda: io.BytesIO(buffer.getvalue())), text


def _trimmed(xml: bytes) -> bytes:
    """A model description's bytes with its ``fmiVersion`` stripped of spaces."""
    return re.sub(rb"""fmiVersion\s*=\s*(["'])\s*([^"']*?)\s*\1""", rb'fmiVersion="\2"',
                  xml, count=1)


def trim_version_in(folder) -> None:
    """Strip the spaces around ``fmiVersion`` in an unpacked FMU's model description, which
    fmpy's source build reads again from ``folder`` (read with a warning before)."""
    path = Path(folder) / "modelDescription.xml"
    xml = path.read_bytes()
    if (trimmed := _trimmed(xml)) != xml:
        path.write_bytes(trimmed)


def _source(path: Path, version: FmiVersion, strict: bool | None):
    """What fmpy reads (see :func:`_version_trimmed`); an ``fmiVersion`` with spaces around
    it is a warning, refused if strict."""
    source, padded = _version_trimmed(path)
    if padded is not None:
        nonconformant(f"modelDescription.xml states fmiVersion {padded!r}, with spaces the "
                      "standard does not allow", FmuError, strict=strict, source=path,
                      key="fmiVersion", category=ModelDescriptionWarning,
                      read_anyway=f"read as FMI {version.name}",
                      fix=f'write fmiVersion="{padded.strip()}", or drop --strict')
    return source


def validation_problems(path) -> list[str]:
    """Every problem fmpy's full validation finds in the FMU's model description (names,
    model structure too), in words a reader of the file understands (:func:`_described`),
    as ``gpi-cosim check`` lists them; the archive is checked first (:func:`fmu_version`).
    """
    source, padded = _version_trimmed(Path(path))
    problems = [f"fmiVersion {padded!r} has spaces around it"] if padded is not None else []
    try:
        fmpy.read_model_description(source(), validate=True, validate_variable_names=True,
                                    validate_model_structure=True)
    except Exception as error:  # noqa: BLE001 - fmpy raises bare Exception too
        try:
            lenient = fmpy.read_model_description(source(), validate=False)
        except Exception:  # noqa: BLE001 - unreadable: the strict reader's words
            lenient = None
        problems += (lenient is not None and _unit_none(error)
                     and _display_units_without_unit(lenient)) or _problems(error)
    return problems


def _display_units_without_unit(description: ModelDescription) -> list[str]:
    """The variables that declare a ``displayUnit`` but no ``unit`` (FMI defines a display
    unit only as another view of the unit; fmpy's validation stops at the first)."""
    return [f'variable "{v.name}" (line {v.sourceline}) declares displayUnit '
            f'"{v.displayUnit}" but no unit, so its value is read as SI, not in '
            f'{v.displayUnit}' for v in description.modelVariables
            if v.displayUnit and not declared_unit(v)]


def fmu_version(path, max_unpacked_size: int | None = None) -> FmiVersion:
    """The FMU's FMI version, read from its archive before anything else (steps 1 and 2
    of the module's policy).

    Raises
    ------
    FmuError
        Unless ``path`` is a safe zip archive holding a modelDescription.xml of a
        supported version.
    """
    path = Path(path)
    if path.is_dir():
        raise FmuError("is a folder, not an .fmu file", source=path,
                       fix="name the FMU file itself")
    if not path.is_file():
        raise FmuError("no such FMU file", source=path, fix="check the path (a scenario's "
                       "plant.fmu is relative to the scenario file)")
    if not zipfile.is_zipfile(path):
        empty = path.stat().st_size == 0
        raise FmuError(f"not an FMU ({'an empty file' if empty else 'not a zip archive'})",
                       source=path, fix="export the FMU again (a copy cut short or another "
                       "kind of file?)")
    with open_archive(path) as archive:
        check_archive(path, archive, max_unpacked_size)
        names = archive.namelist()
        if "modelDescription.xml" not in names:
            nested = sorted((n for n in names if n.endswith("/modelDescription.xml")),
                            key=len)
            if nested:
                raise FmuError(f"the archive holds {nested[0]}, not modelDescription.xml at "
                               "its root", source=path, fix="zip the folder's contents, not "
                               "the folder")
            raise FmuError("not an FMU (the archive has no modelDescription.xml)",
                           source=path, fix=VERSION_FIX)
        return fmi_version_named(_root_attribute(path, archive, "fmiVersion"), path)


def _root_attribute(path: Path, archive: zipfile.ZipFile, name: str) -> str | None:
    """The attribute ``name`` of the model description's root element (None if it has
    none), read from the first tag alone."""
    try:
        with archive.open("modelDescription.xml") as member:
            for _, element in ElementTree.iterparse(member, events=("start",)):
                return element.get(name)
    except (ElementTree.ParseError, OSError, RuntimeError, zipfile.BadZipFile) as error:
        raise FmuError(f"invalid modelDescription.xml ({_one_line(error)})", source=path,
                       fix="fix the exporter's output or run `gpi-cosim check` on it") from None
    return None


def read_description(path, max_unpacked_size: int | None = None,
                     strict: bool | None = None) -> ModelDescription:
    """Read and check an FMU's model description; see the module for the policy.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.
    max_unpacked_size : int, optional
        The most bytes its members may unpack to; 1 GiB for None.
    strict : bool, optional
        Refuse a description that breaks the standard yet can be read;
        :data:`gpi_cosim.errors.STRICT` (``--strict``) if None.

    Returns
    -------
    fmpy.model_description.ModelDescription

    Raises
    ------
    FmuError
        If the file is missing, not a zip, not an FMU of FMI 2.0 or 3.0, holds an unsafe
        member path or members beyond the limit, or its XML cannot be read; if strict, also when it
        breaks the standard (naming the file and the rule).

    Warns
    -----
    ModelDescriptionWarning
        When not strict, once for a description that breaks the standard yet can be read.
    """
    path = Path(path)
    version = fmu_version(path, max_unpacked_size)
    source = _source(path, version, strict)
    try:
        return fmpy.read_model_description(source(), validate=True)
    except Exception as error:  # noqa: BLE001 - fmpy raises bare Exception too
        problems, unit_none = _problems(error), _unit_none(error)  # not `error` itself:
        # kept, its traceback would hold fmpy's open member of the archive until a GC
    try:
        description = fmpy.read_model_description(source(), validate=False)
    except Exception:  # noqa: BLE001 - the strict reader's words say it best
        more = f"; and {len(problems) - 1} more" if len(problems) > 1 else ""
        raise FmuError(f"invalid modelDescription.xml ({problems[0]}{more})", source=path,
                       fix="fix the exporter's output or run `gpi-cosim check` on it") from None
    _check_names(path, description)
    problems = (unit_none and _display_units_without_unit(description)) or problems
    if version.number == 3 and description.guid is None:
        _token_from_guid(path, description, strict)
    more = f"; and {len(problems) - 1} more" if len(problems) > 1 else ""
    nonconformant(f"modelDescription.xml breaks the FMI {version.name} "
                  f"standard ({problems[0]}{more})", FmuError, strict=strict, source=path,
                  category=ModelDescriptionWarning,
                  read_anyway="read anyway (`gpi-cosim check` lists every problem; --strict "
                  "refuses such an FMU)",
                  fix="fix the exporter's output, or drop --strict to read it with a warning")
    return description


def _token_from_guid(path: Path, description: ModelDescription, strict: bool | None) -> None:
    """An FMI 3.0 description without ``instantiationToken``: its FMI 2.0 ``guid``, if it
    has one, is the token (a warning; refused if strict), else FmuError: the binary is
    instantiated with it."""
    with open_archive(path) as archive:
        guid = _root_attribute(path, archive, "guid")
    if guid is None:
        raise FmuError("modelDescription.xml has no instantiationToken, which FMI 3.0 "
                       "instantiates the binary with", source=path, key="instantiationToken",
                       fix="export the FMU again")
    nonconformant("modelDescription.xml names its instantiationToken 'guid', as FMI 2.0 does",
                  FmuError, strict=strict, source=path, category=ModelDescriptionWarning,
                  read_anyway="its guid is used as the instantiationToken",
                  fix="rename the attribute instantiationToken, or drop --strict")
    description.guid = guid


def _check_names(path: Path, description: ModelDescription) -> None:
    """FmuError if two variables share a name: no name would say which one it means."""
    seen = {}
    for variable in description.modelVariables:
        if variable.name in seen:
            raise FmuError(f"modelDescription.xml names two variables {variable.name!r} "
                           f"(lines {seen[variable.name]} and {variable.sourceline}), so the "
                           "name is ambiguous", source=path, key=variable.name,
                           fix="export the FMU again with unique variable names")
        seen[variable.name] = variable.sourceline


def provides_directional_derivatives(unzip_dir) -> bool:
    """Whether the extracted FMU's Model Exchange interface provides directional derivatives.

    FMI 2.0 spells the flag ``providesDirectionalDerivative``, FMI 3.0
    ``providesDirectionalDerivatives`` (which fmpy does not keep); either is accepted.

    Parameters
    ----------
    unzip_dir : path-like
        The folder the FMU was extracted into.
    """
    try:
        root = ElementTree.parse(Path(unzip_dir) / "modelDescription.xml").getroot()
    except (OSError, ElementTree.ParseError):
        return False
    element = root.find("ModelExchange")
    if element is None:
        return False
    return any(element.get(flag) in ("true", "1") for flag in
               ("providesDirectionalDerivative", "providesDirectionalDerivatives"))
