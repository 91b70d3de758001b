"""The FMI adapters: one class per FMI version (2.0, 3.0) × interface (CS, ME).

FMI details stay here. All four adapters offer the same small interface (instantiate,
initialize, reader, writer, step_call, set_tunable, reset, terminate, free), so no code
above reads ``fmiVersion``; which adapter opens which version is the table of
:mod:`gpi_cosim.fmi.versions`. FMI status codes become :class:`~gpi_cosim.errors.FmuError`
here and nowhere deeper. The hot path is :meth:`reader`, :meth:`writer` and
:meth:`step_call`: ctypes calls bound once to preallocated arrays, which return the raw
status for the caller to compare with :data:`FMI_FAILURE` (and turn into an error with
:meth:`fail`). Model Exchange is stepped on the master's grid by fmpy's CVODE wrapper.

Imports: errors, fmi.versions, and fmpy.
"""

from __future__ import annotations

import abc
import ctypes
import itertools
import os
import re
import threading
from collections import deque
from dataclasses import dataclass, replace
from functools import partial
from typing import ClassVar

import fmpy
from fmpy import fmi2, fmi3
from fmpy.model_description import ModelDescription

from gpi_cosim.errors import FmuError
from gpi_cosim.fmi.versions import fmi_version

#: FMI status codes at or above this are failures: discard (a step the FMU could not
#: complete, or one after which it asks to terminate), error and fatal.
FMI_FAILURE = 2
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


#: ``(FMI version, variable type) -> the fmpy setter's type`` where they differ: FMI 2.0
#: sets an Enumeration as an Integer, FMI 3.0 as an Int64.
_TYPED_CALLS = {(2, "Enumeration"): "Integer", (3, "Enumeration"): "Int64"}


class MessageLog:
    """The last log messages of an FMU instance, to quote in errors."""

    def __init__(self, size: int = 20):
        self.messages: deque[str] = deque(maxlen=size)

    def add(self, status: int, message: bytes | None) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append(f"[{_STATUS[status] if 0 <= status < 6 else status}] {text}")

    def last(self) -> str:
        return self.messages[-1] if self.messages else "no message logged"


@dataclass(frozen=True)
class NativeHandles:
    """An FMU instance as the loop in C calls it (:mod:`gpi_cosim.sim.native`).

    Attributes
    ----------
    version : int
        The FMI version number (2 or 3).
    interface : {"cs", "me"}
    instance : int
        The instance's address.
    functions : dict of str to int
        The addresses of the FMU's own functions, by role: ``get``, ``set``, ``step``
        (Co-Simulation), or ``get``, ``set`` and the Model Exchange calls of
        ``fmus/native/me_stepper.c``.
    states : int
        The continuous states of a Model Exchange FMU.
    tolerance : float
        CVODE's relative tolerance for a Model Exchange FMU (``plant.tolerance``).
    indicators : int
        Its event indicators.
    next_event : float or None
        The time event it scheduled [s], if any.
    """

    version: int
    interface: str
    instance: int
    functions: dict[str, int]
    states: int = 0
    tolerance: float = 0.0
    indicators: int = 0
    next_event: float | None = None


def _address(pointer) -> int:
    """A ctypes function or a pointer value as an address."""
    return ctypes.cast(pointer, ctypes.c_void_p).value or 0


def _me_functions(prefix: str, get: str, put: str, derivatives: str, update: str) -> dict:
    """The Model Exchange functions of ``fmus/native/me_stepper.c`` by role."""
    names = {"get": get, "set": put, "set_time": "SetTime", "set_states": "SetContinuousStates",
             "get_derivatives": derivatives, "get_states": "GetContinuousStates",
             "get_nominals": "GetNominalsOfContinuousStates",
             "completed_step": "CompletedIntegratorStep", "enter_event_mode": "EnterEventMode",
             "update_discrete": update, "enter_continuous": "EnterContinuousTimeMode",
             "get_event_indicators": "GetEventIndicators"}
    return {role: prefix + name for role, name in names.items()}


class _NoInput:
    """fmpy's CVODE wrapper applies inputs itself; ours are set by the master."""

    def apply(self, time, continuous=True, discrete=True, after_event=False):
        return None


class _Adapter(abc.ABC):
    """Base of the four FMI adapters: status checks and the fast bound calls."""

    #: The interface (``"cs"``, ``"me"``) and the fmpy class (``FMU2Slave`` ...) driven.
    interface = ""
    fmu_class: type

    def __init__(self, fmu, log: MessageLog, label: str):
        self.fmu = fmu
        self.log = log
        self.label = label
        self.component = None

    # --- status handling -------------------------------------------------------------
    def fail(self, what: str, status: int | None = None) -> FmuError:
        """An :class:`FmuError` for a failed call, quoting the FMU's last message."""
        code = f" returned {_STATUS[status]}" if status is not None and status < 6 else " failed"
        return FmuError(f"{what}{code}: {self.log.last()}", source=self.label)

    def call(self, what: str, function, *args):
        """Call an fmpy method and turn its FMI failure into :class:`FmuError`."""
        try:
            return function(*args)
        except fmpy.fmi1.FMICallException as error:
            raise self.fail(what, error.status) from None
        except FmuError:
            raise
        except Exception as error:  # fmpy raises bare Exception for some failures
            said = f": {self.log.messages[-1]}" if self.log.messages else ""
            raise FmuError(f"{what} failed ({error}){said}", source=self.label) from None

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

    #: The FMI version number, and the FMU's functions the loop in C calls by their role
    #: (:meth:`native_handles`).
    version = 0
    native_functions: ClassVar[dict[str, str]] = {}

    def native_handles(self) -> NativeHandles:
        """What the loop in C (:mod:`gpi_cosim.sim.native`) calls: the instance and the
        addresses of the FMU's own functions by role (looked up once per instance)."""
        handles = getattr(self, "_handles", None)
        if handles is None or handles.instance != _address(self.component):
            handles = self._handles = NativeHandles(
                self.version, self.interface, _address(self.component),
                {role: _address(self.raw(name)) for role, name in self.native_functions.items()})
        return handles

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

    def set_typed(self, kind: str, references: list[int], values: list[float]) -> None:
        """Set start values of variables of type ``kind`` (not Float64: ``Integer``,
        ``Boolean``, ``Float32``, ``Int32``, ...) by that type's own FMI call; in FMI 2.0
        each type has its own value references, so the Real call would set another
        variable."""
        setter = f"set{_TYPED_CALLS.get((self.version, kind), kind)}"
        cast = bool if kind == "Boolean" else float if kind == "Float32" else int
        self.call(f"setting start values or parameters of type {kind}",
                  getattr(self.fmu, setter), list(references), [cast(v) for v in values])

    def set_tunable(self, references: list[int], values: list[float]) -> None:
        """Change tunable parameters between steps (CS) or in event mode (ME)."""
        self.set_values(references, values)

    def start_run(self, start_time: float, description: ModelDescription,
                  tolerance: float) -> None:
        """Get ready to step after initialization at ``start_time`` [s] (nothing for CS).

        Parameters
        ----------
        start_time : float
            Experiment start [s].
        description : fmpy ModelDescription
            The FMU's description (number of states and event indicators).
        tolerance : float
            Relative tolerance of the Model Exchange solver.
        """
        return None


#: Each FMI 2.0 instance's log by the id its callbacks give as ``componentEnvironment``.
#: fmpy's logger proxy (it formats the variadic message) calls one logger for the whole
#: process, the last registered: one logger, never freed, routes every message by that id.
_FMI2_LOGS: dict[int, MessageLog] = {}
_FMI2_IDS = itertools.count(1)
_FMI2_LOGGER = fmi2.fmi2CallbackLoggerTYPE(
    lambda env, name, status, category, message:
    log.add(status, message) if (log := _FMI2_LOGS.get(env)) is not None else None)


class _Fmi2(_Adapter):
    version = 2

    def instantiate(self):
        callbacks = fmi2.fmi2CallbackFunctions()
        self._log_id = next(_FMI2_IDS)
        _FMI2_LOGS[self._log_id] = self.log
        callbacks.logger, callbacks.componentEnvironment = _FMI2_LOGGER, self._log_id
        callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
        callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(ctypes.byref(callbacks))
        try:
            self.call("instantiation", self.fmu.instantiate, False, callbacks, False)
        except BaseException:
            _FMI2_LOGS.pop(self._log_id, None)  # no instance to free later
            raise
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
        try:
            self.fmu.freeInstance()
        finally:
            _FMI2_LOGS.pop(getattr(self, "_log_id", None), None)


class _Fmi3(_Adapter):
    version = 3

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
    fmu_class = fmi2.FMU2Slave
    native_functions = {"get": "fmi2GetReal", "set": "fmi2SetReal", "step": "fmi2DoStep"}

    def step_call(self):
        do_step = partial(self.fmu._functions["fmi2DoStep"], self.component)
        return lambda t, h: do_step(t, h, fmi2.fmi2True)


class Fmi3CoSimulation(_Fmi3):
    """FMI 3.0 Co-Simulation: the FMU's own solver steps it."""

    interface = "cs"
    fmu_class = fmi3.FMU3Slave
    native_functions = {"get": "fmi3GetFloat64", "set": "fmi3SetFloat64", "step": "fmi3DoStep"}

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
                return self.terminated()
            return status
        return step

    def terminated(self) -> int:
        """Log that doStep asked to terminate, and return the status that fails the step."""
        self.log.add(2, b"the FMU set terminateSimulation in fmi3DoStep")
        return FMI_FAILURE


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
    #: The fmpy methods of this FMI version: state derivatives, and the discrete-state
    #: update returning ``(needed, terminate, _, _, time_defined, next_time)``.
    derivatives_method = ""
    update_method = ""

    def native_handles(self) -> NativeHandles:
        """:meth:`_Adapter.native_handles`, with the states, CVODE's relative tolerance,
        the event indicators and the scheduled time event."""
        handles = super().native_handles()
        return replace(handles, states=self.solver.nx if not self.solver.discrete else 0,
                       tolerance=self.relative_tolerance, indicators=self.solver.nz,
                       next_event=self.next_event)

    def start_run(self, start_time, description, tolerance):
        self.relative_tolerance = tolerance
        self.fmu_time = start_time
        self.start_solver(start_time, description.numberOfContinuousStates,
                          description.numberOfEventIndicators)

    def start_solver(self, start_time: float, nx: int, nz: int) -> None:
        from fmpy.sundials import CVodeSolver

        fmu = self.fmu
        get_dx = getattr(fmu, self.derivatives_method)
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
        update = getattr(self.fmu, self.update_method)
        while True:
            needed, terminate, _, _, time_defined, next_time = self.call(
                "updating discrete states", update)
            if terminate:
                raise FmuError(f"the FMU requested termination: {self.log.last()}",
                               source=self.label)
            if not needed:
                self.next_event = next_time if time_defined else None
                return self.next_event

    def _handle_event(self, time: float) -> None:
        self.call("enterEventMode", self.fmu.enterEventMode)
        self._event_update()
        self.fmu.enterContinuousTimeMode()
        self.solver.reset(time)

    def solver_failure(self, t: float, error: Exception) -> FmuError:
        """CVODE's failure in a step from ``t`` [s], in its own words without fmpy's build
        paths, and the FMU's last logged message (a derivative it refused, say)."""
        said = _CVODE_PLACE.sub("", str(error))
        logged = f"; the FMU logged {self.log.messages[-1]}" if self.log.messages else ""
        return FmuError(f"integrating the model-exchange FMU from t = {t:.6g} s failed "
                        f"({said}){logged}", source=self.label)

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
                    raise self.solver_failure(t, error) from None
                fmu.setTime(t)
                step_event, terminate = completed()
                if terminate:
                    raise FmuError(f"the FMU requested termination at t = {t:.6g} s: "
                                   f"{self.log.last()}", source=self.label)
                time_event = self.next_event is not None and t >= self.next_event
                if state_event or step_event or time_event:
                    self._handle_event(t)
                if t >= end or end - t <= 1e-12 * max(1.0, abs(end)):
                    return 0
        return step

    # --- the right-hand side, for linearization -------------------------------------------
    def states(self, count: int) -> list[float]:
        """The ``count`` continuous states, in the FMU's order and units."""
        buffer = (ctypes.c_double * max(count, 1))()
        self.call("getting the continuous states", self.fmu.getContinuousStates, buffer, count)
        return list(buffer[:count])

    def set_states(self, values: list[float]) -> None:
        """Set the continuous states (continuous-time mode)."""
        buffer = (ctypes.c_double * max(len(values), 1))(*values)
        self.call("setting the continuous states", self.fmu.setContinuousStates, buffer,
                  len(values))

    def derivatives(self, count: int) -> list[float]:
        """The ``count`` state derivatives at the current states and inputs."""
        buffer = (ctypes.c_double * max(count, 1))()
        self.call("getting the state derivatives", getattr(self.fmu, self.derivatives_method),
                  buffer, count)
        return list(buffer[:count])

    def directional_derivative(self, unknowns: list[int], knowns: list[int],
                               seed: list[float]) -> list[float]:
        """``Σ_j ∂unknown_i/∂known_j · seed_j`` for each unknown, from the FMU itself."""
        return self.call("getting a directional derivative", self.fmu.getDirectionalDerivative,
                         unknowns, knowns, seed)

    def set_tunable(self, references, values):
        self.call("enterEventMode", self.fmu.enterEventMode)
        self.set_values(references, values)
        self._event_update()
        self.fmu.enterContinuousTimeMode()
        self.solver.reset(self.fmu_time)


class Fmi2ModelExchange(_ModelExchange, _Fmi2):
    """FMI 2.0 Model Exchange, integrated by CVODE."""

    fmu_class = fmi2.FMU2Model

    derivatives_method = "getDerivatives"
    update_method = "newDiscreteStates"
    native_functions = _me_functions("fmi2", "GetReal", "SetReal", "GetDerivatives",
                                     "NewDiscreteStates")


class Fmi3ModelExchange(_ModelExchange, _Fmi3):
    """FMI 3.0 Model Exchange, integrated by CVODE."""

    fmu_class = fmi3.FMU3Model

    derivatives_method = "getContinuousStateDerivatives"
    update_method = "updateDiscreteStates"
    native_functions = _me_functions("fmi3", "GetFloat64", "SetFloat64",
                                     "GetContinuousStateDerivatives", "UpdateDiscreteStates")

    def instantiate(self):
        self.call("instantiation", self.fmu.instantiate, False, False, self._log_message)
        self.component = self.fmu.component


def adapter_classes(description: ModelDescription, interface: str,
                    source=None) -> tuple[type, type]:
    """``(adapter_class, fmu_class)`` opening ``description`` through ``interface``.

    Parameters
    ----------
    description : fmpy ModelDescription
        The FMU's model description.
    interface : {"cs", "me"}
        Co-Simulation or Model Exchange.
    source : path-like, optional
        The FMU an error names.

    Returns
    -------
    tuple of type
        One of the four adapters and the fmpy class (``FMU2Slave`` ...) it drives, as
        :data:`gpi_cosim.fmi.versions.FMI_VERSIONS` pairs them.

    Raises
    ------
    FmuError
        If the description is of an unsupported FMI version.
    """
    adapter = fmi_version(description, source).adapter(interface)
    return adapter, adapter.fmu_class


def platform_name(description: ModelDescription, source=None) -> str:
    """This platform as the FMU's standard names it (``linux64`` or ``x86_64-linux``)."""
    return fmi_version(description, source).platform()


#: Where fmpy's CVODE errors say they were raised (a path on fmpy's build machine).
_CVODE_PLACE = re.compile(r" in module \w+, function \S+:")

#: fmpy changes the process's working folder into the binary's to load it (and stays
#: there when loading fails): loads in threads of one process (:mod:`gpi_cosim.batch.threads`)
#: take this lock, so that none saves another's binary folder as "the working folder".
_LOADING = threading.Lock()


def new_fmu(fmu_class: type, description: ModelDescription, interface: str, unzip_dir: str,
            instance_name: str):
    """An fmpy FMU object (binary loaded, not instantiated) of ``description``; the
    working folder is the same after it, whether the binary loaded or not."""
    part = description.coSimulation if interface == "cs" else description.modelExchange
    with _LOADING:
        cwd = os.getcwd()
        try:
            return fmu_class(guid=description.guid, unzipDirectory=unzip_dir,
                             modelIdentifier=part.modelIdentifier, instanceName=instance_name)
        finally:
            os.chdir(cwd)
