"""An FMU as a plant: open it through fmpy, look up variables, step it as CS or ME.

FMI details stay here. Each of FMI 2.0 and 3.0, Co-Simulation and Model Exchange, has
its own adapter class; all four offer the same small interface, so the master never
reads ``fmiVersion``. FMI status codes become :class:`~gpi_cosim.exceptions.FmuError`
here and nowhere deeper.

The hot path of the master uses :meth:`Plant.reader`, :meth:`Plant.writer` and
:meth:`Plant.stepper`: ctypes calls bound once to preallocated arrays, so that a
sample costs no allocation and no lookup by name.
"""

from __future__ import annotations

import abc
import ctypes
import difflib
import os
import shutil
import zipfile
from collections import deque
from functools import partial
from pathlib import Path

import fmpy
from fmpy import fmi2, fmi3
from fmpy.model_description import ModelDescription, ScalarVariable

from .exceptions import FmuError
from .units import SI_UNIT, UnitError, conversion

#: FMI status codes at or above this are failures: discard (a step the FMU could not
#: complete, or one after which it asks to terminate), error and fatal.
FMI_FAILURE = 2
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class MessageLog:
    """The last log messages of an FMU instance, to quote in errors."""

    def __init__(self, size: int = 20):
        self.messages: deque[str] = deque(maxlen=size)

    def add(self, status: int, message: bytes | None) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append(f"[{_STATUS[status] if 0 <= status < 6 else status}] {text}")

    def last(self) -> str:
        return self.messages[-1] if self.messages else "no message logged"


class _NoInput:
    """fmpy's CVODE wrapper applies inputs itself; ours are set by the master."""

    def apply(self, time, continuous=True, discrete=True, after_event=False):
        return None


class _Adapter(abc.ABC):
    """Base of the four FMI adapters: status checks and the fast bound calls."""

    fmi_version = ""
    interface = ""

    def __init__(self, fmu, log: MessageLog, label: str):
        self.fmu = fmu
        self.log = log
        self.label = label
        self.component = None

    # --- status handling -------------------------------------------------------------
    def fail(self, what: str, status: int | None = None) -> FmuError:
        """An :class:`FmuError` for a failed call, quoting the FMU's last message."""
        code = f" returned {_STATUS[status]}" if status is not None and status < 6 else " failed"
        return FmuError(f"{self.label}: {what}{code}: {self.log.last()}")

    def call(self, what: str, function, *args):
        """Call an fmpy method and turn its FMI failure into :class:`FmuError`."""
        try:
            return function(*args)
        except fmpy.fmi1.FMICallException as error:
            raise self.fail(what, error.status) from None
        except FmuError:
            raise
        except Exception as error:  # fmpy raises bare Exception for some failures
            raise FmuError(f"{self.label}: {what} failed: {error}") from None

    # --- the hot path --------------------------------------------------------------------
    def raw(self, name: str):
        """A fresh ctypes pointer to the FMI function ``name``, without argument types.

        Its callers pass ready-made ctypes objects, so no per-call conversion happens;
        this roughly halves the cost of a get or set against fmpy's typed wrappers.
        """
        function = self.fmu.dll[name]
        function.restype = ctypes.c_int
        return function

    def bound(self, name: str, references: list[int], *, fmi3: bool = False):
        """``(call, values)`` for a Get/Set Float64 call bound to preallocated arrays."""
        n = len(references)
        vr = (ctypes.c_uint32 * n)(*references)
        values = (ctypes.c_double * n)()
        size = ctypes.c_size_t(n)
        extra = (size,) if fmi3 else ()
        return partial(self.raw(name), ctypes.c_void_p(self.component), vr, size, values,
                       *extra), values

    @abc.abstractmethod
    def reader(self, references: list[int]):
        """A bound call that reads Float64 variables into a preallocated array.

        Returns
        -------
        call : callable
            ``call() -> status``.
        values : ctypes array of float
            Filled by each call, in the order of ``references``.
        """

    @abc.abstractmethod
    def writer(self, references: list[int]):
        """A bound call that writes a preallocated array to Float64 variables."""

    @abc.abstractmethod
    def step_call(self):
        """A callable ``step(t, h) -> status`` advancing the plant from t by h [s]."""

    # --- setup ---------------------------------------------------------------------------
    def set_values(self, references: list[int], values: list[float]) -> None:
        call, buffer = self.writer(references)
        buffer[:] = values
        status = call()
        if status >= FMI_FAILURE:
            raise self.fail("setting start values or parameters", status)

    def get_values(self, references: list[int]) -> list[float]:
        call, buffer = self.reader(references)
        status = call()
        if status >= FMI_FAILURE:
            raise self.fail("reading variables", status)
        return list(buffer)

    def set_tunable(self, references: list[int], values: list[float]) -> None:
        """Change tunable parameters between steps (CS) or in event mode (ME)."""
        self.set_values(references, values)


class _Fmi2(_Adapter):
    fmi_version = "2.0"

    def instantiate(self):
        callbacks = fmi2.fmi2CallbackFunctions()
        callbacks.logger = fmi2.fmi2CallbackLoggerTYPE(
            lambda env, name, status, category, message: self.log.add(status, message))
        callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
        callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(ctypes.byref(callbacks))
        self.call("instantiation", self.fmu.instantiate, False, callbacks, False)
        self.component = self.fmu.component

    def initialize(self, start_time: float, stop_time: float, set_start) -> None:
        self.call("setupExperiment", self.fmu.setupExperiment, None, start_time, stop_time)
        set_start()
        self.call("enterInitializationMode", self.fmu.enterInitializationMode)
        self.call("exitInitializationMode", self.fmu.exitInitializationMode)

    def reader(self, references):
        return self.bound("fmi2GetReal", references)

    def writer(self, references):
        return self.bound("fmi2SetReal", references)

    def reset(self):
        self.call("fmi2Reset", self.fmu.reset)

    def terminate(self):
        self.call("fmi2Terminate", self.fmu.terminate)

    def free(self):
        self.fmu.freeInstance()


class _Fmi3(_Adapter):
    fmi_version = "3.0"

    def _log_message(self, env, status, category, message):
        self.log.add(status, message)

    def initialize(self, start_time, stop_time, set_start):
        set_start()
        self.call("enterInitializationMode", self.fmu.enterInitializationMode, None,
                  start_time, stop_time)
        self.call("exitInitializationMode", self.fmu.exitInitializationMode)

    def reader(self, references):
        return self.bound("fmi3GetFloat64", references, fmi3=True)

    def writer(self, references):
        return self.bound("fmi3SetFloat64", references, fmi3=True)

    def reset(self):
        self.call("fmi3Reset", self.fmu.reset)

    def terminate(self):
        self.call("fmi3Terminate", self.fmu.terminate)

    def free(self):
        self.fmu.freeInstance()


class Fmi2CoSimulation(_Fmi2):
    """FMI 2.0 Co-Simulation: the FMU's own solver steps it."""

    interface = "cs"

    def step_call(self):
        do_step = partial(self.fmu._functions["fmi2DoStep"], self.component)
        return lambda t, h: do_step(t, h, fmi2.fmi2True)


class Fmi3CoSimulation(_Fmi3):
    """FMI 3.0 Co-Simulation: the FMU's own solver steps it."""

    interface = "cs"

    def instantiate(self):
        self.call("instantiation", self.fmu.instantiate, False, False, False, False,
                  self._log_message)
        self.component = self.fmu.component
        self._flags = [fmi3.fmi3Boolean() for _ in range(3)]
        self._last_time = fmi3.fmi3Float64()

    def step_call(self):
        do_step = self.fmu._functions["fmi3DoStep"]
        pointers = [ctypes.byref(flag) for flag in self._flags] + [ctypes.byref(self._last_time)]
        bound = partial(do_step, self.component)
        event, terminate, early, last = pointers
        terminate_flag = self._flags[1]

        def step(t: float, h: float) -> int:
            status = bound(t, h, True, event, terminate, early, last)
            if status < FMI_FAILURE and terminate_flag.value:
                self.log.add(2, b"the FMU set terminateSimulation in fmi3DoStep")
                return FMI_FAILURE
            return status
        return step


class _ModelExchange:
    """Model Exchange stepped on the master's grid by fmpy's CVODE wrapper.

    Inputs are piecewise constant between the master's steps, so the solver restarts
    at every step, after an event iteration when the FMU has event indicators (a jump
    of an input may cross one); state events found by CVODE and time events are handled
    in event mode before the step continues.
    """

    interface = "me"
    #: CVODE's relative tolerance; :class:`Plant` sets it per instance.
    relative_tolerance = 1e-11

    def start_solver(self, start_time: float, nx: int, nz: int) -> None:
        from fmpy.sundials import CVodeSolver

        fmu = self.fmu
        get_dx = fmu.getContinuousStateDerivatives if self.fmi_version == "3.0" else \
            fmu.getDerivatives
        self._event_update()
        fmu.enterContinuousTimeMode()
        self.solver = CVodeSolver(
            nx=nx, nz=nz, get_x=fmu.getContinuousStates, set_x=fmu.setContinuousStates,
            get_dx=get_dx, get_z=fmu.getEventIndicators,
            get_nominals=fmu.getNominalsOfContinuousStates, set_time=fmu.setTime,
            input=_NoInput(), startTime=start_time, relativeTolerance=self.relative_tolerance,
            maxNumSteps=100000)

    def _event_update(self) -> float | None:
        """Iterate discrete states to a fixed point; return the next time event."""
        update = self.fmu.updateDiscreteStates if self.fmi_version == "3.0" else \
            self.fmu.newDiscreteStates
        while True:
            needed, terminate, _, _, time_defined, next_time = self.call(
                "updating discrete states", update)
            if terminate:
                raise FmuError(f"{self.label}: the FMU requested termination: "
                               f"{self.log.last()}")
            if not needed:
                self.next_event = next_time if time_defined else None
                return self.next_event

    def _handle_event(self, time: float) -> None:
        self.call("enterEventMode", self.fmu.enterEventMode)
        self._event_update()
        self.fmu.enterContinuousTimeMode()
        self.solver.reset(time)

    def step_call(self):
        fmu, solver = self.fmu, self.solver
        completed = fmu.completedIntegratorStep
        has_events = solver.nz > 0

        def step(t: float, h: float) -> int:
            end = t + h
            if has_events:  # the inputs just jumped: an event the FMU may react to
                self._handle_event(t)
            else:
                solver.reset(t)
            while True:
                target = end
                if self.next_event is not None and t < self.next_event < end:
                    target = self.next_event
                try:
                    state_event, _, t = solver.step(t, target)
                except RuntimeError as error:
                    raise FmuError(f"{self.label}: CVODE failed at t = {t:.6g} s: {error}") \
                        from None
                fmu.setTime(t)
                step_event, terminate = completed()
                if terminate:
                    raise FmuError(f"{self.label}: the FMU requested termination at "
                                   f"t = {t:.6g} s: {self.log.last()}")
                time_event = self.next_event is not None and t >= self.next_event
                if state_event or step_event or time_event:
                    self._handle_event(t)
                if t >= end or end - t <= 1e-12 * max(1.0, abs(end)):
                    return 0
        return step

    def set_tunable(self, references, values):
        self.call("enterEventMode", self.fmu.enterEventMode)
        self.set_values(references, values)
        self._event_update()
        self.fmu.enterContinuousTimeMode()
        self.solver.reset(self.fmu_time)


class Fmi2ModelExchange(_ModelExchange, _Fmi2):
    """FMI 2.0 Model Exchange, integrated by CVODE."""


class Fmi3ModelExchange(_ModelExchange, _Fmi3):
    """FMI 3.0 Model Exchange, integrated by CVODE."""

    def instantiate(self):
        self.call("instantiation", self.fmu.instantiate, False, False, self._log_message)
        self.component = self.fmu.component


_ADAPTERS = {
    ("2.0", "cs"): (Fmi2CoSimulation, fmi2.FMU2Slave),
    ("2.0", "me"): (Fmi2ModelExchange, fmi2.FMU2Model),
    ("3.0", "cs"): (Fmi3CoSimulation, fmi3.FMU3Slave),
    ("3.0", "me"): (Fmi3ModelExchange, fmi3.FMU3Model),
}


def read_description(path: Path) -> ModelDescription:
    """Read and check an FMU's model description, with one-line errors.

    Raises
    ------
    FmuError
        If the file is missing, not a zip, not an FMU, or its XML is invalid.
    """
    if path.is_dir():
        raise FmuError(f"{path}: is a folder, not an .fmu file; name the FMU file itself")
    if not path.is_file():
        raise FmuError(f"{path}: no such FMU file; check the path (a scenario's plant.fmu is "
                       "relative to the scenario file)")
    if not zipfile.is_zipfile(path):
        raise FmuError(f"{path}: not an FMU (not a zip archive); export the plant again as an "
                       "FMI 2.0 or 3.0 FMU")
    with zipfile.ZipFile(path) as archive:
        if "modelDescription.xml" not in archive.namelist():
            raise FmuError(f"{path}: not an FMU (the archive has no modelDescription.xml); "
                           "export the plant again as an FMI 2.0 or 3.0 FMU")
    try:
        return fmpy.read_model_description(str(path), validate=True)
    except Exception as error:
        detail = " ".join(str(error).split())
        raise FmuError(f"{path}: invalid modelDescription.xml ({detail[:300]}); fix the "
                       "exporter's output or run `gpi-cosim check` on it") from None


class Plant:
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

    Raises
    ------
    FmuError
        If the FMU is missing, corrupt, lacks the interface, or has no binary for this
        platform.

    Examples
    --------
    >>> plant = Plant("SingleLinkManipulator_fmi2.fmu")          # doctest: +SKIP
    >>> plant.start({"theta0": 1.0}, start_time=0.0)             # doctest: +SKIP
    >>> plant.get(["theta"])                                     # doctest: +SKIP
    [1.0]
    """

    def __init__(self, path, interface: str = "auto", instance_name: str = "plant",
                 tolerance: float = 1e-11):
        self.path = Path(path)
        self.tolerance = tolerance
        self.description = read_description(self.path)
        md = self.description
        offered = [name for name, part in (("cs", md.coSimulation), ("me", md.modelExchange))
                   if part is not None]
        if interface == "auto":
            interface = offered[0] if offered else "cs"
        if interface not in offered:
            raise FmuError(f"{self.path}: the FMU offers no {interface.upper()} interface "
                           f"(it offers {', '.join(offered) or 'none'}); set plant.interface "
                           f"to one of {offered}")
        self.interface = interface
        part = md.coSimulation if interface == "cs" else md.modelExchange
        # fmpy names platforms the FMI 2 way ("linux64") for both versions.
        platforms = fmpy.supported_platforms(str(self.path))
        here = fmpy.platform_tuple if md.fmiVersion.startswith("3") else fmpy.platform
        if fmpy.platform not in platforms and "c-code" not in platforms:
            raise FmuError(f"{self.path}: no binary for this platform ({here}); the FMU has "
                           f"{', '.join(platforms) or 'no binaries'}: export it for {here} "
                           "or as a source-code FMU")
        version = "3.0" if md.fmiVersion.startswith("3") else "2.0"
        adapter_class, fmu_class = _ADAPTERS[(version, interface)]
        self.unzip_dir = fmpy.extract(str(self.path))
        self.log = MessageLog()
        try:
            if fmpy.platform not in platforms:
                self._build_from_source()
            cwd = os.getcwd()  # fmpy changes into the binary's folder to load it, and
            try:               # stays there when loading fails
                fmu = fmu_class(guid=md.guid, unzipDirectory=self.unzip_dir,
                                modelIdentifier=part.modelIdentifier, instanceName=instance_name)
            except Exception as error:
                raise FmuError(f"{self.path}: cannot load its binary ({error}); rebuild the "
                               f"FMU for {here}") from None
            finally:
                os.chdir(cwd)
            self.adapter = adapter_class(fmu, self.log, str(self.path))
            self.adapter.instantiate()
        except BaseException:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            raise
        self._variables = {v.name: v for v in md.modelVariables}
        self._running = False
        self.can_reset = True

    def _build_from_source(self) -> None:
        from fmpy.build import build_platform_binary

        try:
            build_platform_binary(os.path.abspath(self.unzip_dir))
        except Exception as error:
            raise FmuError(f"{self.path}: no binary for this platform and building its sources "
                           f"failed ({error}); install a C compiler and cmake") from None

    # --- variables ---------------------------------------------------------------------
    def variable(self, name: str, key: str = "plant") -> ScalarVariable:
        """The FMU variable called ``name``.

        Raises
        ------
        FmuError
            If the FMU has no such variable; the message lists the closest names.
        """
        try:
            return self._variables[name]
        except KeyError:
            close = difflib.get_close_matches(name, list(self._variables), n=3, cutoff=0.0)
            raise FmuError(f"{key}: {self.path.name} has no variable '{name}'; closest: "
                           f"{', '.join(close)} (`gpi-cosim inspect {self.path}` lists all)") \
                from None

    def check_roles(self, roles, source: str) -> None:
        """Check that the loop's variables exist and have the causality their part needs.

        Parameters
        ----------
        roles : PlantRoles
            The input, output, velocity, disturbance and recorded variable names.
        source : str
            The scenario file, quoted in errors.

        Raises
        ------
        FmuError
            Naming the scenario key, the variable and the names that would fit.
        """
        wanted = [("input", roles.input, "input", "torque"),
                  ("output", roles.output, "output", "angle"),
                  ("velocity", roles.velocity, "output", "angular velocity"),
                  ("disturbance", roles.disturbance, "input", "torque")]
        wanted += [("record", name, "output", None) for name in roles.record]
        for key, name, causality, quantity in wanted:
            if name is None:
                continue
            variable = self.variable(name, f"{source}: plant.{key}")
            if variable.causality != causality:
                fitting = [v.name for v in self.description.modelVariables
                           if v.causality == causality]
                article = "an" if variable.causality[0] in "aeiou" else "a"
                raise FmuError(f"{source}: plant.{key}: '{name}' is {article} "
                               f"{variable.causality} of {self.path.name}, not an {causality}; "
                               f"set plant.{key} to one of its {causality}s: "
                               f"{', '.join(fitting) or 'none'}")
            if quantity is not None:
                self.si_conversion(name, quantity, f"{source}: plant.{key}")

    def require_tunable(self, name: str, key: str) -> None:
        """Check that ``name`` is a tunable parameter, so it may change mid-run.

        Raises
        ------
        FmuError
            Naming ``key`` and listing the FMU's tunable parameters.
        """
        variable = self.variable(name, key)
        if variable.causality != "parameter" or variable.variability != "tunable":
            tunable = [v.name for v in self.description.modelVariables
                       if v.causality == "parameter" and v.variability == "tunable"]
            raise FmuError(f"{key}: '{name}' is not a tunable parameter of {self.path.name}; "
                           f"tunable: {', '.join(tunable) or 'none'}")

    def si_conversion(self, name: str, quantity: str, key: str) -> tuple[float, float]:
        """``(factor, offset)`` taking the variable's declared unit to SI.

        Parameters
        ----------
        name : str
            FMU variable name.
        quantity : {"angle", "angular velocity", "torque"}
            What the loop uses it for.
        key : str
            Scenario key quoted in errors, e.g. ``"x.toml: plant.output"``.

        Raises
        ------
        FmuError
            If the unit is unknown or of another dimension.
        """
        variable = self.variable(name, key)
        unit = variable.unit or (variable.declaredType.unit if variable.declaredType else None)
        definitions = {u.name: u.baseUnit for u in self.description.unitDefinitions
                       if u.baseUnit is not None}
        try:
            return conversion(unit, definitions, quantity)
        except UnitError as error:
            raise FmuError(f"{key}: '{name}' of {self.path.name}: {error}; name a variable "
                           f"in {SI_UNIT[quantity]} (or a unit convertible to it)") from None

    def references(self, names, key: str = "plant") -> list[int]:
        """Value references of the named variables."""
        return [self.variable(name, key).valueReference for name in names]

    # --- running ------------------------------------------------------------------------
    def start(self, values: dict[str, float] | None = None, start_time: float = 0.0,
              stop_time: float | None = None) -> None:
        """(Re)initialize the plant at ``start_time`` with start values and parameters.

        A second call resets the instance (``fmiXReset``) or, where the FMU cannot
        reset, frees and instantiates it again.

        Parameters
        ----------
        values : dict of str to float
            Start values and parameters by FMU variable name.
        start_time, stop_time : float
            The experiment interval [s].
        """
        values = values or {}
        references = self.references(values, "plant.start")
        if self._running:
            self._restart()
        adapter = self.adapter
        self._running = True

        def set_start():
            if references:
                adapter.set_values(references, [float(v) for v in values.values()])

        adapter.initialize(start_time, stop_time, set_start)
        if self.interface == "me":
            md = self.description
            adapter.relative_tolerance = self.tolerance
            adapter.fmu_time = start_time
            adapter.start_solver(start_time, md.numberOfContinuousStates,
                                 md.numberOfEventIndicators)

    def _restart(self) -> None:
        if self.can_reset:
            try:
                self.adapter.reset()
                return
            except FmuError:
                self.can_reset = False
        self.adapter.free()
        fmu_class = type(self.adapter.fmu)
        md = self.description
        part = md.coSimulation if self.interface == "cs" else md.modelExchange
        fmu = fmu_class(guid=md.guid, unzipDirectory=self.unzip_dir,
                        modelIdentifier=part.modelIdentifier,
                        instanceName=self.adapter.fmu.instanceName)
        self.adapter = type(self.adapter)(fmu, self.log, str(self.path))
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

    def fail(self, what: str, status: int) -> FmuError:
        """An :class:`FmuError` for a failed hot-path call."""
        return self.adapter.fail(what, status)

    def close(self) -> None:
        """Terminate and free the instance, and delete the extracted files."""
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
