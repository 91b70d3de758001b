"""The perturbation schedule of one run: every perturbation kind's effects on the grid.

:class:`PerturbationSchedule` is built once before the loop from the scenario's
perturbations (by asking each kind of :data:`gpi_cosim.perturbations.PERTURBATIONS`
for its :class:`~gpi_cosim.perturbations.base.LoopEffects`): the rows and actions of
parameter jumps, the disturbance on the grid in the FMU's unit, the sensor's noise and
quantization. The loop's hot path then only indexes precomputed lists; it never asks
which kinds there are.

Imports: perturbations.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from gpi_cosim.perturbations import PERTURBATIONS, LoopGrid


@dataclass(frozen=True)
class PerturbationSchedule:
    """What the perturbations do at each communication point of one run.

    Attributes
    ----------
    action_rows : list of int
        Rows of the actions in increasing order, ending with the sentinel -1.
    actions : list of callable
        ``action(t)`` to run at the matching row (time ``t`` [s]), before the read.
    inputs : tuple of str
        Plant inputs written at every row besides the control input.
    input_values : tuple of (int, list of float)
        ``(position, values)``: the writer's slot of each extra input (the control
        input is slot 0) and its value at every row, in the FMU's unit.
    measure : callable or None
        ``measure(y, sample) -> y_measured`` [rad] of the controller's measurement.
    columns : dict of str to ndarray
        Extra trace columns on the whole grid, in SI units.
    """

    action_rows: list[int]
    actions: list[Callable[[float], None]]
    inputs: tuple[str, ...]
    input_values: tuple[tuple[int, list[float]], ...]
    measure: Callable[[float, int], float] | None
    columns: dict[str, np.ndarray]

    @classmethod
    def build(cls, perturbations: Mapping[str, object], plant, roles,
              grid: LoopGrid) -> PerturbationSchedule:
        """Every kind's effects, in registry order, for a started plant.

        Parameters
        ----------
        perturbations : mapping of str to object
            Values by kind key, as :attr:`Scenario.perturbations`; a missing key is no
            perturbation of that kind.
        plant : Plant
            Started: jumps read their parameters' start values from it.
        roles : PlantRoles
            The plant's loop variables (e.g. its disturbance input).
        grid : LoopGrid
            The run's communication grid.
        """
        effects = [kind.effects(perturbations[kind.key], plant, roles, grid)
                   for kind in PERTURBATIONS if kind.key in perturbations]
        effects = [effect for effect in effects if effect is not None]
        actions = sorted((action for effect in effects for action in effect.actions),
                         key=lambda action: action[0])
        inputs = [item for effect in effects for item in effect.inputs]
        return cls(
            action_rows=[row for row, _ in actions] + [-1],
            actions=[action for _, action in actions],
            inputs=tuple(name for name, _ in inputs),
            input_values=tuple((position, values) for position, (_, values)
                               in enumerate(inputs, start=1)),
            measure=_chain([effect.measure for effect in effects if effect.measure]),
            columns={name: column for effect in effects
                     for name, column in effect.columns.items()},
        )


def _chain(measures: list[Callable[[float, int], float]]):
    """One measurement applying ``measures`` in order; None for none."""
    if len(measures) <= 1:
        return measures[0] if measures else None

    def measure(y: float, sample: int) -> float:
        for each in measures:
            y = each(y, sample)
        return y

    return measure
