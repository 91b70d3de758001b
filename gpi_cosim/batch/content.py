"""What travels to a cluster's workers by content: FMUs and plug-in modules, by sha256.

A worker of a cluster shares no disk with the client, so nothing a run needs goes by
the client's path:

- every FMU of a run's plant (its own, a built-in plant's, each component's of a system
  or an SSP) is named by :func:`fmu_key` and travels as its bytes, keyed by their
  sha256;
- a user's ``package.module:Class`` nominal model that is not an installed
  distribution (a module beside the scenario file, or on the client's ``PYTHONPATH``)
  travels as a zip of its top-level module or package (:func:`module_archive`), keyed
  by its sha256, and is imported from that zip on the worker.

The client keeps one :class:`Shipment` per sweep: it says which blobs each run needs
and holds each blob once. A worker writes each blob once into its cache folder
(:func:`store_blob`, under :func:`cache_folder`) and rewrites a run's plant onto the
cached files (:func:`localized`).

Imports: errors, fmi.build (on first use).
"""

from __future__ import annotations

import hashlib
import io
import os
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

from gpi_cosim.errors import GpiCosimError

#: The folder, in a worker's own directory, where the blobs it received are kept.
CACHE_NAME = "gpi-cosim-cache"
#: Top-level modules that every worker has: gpi-cosim's own.
_OWN = ("gpi_cosim", "builtins")
#: A fixed time stamp for the members of a module archive, so its bytes (and sha256)
#: depend only on the files' names and content.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def sha256_hex(data: bytes) -> str:
    """The sha256 of ``data``, in hex."""
    return hashlib.sha256(data).hexdigest()


def fmu_key(fmu, model: str | None, fmi_version: int) -> str:
    """The name of an FMU the same on the client and on a worker: the client's path of a
    given FMU file, else the built-in plant and its FMI version."""
    return str(fmu) if fmu is not None else f"{model}:fmi{fmi_version}"


def plant_fmus(spec) -> list[tuple[str, Path | None, str | None]]:
    """``(fmu_key, FMU file or None, built-in plant or None)`` of every FMU of a plant (its
    own, or each component's).

    Parameters
    ----------
    spec : PlantSpec
    """
    if spec.system is None:
        return [(fmu_key(spec.fmu, spec.model, spec.fmi_version), spec.fmu, spec.model)]
    return [(fmu_key(c.fmu, c.model, spec.fmi_version), c.fmu, c.model)
            for c in spec.system.components]


def client_file(fmu: Path | None, model: str | None, fmi_version: int) -> Path:
    """The client's FMU file: ``fmu``, or the built-in plant's (built on first use)."""
    if fmu is not None:
        return Path(fmu)
    from gpi_cosim.fmi.build import fmu_path

    return fmu_path(model, fmi_version)


def localized(spec, files: dict[str, str]):
    """``spec`` with every FMU replaced by the worker's cached copy.

    Parameters
    ----------
    spec : PlantSpec or None
    files : dict of str to str
        :func:`fmu_key` -> the cached file on this worker.

    Returns
    -------
    PlantSpec or None
        A built-in plant keeps its ``model`` (its units and defaults) and opens the
        cached FMU. None if ``spec`` is None or one of its FMUs is not in ``files``.
    """
    if spec is None:
        return None
    try:
        if spec.system is None:
            return replace(spec, fmu=Path(files[fmu_key(spec.fmu, spec.model,
                                                         spec.fmi_version)]))
        components = tuple(replace(c, fmu=Path(files[fmu_key(c.fmu, c.model,
                                                              spec.fmi_version)]))
                           for c in spec.system.components)
    except KeyError:
        return None
    return replace(spec, system=replace(spec.system, components=components))


def _shipped_top(cls: type) -> str | None:
    """The top-level module of a user's model class that must travel, or None: gpi-cosim's
    own models, and modules of an installed distribution (installed on every worker)."""
    from importlib.metadata import packages_distributions

    top = cls.__module__.split(".")[0]
    if top in _OWN or top in sys.stdlib_module_names or top in packages_distributions():
        return None
    module = sys.modules.get(top)
    return top if getattr(module, "__file__", None) else None


def module_archive(cls: type) -> tuple[str, bytes] | None:
    """A zip of the top-level module (or whole package) that defines ``cls``.

    Returns
    -------
    (str, bytes) or None
        The top-level name and the archive (its members' ``.py`` files, sorted, with a
        fixed time stamp: the same files give the same bytes). None when the module need
        not travel (:func:`_shipped_top`).
    """
    top = _shipped_top(cls)
    if top is None:
        return None
    file = Path(sys.modules[top].__file__)
    if file.name == "__init__.py":
        root = file.parent.parent
        members = sorted(p for p in file.parent.rglob("*.py") if "__pycache__" not in p.parts)
    else:
        root, members = file.parent, [file]
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in members:
            info = zipfile.ZipInfo(path.relative_to(root).as_posix(), _ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, path.read_bytes())
    return top, buffer.getvalue()


class Shipment:
    """The client's side: which blobs each run needs, each blob read once.

    Attributes
    ----------
    blobs : dict of str to bytes
        sha256 -> bytes, of every FMU and module archive seen so far.
    """

    def __init__(self):
        self.blobs: dict[str, bytes] = {}
        self._files: dict[str, str] = {}  # fmu_key -> sha256
        self._modules: dict[type, str | None] = {}  # model class -> archive sha256

    def _add(self, data: bytes) -> str:
        digest = sha256_hex(data)
        self.blobs.setdefault(digest, data)
        return digest

    def needs(self, scenario) -> tuple[dict[str, str], tuple[str, ...]]:
        """``({fmu_key: sha256}, (module sha256, ...))`` of one run's scenario.

        Raises
        ------
        GpiCosimError
            If an FMU file cannot be read.
        """
        files = {}
        for key, fmu, model in plant_fmus(scenario.plant):
            if key not in self._files:
                path = client_file(fmu, model, scenario.plant.fmi_version)
                try:
                    self._files[key] = self._add(path.read_bytes())
                except OSError as error:
                    raise GpiCosimError(f"cannot read the FMU to send to the workers "
                                        f"({error.strerror or error})", source=path) from None
            files[key] = self._files[key]
        cls = type(scenario.controller.model)
        if cls not in self._modules:
            archive = module_archive(cls)
            self._modules[cls] = None if archive is None else self._add(archive[1])
        module = self._modules[cls]
        return files, () if module is None else (module,)


def cache_folder() -> Path:
    """This worker's cache of received blobs: ``gpi-cosim-cache`` in the Dask worker's
    ``local_directory``, else in the working directory."""
    try:
        from distributed import get_worker

        base = Path(get_worker().local_directory)
    except (ImportError, ValueError):  # not in a Dask worker
        base = Path.cwd()
    folder = base / CACHE_NAME
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    return folder


def store_blob(folder: Path, digest: str, data: bytes, suffix: str) -> Path:
    """``folder/<digest><suffix>``, written once (through a partial file) and checked.

    Raises
    ------
    GpiCosimError
        If ``data`` is not what ``digest`` names (damaged on the way).
    """
    path = folder / f"{digest}{suffix}"
    if path.is_file():
        return path
    if sha256_hex(data) != digest:
        raise GpiCosimError(f"a file sent to the worker arrived damaged (sha256 {digest[:12]}…)",
                            fix="run the sweep again")
    partial = folder / f".{digest}.{os.getpid()}.partial"
    partial.write_bytes(data)
    os.replace(partial, path)
    return path
