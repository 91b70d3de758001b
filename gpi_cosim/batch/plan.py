"""Sweep plans: the ``[sweep]`` grammar, its expansion into runs, and the runs' ids.

The ``[sweep]`` table
---------------------
A sweep varies dotted scenario keys (any key
:func:`gpi_cosim.config.overrides.set_dotted` accepts: ``controller.sample_period``,
``controller.kind``, ``controller.design.wn``, ``plant.parameters.m``,
``events[0].factor``, …). It has three optional parts, which combine as a Cartesian
product (grid axes × zip groups × Monte Carlo draws)::

    [sweep.grid]                        # every combination; the last key varies fastest
    "controller.sample_period" = [0.001, 0.01, 0.05]
    "controller.kind" = ["gpi", "measured_velocity", "backward_difference"]

    [sweep.zip.plant]                   # a named group of keys that vary together;
    "plant.model" = ["SingleLinkManipulator", "InertiaWheelPendulum"]   # equal lengths
    "simulation.stop_time" = [2.0, 4.0]                  # a value may be a whole table

    [sweep.random]                      # Monte Carlo: n draws of every key, seeded
    n = 20
    seed = 1
    [sweep.random.draws]
    "events[0].factor" = { uniform = [0.5, 2.0] }        # low, high
    "plant.parameters.c" = { normal = [0.0, 0.01] }      # mean, standard deviation
    "sensor.noise_std" = { log_uniform = [1e-5, 1e-3] }  # low, high (both > 0)

Every run is the base scenario with its values set. :func:`plan_sweep` checks the
``[sweep]`` table (:mod:`gpi_cosim.batch.axes`) and counts the runs at once, from the
axes' lengths alone (:attr:`SweepPlan.count`, :func:`count_runs`; the Monte Carlo draws
are made when runs are read): a refusal by count, or a dry run's first lines, never
wait for the runs. Then every run is validated, before anything runs
(:meth:`SweepPlan.validate`, with a progress bar on a terminal for more than
:data:`PROGRESS_RUNS` runs), through a memo of the scenario's parts, so that a run
re-reads only the parts its swept keys touch (:mod:`gpi_cosim.batch.runs`); swept
design keys are checked in batches (:mod:`gpi_cosim.batch.designs`). The plan holds no
scenario: :meth:`SweepPlan.scenario_of` builds run ``i``'s
:class:`~gpi_cosim.config.load.Scenario` (equal to :func:`scenario_for`'s) when a check
or a worker needs it. A bad value raises a :class:`~gpi_cosim.errors.ScenarioError`
naming the file and the axis (:func:`run_error`). A run's id is the first 12 hex digits
of the sha256 of the canonical JSON of its values, so it does not depend on the order of
the runs, on the executor or on the worker count. Monte Carlo draws come from
``numpy.random.default_rng(seed)``, one key after the other in the order written.

Sizes
-----
Validating every run is refused above :data:`RUN_LIMIT` (10⁷) runs, and not as a
matter of time: with 48-bit run ids, n runs share one with probability about n²/2⁴⁹
(16 % at 10⁷, about 1800 shared pairs at 10⁹), and the store keys rows by id. Checking
the distinct values of each axis instead of every run would not do either: a
controller design depends on the combination of its keys, hence the batched design
check. Below the limit, a dry run (``validate(keep_ids=False)``) works in flat memory:
the first runs of the parts' combinations are streamed in order, the memo is bounded
(:data:`~gpi_cosim.batch.runs.MEMO_LIMIT`), the designs are checked in chunks and the
ids are streamed through a fixed filter (:mod:`gpi_cosim.batch.identity`); a sweep
keeps its ids (8 bytes a run) for its journal.

Imports: errors, config, batch.axes, batch.designs, batch.identity, batch.runs,
batch.store.

Examples
--------
>>> from gpi_cosim.batch.plan import plan_sweep
>>> plan = plan_sweep("scenarios/sweep_mass_jump.toml")        # doctest: +SKIP
>>> plan.count, plan.runs[0].run_id                             # doctest: +SKIP
(21, '3f1c…')
"""

from __future__ import annotations

import copy
import heapq
import itertools
import math
import os
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpi_cosim.batch.axes import DISTRIBUTIONS, Draws, column_type, sweep_factors
from gpi_cosim.batch.designs import DesignBatch
from gpi_cosim.batch.identity import first_shared_id
from gpi_cosim.batch.runs import (
    RUN_LABEL,
    RUN_LIMIT,
    Factor,
    OnDemand,
    PartMemo,
    Run,
    RunList,
    run_id,
)
from gpi_cosim.batch.store import canonical_json
from gpi_cosim.config.load import PARTS, Scenario, load_scenario
from gpi_cosim.config.overrides import apply_overrides
from gpi_cosim.errors import GpiCosimError, ScenarioError, argument_error

__all__ = ["DISTRIBUTIONS", "PROGRESS_RUNS", "RUN_LIMIT", "Run", "SweepPlan", "base_data",
           "count_runs", "plan_sweep", "run_error", "run_id", "scenario_for"]

#: Plans of more runs show a progress bar while they are validated (on a terminal).
PROGRESS_RUNS = 10_000
#: The parts of a run that :func:`gpi_cosim.batch.run.check_plan` checks against its FMU.
CHECKED_PARTS = ("plant", "perturbations")


def base_data(scenario: Scenario) -> dict:
    """A copy of the scenario's raw data without its ``[sweep]`` table."""
    data = copy.deepcopy(scenario.data)
    data.pop("sweep", None)
    return data


def scenario_for(scenario: Scenario, values: dict, source: str | None = None) -> Scenario:
    """The base scenario with the run's ``values`` set, validated.

    Raises
    ------
    ScenarioError
        Naming ``source`` (the sweep's file) and the offending key.
    """
    data = apply_overrides(base_data(scenario), values.items(), source or scenario.source)
    return load_scenario(data, name=scenario.name, folder=scenario.folder)


def _axis_of(scenario: Scenario, key: str) -> str:
    sweep = scenario.sweep
    if key in sweep.get("grid", {}):
        return f"sweep.grid.\"{key}\""
    for group, table in sweep.get("zip", {}).items():
        if key in table:
            return f"sweep.zip.{group}.\"{key}\""
    return f"sweep.random.draws.\"{key}\""


def _names(axis: str, key: str | None) -> bool:
    """Whether the swept ``axis`` (``events[0].time``) is at, in or above the dotted
    ``key`` an error names (``controller.design`` for the axis ``controller.design.wn``)."""
    if not key:
        return False
    axis = axis.split("[")[0]
    return any(a == b or a.startswith(f"{b}.") or a.startswith(f"{b}[")
               for a, b in ((axis, key), (key, axis)))


def run_error(scenario: Scenario, run: Run, error: GpiCosimError) -> GpiCosimError:
    """``error`` (of a run's scenario) as the error of the sweep: of the sweep's file,
    with the run's id and the swept values at or around the error's key (all of them if
    none is), of ``error``'s class.

    The key, problem and fix are ``error``'s; an error of another file (an FMU) is the
    ``__cause__`` of one whose problem is that file's line
    (:meth:`~gpi_cosim.errors.GpiCosimError.within`).
    """
    error = _unlabelled(error, str(scenario.source))
    axes = {k: f"{_axis_of(scenario, k)} = {canonical_json(v)}" for k, v in run.values.items()}
    named = [text for k, text in axes.items() if _names(k, error.key)]
    if error.source not in (None, RUN_LABEL, str(scenario.source)):
        error = error.within(scenario.source)
    return error.copy_with(source=scenario.source, run=run.run_id,
                            axes=", ".join(named or axes.values()))


def _unlabelled(error: GpiCosimError, source: str) -> GpiCosimError:
    """``error`` without the run's label (:data:`~gpi_cosim.batch.runs.RUN_LABEL`, the
    "file" of a run's data) where a part of the scenario wrote it into its text (an
    inline system's ``<dict>: plant.connections[0]``): a leading one dropped, any other
    the sweep's file (``gpi-cosim inspect FILE``)."""
    changed = {}
    for name in ("source", "key", "problem", "fix"):
        text = getattr(error, name, None)
        if isinstance(text, str) and RUN_LABEL in text and text != RUN_LABEL:
            text = text.removeprefix(f"{RUN_LABEL}: ")
            changed[name] = text.replace(RUN_LABEL, source)
    return error.copy_with(**changed) if changed else error


def _check_rows(scenario: Scenario, factors: list[Factor]) -> None:
    """Refuse the first run (in run order) with a value that is not plain data, or with
    the same values as an earlier run, as checking every run's id in order would.

    A run repeats an earlier one only if a factor repeats a row; the first such run has
    that factor at its first repeating level and every other factor at level 0.

    Raises
    ------
    ScenarioError
        Naming the run(s) and the fix.
    """
    sizes = [len(rows) for _, rows in factors]
    strides = [math.prod(sizes[f + 1:]) for f in range(len(factors))]
    bad, repeat = None, None  # (run index, error) and (run index, earlier run index)
    for stride, (_, rows) in zip(strides, factors, strict=True):
        seen: dict[str, int] = {}
        for level, row in enumerate(rows):
            try:
                text = canonical_json(list(row))
            except (TypeError, ValueError) as error:
                bad = min(bad or (level * stride, error), (level * stride, error),
                          key=lambda pair: pair[0])
                break
            if text in seen:
                repeat = min(repeat or (level * stride, seen[text] * stride),
                             (level * stride, seen[text] * stride))
                break
            seen[text] = level
    if bad is not None and (repeat is None or bad[0] <= repeat[0]):
        raise ScenarioError(f"run {bad[0]} has a value that is not plain data ({bad[1]})",
                            source=scenario.source, key="sweep",
                            fix="use numbers, strings, lists or tables")
    if repeat is not None:
        values = RunList(factors)[repeat[0]].values
        raise ScenarioError(f"runs {repeat[1]} and {repeat[0]} have the same values "
                            f"{canonical_json(values)}", source=scenario.source, key="sweep",
                            fix="remove the repeated axis value")


@dataclass(frozen=True)
class SweepPlan:
    """An expanded sweep, whose runs and scenarios are made when read.

    Attributes
    ----------
    scenario : Scenario
        The base scenario (with its ``[sweep]`` table).
    runs : sequence of Run
        In expansion order (:class:`~gpi_cosim.batch.runs.RunList`: ``len``, indexing,
        slicing and iteration, each run made when read).
    keys : tuple of str
        The swept dotted keys, one column each in runs.parquet.
    column_types : dict of str to str
        ``"bool"``, ``"int"``, ``"float"``, ``"str"`` or ``"json"`` per key.
    shape : str
        How the runs were formed, e.g. ``"grid 4 × 3 × random 5"``.
    progress : bool
        Show a progress bar on stderr while validating more than :data:`PROGRESS_RUNS`
        runs, when stderr is a terminal.
    memo : PartMemo
        The runs' validated parts (:class:`~gpi_cosim.batch.runs.PartMemo`).
    state : dict
        What :meth:`validate` found: ``checked`` (the runs :meth:`check_runs` yields),
        ``identifiers`` (every run id as a 48-bit integer, in run order) and, once
        :meth:`run_ids` is asked, ``run_ids``.
    """

    scenario: Scenario
    runs: RunList
    keys: tuple[str, ...]
    column_types: dict
    shape: str
    progress: bool = True
    memo: PartMemo | None = field(default=None, repr=False, compare=False)
    state: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def count(self) -> int:
        """The number of runs, from the factors' sizes alone (nothing made)."""
        return self.runs.count

    @property
    def validated(self) -> bool:
        """Whether every run has been validated (:meth:`validate`)."""
        return "checked" in self.state

    @property
    def scenarios(self) -> OnDemand | tuple:
        """Every run's scenario, in the order of ``runs``, each built when read (empty
        before :meth:`validate`)."""
        return OnDemand(range(len(self.runs)), self.scenario_of) if self.validated else ()

    def scenario_of(self, index: int) -> Scenario:
        """Run ``index``'s validated scenario, built now (its shared parts from the memo).

        Raises
        ------
        ScenarioError
            Naming the sweep's file and the run's axis values (:func:`run_error`).
        """
        return self._build(index, self.runs.levels(index))[0]

    def run_ids(self) -> list[str]:
        """Every run's id, in the order of ``runs``: from the ids :meth:`validate` hashed
        (made once, then kept), else hashed now."""
        if "run_ids" not in self.state:
            identifiers = self.state.get("identifiers")
            if identifiers is None:
                return [run.run_id for run in self.runs]
            self.state["run_ids"] = [f"{int(identifier):012x}" for identifier in identifiers]
        return self.state["run_ids"]

    def pending(self, needs_run: Callable[[str], bool],
                request: Callable[[str, dict, int], Any]) -> OnDemand:
        """``request(run_id, values, index)`` of every run for which ``needs_run(run_id)``,
        in order, each made only when read or taken (:meth:`OnDemand.get_nowait`); the
        run's scenario is built where it executes
        (:func:`~gpi_cosim.batch.run.run_scenario`)."""
        run_ids = self.run_ids()
        indices = [index for index, run_id in enumerate(run_ids) if needs_run(run_id)]

        def build(index: int) -> Any:
            return request(run_ids[index], self.runs.values(self.runs.levels(index)), index)

        return OnDemand(indices, build)

    def _build(self, index: int, levels: tuple[int, ...]) -> tuple[Scenario, dict]:
        try:
            return self.memo.scenario(levels)
        except ScenarioError as error:
            run = self.runs.run(index, levels)
            raise run_error(self.scenario, run, error) from error

    def validate(self, keep_ids: bool = True) -> SweepPlan:
        """Validate every run (once), before anything runs; returns this plan.

        Parameters
        ----------
        keep_ids : bool
            Keep every run id (8 bytes a run) for :meth:`run_ids`, as a sweep needs;
            without it (a dry run) the ids are streamed twice and memory stays flat
            (:func:`~gpi_cosim.batch.identity.first_shared_id`).

        Raises
        ------
        ScenarioError
            For a plan of more than :data:`RUN_LIMIT` runs, or the first run that does
            not validate, naming the axis and the value.
        """
        if not self.validated:
            self._validate_all(keep_ids)
        return self

    def check_runs(self) -> Iterator[tuple[int, Run]]:
        """``(index, run)`` of the first run of each distinct plant and perturbations:
        all that :func:`~gpi_cosim.batch.run.check_plan` opens and checks against an FMU
        (the other runs share their checks), made one at a time. Validates the plan first.

        Raises
        ------
        ScenarioError
            For the first run that does not validate.
        """
        self.validate()
        for index in _first_runs(self.runs, self.state["checked"]):
            yield index, self.runs[index]

    def first_runs_of(self, parts: tuple[str, ...]) -> Iterator[int]:
        """The index of the first run of each distinct combination of ``parts`` (names
        of :data:`PARTS`) but their swept designs (checked in batches: they change only
        the gains), in increasing order, of a validated plan."""
        closure, designs = self.memo.closure, self.memo.checked_designs or ()
        factors = set().union(*(closure[p] for p in parts)) - set(designs)
        return _first_runs(self.runs, tuple(sorted(factors)))

    def _validate_all(self, keep_ids: bool) -> None:
        """Validate the first run of each combination of the levels each part depends on.

        A part fails for every run with the same levels of the factors that touch it; so
        the first of these runs that fails, in run order, is the first run that fails,
        with the same error. Swept design keys are left out of those levels and checked
        in batches (:class:`~gpi_cosim.batch.designs.DesignBatch`). Then every run id is
        checked to be unique.
        """
        runs = self.runs
        if runs.count > RUN_LIMIT:
            raise ScenarioError(f"{runs.count} runs, more than the {RUN_LIMIT} a sweep may "
                                "have (their 48-bit run ids would collide)",
                                source=self.scenario.source, key="sweep",
                                fix="split it into smaller sweeps")
        if any(isinstance(rows, Draws) for _, rows in runs.factors):
            _check_rows(self.scenario, runs.factors)  # the draws, drawn now
        designs = DesignBatch.of(runs, self.memo)
        closures = (designs.reduced if designs else self.memo.closure)
        bound = sum(math.prod(runs.sizes[f] for f in closures[part.name]) for part in PARTS)
        if designs is not None:
            bound += designs.combinations * math.prod(runs.sizes[f]
                                                      for f in closures["controller"])
        with _PlanningBar(self, bound + runs.count) as bar:
            if not self._validate_parts(closures, designs, bar):  # the batch disagreed
                self._validate_parts(self.memo.closure, None, bar)
            elif designs is not None:
                self.memo.checked_designs = frozenset(designs.factors)
            identifiers = runs.all_identifiers(bar.update if bar else None) if keep_ids \
                else None
            shared = first_shared_id(runs.identifier_chunks, runs.count, identifiers,
                                     None if bar is None or keep_ids else bar.update)
        if shared is not None:
            earlier, later, identifier = shared
            raise ScenarioError(f"runs {earlier} and {later} share the run id "
                                f"{identifier:012x}", source=self.scenario.source, key="sweep",
                                fix="change one of their values slightly (for [sweep.random] "
                                "draws: another sweep.random.seed)")
        if keep_ids:
            self.state["identifiers"] = identifiers  # 8 bytes a run: for run_ids()
        closure = self.memo.closure
        self.state["checked"] = tuple(sorted(set().union(*(closure[p] for p in CHECKED_PARTS))))

    def _validate_parts(self, closures: dict, designs: DesignBatch | None, bar) -> bool:
        """Build the first run of each combination of ``closures``' levels, in run order,
        and check the designs of each controller combination in batches; False if the
        batch refused a run that its own build accepts.

        Raises
        ------
        ScenarioError
            For the first run, in run order, that does not validate.
        """
        runs, memo = self.runs, self.memo
        for count, index in enumerate(_merged(runs, [closures[p.name] for p in PARTS]), 1):
            if designs is not None and designs.first_refusal is not None and \
                    designs.first_refusal < index:
                break
            levels = runs.levels(index)
            if memo.known(levels) is None:
                self._build(index, levels)
            if designs is not None and designs.opens(levels):
                checked = designs.checked
                designs.check(index, levels, memo.scenario(levels)[0].controller)
                if bar is not None:
                    bar.update(designs.checked - checked)
            if bar is not None and count % 1024 == 0:
                bar.update(1024)
        if designs is not None and designs.first_refusal is not None:
            refused = designs.first_refusal
            self._build(refused, runs.levels(refused))  # its own error
            return False
        return True


def _first_runs(runs: RunList, factors: tuple[int, ...]) -> Iterator[int]:
    """The index of the first run of each combination of the levels of ``factors``, in
    increasing order."""
    for combination in itertools.product(*(range(runs.sizes[f]) for f in factors)):
        yield sum(level * runs.strides[f] for f, level in zip(factors, combination,
                                                              strict=True))


def _merged(runs: RunList, closures: list[tuple[int, ...]]) -> Iterator[int]:
    """The first runs of every closure's combinations, once each, in increasing order,
    streamed (:func:`heapq.merge`)."""
    previous = None
    for index in heapq.merge(*(_first_runs(runs, closure) for closure in closures)):
        if index != previous:
            yield index
            previous = index


class _PlanningBar:
    """A tqdm bar on stderr for a large plan's validation (None otherwise), erased after."""

    def __init__(self, plan: SweepPlan, total: int):
        isatty = getattr(sys.stderr, "isatty", None)
        self.bar = None
        if plan.progress and plan.count > PROGRESS_RUNS and isatty is not None and \
                isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="check", file=sys.stderr, leave=False,
                            desc=f"{plan.scenario.name}: validating", dynamic_ncols=True,
                            mininterval=0.2)

    def __enter__(self):
        return self.bar

    def __exit__(self, *exc_info) -> None:
        if self.bar is not None:
            self.bar.close()


def count_runs(scenario: Scenario | str | Path) -> int:
    """The number of runs of a scenario's ``[sweep]`` table, from its axes alone: the
    product of the grid lengths, zip lengths and ``sweep.random.n``, nothing made.

    Raises
    ------
    ScenarioError
        For a malformed ``[sweep]`` table, or none.
    """
    return plan_sweep(scenario_argument("count_runs(scenario)", scenario),
                      validate=False).count


def scenario_argument(call: str, scenario) -> Scenario:
    """``scenario`` as a validated :class:`Scenario`: itself, or loaded from its file or
    dict.

    Parameters
    ----------
    call : str
        The public function and argument that took it (``"plan_sweep(scenario)"``), which
        the error of another type names.

    Raises
    ------
    ScenarioError
        If it is none of these (naming ``call``), or as :func:`load_scenario`.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, (str, os.PathLike, dict)):
        raise argument_error(call, scenario, "a Scenario, a scenario file's path (str or "
                             "os.PathLike) or a dict of its tables", ScenarioError)
    return load_scenario(scenario)


def plan_sweep(scenario: Scenario | str | Path, validate: bool = True,
               progress: bool = True) -> SweepPlan:
    """Expand a scenario's ``[sweep]`` table into runs and validate every one.

    Parameters
    ----------
    scenario : Scenario, path or dict
        A validated scenario, or its TOML file, or a dict of its tables.
    validate : bool
        Validate every run now (default). Without it the plan is ready at once (its
        count, ids and values, the ``[sweep]`` table checked); :meth:`SweepPlan.validate`
        or :meth:`SweepPlan.check_runs` validate later.
    progress : bool
        Allow a progress bar on stderr while validating (:class:`SweepPlan`).

    Returns
    -------
    SweepPlan

    Raises
    ------
    ScenarioError
        For a malformed ``[sweep]`` table (the message names the file and the axis),
        zipped lists of unequal length, two runs with the same values, or a run whose
        scenario does not validate (naming the axis and the value); for a ``scenario``
        of another type (naming ``plan_sweep(scenario)``).
    GpiCosimError
        If ``validate`` or ``progress`` is not a bool.
    """
    scenario = scenario_argument("plan_sweep(scenario)", scenario)
    for argument, value in (("validate", validate), ("progress", progress)):
        if not isinstance(value, bool):
            raise argument_error(f"plan_sweep({argument})", value, "True or False")
    if not scenario.sweep:
        raise ScenarioError("has no [sweep] table", source=scenario.source,
                            fix="add e.g. [sweep.grid] \"controller.sample_period\" = "
                            "[0.001, 0.01]")
    factors, shape = sweep_factors(scenario)
    if not any(isinstance(rows, Draws) for _, rows in factors):
        _check_rows(scenario, factors)  # with draws: when validated (they are drawn then)
    runs = RunList(factors)
    keys = tuple(k for factor_keys, _ in factors for k in factor_keys)
    column_types = {key: column_type(rows, j)
                    for names, rows in factors for j, key in enumerate(names)}
    plan = SweepPlan(scenario=scenario, runs=runs, keys=keys, column_types=column_types,
                     shape=" × ".join(shape), progress=progress,
                     memo=PartMemo(scenario, base_data(scenario), runs))
    return plan.validate() if validate else plan
