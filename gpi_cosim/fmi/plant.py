"""An FMU as a plant: open it through fmpy, look up variables, start, step and close it.

:class:`Plant` is what the rest of gpi-cosim holds. It reads and checks the model
description (:func:`gpi_cosim.fmi.description.read_description`, re-exported here),
picks the interface, loads the binary (building a source-code FMU if there is no binary
for this platform) and drives one of the four adapters of :mod:`gpi_cosim.fmi.adapters`,
which keep every FMI detail; the role and unit checks live in :mod:`gpi_cosim.fmi.roles`,
behind thin methods.

The hot path of the master uses :meth:`Plant.reader`, :meth:`Plant.writer` and
:meth:`Plant.stepper`: ctypes calls bound once to preallocated arrays, so that a
sample costs no allocation and no lookup by name. Their status codes compare with
:data:`FMI_FAILURE`, and :meth:`Plant.fail` turns a failed one into an FmuError.

Imports: errors, fmi.adapters, fmi.archive, fmi.description, fmi.roles, fmi.versions,
fmi.build (a source FMU's build log, on use), and fmpy.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import fmpy
from fmpy.model_description import ScalarVariable

from gpi_cosim.errors import FmuError, GpiCosimError, nonconformant
from gpi_cosim.fmi.adapters import (
    FMI_FAILURE,
    MessageLog,
    adapter_classes,
    new_fmu,
    platform_name,
)
from gpi_cosim.fmi.archive import extract_archive
from gpi_cosim.fmi.description import (
    ModelDescriptionWarning,
    read_description,
    trim_version_in,
)
from gpi_cosim.fmi.roles import (
    FLOAT64_TYPES,
    RoleChecks,
    closest_names,
    si_conversion,
    start_type,
)
from gpi_cosim.fmi.versions import FMI_VERSIONS, fmi_version

__all__ = ["FMI_FAILURE", "Plant", "read_description"]


class SourceBuilt(UserWarning):
    """An FMU without a binary for this platform, compiled from its ``sources/`` (a
    one-line note: its code is then this machine's build of the exporter's C)."""


class Plant(RoleChecks):
    """An FMU opened as a plant.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.
    interface : {"auto", "cs", "me"}
        Co-Simulation, Model Exchange, or CS when the FMU offers it.
    instance_name : str
        Name given to the FMU instance.
    tolerance : float
        Relative tolerance of CVODE for Model Exchange (absolute: this times each
        state's nominal value); unused for Co-Simulation.
    max_unpacked_size : int, optional
        The most bytes the archive's members may unpack to (``plant.max_unpacked_size``);
        1 GiB for None.
    label : str, optional
        How the errors of the running FMU name it; ``path`` if None (an .ssp's member,
        unpacked into the cache, is named as the archive's: ``plant.ssp/resources/arm.fmu``).

    Raises
    ------
    FmuError
        If the FMU is missing, corrupt, holds an unsafe member path or members beyond
        the limit, lacks the interface, or has no binary for this platform; with
        ``--strict``, if its model description breaks the standard. Nothing is left in
        ``$TMPDIR``.

    Warns
    -----
    ConformanceWarning
        If its model description breaks the standard yet can be read (not strict).

    Examples
    --------
    >>> plant = Plant("SingleLinkManipulator_fmi2.fmu")          # doctest: +SKIP
    >>> plant.start({"theta0": 1.0}, start_time=0.0)             # doctest: +SKIP
    >>> plant.get(["theta"])                                     # doctest: +SKIP
    [1.0]
    """

    def __init__(self, path, interface: str = "auto", instance_name: str = "plant",
                 tolerance: float = 1e-11, max_unpacked_size: int | None = None,
                 label: str | None = None):
        self.path = Path(path)
        self.label = label or str(self.path)
        self.tolerance = tolerance
        self.description = read_description(self.path, max_unpacked_size)
        md = self.description
        self.interface = self._pick_interface(interface)
        # fmpy names platforms the FMI 2 way ("linux64") for both versions.
        platforms = fmpy.supported_platforms(str(self.path))
        here = platform_name(md, self.path)
        if fmpy.platform not in platforms and "c-code" not in platforms:
            raise FmuError(f"no binary for this platform ({here})", source=self.path,
                           fix=f"the FMU has {', '.join(platforms) or 'no binaries'}: export "
                           f"it for {here} or as a source-code FMU")
        adapter_class, fmu_class = adapter_classes(md, self.interface, self.path)
        self.unzip_dir = extract_archive(self.path, max_unpacked_size)
        self.log = MessageLog()
        try:
            if fmpy.platform not in platforms:
                self._build_from_source()
                others = sorted(set(platforms) - {"c-code"})
                warnings.warn(f"{self.path}: compiled from its sources for {fmpy.platform} "
                              f"(its binaries are for {', '.join(others) or 'no platform'})",
                              SourceBuilt, stacklevel=2)
            else:
                _find_binary(md, self.interface, Path(self.unzip_dir), self.path, here)
            try:
                fmu = new_fmu(fmu_class, md, self.interface, self.unzip_dir, instance_name)
            except Exception as error:
                raise FmuError(f"cannot load its binary ({error})", source=self.path,
                               fix=f"rebuild the FMU for {here}") from None
            self.adapter = adapter_class(fmu, self.log, self.label)
            self.adapter.instantiate()
        except BaseException:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            raise
        self._variables = {v.name: v for v in md.modelVariables}
        self._running = False
        self.can_reset = True
        self._start_kinds: dict = {}  # name -> (type, variable) of each start value set

    def _pick_interface(self, interface: str) -> str:
        """The interface to open: ``interface``, or the first offered for ``"auto"``."""
        md = self.description
        offered = [name for name, part in (("cs", md.coSimulation), ("me", md.modelExchange))
                   if part is not None]
        if interface == "auto":
            interface = offered[0] if offered else "cs"
        if interface not in offered:
            raise FmuError(f"the FMU offers no {interface.upper()} interface (it offers "
                           f"{', '.join(offered) or 'none'})", source=self.path,
                           key="plant.interface",
                           fix=f"set plant.interface to one of {offered}")
        return interface

    def _build_from_source(self) -> None:
        """Build the FMU's sources for this platform (fmpy's CMake project), the
        compiler's output in a log: on failure, its first error line and the log's path."""
        from fmpy.build import build_platform_binary

        missing = [tool for tool in ("cmake", "cc") if shutil.which(tool) is None]
        if missing:
            raise FmuError(f"no binary for this platform, and its sources cannot be built "
                           f"here ({' and '.join(missing)} not found)", source=self.path,
                           fix="install a C compiler and cmake, or use an FMU with a binary "
                           f"for {fmpy.platform}")
        handle, log = tempfile.mkstemp(prefix=f"{self.path.stem}-", suffix=".log",
                                       dir=_log_folder())
        try:
            trim_version_in(self.unzip_dir)  # a padded fmiVersion, read with a warning
            with _output_to(handle):
                build_platform_binary(os.path.abspath(self.unzip_dir))
        except Exception as error:  # noqa: BLE001 - CalledProcessError, or CMake's own
            first = next((line.strip() for line in Path(log).read_text(errors="replace")
                          .splitlines() if "error" in line.lower()), str(error)).replace(
                f"{os.path.abspath(self.unzip_dir)}{os.sep}", "")  # sources/model.c:1:2: …
            raise FmuError(f"no binary for this platform, and building its sources failed "
                           f"({first[:300]})", source=self.path,
                           fix=f"fix the FMU's sources or export it with a binary for "
                           f"{fmpy.platform}; full log: {log}") from None
        os.unlink(log)

    # --- variables ---------------------------------------------------------------------
    def variable(self, name: str, key: str = "plant",
                 causality: str | None = None) -> ScalarVariable:
        """The FMU variable called ``name``.

        Parameters
        ----------
        name : str
            The variable's name.
        key : str
            The scenario key quoted in errors.
        causality : str, optional
            The causality its part needs; a missing name's suggestions have it first.

        Raises
        ------
        FmuError
            If the FMU has no such variable; the message lists the closest names.
        """
        try:
            return self._variables[name]
        except KeyError:
            close = closest_names(name, {n: v.causality for n, v in self._variables.items()},
                                  causality)
            raise FmuError(f"{self.path.name} has no variable '{name}'", key=key,
                           fix=f"{close} (`gpi-cosim inspect {self.path}` lists all)") from None

    def si_conversion(self, name: str, quantity: str, key: str) -> tuple[float, float]:
        """``(factor, offset)`` to SI; see :func:`gpi_cosim.fmi.roles.si_conversion`."""
        return si_conversion(self, name, quantity, key)

    def references(self, names, key: str = "plant") -> list[int]:
        """Value references of the named variables."""
        return [self.variable(name, key).valueReference for name in names]

    # --- running ------------------------------------------------------------------------
    def start(self, values: dict[str, float] | None = None, start_time: float = 0.0,
              stop_time: float | None = None) -> None:
        """(Re)initialize the plant at ``start_time`` with start values and parameters.

        A second call resets the instance (``fmiXReset``) or, where the FMU cannot
        reset, frees and instantiates it again. The FMU's log is emptied first, so that an
        error of this run never quotes a message of an earlier one.

        Parameters
        ----------
        values : dict of str to float
            Start values and parameters by FMU variable name.
        start_time, stop_time : float
            The experiment interval [s].
        """
        grouped = self._start_values(values or {})
        self.log.messages.clear()
        if self._running:
            self._restart()
        adapter = self.adapter
        self._running = True

        def set_start():
            for kind, (references, typed) in grouped.items():
                if kind in FLOAT64_TYPES:
                    adapter.set_values(references, typed)
                else:
                    adapter.set_typed(kind, references, typed)

        adapter.initialize(start_time, stop_time, set_start)
        adapter.start_run(start_time, self.description, self.tolerance)

    def _start_values(self, values: dict[str, float]) -> dict[str, tuple[list, list]]:
        """``{type: (value references, values)}`` of the start values, each type set by its
        own call (:func:`gpi_cosim.fmi.roles.start_type`); Float64's under ``"Real"``."""
        grouped: dict[str, tuple[list, list]] = {}
        known = self._start_kinds  # the description never changes: looked up once a name
        for name, value in values.items():
            if name not in known:
                variable = self.variable(name, "plant.start")
                known[name] = start_type(self, variable, name, value, "plant.start"), variable
            elif known[name][0] not in FLOAT64_TYPES:  # the value must fit its type
                start_type(self, known[name][1], name, value, "plant.start")
            kind, variable = known[name]
            references, typed = grouped.setdefault("Real" if kind in FLOAT64_TYPES else kind,
                                                   ([], []))
            references.append(variable.valueReference)
            typed.append(float(value))
        return grouped

    def _restart(self) -> None:
        if self.can_reset:
            try:
                self.adapter.reset()
                return
            except FmuError:
                self.can_reset = False
        self.adapter.free()
        fmu = new_fmu(type(self.adapter.fmu), self.description, self.interface,
                      self.unzip_dir, self.adapter.fmu.instanceName)
        self.adapter = type(self.adapter)(fmu, self.log, self.label)
        self.adapter.instantiate()

    def get(self, names) -> list[float]:
        """Current values of the named variables (slow path, for setup and checks)."""
        return self.adapter.get_values(self.references(names))

    def set_parameters(self, values: dict[str, float], time: float) -> None:
        """Change tunable parameters mid-run at ``time`` [s]."""
        self.adapter.fmu_time = time
        self.adapter.set_tunable(self.references(values, "events"),
                                 [float(v) for v in values.values()])

    def reader(self, names):
        """Bound ``(call, values)`` reading the named outputs; see the module docstring."""
        return self.adapter.reader(self.references(names))

    def writer(self, names):
        """Bound ``(call, values)`` writing the named inputs."""
        return self.adapter.writer(self.references(names))

    def stepper(self):
        """``step(t, h) -> status``: advance the plant from t [s] by h [s]."""
        return self.adapter.step_call()

    def native_handles(self):
        """The instance and the FMU's functions for the loop in C
        (:class:`gpi_cosim.fmi.adapters.NativeHandles`); before :meth:`start`, a Model
        Exchange plant's have no functions yet (its integration starts with the run)."""
        if self.interface == "me" and not self._running:
            from gpi_cosim.fmi.adapters import NativeHandles

            return NativeHandles(self.adapter.version, "me", 0, {})
        return self.adapter.native_handles()

    def fail(self, what: str, status: int) -> FmuError:
        """An :class:`FmuError` for a failed hot-path call."""
        return self.adapter.fail(what, status)

    def close(self) -> None:
        """Terminate and free the instance, and delete the extracted files; once (a
        second free of an instance crashes many FMUs)."""
        if self.__dict__.get("_closed"):
            return
        self._closed = True
        try:
            if self._running:
                try:
                    self.adapter.terminate()
                except FmuError:
                    pass  # a failed instance may refuse; freeing it is what matters
            self.adapter.free()
        finally:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _find_binary(md, interface: str, unzip_dir: Path, source: Path, here: str) -> None:
    """Check that the extracted FMU has its binary where its standard puts it,
    ``binaries/<platform>/<modelIdentifier>.so``; one in the other FMI version's folder
    (``x86_64-linux`` in an FMI 2.0 FMU) is used with a warning.

    Raises
    ------
    FmuError
        Naming what the archive holds instead, if the binary is not there.
    """
    part = md.coSimulation if interface == "cs" else md.modelExchange
    name = f"{part.modelIdentifier}{fmpy.sharedLibraryExtension}"
    binaries = unzip_dir / "binaries"
    wanted = binaries / here / name
    if wanted.is_file():
        return
    other = next((binaries / v.platform() / name for v in FMI_VERSIONS.values()
                  if v.platform() != here and (binaries / v.platform() / name).is_file()), None)
    if other is not None:
        nonconformant(f"its binary is in binaries/{other.parent.name}/, which FMI "
                      f"{fmi_version(md, source).name} names binaries/{here}/", FmuError,
                      source=source,
                      category=ModelDescriptionWarning, read_anyway="loaded from there",
                      fix=f"move the binary to binaries/{here}/, or drop --strict")
        wanted.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(other, wanted)
        return
    held = sorted(str(f.relative_to(binaries)) for f in binaries.rglob("*") if f.is_file())
    raise FmuError(f"its binary should be binaries/{here}/{name} (the modelIdentifier "
                   f"{part.modelIdentifier!r}), but binaries/ holds "
                   f"{', '.join(held[:4]) or 'nothing'}", source=source,
                   fix="name the binary after the modelIdentifier, or export the FMU again")


def _log_folder() -> Path | None:
    """Where a source FMU's build log is kept: the cache's ``logs/`` (as the built-in
    plants' are), else the temporary folder."""
    from gpi_cosim.fmi.build.cache import cache_root, writable

    try:
        return writable(cache_root() / "logs")
    except GpiCosimError:  # a read-only cache
        return None


@contextlib.contextmanager
def _output_to(handle: int):
    """This process's stdout and stderr (and its children's) to the open file ``handle``,
    which is closed after."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    try:
        os.dup2(handle, 1)
        os.dup2(handle, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, handle):
            os.close(fd)
