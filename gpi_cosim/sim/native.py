"""The native engine: one closed-loop run in C, with the traces of the Python loop.

``simulation.engine`` (``--engine``) chooses what runs :func:`gpi_cosim.sim.loop.run_loop`'s
rows: ``python`` (the reference), ``native`` (C, or exit 2 saying why not) or ``auto``
(the default: C wherever it can, else Python; with a one-line note where the C was
expected and cannot run, :func:`rows_function`).

The C (:mod:`gpi_cosim.sim.native_library`: the fixed ``fmus/native/closed_loop.c``, the
rows of :func:`gpi_cosim.sim.loop._step_rows` operation for operation, around the
controller's traced law) calls the plant FMU's own FMI 2.0 or 3.0 functions: a
Co-Simulation FMU's doStep, a Model Exchange FMU integrated by CVODE
(``fmus/native/me_stepper.c``), or a system of FMUs, each component's own functions in
the master's order (``fmus/native/system.c``, its program from
:meth:`~gpi_cosim.system.master.SystemPlant.native_program`), its Model Exchange
components integrated together by CVODE, through their state, time and step events.

The perturbations are what :mod:`gpi_cosim.sim.schedule` precomputed: the sensor's
noise and quantization and the disturbance inputs are arrays handed to C, so the random
streams stay numpy's, and the parameter jumps run in Python between calls of
``loop_rows``. The trace is recorded into the recorder's own arrays; the metrics and the
verdict's window peaks are computed from them by the library's ``trace_metrics``, with
NumPy's bits (:mod:`gpi_cosim.sim.native_metrics`).

Imports: config.schema, errors, fmi.adapters, models, control.base, perturbations.sensor,
sim.native_library.
"""

from __future__ import annotations

import ctypes
import functools
import threading
import time
import warnings
from dataclasses import dataclass

import numpy as np

from gpi_cosim.config.schema import ENGINES
from gpi_cosim.errors import BuildError, FmuError, GpiCosimError, one_line
from gpi_cosim.fmi.adapters import FMI_FAILURE, NativeHandles
from gpi_cosim.models import MODELS
from gpi_cosim.sim.native_library import (
    ENGINE_FIX,
    ME_ROLES,
    Loop,
    MeMember,
    MeStepper,
    Part,
    System,
    compiled_loop,
    law_literals,
    metrics_library,
    model_terms,
)

__all__ = ["ENGINES", "EngineNote", "NativeUnavailableError", "native_loop", "prepare",
           "released_seconds", "rows_function", "unavailable"]


class NativeUnavailableError(GpiCosimError):
    """``simulation.engine = "native"`` for a run that C cannot run; names the reason
    and the fix."""


class EngineNote(UserWarning):
    """``auto`` runs a loop in Python where C cannot run it: why, in one line."""


#: CVODE's most internal steps per communication step (the Python path's).
ME_MAX_STEPS = 100000
# The codes of me_stepper.c.
_ME_CVODE, _ME_FMU, _ME_TERMINATED = 1, 2, 3

# The codes of closed_loop.c.
_DONE, _DIVERGED = 0, 1
_FAILED_READ, _FAILED_WRITE, _FAILED_STEP, _FAILED_TERMINATED = 1, 2, 3, 4


@dataclass(frozen=True)
class Refusal:
    """Why the loop in C cannot run a loop.

    Attributes
    ----------
    reason, fix : str
        One clause each.
    noted : bool
        ``auto`` says it (:func:`note_fallback`) when it runs the loop in Python: the C
        was expected to run it (no compiler, a library that cannot be built). A loop that
        ``auto`` leaves to Python by its rule (a controller FMU, a model without C) is
        not noted.
    """

    reason: str
    fix: str = ENGINE_FIX
    noted: bool = False


def unavailable(handles, controller, measure) -> Refusal | None:
    """Why the loop in C cannot run a plant (its
    :class:`~gpi_cosim.fmi.adapters.NativeHandles`, None for a plant without them), a
    controller and a measurement (the schedule's, or None); None if it can."""
    if handles is None:
        return Refusal("the plant gives the C no FMI functions")
    if not hasattr(controller, "law_program"):
        return Refusal(f"the controller {type(controller).__name__} has no generated law")
    model = getattr(controller, "model", None)
    no_c = f"give its class a method c_terms() (README, \"Export the controller\"), or {ENGINE_FIX}"
    if not hasattr(model, "c_terms"):
        return Refusal("the nominal model gives no C", no_c)
    try:
        model_terms(model)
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
    was expected and cannot be built (no compiler), it runs Python and says so once
    (:func:`note_fallback`).

    Raises
    ------
    NativeUnavailableError
        For ``engine = "native"`` when C cannot run it: the reason and the fix.
    """
    if engine == "python":
        return None
    return _choose(engine, _handles(plant), controller, schedule.measure)


def prepare(plant, scenario) -> None:
    """Before a sweep's runs, in its own process: refuse ``native`` where C cannot run the
    scenario's loop (one line, before any run), else build the loop's library, which the
    workers then find in the cache; ``auto`` notes once here that it runs Python where
    the C cannot be built. Only for a built-in nominal model: a user's code runs in the
    runs, where its failures are charged. A loop that will be Python's has the C of its
    metrics built here (:func:`~gpi_cosim.sim.native_library.metrics_library`), so that no
    first run pays the compiler against its timeout or the ``auto`` executor's timing.

    Raises
    ------
    NativeUnavailableError
        For ``simulation.engine = "native"``, naming the scenario, the key and the fix.
    """
    from gpi_cosim.control import Controller

    engine = scenario.simulation.engine
    if engine != "python":
        if type(scenario.controller.model) not in MODELS.values():
            return
        try:
            if _choose(engine, _handles(plant), Controller.from_spec(scenario.controller),
                       None) is not None:
                return
        except NativeUnavailableError as error:
            raise error.copy_with(source=scenario.source) from None
    metrics_library()  # a loop in Python: its metrics' C built here, not in a first run


def _handles(plant):
    """The plant's :class:`~gpi_cosim.fmi.adapters.NativeHandles`, or None if it has none."""
    return plant.native_handles() if hasattr(plant, "native_handles") else None


def _choose(engine: str, handles, controller, measure):
    """:func:`rows_function` on the plant's handles and the schedule's measurement."""
    refusal = unavailable(handles, controller, measure)
    if refusal is None:
        try:
            return functools.partial(native_loop, library=compiled_loop(controller),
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
#: This thread's seconds in ``loop_rows``, which ctypes runs without the GIL
#: (:func:`released_seconds`).
_RELEASED = threading.local()


def released_seconds() -> float:
    """[s] The wall time this thread has spent in the loop in C since it started: while
    there, other threads run Python (``ctypes`` releases the GIL around the call), so the
    ``auto`` executor weighs runs in threads by it (:mod:`gpi_cosim.batch.auto`)."""
    return getattr(_RELEASED, "seconds", 0.0)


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
    done, action, steppers, system = 0, 0, [], None
    try:
        if handles.interface == "me":
            steppers.append(_open_stepper(library, [handles], handles.tolerance,
                                          float(times[0]), plant))
            loop.me, loop.written = ctypes.addressof(steppers[0]), arrays["written"].ctypes.data
        elif handles.interface == "system":
            system, arrays["system"] = _system_of(library, plant, signals.names, inputs, loop,
                                                  float(times[0]), steppers)
        for stop in sorted({row for row in action_rows if 0 <= row < rows}) + [rows]:
            while action_rows[action] == done:  # the actions of this row, before its read
                actions[action](float(times[done]))
                action += 1
            for stepper in steppers:  # an action may have changed a parameter
                stepper.dirty = 1
            entered = time.perf_counter()
            code = library.loop_rows(ctypes.byref(loop), done, stop)
            _RELEASED.seconds = released_seconds() + time.perf_counter() - entered
            if code == _DIVERGED:
                return loop.row + 1, "diverged", float(times[loop.row])
            if code != _DONE:
                raise _failure(plant, loop, float(times[loop.row]), inputs, steppers, system)
            done = stop
        return rows, "ok", None
    finally:
        for stepper in steppers:
            _close_stepper(library, stepper)
        memory = arrays["memory"] if loop.memory == arrays["memory"].ctypes.data \
            else arrays["spare"]
        _keep_state(controller, loop, memory, arrays["outputs"])


def _loop_of(plant, controller, grid, targets, signals, schedule, recorder, limit, handles,
             inputs: list[str]) -> tuple[Loop, dict[str, np.ndarray]]:
    """The :class:`Loop` of one run, and the arrays it points into (keep them alive)."""
    measure = schedule.measure
    derivatives = signals.derivatives or ((0.0, 0.0),)
    g, low, high, b, constants, _ = controller._arguments()
    memory = np.array(controller._memory, dtype=float)
    references = plant.references if handles.interface != "system" else \
        (lambda names: range(len(names)))  # the system's program knows its variables
    arrays = {
        "read_refs": np.array(references(signals.names), dtype=np.uint32),
        "write_refs": np.array(references(inputs), dtype=np.uint32),
        "times": np.ascontiguousarray(grid.times, dtype=float),
        "reference": np.ascontiguousarray(np.stack(targets), dtype=float),
        "derivative_index": np.array(signals.derivative_indices or (0,), dtype=np.int64),
        "derivative_scale": np.array([s for s, _ in derivatives], dtype=float),
        "derivative_offset": np.array([o for _, o in derivatives], dtype=float),
        "noise": np.array(measure.noise if measure is not None else [0.0], dtype=float),
        "extra_inputs": np.ascontiguousarray(
            [values for _, values in schedule.input_values] or [[0.0]], dtype=float),
        "arguments": np.array([*g, low, high, b, *constants, *law_literals(controller)],
                              dtype=float),
        "memory": memory, "spare": np.empty_like(memory),
        "outputs": np.zeros(2 + len(controller.extra_outputs)),
        "read_values": np.empty(len(signals.names)), "write_values": np.zeros(len(inputs)),
        "written": np.full(len(inputs), np.nan),  # none yet: the first write re-initializes
    }
    pointers = {name: array.ctypes.data for name, array in arrays.items()
                if name not in ("spare", "written")}
    record = {name: getattr(recorder, name).ctypes.data
              for name in ("recorded", "control", "estimate")}
    loop = Loop(
        fmi_version=handles.version, instance=handles.instance,
        get_real=handles.functions.get("get"), set_real=handles.functions.get("set"),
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


def _keep_state(controller, loop: Loop, memory: np.ndarray, outputs: np.ndarray) -> None:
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


def _open_stepper(library, members, tolerance: float, start_time: float, plant,
                  feed: int | None = None, feed_data: int | None = None,
                  stepper: MeStepper | None = None) -> MeStepper:
    """A started :class:`MeStepper` (``stepper``, or a new one) at ``start_time`` [s] of
    Model Exchange FMUs (their :class:`~gpi_cosim.fmi.adapters.NativeHandles`) integrated
    together at the relative ``tolerance``; ``feed(feed_data)`` applies the connections
    among them."""
    parts = (MeMember * len(members))(*(
        MeMember(fmi_version=h.version, instance=h.instance, states=h.states,
                 **{role: h.functions[role] for role in ME_ROLES}) for h in members))
    stepper = MeStepper() if stepper is None else stepper
    # the events of one FMU; a coupled group has none (the master refuses them)
    alone = members[0] if len(members) == 1 else NativeHandles(0, "me", 0, {})
    for name, value in (("members", ctypes.addressof(parts)), ("n_members", len(members)),
                        ("states", sum(h.states for h in members)), ("rtol", tolerance),
                        ("max_steps", ME_MAX_STEPS), ("failure", FMI_FAILURE),
                        ("feed", feed), ("feed_data", feed_data),
                        ("indicators", alone.indicators),
                        ("next_event", alone.next_event if alone.next_event is not None
                         else float("nan"))):
        setattr(stepper, name, value)
    stepper.parts = parts  # kept alive with it
    if library.me_open(ctypes.byref(stepper), start_time) != 0:
        library.me_close(ctypes.byref(stepper))
        raise _me_failure(plant, stepper, start_time, "starting CVODE")
    return stepper


def _close_stepper(library, stepper: MeStepper) -> None:
    """Free CVODE's memory of a Model Exchange plant's run."""
    library.me_close(ctypes.byref(stepper))


def _me_failure(plant, stepper: MeStepper, t: float, what: str):
    """The FmuError of a failed Model Exchange step from ``t`` [s]."""
    if stepper.failed == _ME_CVODE:
        return FmuError(f"CVODE failed at t = {t:.6g} s (flag {stepper.status}) {what}",
                        source=getattr(plant, "label", plant.path),
                        fix="loosen plant.tolerance, or check the FMU")
    if stepper.failed == _ME_TERMINATED:
        return FmuError(f"the FMU requested termination at t = {stepper.time:.6g} s: "
                        f"{plant.log.last()}", source=getattr(plant, "label", plant.path))
    return plant.fail(f"{what} at t = {t:.6g} s", stepper.status)


def _system_of(library, plant, read_names, write_names, loop: Loop, start_time: float,
               steppers: list):
    """The system's program (:meth:`~gpi_cosim.system.master.SystemPlant.native_program`)
    as a :class:`System`, put in ``loop`` in place of an FMU, its Model Exchange
    components' steppers started at ``start_time`` [s] and appended to ``steppers``; and
    what it points into."""
    program = plant.native_program(read_names, write_names)
    stepper_of = {i: k for k, members in enumerate(program.groups) for i in members}
    parts = (Part * len(program.parts))(*(
        Part(h.version, h.instance, h.functions["get"], h.functions["set"],
             h.functions.get("step"), stepper_of.get(i, -1))
        for i, h in enumerate(program.parts)))
    kept = {name: np.array([*program.programs[name], [0] * 5], dtype=np.int64).ravel()
            for name in ("read", "write", "step", "group")}
    kept |= {"refs": np.array(program.refs or [0], dtype=np.uint32),
             "factors": np.array(program.factors or [0.0], dtype=float),
             "buffer": np.zeros(max(program.buffer_size, 1)),
             "written": np.full(max(program.buffer_size, 1), np.nan),  # none set yet
             "read_slots": np.array(program.read_slots or [0], dtype=np.int64),
             "write_slots": np.array(program.write_slots or [0], dtype=np.int64)}
    groups = (MeStepper * max(len(program.groups), 1))()
    system = System(parts=ctypes.addressof(parts), failure=FMI_FAILURE, failed_stepper=-1,
                     steppers=ctypes.addressof(groups),
                     **{name: array.ctypes.data for name, array in kept.items()})
    functions = (ctypes.c_void_p * 4)()
    library.system_functions(functions)
    paths = list(plant.plants)
    system.members = [[paths[i] for i in members] for members in program.groups]
    for k, members in enumerate(program.groups):
        feed = functions[3] if program.programs["group"] else None
        steppers.append(_open_stepper(
            library, [program.parts[i] for i in members], program.tolerance, start_time,
            plant.plants[system.members[k][0]], feed, ctypes.addressof(system), groups[k]))
    loop.fmi_version, loop.instance = 2, ctypes.addressof(system)
    loop.get_real, loop.set_real, loop.do_step = functions[:3]
    return system, (parts, kept, groups)


def _failure(plant, loop: Loop, t: float, inputs: list[str], steppers=(), system=None):
    """The FmuError the Python loop raises for the same failed call."""
    if system is None and steppers and loop.failed == _FAILED_STEP:
        return _me_failure(plant, steppers[0], t, "integrating the model-exchange FMU")
    if system is not None and system.failed_stepper >= 0 and loop.failed == _FAILED_STEP:
        stepper = steppers[system.failed_stepper]
        members = system.members[system.failed_stepper]
        path = members[stepper.member] if stepper.member >= 0 else \
            list(plant.plants)[system.failed_part]  # a connection among them
        return _me_failure(plant.plants[path], stepper, t,
                           f"integrating the model-exchange components "
                           f"{', '.join(members)} (component {path})")
    if system is not None:  # the component whose call failed
        plant._failed = list(plant.plants)[system.failed_part]
        if system.terminated:
            plant.plants[plant._failed].adapter.terminated()
    if loop.failed == _FAILED_READ:
        return plant.fail(f"reading outputs at t = {t:.6g} s", loop.status)
    if loop.failed == _FAILED_WRITE:
        return plant.fail(f"writing {', '.join(inputs)} at t = {t:.6g} s", loop.status)
    if loop.failed == _FAILED_TERMINATED:
        plant.adapter.terminated()
    return plant.fail(f"doStep at t = {t:.6g} s", loop.status)


