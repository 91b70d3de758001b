"""The co-simulation loop: a sampled controller, a zero-order hold and the plant FMU.

At each communication point ``t_j = t0 + j h/k`` (from the step index, never by
accumulation) the master reads the plant's outputs and records them; at every k-th
point it also samples the controller, whose torque is then held until the next
sample. The hot path (read outputs, controller step, write input, doStep, record)
uses ctypes calls bound once to preallocated arrays (see :mod:`gpi_cosim.fmi.plant`) and
writes into preallocated NumPy arrays (:mod:`gpi_cosim.sim.recorder`): no allocation of
arrays, no lookup by name. What the perturbations do is precomputed before the loop
(:mod:`gpi_cosim.sim.schedule`), so the loop never asks which kinds there are. The same
rows run in C where ``simulation.engine`` allows (:mod:`gpi_cosim.sim.native`), with
the same traces; this loop is the reference.

:func:`simulate` runs a scenario: it opens (:func:`open_plant`) and checks
(:func:`check_perturbations`) the plant, builds the controller (:func:`build_controller`),
runs :func:`run_loop`, adds the nominal model's derived signals, computes the metrics and
gives the verdict (:func:`judge`: ``ok``, ``lost`` or ``diverged``).

Imports: cache_keys, control, errors, models.base, perturbations, fmi.plant, config.schema,
sim.metrics, sim.native, sim.native_metrics, sim.recorder, sim.result, sim.schedule,
sim.verdict; fmi.build and system.master (on first use).
"""

from __future__ import annotations

import hashlib
import math
import os
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gpi_cosim.cache_keys import exact_key
from gpi_cosim.config.schema import DIVERGENCE_LIMIT, PlantRoles, Scenario
from gpi_cosim.control import Controller
from gpi_cosim.control.law import affine, sample_time
from gpi_cosim.errors import (
    FmuError,
    GpiCosimError,
    ScenarioError,
    argument_error,
    one_line,
)
from gpi_cosim.fmi.plant import FMI_FAILURE, Plant
from gpi_cosim.fmi.units import OUTPUT_RATES
from gpi_cosim.models import MODELS
from gpi_cosim.models.base import derived_signals, input_quantity, output_quantity
from gpi_cosim.perturbations import LoopGrid
from gpi_cosim.perturbations import check_perturbations as check_targets
from gpi_cosim.sim.metrics import trace_metrics
from gpi_cosim.sim.native import NativeUnavailableError, rows_function
from gpi_cosim.sim.native_metrics import MetricsKernel, metrics_kernel, python_loop_kernel
from gpi_cosim.sim.recorder import Recorder
from gpi_cosim.sim.result import SimulationResult, loop_output_unit
from gpi_cosim.sim.schedule import PerturbationSchedule
from gpi_cosim.sim.verdict import Verdict, default_settle_tolerance, verdict

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True)
class LoopOptions:
    """The time grid of one closed-loop run.

    Parameters
    ----------
    start_time, stop_time : float
        [s]; the run ends at the last sample at or before ``stop_time``.
    sample_period : float
        Controller sample period h [s].
    substeps : int
        Communication steps per sample; the plant is recorded every h/k.
    divergence_limit : float
        |error| [rad] above which the run stops as ``diverged``.
    engine : {"auto", "native", "python"}
        What runs the rows (:mod:`gpi_cosim.sim.native`).
    """

    start_time: float
    stop_time: float
    sample_period: float
    substeps: int = 1
    divergence_limit: float = DIVERGENCE_LIMIT
    engine: str = "auto"

    @property
    def samples(self) -> int:
        """Number of controller samples after the first."""
        return int(math.floor((self.stop_time - self.start_time) / self.sample_period + 1e-9))

    def grid(self) -> LoopGrid:
        """The communication points ``t0 + j h/k`` [s], j = 0 … samples·k."""
        step = self.sample_period / self.substeps
        rows = self.samples * self.substeps
        return LoopGrid(times=sample_time(self.start_time, step, np.arange(rows + 1)),
                        start_time=self.start_time, step=step, substeps=self.substeps,
                        sample_count=rows // self.substeps + 1)


@dataclass
class LoopOutcome:
    """What :func:`run_loop` recorded.

    Attributes
    ----------
    columns : dict of str to ndarray
        ``time``, ``reference``, ``output``, ``error``, ``control``,
        ``velocity_estimate`` and every recorded plant variable, up to the last row;
        ``time`` and ``reference`` are read-only (shared by the runs of one grid).
    status : str
        ``"ok"`` (it reached the stop time; :func:`simulate` then gives the verdict) or
        ``"diverged"``.
    diverged_at : float or None
        Time [s] of the sample at which |error| first exceeded the limit: the last row
        of ``columns`` (recorded with the input held from the sample before).
    engine : {"native", "python"}
        What ran the rows.
    metrics : MetricsKernel or None
        The metrics in C, for :func:`judge`: the loop library's, or for the Python loop
        ``trace_metrics.c``'s built alone (None: NumPy computes them).
    """

    columns: dict[str, np.ndarray]
    status: str
    diverged_at: float | None
    engine: str = "python"
    metrics: MetricsKernel | None = None


@dataclass(frozen=True)
class LoopSignals:
    """The plant variables the loop reads, and the conversions of its own signals.

    Attributes
    ----------
    names : list of str
        Variables read at every row: the angle first, then the recorded ones (and the
        measured derivatives if the controller needs them).
    derivative_indices : tuple of int
        Positions in ``names`` of the measured ``y', …, y^(n−1)``; empty unless the
        controller needs them.
    output : tuple of float
        ``(scale, offset)`` to rad (to m for a model whose ``output_quantity`` is
        ``"position"``): ``value_SI = scale * value + offset``.
    derivatives : tuple of tuple of float
        ``(scale, offset)`` of each measured derivative to rad/s, rad/s², … (m/s, …).
    input : tuple of float
        ``(gain, shift)`` from the input's SI unit (N·m, V or N) to the FMU's:
        ``value = gain * u + shift``.
    """

    names: list[str]
    derivative_indices: tuple[int, ...]
    output: tuple[float, float]
    derivatives: tuple[tuple[float, float], ...]
    input: tuple[float, float]

    @classmethod
    def of(cls, plant: Plant, roles: PlantRoles, controller: Controller) -> LoopSignals:
        """The signals of ``roles`` on ``plant`` for ``controller``; raises FmuError for a
        unit it cannot use."""
        names = [roles.output] + [v for v in roles.record if v != roles.output]
        measured = roles.measured_derivatives() if controller.needs_velocity else ()
        names += [name for key, name in measured if name not in names]
        quantity = input_quantity(controller.model)
        rates = OUTPUT_RATES[output_quantity(controller.model)]
        scale, offset = plant.si_conversion(roles.input, quantity, "plant.input")
        return cls(names, tuple(names.index(name) for _, name in measured),
                   plant.si_conversion(roles.output, rates[0], "plant.output"),
                   tuple(plant.si_conversion(name, rates[i + 1], key)
                         for i, (key, name) in enumerate(measured)),
                   (1.0 / scale, -offset / scale))


def run_loop(plant: Plant, controller: Controller, reference, options: LoopOptions,
             roles: PlantRoles, perturbations: Mapping[str, object] | None = None
             ) -> LoopOutcome:
    """Run one closed loop on a started plant.

    Parameters
    ----------
    plant : Plant
        A plant already started at ``options.start_time``.
    controller : Controller
        Reset by this function before the first sample.
    reference : object
        ``reference.evaluate(t, order) -> (y*, y*', …, y*^(order))`` in rad, rad/s, …,
        on arrays; ``order`` is the controller's ``reference_order``.
    options : LoopOptions
        The time grid.
    roles : PlantRoles
        Names of the input, output, velocity, disturbance and recorded variables.
    perturbations : mapping of str to object, optional
        Values by perturbation kind (:attr:`Scenario.perturbations`: parameter jumps,
        disturbance torque, sensor model); none if omitted.

    Returns
    -------
    LoopOutcome

    Raises
    ------
    FmuError
        If an FMI call fails; the message gives the time and the FMU's last message.
    NativeUnavailableError
        If ``options.engine`` is ``"native"`` and the loop cannot run in C (the reason
        and the fix in one line).
    """
    grid, targets = _on_grid(options, reference, controller.reference_order)
    signals = LoopSignals.of(plant, roles, controller)
    schedule = PerturbationSchedule.build(perturbations or {}, plant, roles, grid)
    recorder = Recorder(grid.times, targets, signals.names, signals.output,
                        schedule.measure is not None, schedule.columns)
    native = rows_function(options.engine, plant, controller, schedule)
    last, status, diverged_at = (native or _step_rows)(
        plant, controller, grid, targets, signals, schedule, recorder, roles.input,
        options.divergence_limit)
    if native is None:
        return LoopOutcome(recorder.columns(last), status, diverged_at, "python",
                           python_loop_kernel())
    return LoopOutcome(recorder.columns(last), status, diverged_at, "native",
                       metrics_kernel(native.keywords["library"]))


def _on_grid(options: LoopOptions, reference, order: int):
    """``(grid, targets)``: the grid of ``options`` and ``reference.evaluate`` on it up to
    ``order``, read-only, and kept for the next runs of the same grid and reference (the
    designs of a sweep share them)."""
    try:  # by exact_key: a reference from -0.0 has its own targets
        key = exact_key((options, reference, order))
        found = _GRIDS.get(key)
    except TypeError:  # a reference that cannot be hashed: evaluated each run
        found, key = None, None
    if found is None:
        grid = options.grid()
        grid.times.flags.writeable = False
        found = grid, tuple(np.broadcast_to(np.asarray(v, dtype=float), grid.times.shape)
                            for v in reference.evaluate(grid.times, order))
        for target in found[1]:
            target.flags.writeable = False
        if key is not None:
            _GRIDS[key] = found
            if len(_GRIDS) > 16:
                _GRIDS.pop(next(iter(_GRIDS)))
    return found


#: The grids and targets of the last runs (:func:`_on_grid`).
_GRIDS: dict = {}


def _step_rows(plant, controller, grid, targets, signals, schedule, recorder, input_name,
               limit) -> tuple[int, str, float | None]:
    """The hot path of :func:`run_loop`: rows 0 … n; ``(rows taken, status, diverged_at)``."""
    k, n = grid.substeps, len(grid.times) - 1
    inputs = [input_name, *schedule.inputs]
    read, out = plant.reader(signals.names)
    write, inp = plant.writer(inputs)
    step = plant.stepper()
    record = recorder.row_writer(np.ctypeslib.as_array(out))
    y_scale, y_offset = signals.output
    u_gain, u_shift = signals.input
    derivatives = tuple(zip(signals.derivative_indices, signals.derivatives, strict=True))
    measure, extra = schedule.measure, schedule.input_values
    action_rows, actions, action = schedule.action_rows, schedule.actions, 0
    next_action = action_rows[0]
    controller.reset()
    control_step, h = controller.step, grid.step
    time_list = grid.times.tolist()
    rows = zip(time_list, zip(*(v.tolist() for v in targets), strict=True), strict=True)
    u = y_measured = 0.0
    measured = None
    for j, (t, ref) in enumerate(rows):
        while j == next_action:
            actions[action](time_list[j])
            action += 1
            next_action = action_rows[action]
        if (code := read()) >= FMI_FAILURE:
            raise plant.fail(f"reading outputs at t = {t:.6g} s", code)
        if j % k == 0:
            y = affine(out[0], y_scale, y_offset)
            if not abs(y - ref[0]) <= limit:  # also catches NaN
                record(j, u, controller.velocity_estimate, y_measured)  # the crossing row
                return j + 1, "diverged", t
            if measure is not None:
                y = y_measured = measure(y, j // k)
            if derivatives:
                measured = tuple(affine(out[i], scale, offset)
                                 for i, (scale, offset) in derivatives)
            u = control_step(y, measured, ref)
            inp[0] = affine(u, u_gain, u_shift)
            if not extra and (code := write()) >= FMI_FAILURE:
                raise plant.fail(f"writing {input_name} at t = {t:.6g} s", code)
        if extra:
            for position, values in extra:
                inp[position] = values[j]
            if (code := write()) >= FMI_FAILURE:
                raise plant.fail(f"writing {', '.join(inputs)} at t = {t:.6g} s", code)
        record(j, u, controller.velocity_estimate, y_measured)
        if j < n and (code := step(t, h)) >= FMI_FAILURE:
            raise plant.fail(f"doStep at t = {t:.6g} s", code)
    return n + 1, "ok", None


def check_perturbations(plant: Plant, scenario: Scenario, quantities: bool = True) -> None:
    """Check the loop's variables and the perturbations' targets before a run.

    The loop's roles and units, the ``plant.parameters`` overrides (:func:`check_loop`),
    then every perturbation kind's targets
    (:func:`gpi_cosim.perturbations.check_perturbations`). Without ``quantities`` the
    input's and output's units are not checked against the nominal model's quantities
    (``identify``, which proposes the models).

    Raises
    ------
    ScenarioError, FmuError
        Naming the scenario file, the key and the fix.
    """
    check_loop(plant, scenario, quantities)
    _check_targets(plant, scenario)


def check_loop(plant: Plant, scenario: Scenario, quantities: bool = True) -> None:
    """The first half of :func:`check_perturbations`: the loop's roles and units, and the
    ``plant.parameters`` overrides."""
    model = scenario.controller.model
    plant.check_roles(scenario.plant.roles, scenario.source,
                      input_quantity(model) if quantities else None,
                      output_quantity(model) if quantities else None)
    plant.check_settable(scenario.plant.parameters, scenario.source)
    loop_input = scenario.plant.roles.input
    if loop_input in scenario.plant.parameters:
        raise ScenarioError(f"{loop_input!r} is the loop's input (plant.input), which the "
                            "controller sets at every sample", source=scenario.source,
                            key=f"plant.parameters.{loop_input}",
                            fix="remove it (a torque beside the controller's is a "
                            "[disturbance])")


def _check_targets(plant: Plant, scenario: Scenario) -> None:
    """The second half of :func:`check_perturbations`: every perturbation kind's targets."""
    try:
        check_targets(plant, scenario)
    except GpiCosimError as error:  # a kind's check names its key; the file is the scenario
        if error.source is not None:
            raise
        raise error.copy_with(source=scenario.source) from None


def build_controller(scenario: Scenario) -> Controller:
    """The scenario's controller, ready to :meth:`~Controller.reset`."""
    return Controller.from_spec(scenario.controller)


def open_plant(scenario: Scenario) -> Plant:
    """Open the scenario's plant: its FMU (a built-in one built on first use), or its system
    of FMUs (:class:`gpi_cosim.system.master.SystemPlant`)."""
    from gpi_cosim.fmi.build import fmu_path

    spec = scenario.plant
    if spec.system is not None:
        from gpi_cosim.system.master import SystemPlant

        return SystemPlant(spec.system, interface=spec.interface, tolerance=spec.tolerance,
                           max_unpacked_size=spec.max_unpacked_size, coupling=spec.coupling,
                           fmi_version=spec.fmi_version)
    if spec.fmu is None:
        return Plant(fmu_path(spec.model, spec.fmi_version), interface=spec.interface,
                     tolerance=spec.tolerance, max_unpacked_size=spec.max_unpacked_size)
    try:
        return Plant(spec.fmu, interface=spec.interface, tolerance=spec.tolerance,
                     max_unpacked_size=spec.max_unpacked_size)
    except FmuError as error:
        raise error.within(scenario.source, "plant.fmu") from error


def simulate(scenario: Scenario, plant: Plant | None = None,
             controller: Controller | None = None) -> SimulationResult:
    """Run a scenario's closed loop once.

    Parameters
    ----------
    scenario : Scenario
        From :func:`gpi_cosim.load_scenario`.
    plant : Plant, optional
        An open plant to reuse (it is re-started); opened and closed here if omitted.
    controller : Controller, optional
        The controller to close the loop with, e.g. an exported controller FMU
        (:class:`gpi_cosim.export.fmu_controller.FMUController`); the scenario's by
        default.

    Returns
    -------
    SimulationResult
        ``.trace`` with ``time`` [s], ``reference``, ``output``, ``error`` [rad],
        ``control`` (in the input's SI unit: N·m, V or N), the recorded variables and
        the nominal model's derived signals
        (:func:`gpi_cosim.models.base.derived_signals`); ``.metrics``.

    Raises
    ------
    FmuError
        If the FMU is unusable or fails mid-run.
    ScenarioError
        If a user's ``module:Class`` model raises during the run, or ``scenario`` is no
        :class:`~gpi_cosim.config.schema.Scenario` (:func:`gpi_cosim.load_scenario` first).
    GpiCosimError
        If ``plant`` has no ``start`` or ``controller`` no ``step`` method.
    """
    _check_arguments(scenario, plant, controller)
    own = plant is None
    plant = open_plant(scenario) if own else plant
    try:
        sim = scenario.simulation
        check_once(plant, scenario)
        plant.start(scenario.plant.parameters, sim.start_time, sim.stop_time)
        options = LoopOptions(sim.start_time, sim.stop_time, scenario.controller.sample_period,
                              sim.substeps, sim.divergence_limit, sim.engine)
        controller = build_controller(scenario) if controller is None else controller
        outcome = _plugin_guard(scenario, run_loop, plant, controller, scenario.reference,
                                options, scenario.plant.roles, scenario.perturbations)
    except NativeUnavailableError as error:
        raise error.copy_with(source=scenario.source) from None
    except GpiCosimError as error:  # a key of the scenario (events[0].factor) names its file
        if error.source is not None or error.key is None:
            raise
        raise error.copy_with(source=scenario.source) from None
    finally:
        if own:
            plant.close()
    columns = outcome.columns
    columns.update(_plugin_guard(scenario, derived_signals, scenario.controller.model,
                                 scenario.reference, columns))
    metrics, run_verdict = judge(scenario, columns, outcome.status, outcome.diverged_at,
                                 outcome.metrics)
    return SimulationResult(columns, metrics, scenario, run_verdict, outcome.engine)


def _check_arguments(scenario, plant, controller) -> None:
    """Refuse an argument of :func:`simulate` of a type it does not take."""
    if not isinstance(scenario, Scenario):
        fix = f"load it first: simulate(gpi_cosim.load_scenario({str(scenario)!r}))" \
            if isinstance(scenario, (str, os.PathLike)) else \
            "load it first: simulate(gpi_cosim.load_scenario(data))" \
            if isinstance(scenario, dict) else None
        raise argument_error("simulate(scenario)", scenario, "a Scenario (from "
                             "gpi_cosim.load_scenario)", ScenarioError, fix)
    if plant is not None and not callable(getattr(plant, "start", None)):
        raise argument_error("simulate(plant)", plant, "an open plant (a Plant or a "
                             "SystemPlant, as open_plant(scenario) gives) or None")
    if controller is not None and not callable(getattr(controller, "step", None)):
        raise argument_error("simulate(controller)", controller, "a controller (a "
                             "Controller, or an exported controller FMU's FMUController) "
                             "or None")


#: What each open plant has passed :func:`check_perturbations` for (see :func:`check_once`):
#: the keys, and the objects of the last scenario checked.
_CHECKED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def check_once(plant, scenario: Scenario) -> None:
    """:func:`check_perturbations`, unless ``plant`` (kept open across runs) already passed
    it for the same file, roles, input quantity, parameters and perturbations: the checks
    read nothing else but the FMU's description. The loop's own checks (roles, units,
    parameters) are done once for all perturbations (Monte Carlo draws of a jump's
    factor share them). A sweep's runs share these objects, so a run whose objects are
    the last run's own is not compared by value."""
    model = scenario.controller.model
    loop = (scenario.source, scenario.plant.roles, input_quantity(model),
            output_quantity(model), scenario.plant.parameters)
    objects = (*loop, scenario.perturbations)
    try:
        done = _CHECKED.setdefault(plant, [set(), ()])
    except TypeError:  # a plant that cannot be weakly referenced: check every run
        done = [set(), ()]
    keys, last = done
    if len(last) == len(objects) and all(a is b for a, b in zip(last, objects, strict=True)):
        return
    loop_text = repr(loop)
    loop_key = _digest(loop_text)
    if loop_key not in keys:
        check_loop(plant, scenario)
        keys.add(loop_key)
    key = _digest(loop_text + repr(scenario.perturbations))
    if key not in keys:
        _check_targets(plant, scenario)
        keys.add(key)
    done[1] = objects


def _digest(text: str) -> bytes:
    """16 bytes of a checked set's text: what :func:`check_once` keeps of each distinct set
    (10⁵ Monte Carlo draws keep 1.6 MB, not their whole text)."""
    return hashlib.blake2b(text.encode(), digest_size=16).digest()


def settle_tolerance(scenario: Scenario) -> float:
    """The scenario's settle tolerance [rad or m]: ``simulation.settle_tolerance``, or by
    default :func:`~gpi_cosim.sim.verdict.default_settle_tolerance` of its reference's
    maneuver and its model's output quantity."""
    tolerance = scenario.simulation.settle_tolerance
    if tolerance is not None:
        return tolerance
    return default_settle_tolerance(scenario.reference.initial, scenario.reference.final,
                                    output_quantity(scenario.controller.model))


def judge(scenario: Scenario, trace: pd.DataFrame | Mapping, status: str,
          diverged_at: float | None, kernel: MetricsKernel | None = None
          ) -> tuple[dict, Verdict | None]:
    """The metrics and the status of a run's trace, and the verdict of one that ran to the end.

    ``trace`` is the DataFrame, or its columns (``time``, ``error``, ``control`` at least)
    as arrays. ``kernel`` computes the metrics and the verdict's window peaks in C, with
    the same bits (a loop library's, :mod:`gpi_cosim.sim.native_metrics`); NumPy does
    without it.

    A run that reached its stop time (``status`` ``"ok"``) is ``ok`` or ``lost`` by
    :func:`~gpi_cosim.sim.verdict.verdict` at :func:`settle_tolerance`; a ``diverged`` one
    keeps ``diverged_at`` [s] and the metrics of the part it ran, up to its last finite
    row (the crossing row, unless the plant's output was not a number there).

    Returns
    -------
    (dict, Verdict or None)
        :attr:`SimulationResult.metrics`; the verdict (None for a diverged run).

    Raises
    ------
    FmuError
        If a diverged run has no finite row (the plant's first output is not a number).
    """
    # NumPy arrays, not Series: the same values and sums (np.trapezoid converts a
    # Series to an array first), without pandas' dispatch on every ufunc
    t, e, u = (np.asarray(trace[column]) for column in ("time", "error", "control"))
    if status == "diverged":
        finite = np.isfinite(e) & np.isfinite(u)
        end = int(np.argmin(finite)) if not finite.all() else len(t)
        if end == 0:
            raise FmuError(f"{scenario.source}: the plant's output "
                           f"{scenario.plant.roles.output} is not a finite number at "
                           f"t = {diverged_at:.6g} s; check the FMU and plant.parameters")
        metrics = trace_metrics(t[:end], e[:end], u[:end]) if kernel is None else \
            kernel(t[:end], e[:end], u[:end])[0]
        metrics.update(status="diverged", diverged_at=diverged_at)
        return metrics, None
    metrics, peaks = (trace_metrics(t, e, u), None) if kernel is None else kernel(t, e, u)
    run_verdict = verdict(t, e, settle_tolerance(scenario), unit=loop_output_unit(scenario),
                          peaks=peaks)
    metrics.update(status=run_verdict.status, diverged_at=None)
    return metrics, run_verdict


def runs_user_code(scenario: Scenario) -> bool:
    """Whether a run of the scenario executes code that is not ours, which may crash the
    process or hang: an FMU file (``plant.fmu``, or a component's of a system) or a user's
    ``module:Class`` model. The ``auto`` executor runs such runs in worker processes."""
    spec = scenario.plant
    if spec.fmu is not None or not built_in_model(scenario):
        return True
    return spec.system is not None and any(c.fmu is not None for c in spec.system.components)


def built_in_model(scenario: Scenario) -> bool:
    """Whether the scenario's nominal model is one of ours (:data:`~gpi_cosim.models.MODELS`),
    not a user's ``module:Class``."""
    return type(scenario.controller.model) in MODELS.values()


def _plugin_guard(scenario: Scenario, function, *args):
    """``function(*args)``; if a user's ``module:Class`` model is in the loop, whatever
    its code raises (``SystemExit`` included, Ctrl-C not) becomes one line.

    With a built-in model an unexpected exception is a bug of ours and goes up as is.

    Raises
    ------
    ScenarioError
        Naming ``controller.model.kind``, the exception and the fix.
    """
    if built_in_model(scenario):
        return function(*args)
    try:
        return function(*args)
    except (GpiCosimError, KeyboardInterrupt):
        raise
    except BaseException as error:  # noqa: BLE001 - a plug-in's SystemExit is a failure too
        raise ScenarioError(f"the model failed during the run ({one_line(error)})",
                            source=scenario.source, key="controller.model.kind",
                            fix="fix its code, or run `gpi-cosim check` on the scenario") \
            from None
