"""The native engine: one closed-loop run in C, with the traces of the Python loop.

``simulation.engine`` (``--engine``) chooses what runs :func:`gpi_cosim.sim.loop.run_loop`'s
rows: ``python`` (the reference), ``native`` (C, or exit 2 saying why not) or ``auto``
(the default: C wherever it can, else Python; with a one-line note where the C was
expected and cannot run, :func:`rows_function`).

The C is the fixed loop ``fmus/native/closed_loop.c`` (the rows of
:func:`gpi_cosim.sim.loop._step_rows`, operation for operation) included by a generated
file that holds the controller's law: the same traced phases that the Python loop runs
and ``gpi-cosim export`` prints (:func:`gpi_cosim.control.law_c.law_functions`), with every
run-time input read from an argument array, and the nominal model's ``terms`` from its
``c_terms()``. The gains are arguments, so one library serves every design of a sweep.
It is compiled on first use with the FMUs' flags (``-O3 -ffp-contract=off``: C then
rounds as Python does) into the cache, ``$GPI_COSIM_CACHE/native/<sha256>.so``, keyed
by its source.

The loop in C calls the plant FMU's own FMI 2.0 or 3.0 functions: a Co-Simulation FMU's
doStep, or a Model Exchange FMU integrated by CVODE (``fmus/native/me_stepper.c``, linked
against the SUNDIALS 7 libraries fmpy ships and loads: :func:`_sundials`). Systems of
FMUs, and Model Exchange FMUs with event indicators, stay in Python. The perturbations are what
:mod:`gpi_cosim.sim.schedule` precomputed: the sensor's noise and quantization and the
disturbance inputs are arrays handed to C, so the random streams stay numpy's, and the
parameter jumps run in Python between calls of ``loop_rows``. The trace is recorded
into the recorder's own arrays; the metrics are computed from them as for Python.

Imports: config.schema, errors, models, control (base, law_c), fmi.build.cache,
perturbations.sensor, and fmpy (its SUNDIALS libraries).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpi_cosim.config.schema import ENGINES
from gpi_cosim.errors import BuildError, FmuError, GpiCosimError, one_line
from gpi_cosim.models import MODELS

__all__ = ["ENGINES", "EngineNote", "NativeUnavailableError", "native_loop", "rows_function",
           "unavailable"]

#: The compiler's flags: the FMUs' (optimized, no fused multiply-adds), a shared library.
FLAGS = ("-O3", "-ffp-contract=off", "-std=c99", "-shared", "-fPIC")
#: The fixed loop, in ``fmus/native/``.
LOOP_SOURCE = "closed_loop.c"
#: What the compiler's absence costs, and its fix.
NO_COMPILER = "no C compiler (cc or gcc) on the PATH"


class NativeUnavailableError(GpiCosimError):
    """``simulation.engine = "native"`` for a run that C cannot run; names the reason
    and the fix."""


class EngineNote(UserWarning):
    """``auto`` runs a loop in Python where C cannot run it: why, in one line."""


class _Loop(ctypes.Structure):
    """``Loop`` of ``closed_loop.c``, field by field."""

    _array = ctypes.c_void_p  # every array by its address (numpy's .ctypes.data)
    _fields_ = [
        ("fmi_version", ctypes.c_int64),
        ("instance", ctypes.c_void_p), ("get_real", ctypes.c_void_p),
        ("set_real", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
        ("read_refs", _array), ("n_read", ctypes.c_int64),
        ("write_refs", _array), ("n_write", ctypes.c_int64),
        ("failure", ctypes.c_int64),
        ("times", _array), ("rows", ctypes.c_int64), ("substeps", ctypes.c_int64),
        ("step", ctypes.c_double),
        ("reference", _array),
        ("y_scale", ctypes.c_double), ("y_offset", ctypes.c_double),
        ("u_gain", ctypes.c_double), ("u_shift", ctypes.c_double),
        ("limit", ctypes.c_double),
        ("derivative_index", _array),
        ("derivative_scale", _array), ("derivative_offset", _array),
        ("n_derivatives", ctypes.c_int64),
        ("has_measure", ctypes.c_int64), ("noise", _array),
        ("resolution", ctypes.c_double),
        ("extra_inputs", _array),
        ("arguments", _array),
        ("memory", _array), ("next", _array), ("outputs", _array),
        ("steps", ctypes.c_int64), ("saturated_steps", ctypes.c_int64),
        ("u", ctypes.c_double), ("velocity", ctypes.c_double),
        ("y_measured", ctypes.c_double),
        ("read_values", _array), ("write_values", _array),
        ("recorded", _array), ("control", _array), ("estimate", _array),
        ("measured", _array),
        ("row", ctypes.c_int64), ("failed", ctypes.c_int64), ("status", ctypes.c_int64),
        ("me", ctypes.c_void_p), ("written", _array),
    ]


class _MeStepper(ctypes.Structure):
    """``MeStepper`` of ``me_stepper.c``, field by field."""

    _fields_ = [
        ("fmi_version", ctypes.c_int64), ("instance", ctypes.c_void_p),
        *((role, ctypes.c_void_p) for role in (
            "set_time", "set_states", "get_derivatives", "get_states", "get_nominals",
            "completed_step", "enter_event_mode", "update_discrete", "enter_continuous")),
        ("states", ctypes.c_int64), ("rtol", ctypes.c_double), ("max_steps", ctypes.c_int64),
        ("failure", ctypes.c_int64),
        ("dirty", ctypes.c_int64), ("failed", ctypes.c_int64), ("status", ctypes.c_int64),
        ("time", ctypes.c_double), ("rhs_calls", ctypes.c_int64),
        ("memory", ctypes.c_void_p), ("context", ctypes.c_void_p), ("x", ctypes.c_void_p),
        ("abstol", ctypes.c_void_p), ("matrix", ctypes.c_void_p), ("solver", ctypes.c_void_p),
        ("fmu_failed", ctypes.c_int64),
    ]


#: The roles of a Model Exchange FMU's functions in :class:`_MeStepper`.
_ME_ROLES = tuple(name for name, _ in _MeStepper._fields_[2:11])
#: CVODE's most internal steps per communication step (the Python path's).
ME_MAX_STEPS = 100000
# The codes of me_stepper.c.
_ME_CVODE, _ME_FMU, _ME_TERMINATED, _ME_TIME_EVENT = 1, 2, 3, 4

# The codes of closed_loop.c.
_DONE, _DIVERGED = 0, 1
_FAILED_READ, _FAILED_WRITE, _FAILED_STEP, _FAILED_TERMINATED = 1, 2, 3, 4


#: The fix of a loop that C cannot run, unless its reason has its own.
ENGINE_FIX = "set simulation.engine = \"auto\" (C where it can, Python elsewhere) or \"python\""


@dataclass(frozen=True)
class Refusal:
    """Why the loop in C cannot run a loop.

    Attributes
    ----------
    reason, fix : str
        One clause each.
    noted : bool
        ``auto`` says it (:func:`note_fallback`) when it runs the loop in Python: the C
        was expected to run it (an FMU it cannot integrate, no compiler). A loop that
        ``auto`` leaves to Python by its rule (a system, a model without C) is not noted.
    """

    reason: str
    fix: str = ENGINE_FIX
    noted: bool = False


def unavailable(handles, controller, measure) -> Refusal | None:
    """Why the loop in C cannot run a plant (its
    :class:`~gpi_cosim.fmi.adapters.NativeHandles`, None for a system), a controller and a
    measurement (the schedule's, or None); None if it can."""
    if handles is None:
        return Refusal("a system of FMUs runs in Python")
    if handles.refused is not None:
        return Refusal(handles.refused, noted=True)
    if not hasattr(controller, "law_program"):
        return Refusal(f"the controller {type(controller).__name__} has no generated law")
    model = getattr(controller, "model", None)
    no_c = f"give its class a method c_terms() (README, \"Export the controller\"), or {ENGINE_FIX}"
    if not hasattr(model, "c_terms"):
        return Refusal("the nominal model gives no C", no_c)
    try:
        _c_terms(model)
    except Exception as error:  # noqa: BLE001 - a user's hook; ours are tested
        if type(model) in MODELS.values():
            raise
        return Refusal(f"the nominal model gives no C ({one_line(error)})", no_c)
    from gpi_cosim.perturbations.sensor import Reading

    if measure is not None and not isinstance(measure, Reading):
        return Refusal("a measurement other than [sensor]'s is in the loop")
    return None


def rows_function(engine: str, plant, controller, schedule):
    """:func:`native_loop` if ``engine`` runs this loop in C (its library built), else None
    (the Python rows).

    ``auto`` takes C whenever :func:`unavailable` finds nothing against it; where the C
    was expected and cannot run (an FMU it cannot integrate, no compiler), it runs
    Python and says so once (:func:`note_fallback`).

    Raises
    ------
    NativeUnavailableError
        For ``engine = "native"`` when C cannot run it: the reason and the fix.
    """
    if engine == "python":
        return None
    handles = plant.native_handles() if hasattr(plant, "native_handles") else None
    return _choose(engine, handles, controller, schedule.measure)


def prepare(plant, scenario) -> None:
    """Before a sweep's runs, in its own process: refuse ``native`` where C cannot run the
    scenario's loop (one line, before any run), else build the loop's library, which the
    workers then find in the cache; ``auto`` notes once here that it runs Python where
    the C cannot be built. Only for a built-in nominal model: a user's code runs in the
    runs, where its failures are charged.

    Raises
    ------
    NativeUnavailableError
        For ``simulation.engine = "native"``, naming the scenario, the key and the fix.
    """
    from gpi_cosim.control import Controller

    engine = scenario.simulation.engine
    if engine == "python" or type(scenario.controller.model) not in MODELS.values():
        return
    handles = plant.native_handles() if hasattr(plant, "native_handles") else None
    try:
        _choose(engine, handles, Controller.from_spec(scenario.controller), None)
    except NativeUnavailableError as error:
        raise error.copy_with(source=scenario.source) from None


def _choose(engine: str, handles, controller, measure):
    """:func:`rows_function` on the plant's handles and the schedule's measurement."""
    refusal = unavailable(handles, controller, measure)
    if refusal is None:
        try:
            return functools.partial(native_loop, library=_library(controller),
                                     handles=handles)
        except BuildError as error:
            refusal = Refusal(error.problem, error.fix or ENGINE_FIX, noted=True)
    if engine == "native":
        raise NativeUnavailableError(f"\"native\" cannot run this loop: {refusal.reason}",
                                key="simulation.engine", fix=refusal.fix)
    if refusal.noted:
        note_fallback(f"{refusal.reason}; {refusal.fix}" if refusal.fix != ENGINE_FIX
                      else refusal.reason)
    return None


def note_fallback(reason: str) -> None:
    """Say once per reason that ``auto`` runs this loop in Python (an :class:`EngineNote`)."""
    if reason not in _NOTED:
        _NOTED.add(reason)
        warnings.warn(EngineNote(f"simulation.engine = \"auto\": this loop runs in Python: "
                                 f"{reason}"), stacklevel=3)


_NOTED: set[str] = set()


def native_loop(plant, controller, grid, targets, signals, schedule, recorder, input_name,
                limit, *, library, handles) -> tuple[int, str, float | None]:
    """:func:`gpi_cosim.sim.loop._step_rows` in C: ``(rows taken, status, diverged_at)``.

    The arguments are ``_step_rows``'s, then the compiled loop of the controller's law and
    the plant's handles (:func:`rows_function` gives them, :func:`unavailable` having
    passed). The controller is reset first and holds the state of the last sample at the
    end, as after the Python loop. The parameter jumps run here, between the calls of
    ``loop_rows`` that end and start at their rows.

    Raises
    ------
    FmuError
        If an FMI call fails, with the message of the Python loop.
    """
    controller.reset()
    inputs = [input_name, *schedule.inputs]
    loop, arrays = _loop_of(plant, controller, grid, targets, signals, schedule, recorder,
                            limit, handles, inputs)
    times, rows = grid.times, len(grid.times)
    action_rows, actions = schedule.action_rows, schedule.actions
    done, action, stepper = 0, 0, None
    try:
        if handles.interface == "me":
            stepper = _open_stepper(library, handles, float(times[0]), plant)
            loop.me, loop.written = ctypes.addressof(stepper), arrays["written"].ctypes.data
        for stop in sorted({row for row in action_rows if 0 <= row < rows}) + [rows]:
            while action_rows[action] == done:  # the actions of this row, before its read
                actions[action](float(times[done]))
                action += 1
            code = library.loop_rows(ctypes.byref(loop), done, stop)
            if code == _DIVERGED:
                return loop.row + 1, "diverged", float(times[loop.row])
            if code != _DONE:
                raise _failure(plant, loop, float(times[loop.row]), inputs, stepper)
            done = stop
        return rows, "ok", None
    finally:
        if stepper is not None:
            _close_stepper(library, stepper)
        memory = arrays["memory"] if loop.memory == arrays["memory"].ctypes.data \
            else arrays["spare"]
        _keep_state(controller, loop, memory, arrays["outputs"])


def _loop_of(plant, controller, grid, targets, signals, schedule, recorder, limit, handles,
             inputs: list[str]) -> tuple[_Loop, dict[str, np.ndarray]]:
    """The :class:`_Loop` of one run, and the arrays it points into (keep them alive)."""
    from gpi_cosim.fmi.plant import FMI_FAILURE

    measure = schedule.measure
    derivatives = signals.derivatives or ((0.0, 0.0),)
    g, low, high, b, constants, _ = controller._arguments()
    memory = np.array(controller._memory, dtype=float)
    arrays = {
        "read_refs": np.array(plant.references(signals.names), dtype=np.uint32),
        "write_refs": np.array(plant.references(inputs), dtype=np.uint32),
        "times": np.ascontiguousarray(grid.times, dtype=float),
        "reference": np.ascontiguousarray(np.stack(targets), dtype=float),
        "derivative_index": np.array(signals.derivative_indices or (0,), dtype=np.int64),
        "derivative_scale": np.array([s for s, _ in derivatives], dtype=float),
        "derivative_offset": np.array([o for _, o in derivatives], dtype=float),
        "noise": np.array(measure.noise if measure is not None else [0.0], dtype=float),
        "extra_inputs": np.ascontiguousarray(
            [values for _, values in schedule.input_values] or [[0.0]], dtype=float),
        "arguments": np.array([*g, low, high, b, *constants], dtype=float),
        "memory": memory, "spare": np.empty_like(memory),
        "outputs": np.zeros(2 + len(controller.extra_outputs)),
        "read_values": np.empty(len(signals.names)), "write_values": np.zeros(len(inputs)),
        "written": np.full(len(inputs), np.nan),  # none yet: the first write re-initializes
    }
    pointers = {name: array.ctypes.data for name, array in arrays.items()
                if name not in ("spare", "written")}
    record = {name: getattr(recorder, name).ctypes.data
              for name in ("recorded", "control", "estimate")}
    loop = _Loop(
        fmi_version=handles.version, instance=handles.instance,
        get_real=handles.functions["get"], set_real=handles.functions["set"],
        do_step=handles.functions.get("step"), n_read=len(signals.names),
        n_write=len(inputs), failure=FMI_FAILURE, rows=len(grid.times),
        substeps=grid.substeps, step=grid.step, y_scale=signals.output[0],
        y_offset=signals.output[1], u_gain=signals.input[0], u_shift=signals.input[1],
        limit=limit, n_derivatives=len(signals.derivative_indices),
        has_measure=measure is not None,
        resolution=measure.resolution if measure is not None else 0.0,
        next=arrays["spare"].ctypes.data,
        measured=recorder.measured.ctypes.data if recorder.measured is not None else None,
        **pointers, **record)
    return loop, arrays


def _keep_state(controller, loop: _Loop, memory: np.ndarray, outputs: np.ndarray) -> None:
    """The controller's state after the last sample the C took, as the Python steps leave it."""
    from gpi_cosim.control.base import _slot_index

    if loop.steps == 0:
        return
    saturated_slot = _slot_index(controller.memory_layout(), "saturated")
    controller._memory = tuple(memory.tolist())
    controller.steps, controller.saturated_steps = loop.steps, loop.saturated_steps
    controller.applied = loop.u
    controller.saturated = controller._memory[saturated_slot] != 0.0
    controller.velocity_estimate = loop.velocity
    if controller.extra_outputs:
        controller.estimates = {output: value for (output, _, _), value in
                                zip(controller.extra_outputs, outputs[2:].tolist(), strict=True)}


def _open_stepper(library, handles, start_time: float, plant) -> _MeStepper:
    """A started :class:`_MeStepper` of a Model Exchange plant, at ``start_time`` [s]."""
    from gpi_cosim.fmi.plant import FMI_FAILURE

    stepper = _MeStepper(fmi_version=handles.version, instance=handles.instance,
                         states=handles.states, rtol=handles.tolerance,
                         max_steps=ME_MAX_STEPS, failure=FMI_FAILURE,
                         **{role: handles.functions[role] for role in _ME_ROLES})
    if library.me_open(ctypes.byref(stepper), start_time) != 0:
        library.me_close(ctypes.byref(stepper))
        raise _me_failure(plant, stepper, start_time, "starting CVODE")
    return stepper


def _close_stepper(library, stepper: _MeStepper) -> None:
    """Free CVODE's memory of a Model Exchange plant's run."""
    library.me_close(ctypes.byref(stepper))


def _me_failure(plant, stepper: _MeStepper, t: float, what: str):
    """The FmuError of a failed Model Exchange step from ``t`` [s]."""
    if stepper.failed == _ME_CVODE:
        return FmuError(f"CVODE failed at t = {t:.6g} s (flag {stepper.status}) {what}",
                        source=plant.path, fix="loosen plant.tolerance, or check the FMU")
    if stepper.failed == _ME_TERMINATED:
        return FmuError(f"the FMU requested termination at t = {stepper.time:.6g} s: "
                        f"{plant.log.last()}", source=plant.path)
    if stepper.failed == _ME_TIME_EVENT:
        return FmuError(f"the FMU scheduled a time event at t = {stepper.time:.6g} s, which "
                        "the loop in C does not handle", source=plant.path,
                        key="simulation.engine", fix="set simulation.engine = \"python\"")
    return plant.fail(f"{what} at t = {t:.6g} s", stepper.status)


def _failure(plant, loop: _Loop, t: float, inputs: list[str], stepper=None):
    """The FmuError the Python loop raises for the same failed call."""
    if stepper is not None and loop.failed == _FAILED_STEP:
        return _me_failure(plant, stepper, t, "integrating the model-exchange FMU")
    if loop.failed == _FAILED_READ:
        return plant.fail(f"reading outputs at t = {t:.6g} s", loop.status)
    if loop.failed == _FAILED_WRITE:
        return plant.fail(f"writing {', '.join(inputs) if len(inputs) > 1 else inputs[0]} "
                          f"at t = {t:.6g} s", loop.status)
    if loop.failed == _FAILED_TERMINATED:
        plant.adapter.terminated()
    return plant.fail(f"doStep at t = {t:.6g} s", loop.status)


# ------------------------------------------------------------------------------------
# The library


def law_source(controller) -> str:
    """The generated C of the controller's loop: its law and the fixed loop it includes.

    Every run-time input of the law is read from ``v``: the gains ``g[i]`` at ``v[i]``,
    then the input limits, ``b`` and the constant vector ``L``
    (:meth:`~gpi_cosim.control.base.Controller._arguments`' order). Rendered once per
    traced law, model terms and argument sizes (the designs of a sweep share it).
    """
    g, _, _, _, constants, _ = controller._arguments()
    program = controller.law_program
    key = (_c_terms(controller.model), len(g), len(constants))
    rendered = _SOURCES.setdefault(program, {})
    if key not in rendered:
        rendered[key] = _render(controller, *key)
    return rendered[key]


def _c_terms(model) -> str:
    """The model's ``c_terms()``, once per model (a frozen dataclass, so hashable)."""
    try:
        return _TERMS[model]
    except KeyError:
        terms = _TERMS[model] = model.c_terms()
        if len(_TERMS) > 256:
            _TERMS.pop(next(iter(_TERMS)))
        return terms
    except TypeError:  # a user's model that cannot be hashed
        return model.c_terms()


_TERMS: dict = {}
#: The rendered sources by traced law (:class:`~gpi_cosim.control.law.LawProgram`), then
#: by model terms and argument sizes.
_SOURCES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _render(controller, c_terms: str, count: int, constant_count: int) -> str:
    """:func:`law_source`, rendered."""
    from gpi_cosim.control.base import _slot_index
    from gpi_cosim.control.law_c import law_functions

    spelling = {f"g[{i}]": f"v[{i}]" for i in range(count)}
    spelling |= {"low": f"v[{count}]", "high": f"v[{count + 1}]", "b": f"v[{count + 2}]"}
    spelling |= {f"L[{i}]": f"v[{count + 3 + i}]" for i in range(constant_count)}
    program = controller.law_program
    phases = len(program.phases)
    dispatch = "".join(f"    {'else ' if k else ''}if (phase == {k}) "
                       f"phase_{k}(m, y, d, r, v, next, out);\n" for k in range(phases))
    order = getattr(controller, "order", 1)
    return ("/* Generated by gpi-cosim (gpi_cosim/sim/native.py). Do not edit. */\n"
            "#include <math.h>\n#include <stdint.h>\n#include <string.h>\n\n"
            f"#define LAW_PHASES {phases}\n"
            f"#define LAW_REFERENCE {controller.reference_order + 1}\n"
            f"#define LAW_DERIVATIVES {max(order - 1, 1)}\n"
            f"#define LAW_SATURATED {_slot_index(controller.memory_layout(), 'saturated')}\n\n"
            + law_functions(controller, c_terms, spelling) +
            "\nstatic void law(int64_t phase, const double *m, double y, const double *d, "
            "const double *r, const double *v, double *next, double *out)\n{\n"
            f"{dispatch}}}\n\n#include \"{LOOP_SOURCE}\"\n")


def _library(controller) -> ctypes.CDLL:
    """The compiled loop of the controller's law, built on first use (see the module)."""
    source = law_source(controller)
    library = _LOADED.get(source)
    if library is None:
        library = _LOADED[source] = _load(source)
    return library


#: The loaded libraries by generated source.
_LOADED: dict[str, ctypes.CDLL] = {}


def _compiler() -> str | None:
    return shutil.which("cc") or shutil.which("gcc")


def library_folder() -> Path:
    """Where the compiled loops are kept: the cache's ``native/`` folder."""
    from gpi_cosim.fmi.build.cache import cache_root

    return cache_root() / "native"


def _load(source: str) -> ctypes.CDLL:
    from gpi_cosim.fmi.build.cache import _lock, source_root

    folder = source_root() / "native"
    sundials = _sundials()
    key = hashlib.sha256(source.encode())
    for path in sorted(folder.glob("*.c")):
        key.update(b"\0" + path.read_bytes())
    key.update(f"\0{' '.join(FLAGS)}\0{sundials}".encode())
    target = library_folder() / f"{key.hexdigest()[:24]}.so"
    if not target.is_file():
        compiler = _compiler()
        if compiler is None:
            raise BuildError(f"cannot build the native loop: {NO_COMPILER}",
                             fix=f"install gcc, or {ENGINE_FIX}")
        target.parent.mkdir(parents=True, exist_ok=True)
        with _lock(target.with_suffix(".lock")):
            if not target.is_file():
                _compile(compiler, source, folder, sundials, target)
    library = ctypes.CDLL(str(target))
    sizes = (ctypes.c_int64 * 2)()
    library.layout_sizes(sizes)
    if tuple(sizes) != (ctypes.sizeof(_Loop), ctypes.sizeof(_MeStepper)):  # a stale build
        raise BuildError(f"the native loop {target} does not match this gpi-cosim "
                         f"(structures of {tuple(sizes)} bytes)",
                         fix=f"delete {target.parent} and run again")
    for function in ("me_open", "me_step"):
        getattr(library, function).restype = ctypes.c_int64
    library.me_open.argtypes = [ctypes.POINTER(_MeStepper), ctypes.c_double]
    library.me_step.argtypes = [ctypes.POINTER(_MeStepper), ctypes.c_double, ctypes.c_double]
    library.me_close.restype = None
    library.me_close.argtypes = [ctypes.POINTER(_MeStepper)]
    library.loop_rows.restype = ctypes.c_int64
    library.loop_rows.argtypes = [ctypes.POINTER(_Loop), ctypes.c_int64, ctypes.c_int64]
    library.step_only.restype = ctypes.c_int64
    library.step_only.argtypes = [ctypes.POINTER(_Loop), ctypes.c_double, ctypes.c_double,
                                  ctypes.c_int64]
    return library


def _sundials() -> Path:
    """The folder of the SUNDIALS 7 libraries fmpy ships, loaded by fmpy (so that the
    loop's library, linked against their names, finds them in this process).

    Raises
    ------
    BuildError
        If fmpy cannot load them on this platform.
    """
    try:
        from fmpy.sundials.libraries import library_dir
    except Exception as error:  # noqa: BLE001 - an OSError, or fmpy's own version check
        raise BuildError(f"fmpy's SUNDIALS libraries cannot be loaded ({one_line(error)})",
                         fix=f"reinstall fmpy, or {ENGINE_FIX}") from None
    return Path(library_dir)


#: The SUNDIALS libraries the loop links (CVODE and what it needs), as fmpy names them.
SUNDIALS = ("sundials_cvode", "sundials_nvecserial", "sundials_sunmatrixdense",
            "sundials_sunlinsoldense", "sundials_core")


def _compile(compiler: str, source: str, include: Path, sundials: Path, target: Path) -> None:
    """Compile ``source`` into ``target`` atomically; BuildError with the compiler's lines."""
    from fmpy import sharedLibraryExtension

    libraries = [f"-l:{name}{sharedLibraryExtension}" for name in SUNDIALS]
    with tempfile.TemporaryDirectory(prefix="gpi-cosim-native-") as tmp:
        c_file, built = Path(tmp, "loop.c"), Path(tmp, "loop.so")
        c_file.write_text(source, encoding="utf-8")
        done = subprocess.run([compiler, *FLAGS, f"-I{include}", str(c_file), "-o", str(built),
                               f"-L{sundials}", *libraries, "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            lines = " | ".join((done.stderr or done.stdout).strip().splitlines()[-3:])
            raise BuildError(f"compiling the native loop failed: {lines}",
                             fix=f"report it with the scenario; {ENGINE_FIX} meanwhile")
        with contextlib.suppress(FileNotFoundError):
            os.replace(built, target)
