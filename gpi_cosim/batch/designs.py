"""A plan's swept controller designs, checked many at a time instead of one by one.

Sweeping two design keys with 1000 values each makes 10⁶ designs, and building each
(``read_controller``: the gains, two Hurwitz checks and the controller, about 1 ms) would
take a quarter of an hour. What depends on the combination of the design values is only
numeric: the gains (:func:`~gpi_cosim.control.design.damped_coefficients`,
:func:`~gpi_cosim.control.design.repeated_pole_coefficients` or the listed gains), their
finiteness and Hurwitz test in both times, and the kind's own polynomial checks
(:meth:`~gpi_cosim.control.Controller.gain_checks`). :class:`DesignBatch` computes these
for every combination of the design factors' levels, in chunks of :data:`CHUNK` (one
stacked eigenvalue call each: :func:`~gpi_cosim.control.design.hurwitz_refusals`), with
the same arithmetic as one design alone, so the same verdicts.

The plan validates the rest as before, with the design factors at their first level:
every check of ``read_controller`` that is not numeric reads each design value alone
(here: a plain finite number, a bandwidth > 0) or the keys present, which all the
combinations share; and no other part reads the design (``run_length`` reads only the
sample period). It applies when every swept key of the controller that lies under
``controller.design`` is ``controller.design.chi``, ``.wn``, ``.beta``, ``.bandwidth`` or
``.gains[i]`` (a factor of these keys only, its values plain finite numbers), and every
controller kind the sweep may use states its gain checks; otherwise every design is
built alone, as before. The error of the first refused run is the per-design path's own:
the plan builds that run.

Imports: config (controller, overrides), control, models, batch.rows, batch.runs.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator

import numpy as np

from gpi_cosim.batch.rows import is_number
from gpi_cosim.batch.runs import PartMemo, RunList
from gpi_cosim.config.controller import DAMPED_DEFAULTS
from gpi_cosim.config.overrides import with_overrides
from gpi_cosim.control import CONTROLLERS
from gpi_cosim.control.design import (
    HURWITZ_TOLERANCE,
    damped_coefficients,
    hurwitz_refusals,
    in_both_times,
    repeated_pole_coefficients,
)
from gpi_cosim.models.base import model_order

#: Designs per stacked eigenvalue call (memory about CHUNK · 30 · d² bytes).
CHUNK = 1 << 15
#: The design keys checked in batches: a scalar of the damped or bandwidth design, or
#: one listed gain.
_DESIGN_KEY = re.compile(r"controller\.design\.(chi|wn|beta|bandwidth|gains\[(\d+)\])")


def _batched_key(key: str, values) -> bool:
    """Whether ``key`` is a batched design key and every value a number its reader takes
    as it is (finite; a bandwidth > 0)."""
    match = _DESIGN_KEY.fullmatch(key)
    if match is None:
        return False
    for value in values:
        if not is_number(value):
            return False
        try:
            number = float(value)
        except OverflowError:
            return False
        if not math.isfinite(number) or (match.group(1) == "bandwidth" and number <= 0):
            return False
    return True


def _kinds(data: dict, runs: RunList) -> set:
    """Every ``controller.kind`` the runs may take (the base one and the swept ones)."""
    controller = data.get("controller", {})
    kinds = {controller.get("kind", "gpi") if isinstance(controller, dict) else None}
    for names, rows in runs.factors:
        for j, key in enumerate(names):
            if key == "controller.kind":
                kinds.update(row[j] for row in rows)
    return kinds


class DesignBatch:
    """The batched design checks of one plan, and the first run they refuse.

    Parameters
    ----------
    runs : RunList
    memo : PartMemo
        The plan's memo (its ``closure`` of each part).
    factors : tuple of int
        The design factors, checked here: the plan validates its runs with these at
        their first level (:attr:`reduced`).

    Attributes
    ----------
    reduced : dict of str to tuple of int
        Each part's closure without the design factors.
    first_refusal : int or None
        The first run, in run order, whose design the checks so far refuse.
    """

    def __init__(self, runs: RunList, memo: PartMemo, factors: tuple[int, ...]):
        self.runs, self.memo, self.factors = runs, memo, factors
        self.reduced = {part: tuple(f for f in closure if f not in factors)
                        for part, closure in memo.closure.items()}
        self.first_refusal: int | None = None
        self.checked = 0
        self._values = [{key: np.array([float(row[j]) for row in runs.factors[f][1]])
                         for j, key in enumerate(runs.factors[f][0])} for f in factors]
        self.combinations = math.prod(runs.sizes[f] for f in factors)

    @classmethod
    def of(cls, runs: RunList, memo: PartMemo) -> DesignBatch | None:
        """The plan's design batch, or None where each design must be built alone."""
        design = []
        for f in memo.own["controller"]:
            names, rows = runs.factors[f]
            if all(_batched_key(key, [row[j] for row in rows]) for j, key in enumerate(names)):
                design.append(f)
            elif any(key == "controller" or key.startswith("controller.design")
                     for key in names):
                return None
        kinds = _kinds(memo.data, runs)
        if not design or not all(isinstance(kind, str) and kind in CONTROLLERS and all(
                CONTROLLERS[kind].gain_checks(2, bandwidth) is not None
                for bandwidth in (None, 1.0)) for kind in kinds):
            return None
        return cls(runs, memo, tuple(design))

    def opens(self, levels: tuple[int, ...]) -> bool:
        """Whether the run of ``levels`` is the first of its combination of the
        controller's reduced closure (every other factor at its first level)."""
        own = set(self.reduced["controller"])
        return all(level == 0 for f, level in enumerate(levels) if f not in own)

    def check(self, index: int, levels: tuple[int, ...], spec) -> None:
        """Check every design of the combination that run ``index`` (:meth:`opens`)
        starts, whose controller (built, with the design factors at level 0) is
        ``spec``; keep the first refused run in :attr:`first_refusal`."""
        for runs, refused in self.refusals(index, levels, spec):
            self.checked += len(runs)
            if self.first_refusal is not None and runs[0] >= self.first_refusal:
                return
            if refused.any():
                run = int(runs[np.flatnonzero(refused)[0]])
                self.first_refusal = run if self.first_refusal is None else \
                    min(run, self.first_refusal)
                return

    def refusals(self, index: int, levels: tuple[int, ...],
                 spec) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """``(runs, refused)`` for every design of the combination that run ``index``
        starts, :data:`CHUNK` designs at a time, in run order: the first run of each
        design and whether the per-design path refuses it."""
        data = with_overrides(self.memo.data, self.runs.values(levels).items(),
                              self.memo.base.source)
        design = data["controller"].get("design", {})
        order = model_order(spec.model)
        time = "physical" if "bandwidth" in design else design.get("time", "normalized")
        other = "normalized" if time == "physical" else "physical"
        checks = CONTROLLERS[spec.kind].gain_checks(order, spec.bandwidth)
        strides = [self.runs.strides[f] for f in self.factors]
        sizes = [self.runs.sizes[f] for f in self.factors]
        for start in range(0, self.combinations, CHUNK):
            numbers = np.arange(start, min(start + CHUNK, self.combinations))
            digits = np.unravel_index(numbers, sizes)  # the design levels, last fastest
            runs = index + sum(level.astype(np.int64) * stride  # < RUN_LIMIT: int64
                               for level, stride in zip(digits, strides, strict=True))
            own = self._coefficients(design, digits, order, spec.integrals, len(numbers))
            both = in_both_times(own, time, spec.model.natural_frequency)
            refused = hurwitz_refusals(both[time])
            for coefficients, tolerance in [(both[other], HURWITZ_TOLERANCE)] + [
                    (both["physical"][:, :count], tolerance) for count, tolerance in checks]:
                accepted = np.flatnonzero(~refused)  # the rest need not be checked again
                refused[accepted] = hurwitz_refusals(coefficients[accepted], tolerance)
            yield runs, refused

    def _coefficients(self, design: dict, digits: tuple, order: int, integrals: int,
                      count: int) -> np.ndarray:
        """The designs' coefficients in their own time, one row per combination."""
        values = {}
        for table, level in zip(self._values, digits, strict=True):
            values.update({key.removeprefix("controller.design."): column[level]
                           for key, column in table.items()})
        degree = order + integrals
        if "bandwidth" in design:
            return repeated_pole_coefficients(values["bandwidth"], degree)
        if "gains" in design:
            gains = np.tile(np.array([float(k) for k in design["gains"]]), (count, 1))
            for name, column in values.items():
                gains[:, int(name[len("gains["):-1])] = column
            return gains
        return damped_coefficients(*(values.get(key, float(design.get(key, default)))
                                     for key, default in DAMPED_DEFAULTS.items()),
                                   integrals, order)
