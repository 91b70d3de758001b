"""The perturbation-kind protocol, and what a kind hands the closed loop.

A perturbation kind is one top-level table (or array of tables) of a scenario and one
object in :data:`gpi_cosim.perturbations.PERTURBATIONS`. It says how its key is read,
how its targets are checked against an open plant, the units of its keys, and what it
does in the loop, as :class:`LoopEffects` computed once before the loop starts (rows
of actions, extra plant inputs on the grid, a measurement model), so that the loop's
hot path only indexes precomputed lists.

The plant, the scenario and its simulation spec are passed in and used by their
attributes only (they live in higher layers: fmi.plant, config).

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class LoopGrid:
    """The communication grid of one run, as the perturbations see it.

    Attributes
    ----------
    times : ndarray
        Communication points ``t_j = t0 + j h/k`` [s], j = 0 … n.
    start_time : float
        t0 [s].
    step : float
        Communication step h/k [s].
    substeps : int
        k, communication steps per controller sample.
    sample_count : int
        Controller samples in the run, the first included (n/k + 1).
    """

    times: np.ndarray
    start_time: float
    step: float
    substeps: int
    sample_count: int


@dataclass(frozen=True)
class LoopEffects:
    """What one perturbation kind does in the loop, precomputed on the grid.

    Attributes
    ----------
    actions : tuple of (int, callable)
        ``(row, action)`` pairs, rows in increasing order: ``action(t)`` runs at
        communication point ``row`` (time ``t`` [s]) before the plant's outputs are
        read there.
    inputs : tuple of (str, list of float)
        Extra plant inputs, each with its value at every row in the FMU's own unit;
        written at every communication point together with the control input.
    measure : callable or None
        ``measure(y, sample) -> y_measured`` [rad]: the angle the controller sees at
        controller sample ``sample`` given the plant's angle ``y`` [rad]. Its result is
        recorded as the trace's ``measured`` column.
    columns : dict of str to ndarray
        Extra trace columns on the whole grid (SI units), cut to the rows the run took.
    """

    actions: tuple[tuple[int, Callable[[float], None]], ...] = ()
    inputs: tuple[tuple[str, list[float]], ...] = ()
    measure: Callable[[float, int], float] | None = None
    columns: dict[str, np.ndarray] = field(default_factory=dict)


class PerturbationKind(Protocol):
    """One kind of perturbation: its scenario key, parsing, checks, units and effects.

    Attributes
    ----------
    key : str
        Its top-level scenario key, e.g. ``"disturbance"``.
    key_units : dict of str to str
        Units of its dotted keys for reports, e.g. ``{"disturbance.amplitude": "N·m"}``;
        the items of an array of tables are written ``events[].time``.
    key_docs : dict of str to KeyDoc
        Every key it reads, dotted as in ``key_units``, with its meaning, type and
        default (:class:`gpi_cosim.config.reader.KeyDoc`): the keys its table accepts,
        and the rows of the scenario reference.
    """

    key: str
    key_units: dict[str, str]
    key_docs: dict[str, Any]

    def parse(self, read: Any, data: dict, simulation: Any) -> object:
        """The validated value from the raw scenario ``data`` (absent: None or ``()``).

        ``read`` is a :class:`gpi_cosim.config.reader.Reader`; ``simulation`` has
        ``start_time`` and ``stop_time`` [s]. Raises ScenarioError naming the key.
        """
        ...

    def check(self, value: object, plant: Any, scenario: Any) -> None:
        """Check the value's targets against an open plant before a run.

        ``scenario`` gives ``source`` and ``plant.roles``. Raises ScenarioError or
        FmuError naming the scenario file, the key and the fix.
        """
        ...

    def effects(self, value: object, plant: Any, roles: Any,
                grid: LoopGrid) -> LoopEffects | None:
        """What the value does in the loop on ``grid``; None if nothing.

        ``plant`` is started; ``roles`` names the plant's loop variables.
        """
        ...
