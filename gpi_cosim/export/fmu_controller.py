"""An exported controller FMU as the loop's controller: the FMU closing the loop on a plant.

:class:`FMUController` has what :func:`gpi_cosim.sim.loop.run_loop` reads of a
:class:`~gpi_cosim.control.Controller` (``reset``, ``step``, ``velocity_estimate``,
``needs_velocity``, ``reference_order``, ``model``), and does each sample through the
FMU's own interface, as a host does: set the inputs at t_k, read ``u``, doStep(t_k, h).
With it the loop is *controller FMU + plant FMU*, every perturbation of the scenario
included, and its trace can be set beside the Python controller's.

Imports: errors, control, models.base, export.declaration, fmi.description (its model
description, by the one policy), fmi.adapters (the one way to load a binary), fmi.versions,
and fmpy.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

from gpi_cosim.control import Controller
from gpi_cosim.errors import FmuError
from gpi_cosim.export.declaration import PlantSignals


class FMUController:
    """Run a controller FMU of ``gpi-cosim export`` as the loop's controller.

    Parameters
    ----------
    path : path-like
        The exported FMU (FMI 2.0 or 3.0).
    twin : Controller
        The Python controller it was exported from: what the loop reads of a controller
        (its model, whether it needs the measured derivatives, its reference order).
    signals : PlantSignals
        The plant's units: the loop passes SI values, the FMU takes the plant's.
    start_time : float
        t0 [s] of the run.
    external_reference : bool
        Whether the FMU takes the reference as inputs (``y_ref, dy_ref, …``).
    parameters : mapping of str to float, optional
        FMU parameters to set before each run (``k0``, ``u_max``, ``sample_period``, …).
    """

    def __init__(self, path, twin: Controller, signals: PlantSignals, start_time: float,
                 external_reference: bool = False, parameters=None):
        from fmpy import extract

        from gpi_cosim.fmi.description import read_description
        from gpi_cosim.fmi.versions import fmi_version

        self.path = Path(path)
        self.model, self.needs_velocity = twin.model, twin.needs_velocity
        self.reference_order, self.sample_period = twin.reference_order, twin.sample_period
        self.signals, self.start_time, self.velocity_estimate = signals, start_time, 0.0
        self._description = read_description(self.path)
        self._unzipped = extract(str(self.path))
        refs = {v.name: v.valueReference for v in self._description.modelVariables}
        n = twin.order
        names = ["y"] + [("dy" if i == 1 else f"d{i}y") for i in range(1, n)
                         if twin.needs_velocity]
        if external_reference:
            names += ["y_ref"] + [("dy_ref" if i == 1 else f"d{i}y_ref")
                                  for i in range(1, n + 1)]
        self._inputs = [refs[name] for name in names]
        self._outputs = [refs["u"], refs["velocity_estimate"]]
        unknown = sorted(set(parameters or {}) - set(refs))
        if unknown:
            raise FmuError(f"{self.path.name} has no parameter {', '.join(unknown)}")
        self._parameters = ([refs[name] for name in parameters or {}],
                            [float(value) for value in (parameters or {}).values()])
        self._external = external_reference
        self._v3 = fmi_version(self._description, self.path).number == 3
        self._fmu = self._instantiate()
        self._time, self._initialized = start_time, False

    def _instantiate(self):
        from gpi_cosim.fmi.adapters import new_fmu

        if self._v3:
            from fmpy.fmi3 import FMU3Slave as Slave
        else:
            from fmpy.fmi2 import FMU2Slave as Slave
        fmu = new_fmu(Slave, self._description, "cs", self._unzipped, "controller")
        fmu.instantiate()
        return fmu

    def reset(self) -> None:
        """Start the FMU again at t0: the next :meth:`step` is its sample 0."""
        fmu = self._fmu
        fmu.reset()
        self._initialized = False  # instantiated again, until initialized below
        if self._parameters[0]:
            (fmu.setFloat64 if self._v3 else fmu.setReal)(*self._parameters)
        if self._v3:
            fmu.enterInitializationMode(startTime=self.start_time)
        else:
            fmu.setupExperiment(startTime=self.start_time)
            fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        self._time, self._steps, self._initialized = self.start_time, 0, True

    def step(self, y: float, measured, reference) -> float:
        """One sample through the FMU; the applied input in SI (N·m, V or N)."""
        (y_scale, y_offset), (u_gain, u_shift) = self.signals.output, self.signals.input
        values = [(y - y_offset) / y_scale]
        if self.needs_velocity:
            values += [(m - offset) / scale
                       for m, (scale, offset) in zip(measured, self.signals.derivatives,
                                                     strict=True)]
        if self._external:
            values += list(reference[:self.reference_order + 1])
        fmu = self._fmu
        try:
            if self._v3:
                fmu.setFloat64(self._inputs, values)
                u, self.velocity_estimate = fmu.getFloat64(self._outputs)
            else:
                fmu.setReal(self._inputs, values)
                u, self.velocity_estimate = fmu.getReal(self._outputs)
            t = self.start_time + self.sample_period * self._steps
            fmu.doStep(t, self.sample_period)
        except Exception as error:  # fmpy raises FMICallException and others
            raise FmuError(f"{self.path.name}: the controller FMU failed at sample "
                           f"{self._steps} ({error})") from None
        self._steps += 1
        return (u - u_shift) / u_gain

    def close(self) -> None:
        """Free the instance and its unzipped folder; terminated first only if it was
        initialized (FMI refuses fmi2Terminate on an instance never initialized, which
        a run stopped by a bad scenario before its first sample leaves)."""
        try:
            if self._initialized:
                self._fmu.terminate()
            self._fmu.freeInstance()
        finally:
            shutil.rmtree(self._unzipped, ignore_errors=True)


def compare_loops(scenario, fmu, external_reference: bool = False) -> dict[str, float]:
    """Run the scenario with its Python controller and with the exported FMU.

    Parameters
    ----------
    scenario : Scenario
        The scenario the FMU was exported from (perturbations included).
    fmu : path-like
        The exported controller FMU.
    external_reference : bool
        Whether it was exported with ``--external-reference``.

    Returns
    -------
    dict of str to float
        ``output`` [rad], ``control`` (in the input's SI unit) and
        ``velocity_estimate`` [rad/s]: the largest difference of the two traces;
        ``rows``, the rows compared (the shorter trace, if one run diverged sooner).
    """
    import numpy as np

    from gpi_cosim.export import plant_signals
    from gpi_cosim.sim.loop import build_controller, simulate

    twin = build_controller(scenario)
    controller = FMUController(fmu, twin, plant_signals(scenario, twin),
                               scenario.simulation.start_time, external_reference)
    # both loops in Python, the one that can drive an FMU controller: the same plant
    # stepping (the loop in C integrates a Model Exchange plant with its own CVODE)
    scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
        scenario.simulation, engine="python"))
    try:
        python, exported = simulate(scenario).trace, simulate(scenario, controller=controller).trace
    finally:
        controller.close()
    rows = min(len(python), len(exported))
    out = {name: float(np.max(np.abs(python[name].to_numpy()[:rows] -
                                     exported[name].to_numpy()[:rows])))
           for name in ("output", "control", "velocity_estimate")}
    out["rows"] = rows
    return out
