"""The disturbance (``[disturbance]``): a torque profile on the plant's disturbance input.

Imports: config.reader (the keys' documentation), errors, perturbations.base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpi_cosim.config.reader import KeyDoc, names
from gpi_cosim.errors import ScenarioError
from gpi_cosim.perturbations.base import LoopEffects, LoopGrid

DISTURBANCE_KINDS = ("step", "ramp", "sine")


@dataclass(frozen=True)
class Disturbance:
    """An external disturbance torque on the plant's disturbance input.

    Parameters
    ----------
    kind : {"step", "ramp", "sine"}
        ``step``: ``amplitude`` from ``start``; ``ramp``: ``amplitude`` N·m/s times
        (t − start); ``sine``: ``amplitude`` sin(2π ``frequency`` (t − start)).
    amplitude : float
        [N·m], or [N·m/s] for a ramp.
    start : float
        Onset [s].
    stop : float
        End [s]; the torque is zero after it.
    frequency : float
        [Hz], for a sine.
    """

    kind: str
    amplitude: float
    start: float = 0.0
    stop: float = math.inf
    frequency: float = 1.0

    @property
    def amplitude_unit(self) -> str:
        """The unit of :attr:`amplitude`: N·m, or N·m/s for a ramp."""
        return "N·m/s" if self.kind == "ramp" else "N·m"

    def evaluate(self, t) -> np.ndarray:
        """The disturbance torque [N·m] at times ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        since = t - self.start
        if self.kind == "step":
            torque = np.full_like(t, self.amplitude)
        elif self.kind == "ramp":
            torque = self.amplitude * since
        else:
            torque = self.amplitude * np.sin(2 * np.pi * self.frequency * since)
        return np.where((t >= self.start) & (t <= self.stop), torque, 0.0)


class Disturbances:
    """The ``[disturbance]`` kind: a :class:`Disturbance`, or None."""

    key = "disturbance"
    key_units = {"disturbance.amplitude": "N·m", "disturbance.start": "s",
                 "disturbance.stop": "s", "disturbance.frequency": "Hz"}
    key_docs = {
        "disturbance.kind": KeyDoc("the torque's shape: amplitude from start (step), "
                                   "amplitude × (t − start) (ramp, amplitude in N·m/s) or "
                                   "amplitude · sin(2π frequency (t − start)) (sine)",
                                   " | ".join(DISTURBANCE_KINDS), DISTURBANCE_KINDS[0]),
        "disturbance.amplitude": KeyDoc("the torque on the plant's disturbance input "
                                        "(plant.disturbance); N·m/s for a ramp"),
        "disturbance.start": KeyDoc("onset", default=0.0),
        "disturbance.stop": KeyDoc("end: the torque is zero after it", default=math.inf),
        "disturbance.frequency": KeyDoc("frequency of a sine", default=1.0),
    }

    def parse(self, read, data: dict, simulation) -> Disturbance | None:
        """The ``[disturbance]`` table; None without it."""
        if "disturbance" not in data:
            return None
        table = read.table(data["disturbance"], "disturbance", names(self.key_docs))
        start = read.number(table, "start", "disturbance", 0.0)
        if not start < simulation.stop_time:
            raise read.error("disturbance.start", f"must be before simulation.stop_time "
                             f"({simulation.stop_time} s), got {start} s: it would never act")
        stop = read.number(table, "stop", "disturbance", math.inf)
        if stop <= start:
            raise read.error("disturbance.stop", f"must be after disturbance.start ({start} s), "
                             f"got {stop} s")
        return Disturbance(
            kind=read.choice(table, "kind", "disturbance", "step", DISTURBANCE_KINDS),
            amplitude=read.number(table, "amplitude", "disturbance"),
            start=start, stop=stop,
            frequency=read.number(table, "frequency", "disturbance", 1.0, positive=True))

    def check(self, disturbance: Disturbance | None, plant, scenario) -> None:
        """The plant has a disturbance input (``plant.disturbance``), else ScenarioError."""
        if disturbance is not None and scenario.plant.roles.disturbance is None:
            raise ScenarioError("the plant has no disturbance input", source=scenario.source,
                                key="disturbance",
                                fix="set plant.disturbance to the FMU input that takes it")

    def effects(self, disturbance: Disturbance | None, plant, roles,
                grid: LoopGrid) -> LoopEffects | None:
        """The torque on the grid: in the FMU's unit as an input, in N·m as a column."""
        if disturbance is None:
            return None
        scale, offset = plant.si_conversion(roles.disturbance, "torque", "plant.disturbance")
        torque = disturbance.evaluate(grid.times)
        return LoopEffects(inputs=((roles.disturbance, ((torque - offset) / scale).tolist()),),
                           columns={"disturbance": torque})
