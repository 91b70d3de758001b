"""Perturbations of a run and their registry: parameter jumps, disturbance, sensor model.

:data:`PERTURBATIONS` is the only list of kinds. Each kind lives in its own module
(:mod:`~gpi_cosim.perturbations.jump`, :mod:`~gpi_cosim.perturbations.disturbance`,
:mod:`~gpi_cosim.perturbations.sensor`) and declares, behind the protocol of
:mod:`~gpi_cosim.perturbations.base`, its top-level scenario key, how it is parsed, how
its targets are checked against an open plant, the units of its keys and what it does in
the loop. A new kind is its module plus one line of :data:`PERTURBATIONS`.

A perturbation that needs no code here: the controller's nominal model
(``controller.model``) may differ from the plant's parameters.

Imports: perturbations.base and the kind modules of this package (which import errors).
Never sim, batch, report, preflight or cli.
"""

from __future__ import annotations

from gpi_cosim.perturbations.base import LoopEffects, LoopGrid, PerturbationKind
from gpi_cosim.perturbations.disturbance import DISTURBANCE_KINDS, Disturbance, Disturbances
from gpi_cosim.perturbations.jump import ParameterJump, ParameterJumps
from gpi_cosim.perturbations.sensor import Sensor, SensorModel, quantize

#: Every perturbation kind, in the order a scenario's keys are parsed, checked and
#: applied in the loop.
PERTURBATIONS: tuple[PerturbationKind, ...] = (
    ParameterJumps(),
    Disturbances(),
    SensorModel(),
)

#: The kinds' top-level scenario keys, in registry order.
PERTURBATION_KEYS: tuple[str, ...] = tuple(kind.key for kind in PERTURBATIONS)

#: Units of the kinds' dotted keys for reports; array items are written ``events[].time``.
KEY_UNITS: dict[str, str] = {key: unit for kind in PERTURBATIONS
                             for key, unit in kind.key_units.items()}


def parse_all(read, data: dict, simulation) -> dict[str, object]:
    """Every kind's validated value, by its top-level key.

    Parameters
    ----------
    read : gpi_cosim.config.reader.Reader
        Names the scenario file in errors.
    data : dict
        The raw scenario.
    simulation : SimulationSpec
        Its ``start_time`` and ``stop_time`` [s] bound the event times.

    Returns
    -------
    dict of str to object
        ``{"events": tuple of ParameterJump, "disturbance": Disturbance or None,
        "sensor": Sensor or None}``.

    Raises
    ------
    ScenarioError
        Naming the file, the dotted key and the fix.
    """
    return {kind.key: kind.parse(read, data, simulation) for kind in PERTURBATIONS}


def check_perturbations(plant, scenario) -> None:
    """Check every perturbation's targets against an open plant, before a run.

    Parameters
    ----------
    plant : gpi_cosim.fmi.plant.Plant
        The open plant.
    scenario : Scenario
        Its ``perturbations``, ``source`` and ``plant.roles`` are read.

    Raises
    ------
    ScenarioError, FmuError
        Naming the scenario file, the key and the fix.
    """
    for kind in PERTURBATIONS:
        if kind.key in scenario.perturbations:
            kind.check(scenario.perturbations[kind.key], plant, scenario)


__all__ = [
    "DISTURBANCE_KINDS", "KEY_UNITS", "PERTURBATIONS", "PERTURBATION_KEYS", "Disturbance",
    "LoopEffects", "LoopGrid", "ParameterJump", "PerturbationKind", "Sensor",
    "check_perturbations", "parse_all", "quantize",
]
