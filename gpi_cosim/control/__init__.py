"""Sampled controllers and their gain design.

``CONTROLLERS`` maps the scenario's ``controller.kind`` to a class, and is the only list
of kinds: config reads each kind's ``scenario_options`` from it and
:meth:`Controller.from_spec` builds through it. A new kind is its own module plus one
line here.

Imports: its own modules (control.base, the kinds; they import models and errors).
"""

from gpi_cosim.control.base import Controller, ControllerOptions, ScenarioOption
from gpi_cosim.control.baselines import BackwardDifferenceController, MeasuredVelocityController
from gpi_cosim.control.gpi import GPIController
from gpi_cosim.control.gpi_observer import GPIObserverController
from gpi_cosim.control.observer import ObserverController

CONTROLLERS: dict[str, type[Controller]] = {
    "gpi": GPIController,
    "measured_velocity": MeasuredVelocityController,
    "backward_difference": BackwardDifferenceController,
    "observer": ObserverController,
    "gpi_observer": GPIObserverController,
}
Controller.registry = CONTROLLERS  # what Controller.from_spec dispatches through

__all__ = [
    "CONTROLLERS",
    "BackwardDifferenceController",
    "Controller",
    "ControllerOptions",
    "GPIController",
    "GPIObserverController",
    "MeasuredVelocityController",
    "ObserverController",
    "ScenarioOption",
]
