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
``[sweep]`` table and counts the runs at once; then every run is validated, before
anything runs (:meth:`SweepPlan.validate`, with a progress bar on a terminal for more
than :data:`PROGRESS_RUNS` runs), through a memo of the scenario's parts, so that a run
re-reads only the parts its swept keys touch (:mod:`gpi_cosim.batch.runs`). The plan
holds no scenario: :meth:`SweepPlan.scenario_of` builds run ``i``'s
:class:`~gpi_cosim.config.load.Scenario` (equal to :func:`scenario_for`'s) when a check
or a worker needs it. A bad value raises a :class:`~gpi_cosim.errors.ScenarioError`
naming the file and the axis (:func:`run_error`). A run's id is the first 12 hex digits
of the sha256 of the canonical JSON of its values, so it does not depend on the order of
the runs, on the executor or on the worker count. Monte Carlo draws come from
``numpy.random.default_rng(seed)``, one key after the other in the order written.

Imports: errors, config, batch.rows, batch.runs, batch.store.

Examples
--------
>>> from gpi_cosim.batch.plan import plan_sweep
>>> plan = plan_sweep("scenarios/sweep_mass_jump.toml")        # doctest: +SKIP
>>> len(plan.runs), plan.runs[0].run_id                        # doctest: +SKIP
(21, '3f1c…')
"""

from __future__ import annotations

import copy
import itertools
import math
import sys
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpi_cosim.batch.rows import is_number
from gpi_cosim.batch.runs import Factor, OnDemand, PartMemo, Run, RunList, run_id, top_key
from gpi_cosim.batch.store import RESULT_COLUMNS, canonical_json
from gpi_cosim.config.load import PARTS, Scenario, load_scenario
from gpi_cosim.config.overrides import apply_overrides
from gpi_cosim.errors import ScenarioError

__all__ = ["DISTRIBUTIONS", "PROGRESS_RUNS", "Run", "SweepPlan", "base_data", "plan_sweep",
           "run_error", "run_id", "scenario_for"]

DISTRIBUTIONS = ("uniform", "normal", "log_uniform")
#: Plans of more runs show a progress bar while they are validated (on a terminal).
PROGRESS_RUNS = 10_000
#: The parts of a run that :func:`gpi_cosim.batch.run.check_plan` checks against its FMU.
CHECKED_PARTS = ("plant", "perturbations")


def _axis_list(source: str, key: str, values: Any) -> list:
    if not isinstance(values, list) or not values:
        raise ScenarioError(f"{source}: {key}: must be a non-empty list of values, "
                            f"got {values!r}")
    return values


def _check_key(source: str, table: str, key: str, seen: dict) -> None:
    if not isinstance(key, str) or not key or top_key(key) == "sweep":
        raise ScenarioError(f"{source}: {table}: {key!r} is not a dotted scenario key such as "
                            "\"controller.sample_period\"")
    if key in RESULT_COLUMNS:
        raise ScenarioError(f"{source}: {table}.{key}: the name is taken by a result column; "
                            "sweep a dotted key such as \"controller.kind\"")
    if key in seen:
        raise ScenarioError(f"{source}: {table}.\"{key}\": already swept in {seen[key]}; "
                            "sweep each key in one place")
    seen[key] = table


def _draw_bounds(where: str, spec: Any) -> tuple[str, float, float]:
    """The distribution's kind and its two finite parameters."""
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise ScenarioError(f"{where}: write one of {{ uniform = [low, high] }}, "
                            "{ normal = [mean, std] }, { log_uniform = [low, high] }")
    (kind, args), = spec.items()
    if not isinstance(args, list) or len(args) != 2 or not all(is_number(a) for a in args):
        raise ScenarioError(f"{where}.{kind}: must be a list of two numbers, got {args!r}")
    a, b = float(args[0]), float(args[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ScenarioError(f"{where}.{kind}: needs two finite numbers, got {args!r}; "
                            "write the bounds as numbers, not inf or nan")
    if kind == "uniform" and a < b and not math.isfinite(b - a):
        raise ScenarioError(f"{where}.uniform: the range [{a}, {b}] is too wide for a "
                            "float; narrow it")
    return kind, a, b


def _draw(source: str, key: str, spec: Any, rng, n: int) -> list[float]:
    where = f"{source}: sweep.random.draws.\"{key}\""
    kind, a, b = _draw_bounds(where, spec)
    if kind == "normal":
        if not b > 0:
            raise ScenarioError(f"{where}.normal: the standard deviation must be > 0, got {b}")
        values = rng.normal(a, b, n)
    elif kind == "uniform":
        if not a < b:
            raise ScenarioError(f"{where}.uniform: needs low < high, got [{a}, {b}]")
        values = rng.uniform(a, b, n)
    else:
        if not 0 < a < b:
            raise ScenarioError(f"{where}.log_uniform: needs 0 < low < high, got [{a}, {b}]")
        values = [math.exp(v) for v in rng.uniform(math.log(a), math.log(b), n)]
    return [float(v) for v in values]


def _grid_factors(source: str, grid: Any, seen: dict) -> list[tuple[Factor, str]]:
    """One factor per ``[sweep.grid]`` key, with its part of the shape."""
    if not isinstance(grid, dict):
        raise ScenarioError(f"{source}: sweep.grid: must be a table of \"dotted.key\" = [values]")
    factors = []
    for key, values in grid.items():
        _check_key(source, "sweep.grid", key, seen)
        values = _axis_list(source, f"sweep.grid.\"{key}\"", values)
        factors.append((([key], [(v,) for v in values]), str(len(values))))
    return factors


def _zip_factors(source: str, groups: Any, seen: dict) -> list[tuple[Factor, str]]:
    """One factor per ``[sweep.zip.NAME]`` group, with its part of the shape."""
    if not isinstance(groups, dict) or not all(isinstance(g, dict) for g in groups.values()):
        raise ScenarioError(f"{source}: sweep.zip: must hold named groups, e.g. "
                            "[sweep.zip.plant] \"plant.model\" = [...]")
    factors = []
    for group, table in groups.items():
        if not table:
            raise ScenarioError(f"{source}: sweep.zip.{group}: is empty; give it keys")
        lengths = {}
        for key, values in table.items():
            _check_key(source, f"sweep.zip.{group}", key, seen)
            lengths[key] = len(_axis_list(source, f"sweep.zip.{group}.\"{key}\"", values))
        if len(set(lengths.values())) > 1:
            detail = ", ".join(f"{k} has {n}" for k, n in lengths.items())
            raise ScenarioError(f"{source}: sweep.zip.{group}: zipped keys need lists of equal "
                                f"length ({detail}); make them equal or use sweep.grid")
        factors.append(((list(table), list(zip(*table.values(), strict=True))),
                         f"zip {next(iter(lengths.values()))}"))
    return factors


def _random_factor(source: str, table: Any, seen: dict) -> tuple[Factor, str]:
    """The ``[sweep.random]`` factor (n seeded draws of every key) and its shape part."""
    import numpy as np

    if not isinstance(table, dict):
        raise ScenarioError(f"{source}: sweep.random: must be a table with n, seed, draws")
    extra = [k for k in table if k not in ("n", "seed", "draws")]
    if extra:
        raise ScenarioError(f"{source}: sweep.random.{extra[0]}: unknown key; put the "
                            "distributions in [sweep.random.draws]")
    n, seed = table.get("n"), table.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ScenarioError(f"{source}: sweep.random.n: must be a positive integer (the "
                            f"number of draws), got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{source}: sweep.random.seed: must be an integer >= 0, "
                            f"got {seed!r}")
    draws = table.get("draws")
    if not isinstance(draws, dict) or not draws:
        raise ScenarioError(f"{source}: sweep.random.draws: give at least one key, e.g. "
                            "\"events[0].factor\" = { uniform = [0.5, 2.0] }")
    rng = np.random.default_rng(seed)
    columns = []
    for key, spec in draws.items():
        _check_key(source, "sweep.random.draws", key, seen)
        columns.append(_draw(source, key, spec, rng, n))
    return (list(draws), list(zip(*columns, strict=True))), f"random {n}"


def _factors(scenario: Scenario) -> tuple[list[Factor], list[str]]:
    """The sweep's factors: ``[(keys, [value tuples])]`` and their description."""
    source, sweep = scenario.source, scenario.sweep
    unknown = [k for k in sweep if k not in ("grid", "zip", "random")]
    if unknown:
        raise ScenarioError(f"{source}: sweep.{unknown[0]}: unknown key; the sweep table "
                            "holds grid, zip and random (see gpi_cosim.batch.sweep)")
    seen: dict[str, str] = {}
    parts = _grid_factors(source, sweep.get("grid", {}), seen)
    parts += _zip_factors(source, sweep.get("zip", {}), seen)
    if "random" in sweep:
        parts.append(_random_factor(source, sweep["random"], seen))
    if not parts:
        raise ScenarioError(f"{source}: sweep: no axes; add [sweep.grid] \"dotted.key\" = "
                            "[values], [sweep.zip.NAME] or [sweep.random]")
    return [factor for factor, _ in parts], [shape for _, shape in parts]


def _column_type(values: list) -> str:
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(is_number(v) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return "json"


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


def run_error(scenario: Scenario, run: Run, error: BaseException | str) -> str:
    """``error`` as one line naming the sweep's file and the run's axis values (those the
    message mentions, else all of them)."""
    message = " ".join(str(error).split()).removeprefix("<dict>: ")
    message = message.removeprefix(f"{scenario.source}: ")
    axes = {k: f"{_axis_of(scenario, k)} = {canonical_json(v)}" for k, v in run.values.items()}
    named = [text for k, text in axes.items() if k.split("[")[0] in message or k in message]
    return f"{scenario.source}: {', '.join(named or axes.values())}: {message}"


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
        raise ScenarioError(f"{scenario.source}: sweep: run {bad[0]} has a value that is "
                            f"not plain data ({bad[1]}); use numbers, strings, lists or "
                            "tables")
    if repeat is not None:
        values = RunList(factors)[repeat[0]].values
        raise ScenarioError(f"{scenario.source}: sweep: runs {repeat[1]} and {repeat[0]} "
                            f"have the same values {canonical_json(values)}; remove the "
                            "repeated axis value")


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
            self.state["run_ids"] = [f"{identifier:012x}" for identifier in identifiers]
        return self.state["run_ids"]

    def pending(self, needs_run: Callable[[str], bool],
                request: Callable[[str, dict, Scenario], Any]) -> OnDemand:
        """``request(run_id, values, scenario)`` of every run for which ``needs_run(run_id)``,
        in order, each built (its scenario too) only when read or taken
        (:meth:`OnDemand.get_nowait`)."""
        run_ids = self.run_ids()
        indices = [index for index, run_id in enumerate(run_ids) if needs_run(run_id)]

        def build(index: int) -> Any:
            levels = self.runs.levels(index)
            scenario = self._build(index, levels)[0]
            return request(run_ids[index], self.runs.values(levels), scenario)

        return OnDemand(indices, build)

    def _build(self, index: int, levels: tuple[int, ...]) -> tuple[Scenario, dict]:
        try:
            return self.memo.scenario(levels)
        except ScenarioError as error:
            run = self.runs.run(index, levels)
            raise ScenarioError(run_error(self.scenario, run, error)) from None

    def validate(self) -> SweepPlan:
        """Validate every run (once), before anything runs; returns this plan.

        Raises
        ------
        ScenarioError
            For the first run that does not validate, naming the axis and the value.
        """
        if not self.validated:
            self._validate_all()
        return self

    def check_runs(self) -> Iterator[tuple[int, Run]]:
        """``(index, run)`` of the first run of each distinct plant and perturbations:
        all that :func:`~gpi_cosim.batch.run.check_plan` opens and checks against an FMU
        (the other runs share their checks). Validates the plan first.

        Raises
        ------
        ScenarioError
            For the first run that does not validate.
        """
        self.validate()
        for index in self.state["checked"]:
            yield index, self.runs[index]

    def _validate_all(self) -> None:
        """Validate the first run of each combination of the levels each part depends on.

        A part fails for every run with the same levels of the factors that touch it; so
        the first of these runs that fails, in run order, is the first run that fails,
        with the same error. Then every run id is checked to be unique.
        """
        runs, closure = self.runs, self.memo.closure
        firsts = sorted(set().union(*(_first_runs(runs, closure[part.name]) for part in PARTS)))
        with _PlanningBar(self, len(firsts) + len(runs)) as bar:
            for count, index in enumerate(firsts, 1):
                levels = runs.levels(index)
                if self.memo.known(levels) is None:
                    self._build(index, levels)
                if bar is not None and count % 1024 == 0:
                    bar.update(1024)
            if bar is not None:
                bar.update(len(firsts) % 1024)
            identifiers = runs.all_identifiers(None if bar is None else bar.update)
        _check_unique(self.scenario, identifiers)
        self.state["identifiers"] = identifiers  # 8 bytes a run: for run_ids()
        checked = tuple(sorted(set().union(*(closure[part] for part in CHECKED_PARTS))))
        self.state["checked"] = tuple(sorted(_first_runs(runs, checked)))


def _first_runs(runs: RunList, factors: tuple[int, ...]) -> Iterator[int]:
    """The index of the first run of each combination of the levels of ``factors``."""
    for combination in itertools.product(*(range(runs.sizes[f]) for f in factors)):
        yield sum(level * runs.strides[f] for f, level in zip(factors, combination,
                                                              strict=True))


def _check_unique(scenario: Scenario, identifiers: array) -> None:
    """Refuse two runs whose different values hash to the same 48-bit run id."""
    import numpy as np

    ids = np.asarray(identifiers, dtype=np.int64)
    unique, first = np.unique(ids, return_index=True)
    if len(unique) < len(ids):
        repeated = np.setdiff1d(np.arange(len(ids)), first)[0]
        earlier = int(np.flatnonzero(ids == ids[repeated])[0])
        raise ScenarioError(f"{scenario.source}: sweep: runs {earlier} and {repeated} share "
                            f"the run id {int(ids[repeated]):012x}; change one of their "
                            "values slightly")


class _PlanningBar:
    """A tqdm bar on stderr for a large plan's validation (None otherwise), erased after."""

    def __init__(self, plan: SweepPlan, total: int):
        isatty = getattr(sys.stderr, "isatty", None)
        self.bar = None
        if plan.progress and len(plan.runs) > PROGRESS_RUNS and isatty is not None and \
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


def plan_sweep(scenario: Scenario | str | Path, validate: bool = True,
               progress: bool = True) -> SweepPlan:
    """Expand a scenario's ``[sweep]`` table into runs and validate every one.

    Parameters
    ----------
    scenario : Scenario or path
        A validated scenario, or its TOML file.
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
        scenario does not validate (naming the axis and the value).
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if not scenario.sweep:
        raise ScenarioError(f"{scenario.source}: has no [sweep] table; add e.g. [sweep.grid] "
                            "\"controller.sample_period\" = [0.001, 0.01]")
    factors, shape = _factors(scenario)
    _check_rows(scenario, factors)
    runs = RunList(factors)
    keys = tuple(k for factor_keys, _ in factors for k in factor_keys)
    column_types = {key: _column_type([row[j] for row in rows])
                    for names, rows in factors for j, key in enumerate(names)}
    plan = SweepPlan(scenario=scenario, runs=runs, keys=keys, column_types=column_types,
                     shape=" × ".join(shape), progress=progress,
                     memo=PartMemo(scenario, base_data(scenario), runs))
    return plan.validate() if validate else plan
