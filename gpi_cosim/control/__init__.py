"""Sampled controllers and their gain design.

``CONTROLLERS`` maps the scenario's ``controller.kind`` to a class.
"""

from .base import Controller, ControllerOptions
from .baselines import BackwardDifferenceController, MeasuredVelocityController
from .gpi import GPIController
from .observer import ObserverController

CONTROLLERS: dict[str, type[Controller]] = {
    "gpi": GPIController,
    "measured_velocity": MeasuredVelocityController,
    "backward_difference": BackwardDifferenceController,
    "observer": ObserverController,
}

__all__ = [
    "CONTROLLERS",
    "BackwardDifferenceController",
    "Controller",
    "ControllerOptions",
    "GPIController",
    "MeasuredVelocityController",
    "ObserverController",
]
