"""The co-simulation loop: a sampled controller, a zero-order hold and the plant FMU.

At each communication point ``t_j = t0 + j h/k`` (from the step index, never by
accumulation) the master reads the plant's outputs and records them; at every k-th
point it also samples the controller, whose torque is then held until the next
sample. The hot path (read outputs, controller step, write input, doStep, record)
uses ctypes calls bound once to preallocated arrays (see :mod:`gpi_cosim.plant`) and
writes into preallocated NumPy arrays: no allocation of arrays, no lookup by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .control import CONTROLLERS, Controller, ControllerOptions
from .exceptions import FmuError, ScenarioError
from .metrics import METRIC_KEYS, trace_metrics
from .models import InertiaWheelPendulum
from .perturb import Disturbance, ParameterJump, Sensor, quantize
from .plant import FMI_FAILURE, Plant
from .result import SimulationResult
from .scenario import DIVERGENCE_LIMIT, PlantRoles, Scenario
from .trajectory import wheel_nominal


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
    """

    start_time: float
    stop_time: float
    sample_period: float
    substeps: int = 1
    divergence_limit: float = DIVERGENCE_LIMIT

    @property
    def samples(self) -> int:
        """Number of controller samples after the first."""
        return int(math.floor((self.stop_time - self.start_time) / self.sample_period + 1e-9))


@dataclass
class LoopOutcome:
    """What :func:`run_loop` recorded.

    Attributes
    ----------
    columns : dict of str to ndarray
        ``time``, ``reference``, ``output``, ``error``, ``control``,
        ``velocity_estimate`` and every recorded plant variable, up to the last row.
    status : str
        ``"ok"`` or ``"diverged"``.
    diverged_at : float or None
        Time [s] at which |error| first exceeded the limit.
    """

    columns: dict[str, np.ndarray]
    status: str
    diverged_at: float | None


@dataclass(frozen=True)
class Perturbations:
    """What :func:`run_loop` does to the plant and the measurement besides control.

    Attributes
    ----------
    events : tuple of ParameterJump
        Tunable-parameter jumps, applied at the first communication point at or after
        their time.
    disturbance : Disturbance or None
        Torque written to the plant's disturbance input at every communication point.
    sensor : Sensor or None
        Noise and quantization of the angle the controller sees.
    """

    events: tuple[ParameterJump, ...] = ()
    disturbance: Disturbance | None = None
    sensor: Sensor | None = None


def run_loop(plant: Plant, controller: Controller, reference, options: LoopOptions,
             roles: PlantRoles, perturbations: Perturbations = Perturbations()) -> LoopOutcome:
    """Run one closed loop on a started plant.

    Parameters
    ----------
    plant : Plant
        A plant already started at ``options.start_time``.
    controller : Controller
        Reset by this function before the first sample.
    reference : object
        ``reference.evaluate(t) -> (y*, y*', y*'')`` in rad, rad/s, rad/s², on arrays.
    options : LoopOptions
        The time grid.
    roles : PlantRoles
        Names of the input, output, velocity, disturbance and recorded variables.
    perturbations : Perturbations
        Parameter jumps, disturbance torque and sensor model.

    Returns
    -------
    LoopOutcome

    Raises
    ------
    FmuError
        If an FMI call fails; the message gives the time and the FMU's last message.
    """
    k = options.substeps
    h_comm = options.sample_period / k
    n = options.samples * k
    times = options.start_time + h_comm * np.arange(n + 1)
    r, dr, ddr = (np.broadcast_to(np.asarray(v, dtype=float), times.shape)
                  for v in reference.evaluate(times))
    names = [roles.output] + [v for v in roles.record if v != roles.output]
    if controller.needs_velocity and roles.velocity not in names:
        names.append(roles.velocity)
    velocity_index = names.index(roles.velocity) if controller.needs_velocity else None

    # Unit conversions to the loop's SI units: value_SI = factor * value + offset.
    y_scale, y_offset = plant.si_conversion(roles.output, "angle", "plant.output")
    v_scale, v_offset = (plant.si_conversion(roles.velocity, "angular velocity",
                                             "plant.velocity")
                         if velocity_index is not None else (1.0, 0.0))
    u_scale, u_offset = plant.si_conversion(roles.input, "torque", "plant.input")
    u_gain, u_shift = 1.0 / u_scale, -u_offset / u_scale

    disturbance = perturbations.disturbance
    inputs = [roles.input] + ([roles.disturbance] if disturbance is not None else [])
    torque_disturbance = disturbance_si = None
    if disturbance is not None:
        d_scale, d_offset = plant.si_conversion(roles.disturbance, "torque", "plant.disturbance")
        disturbance_si = disturbance.evaluate(times)
        torque_disturbance = ((disturbance_si - d_offset) / d_scale).tolist()
    sensor = perturbations.sensor
    noise = sensor.noise(n // k + 1).tolist() if sensor else None
    resolution = sensor.resolution if sensor else 0.0
    event_rows = [int(math.ceil((e.time - options.start_time) / h_comm - 1e-9))
                  for e in perturbations.events]
    starts = plant.get([e.parameter for e in perturbations.events]) if event_rows else []
    event_values = [e.new_value(v) for e, v in zip(perturbations.events, starts, strict=True)]
    next_event = event_rows[0] if event_rows else -1

    read, out = plant.reader(names)
    write, inp = plant.writer(inputs)
    step = plant.stepper()
    out_array = np.ctypeslib.as_array(out)
    recorded = np.empty((n + 1, len(names)))
    control = np.empty(n + 1)
    estimate = np.empty(n + 1)
    measured = np.empty(n + 1) if sensor else None

    controller.reset()
    control_step = controller.step
    limit = options.divergence_limit
    time_list, r_list, dr_list, ddr_list = times.tolist(), r.tolist(), dr.tolist(), ddr.tolist()
    nan = math.nan
    u = y_measured = 0.0
    event = 0
    last, status, diverged_at = n + 1, "ok", None
    for j in range(n + 1):
        while j == next_event:
            plant.set_parameters({perturbations.events[event].parameter: event_values[event]},
                                 time_list[j])
            event += 1
            next_event = event_rows[event] if event < len(event_rows) else -1
        if (code := read()) >= FMI_FAILURE:
            raise plant.fail(f"reading outputs at t = {time_list[j]:.6g} s", code)
        if j % k == 0:
            y = out[0] * y_scale + y_offset
            if not abs(y - r_list[j]) <= limit:  # also catches NaN
                last, status, diverged_at = j, "diverged", time_list[j]
                break
            if sensor:
                y = y + noise[j // k]
                if resolution:
                    y = quantize(y, resolution)
                y_measured = y
            velocity = out[velocity_index] * v_scale + v_offset \
                if velocity_index is not None else nan
            u = control_step(y, velocity, r_list[j], dr_list[j], ddr_list[j])
            inp[0] = u * u_gain + u_shift
            if torque_disturbance is None and (code := write()) >= FMI_FAILURE:
                raise plant.fail(f"writing {roles.input} at t = {time_list[j]:.6g} s", code)
        if torque_disturbance is not None:
            inp[1] = torque_disturbance[j]
            if (code := write()) >= FMI_FAILURE:
                raise plant.fail(f"writing {', '.join(inputs)} at t = {time_list[j]:.6g} s",
                                 code)
        recorded[j] = out_array
        control[j] = u
        estimate[j] = controller.velocity_estimate
        if sensor:
            measured[j] = y_measured
        if j < n and (code := step(time_list[j], h_comm)) >= FMI_FAILURE:
            raise plant.fail(f"doStep at t = {time_list[j]:.6g} s", code)

    rows = slice(0, last)
    output = recorded[rows, 0] * y_scale + y_offset
    columns = {
        "time": times[rows],
        "reference": r[rows],
        "output": output,
        "error": output - r[rows],
        "control": control[rows],
        "velocity_estimate": estimate[rows],
    }
    if sensor:
        columns["measured"] = measured[rows]
    if disturbance is not None:
        columns["disturbance"] = disturbance_si[rows]
    for index, name in enumerate(names[1:], start=1):
        columns[name] = recorded[rows, index]
    return LoopOutcome(columns, status, diverged_at)


def check_perturbations(plant: Plant, scenario: Scenario) -> None:
    """Check the loop's variables and the perturbations' targets before a run.

    Raises
    ------
    ScenarioError, FmuError
        Naming the scenario file, the key and the fix.
    """
    roles = scenario.plant.roles
    plant.check_roles(roles, scenario.source)
    for name in scenario.plant.parameters:
        key = f"{scenario.source}: plant.parameters.{name}"
        variable = plant.variable(name, key)
        if variable.causality in ("output", "independent", "calculatedParameter") or \
                variable.variability == "constant":
            raise FmuError(f"{key}: '{name}' is a {variable.variability} "
                           f"{variable.causality} of {plant.path.name}; plant.parameters sets "
                           "parameters and start values")
    if scenario.disturbance is not None and roles.disturbance is None:
        raise ScenarioError(f"{scenario.source}: disturbance: the plant has no disturbance "
                            "input; set plant.disturbance to the FMU input that takes it")
    for index, event in enumerate(scenario.events):
        plant.require_tunable(event.parameter, f"{scenario.source}: events[{index}].parameter")


def build_controller(scenario: Scenario) -> Controller:
    """The scenario's controller, ready to :meth:`~Controller.reset`."""
    spec = scenario.controller
    options = ControllerOptions(spec.sample_period, spec.torque_limits, spec.delay)
    cls = CONTROLLERS[spec.kind]
    if spec.kind == "gpi":
        return cls(spec.model, spec.gains, options, reconstructor=spec.reconstructor)
    if spec.kind == "observer":
        return cls(spec.model, spec.gains, options, speed=spec.observer_speed,
                   initial_velocity=spec.observer_initial_velocity)
    return cls(spec.model, spec.gains, options)


def open_plant(scenario: Scenario) -> Plant:
    """Open the scenario's plant FMU, building the built-in FMUs on first use."""
    from .fmu_build import fmu_path

    spec = scenario.plant
    if spec.fmu is None:
        return Plant(fmu_path(spec.model, spec.fmi_version), interface=spec.interface,
                     tolerance=spec.tolerance)
    try:
        return Plant(spec.fmu, interface=spec.interface, tolerance=spec.tolerance)
    except FmuError as error:
        raise FmuError(f"{scenario.source}: plant.fmu: {error}") from None


def simulate(scenario: Scenario, plant: Plant | None = None) -> SimulationResult:
    """Run a scenario's closed loop once.

    Parameters
    ----------
    scenario : Scenario
        From :func:`gpi_cosim.load_scenario`.
    plant : Plant, optional
        An open plant to reuse (it is re-started); opened and closed here if omitted.

    Returns
    -------
    SimulationResult
        ``.trace`` with ``time`` [s], ``reference``, ``output``, ``error`` [rad],
        ``control`` [N·m] and the recorded variables; ``.metrics``.

    Raises
    ------
    FmuError
        If the FMU is unusable or fails mid-run.
    """
    own = plant is None
    plant = open_plant(scenario) if own else plant
    try:
        sim = scenario.simulation
        check_perturbations(plant, scenario)
        plant.start(scenario.plant.parameters, sim.start_time, sim.stop_time)
        options = LoopOptions(sim.start_time, sim.stop_time, scenario.controller.sample_period,
                              sim.substeps, sim.divergence_limit)
        perturbations = Perturbations(scenario.events, scenario.disturbance, scenario.sensor)
        outcome = run_loop(plant, build_controller(scenario), scenario.reference, options,
                           scenario.plant.roles, perturbations)
    finally:
        if own:
            plant.close()
    trace = pd.DataFrame(outcome.columns)
    model = scenario.controller.model
    if isinstance(model, InertiaWheelPendulum) and "theta2" in trace and len(trace) > 1:
        nominal = wheel_nominal(scenario.reference, model, trace["time"].to_numpy(),
                                wheel_angle_start=float(trace["theta2"].iloc[0]))
        for name, values in nominal.items():
            trace[name] = values
    if outcome.status == "ok":
        metrics = trace_metrics(trace["time"], trace["error"], trace["control"])
    else:
        metrics = dict.fromkeys(METRIC_KEYS, math.nan)
    metrics["status"] = outcome.status
    metrics["diverged_at"] = outcome.diverged_at
    return SimulationResult(trace=trace, metrics=metrics, scenario=scenario)
