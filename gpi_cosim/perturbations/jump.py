"""Parameter jumps (``[[events]]``): a tunable FMU parameter changes mid-run.

Imports: config.reader (the keys' documentation), errors, perturbations.base.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from functools import partial
from typing import Any

from gpi_cosim.config.reader import KeyDoc, names
from gpi_cosim.errors import ScenarioError
from gpi_cosim.perturbations.base import LoopEffects, LoopGrid


@dataclass(frozen=True)
class ParameterJump:
    """At ``time``, set a tunable FMU parameter to ``value`` or to ``factor`` × nominal.

    Parameters
    ----------
    time : float
        When the jump happens [s]; it takes effect from the first communication point
        at or after it.
    parameter : str
        The FMU parameter's name (it must be tunable).
    value : float, optional
        The new value, in the unit the FMU declares for the parameter.
    factor : float, optional
        The new value as a multiple of the value at the start of the run.
    index : int
        Its place in the scenario's ``[[events]]`` (``events[index]``), which errors name.
    """

    time: float
    parameter: str
    value: float | None = None
    factor: float | None = None
    index: int = field(default=0, compare=False)

    def new_value(self, nominal: float) -> float:
        """The value after the jump, given the parameter's value at the start."""
        return self.value if self.value is not None else self.factor * nominal


class ParameterJumps:
    """The ``[[events]]`` kind: a tuple of :class:`ParameterJump`, in time order."""

    key = "events"
    key_units = {"events[].time": "s", "events[].factor": "× nominal"}
    key_docs = {
        "events[].time": KeyDoc("when the parameter jumps; from the first communication "
                                "point at or after it, within the run"),
        "events[].parameter": KeyDoc("the tunable FMU parameter that jumps", "string"),
        "events[].value": KeyDoc("its new value (give value or factor)", default="none",
                                 unit="the FMU's"),
        "events[].factor": KeyDoc("its new value as a multiple of its value at the start of "
                                  "the run (give value or factor)", default="none"),
    }

    def parse(self, read, data: dict, simulation) -> tuple[ParameterJump, ...]:
        """The jumps of ``data["events"]``, sorted by time; ``()`` without it."""
        items = data.get("events", [])
        if not isinstance(items, list):
            raise read.error("events", "must be an array of tables: [[events]] time = ..., "
                             "parameter = ..., factor = ... (or value = ...)")
        events = []
        for index, item in enumerate(items):
            key = f"events[{index}]"
            table = read.table(item, key, names(self.key_docs))
            if not isinstance(table.get("parameter"), str):
                raise read.error(f"{key}.parameter",
                                 "must name a tunable FMU parameter, e.g. \"m\"")
            if ("value" in table) == ("factor" in table):
                raise read.error(key, "give exactly one of value (the new value) or factor "
                                 "(a multiple of the value at the start)")
            time = read.number(table, "time", key)
            if not simulation.start_time <= time <= simulation.stop_time:
                raise read.error(f"{key}.time", f"must lie in the run [{simulation.start_time}, "
                                 f"{simulation.stop_time}] s, got {time}")
            same = [e for e in events if (e.time, e.parameter) == (time, table["parameter"])]
            if same:
                raise read.error(f"{key}.time", f"events[{same[0].index}] sets "
                                 f"{table['parameter']} at the same time ({time} s): one of "
                                 "the two would be lost; keep one event")
            events.append(ParameterJump(
                time=time, parameter=table["parameter"],
                value=read.number(table, "value", key, None),
                factor=read.number(table, "factor", key, None), index=index))
        return tuple(sorted(events, key=lambda e: e.time))

    def check(self, events: tuple[ParameterJump, ...], plant, scenario) -> None:
        """Every jumped parameter is a tunable parameter of the plant, and a new ``value``
        inside the range the FMU declares (else FmuError); a ``factor``'s is checked
        when the run starts (:meth:`effects`), from the value the plant then holds."""
        for event in events:
            key = f"events[{event.index}]"
            plant.require_tunable(event.parameter, f"{key}.parameter")
            if event.value is not None:
                plant.check_in_range(event.parameter, event.value, f"{key}.value")

    def effects(self, events: tuple[ParameterJump, ...], plant, roles: Any,
                grid: LoopGrid) -> LoopEffects | None:
        """Each jump as an action at the first row at or after its time.

        The new values are computed from the parameters' values at the start of the run
        (after ``plant.parameters`` and a system's bindings): a factor's must lie in the
        range the FMU declares, and a factor of a parameter that starts at 0 is warned
        of (it changes nothing). Two jumps of one parameter on one row would lose one.

        Raises
        ------
        FmuError
            Naming ``events[i].factor``, for a new value outside the declared range.
        ScenarioError
            Naming ``events[i].time``, for two jumps of one parameter on one row.
        """
        if not events:
            return None
        rows = [int(math.ceil((e.time - grid.start_time) / grid.step - 1e-9)) for e in events]
        starts = plant.get([e.parameter for e in events])
        landed: dict = {}
        for row, event, start in zip(rows, events, starts, strict=True):
            key = f"events[{event.index}]"
            if (row, event.parameter) in landed:
                raise ScenarioError(f"lands on the communication point of "
                                    f"events[{landed[row, event.parameter]}] "
                                    f"(t = {grid.start_time + row * grid.step:.6g} s), which "
                                    f"also sets {event.parameter}: one would be lost",
                                    key=f"{key}.time", fix="keep one of the two events")
            landed[row, event.parameter] = event.index
            if event.value is None:
                plant.check_in_range(event.parameter, event.new_value(start), f"{key}.factor")
                if start == 0.0 and event.factor != 1.0:
                    warnings.warn(f"{key}.factor: {event.parameter} is 0 at the start, so "
                                  f"{event.factor:g} × 0 changes nothing; give {key}.value "
                                  "(the new value) instead", stacklevel=2)
        return LoopEffects(actions=tuple(
            (row, partial(plant.set_parameters, {event.parameter: event.new_value(start)}))
            for row, event, start in zip(rows, events, starts, strict=True)))
