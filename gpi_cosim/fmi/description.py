"""An FMU's model description, read by one policy: :func:`read_description`.

Every part of gpi-cosim that reads a model description (plants, system components,
``inspect``, ``check``, the export's verification, the report's units) reads it here:

1. the archive's directory is checked first (:func:`gpi_cosim.fmi.archive.check_archive`),
   so nothing of an unsafe or oversized archive is read;
2. fmpy reads it strictly (``validate=True``: the FMI XSD, then fmpy's rules: variability
   allowed for the type, start values required, legal causality × variability ×
   initial, units defined, unique names);
3. if that fails, fmpy reads it leniently (``validate=False``). If that works, the
   violation does not stop the FMU from loading: one :class:`ModelDescriptionWarning`
   line names the file and the first rule broken, or with ``--strict`` an
   :class:`~gpi_cosim.errors.FmuError` does (:func:`gpi_cosim.errors.nonconformant`).
   If it fails too, the XML is unreadable: an FmuError names what stops it. Two
   variables of one name are refused either way, since a name would not say which.

Imports: errors, fmi.archive, and fmpy.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import fmpy
from fmpy.model_description import ModelDescription

from gpi_cosim.errors import ConformanceWarning, FmuError, nonconformant
from gpi_cosim.fmi.archive import check_archive, open_archive

__all__ = ["ModelDescriptionWarning", "read_description"]


class ModelDescriptionWarning(ConformanceWarning):
    """An FMU's modelDescription.xml breaks the FMI standard, yet can be read."""


#: The most characters of one problem quoted in a message.
_QUOTED = 300


def _one_line(text: str) -> str:
    return " ".join(str(text).split())[:_QUOTED]


def _problems(error: Exception) -> list[str]:
    """What fmpy's strict reader found: its ValidationError's problems, else its message."""
    problems = getattr(error, "problems", None) or [str(error)]
    return [_one_line(p) for p in problems]


def _check_file(path: Path, max_unpacked_size: int | None) -> None:
    """FmuError unless ``path`` is a safe zip archive holding a modelDescription.xml."""
    if path.is_dir():
        raise FmuError(f"{path}: is a folder, not an .fmu file; name the FMU file itself")
    if not path.is_file():
        raise FmuError(f"{path}: no such FMU file; check the path (a scenario's plant.fmu is "
                       "relative to the scenario file)")
    if not zipfile.is_zipfile(path):
        raise FmuError(f"{path}: not an FMU (not a zip archive); export the plant again as an "
                       "FMI 2.0 or 3.0 FMU")
    with open_archive(path) as archive:
        check_archive(path, archive, max_unpacked_size)
        if "modelDescription.xml" not in archive.namelist():
            raise FmuError(f"{path}: not an FMU (the archive has no modelDescription.xml); "
                           "export the plant again as an FMI 2.0 or 3.0 FMU")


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
        If the file is missing, not a zip, not an FMU, holds an unsafe member path or
        members beyond the limit, or its XML cannot be read; if strict, also when it
        breaks the standard (naming the file and the rule).

    Warns
    -----
    ModelDescriptionWarning
        When not strict, once for a description that breaks the standard yet can be read.
    """
    path = Path(path)
    _check_file(path, max_unpacked_size)
    try:
        return fmpy.read_model_description(str(path), validate=True)
    except Exception as error:  # noqa: BLE001 - fmpy raises bare Exception too
        problems = _problems(error)
    try:
        description = fmpy.read_model_description(str(path), validate=False)
    except Exception as error:  # noqa: BLE001
        raise FmuError(f"{path}: invalid modelDescription.xml ({_one_line(error)}); fix the "
                       "exporter's output or run `gpi-cosim check` on it") from None
    _check_names(path, description)
    more = f"; and {len(problems) - 1} more" if len(problems) > 1 else ""
    nonconformant(f"{path}: modelDescription.xml breaks the FMI {description.fmiVersion} "
                  f"standard ({problems[0]}{more})", FmuError, strict=strict,
                  category=ModelDescriptionWarning,
                  read_anyway="read anyway (`gpi-cosim check` lists every problem; --strict "
                  "refuses such an FMU)",
                  fix="fix the exporter's output, or drop --strict to read it with a warning")
    return description


def _check_names(path: Path, description: ModelDescription) -> None:
    """FmuError if two variables share a name: no name would say which one it means."""
    seen = {}
    for variable in description.modelVariables:
        if variable.name in seen:
            raise FmuError(f"{path}: modelDescription.xml names two variables "
                           f"{variable.name!r} (lines {seen[variable.name]} and "
                           f"{variable.sourceline}), so the name is ambiguous; export the FMU "
                           "again with unique variable names")
        seen[variable.name] = variable.sourceline
