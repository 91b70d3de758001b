"""The ``[sweep]`` table's axes: grid keys, zip groups and Monte Carlo draws, as factors.

:func:`sweep_factors` checks the table (the grammar is in :mod:`gpi_cosim.batch.plan`)
and returns one factor per grid key, zip group and ``[sweep.random]`` table: its keys
and a sequence of value rows, one per level. Grid and zip rows are the lists the file
holds; the random rows are :class:`Draws`, counted from ``n`` and drawn only when read,
so that a plan's size is known before any run, or draw, is made.

Imports: errors, batch.rows, batch.runs, batch.store.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Sequence
from typing import Any

from gpi_cosim.batch.rows import is_number
from gpi_cosim.batch.runs import RUN_LIMIT, Factor, top_key
from gpi_cosim.batch.store import RESULT_COLUMNS
from gpi_cosim.config.load import Scenario
from gpi_cosim.config.schema import MAX_SEED
from gpi_cosim.errors import ScenarioError

__all__ = ["DISTRIBUTIONS", "Draws", "column_type", "sweep_factors"]

DISTRIBUTIONS = ("uniform", "normal", "log_uniform")


def _axis_list(source: str, key: str, values: Any) -> list:
    if not isinstance(values, list) or not values:
        raise ScenarioError(f"must be a non-empty list of values, got {values!r}",
                            source=source, key=key)
    for value in values:
        if isinstance(value, float) and not math.isfinite(value):
            raise ScenarioError(f"= {value}: a swept value must be finite", source=source,
                                key=key, fix="give finite numbers (a run's id and its row "
                                "are made of them)")
    return values


def _check_key(source: str, table: str, key: str, seen: dict) -> None:
    if not isinstance(key, str) or not key or top_key(key) == "sweep":
        raise ScenarioError(f"{key!r} is not a dotted scenario key such as "
                            "\"controller.sample_period\"", source=source, key=table)
    if key in RESULT_COLUMNS:
        raise ScenarioError("the name is taken by a result column", source=source,
                            key=f"{table}.{key}",
                            fix="sweep a dotted key such as \"controller.kind\"")
    if key in seen:
        raise ScenarioError(f"already swept in {seen[key]}", source=source,
                            key=f"{table}.\"{key}\"", fix="sweep each key in one place")
    seen[key] = table


def _draw_bounds(source: str, where: str, spec: Any) -> tuple[str, float, float]:
    """The distribution's kind and its two finite parameters."""
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise ScenarioError("write one of { uniform = [low, high] }, "
                            "{ normal = [mean, std] }, { log_uniform = [low, high] }",
                            source=source, key=where)
    (kind, args), = spec.items()
    if not isinstance(args, list) or len(args) != 2 or not all(is_number(a) for a in args):
        raise ScenarioError(f"must be a list of two numbers, got {args!r}", source=source,
                            key=f"{where}.{kind}")
    a, b = float(args[0]), float(args[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ScenarioError(f"needs two finite numbers, got {args!r}", source=source,
                            key=f"{where}.{kind}", fix="write the bounds as numbers, not inf "
                            "or nan")
    if kind == "uniform" and a < b and not math.isfinite(b - a):
        raise ScenarioError(f"the range [{a}, {b}] is too wide for a float", source=source,
                            key=f"{where}.uniform", fix="narrow it")
    return kind, a, b


def _checked_draw(source: str, key: str, spec: Any) -> tuple[str, float, float]:
    """The distribution's kind and parameters, checked (nothing drawn)."""
    where = f"sweep.random.draws.\"{key}\""
    kind, a, b = _draw_bounds(source, where, spec)
    if kind == "normal" and not b > 0:
        raise ScenarioError(f"the standard deviation must be > 0, got {b}", source=source,
                            key=f"{where}.normal")
    if kind == "uniform" and not a < b:
        raise ScenarioError(f"needs low < high, got [{a}, {b}]", source=source,
                            key=f"{where}.uniform")
    if kind == "log_uniform" and not 0 < a < b:
        raise ScenarioError(f"needs 0 < low < high, got [{a}, {b}]", source=source,
                            key=f"{where}.log_uniform")
    return kind, a, b


class Draws(Sequence):
    """The rows of ``[sweep.random]``: n seeded draws of each key, drawn when first read.

    The plan counts them from ``n`` alone; reading a row draws every column (8 bytes a
    value), one key after the other from ``numpy.random.default_rng(seed)``, in the
    order written, so that the values (and so the run ids) do not depend on when they
    are drawn. More than :data:`~gpi_cosim.batch.runs.RUN_LIMIT` draws are refused.

    Parameters
    ----------
    source : str
        The sweep's file, for errors.
    specs : list of (str, float, float)
        Each key's checked distribution: kind and its two parameters.
    n, seed : int
    """

    def __init__(self, source: str, specs: list[tuple[str, float, float]], n: int, seed: int):
        self.source, self.specs, self.n, self.seed = source, specs, n, seed
        self._columns: list | None = None

    def __len__(self) -> int:
        return self.n

    def columns(self) -> list:
        """Every key's n draws (numpy arrays), drawn on the first call.

        Raises
        ------
        ScenarioError
            If n is more than :data:`~gpi_cosim.batch.runs.RUN_LIMIT`.
        """
        if self._columns is None:
            if self.n > RUN_LIMIT:
                raise ScenarioError(f"{self.n} draws, more than the {RUN_LIMIT} runs a sweep "
                                    "may have", source=self.source, key="sweep.random.n",
                                    fix="lower n, or split the sweep")
            import numpy as np

            rng, columns = np.random.default_rng(self.seed), []
            for kind, a, b in self.specs:
                if kind == "normal":
                    columns.append(rng.normal(a, b, self.n))
                elif kind == "uniform":
                    columns.append(rng.uniform(a, b, self.n))
                else:
                    logs = rng.uniform(math.log(a), math.log(b), self.n)
                    columns.append(np.fromiter(map(math.exp, logs), float, self.n))
            self._columns = columns
        return self._columns

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self.n))]
        if not -self.n <= index < self.n:
            raise IndexError(f"draw {index} of {self.n}")
        return tuple(float(column[index]) for column in self.columns())


def _grid_factors(source: str, grid: Any, seen: dict) -> list[tuple[Factor, str]]:
    """One factor per ``[sweep.grid]`` key, with its part of the shape."""
    if not isinstance(grid, dict):
        raise ScenarioError("must be a table of \"dotted.key\" = [values]", source=source,
                            key="sweep.grid")
    factors = []
    for key, values in grid.items():
        _check_key(source, "sweep.grid", key, seen)
        values = _axis_list(source, f"sweep.grid.\"{key}\"", values)
        factors.append((([key], [(v,) for v in values]), str(len(values))))
    return factors


def _zip_factors(source: str, groups: Any, seen: dict) -> list[tuple[Factor, str]]:
    """One factor per ``[sweep.zip.NAME]`` group, with its part of the shape."""
    if not isinstance(groups, dict) or not all(isinstance(g, dict) for g in groups.values()):
        raise ScenarioError("must hold named groups, e.g. [sweep.zip.plant] \"plant.model\" "
                            "= [...]", source=source, key="sweep.zip")
    factors = []
    for group, table in groups.items():
        if not table:
            raise ScenarioError("is empty", source=source, key=f"sweep.zip.{group}",
                                fix="give it keys")
        lengths = {}
        for key, values in table.items():
            _check_key(source, f"sweep.zip.{group}", key, seen)
            lengths[key] = len(_axis_list(source, f"sweep.zip.{group}.\"{key}\"", values))
        if len(set(lengths.values())) > 1:
            detail = ", ".join(f"{k} has {n}" for k, n in lengths.items())
            raise ScenarioError(f"zipped keys need lists of equal length ({detail})",
                                source=source, key=f"sweep.zip.{group}",
                                fix="make them equal or use sweep.grid")
        factors.append(((list(table), list(zip(*table.values(), strict=True))),
                         f"zip {next(iter(lengths.values()))}"))
    return factors


def _random_factor(source: str, table: Any, seen: dict) -> tuple[Factor, str]:
    """The ``[sweep.random]`` factor (n seeded draws of every key, drawn when read) and
    its shape part."""
    if not isinstance(table, dict):
        raise ScenarioError("must be a table with n, seed, draws", source=source,
                            key="sweep.random")
    extra = [k for k in table if k not in ("n", "seed", "draws")]
    if extra:
        raise ScenarioError("unknown key", source=source, key=f"sweep.random.{extra[0]}",
                            fix=_known(extra[0], ("n", "seed", "draws"), "[sweep.random] "
                                       "holds n, seed and draws, the distributions"))
    n, seed = table.get("n"), table.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ScenarioError(f"must be a positive integer (the number of draws), got {n!r}",
                            source=source, key="sweep.random.n")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ScenarioError(f"must be an integer from 0 to {MAX_SEED}, got {seed!r}",
                            source=source, key="sweep.random.seed")
    draws = table.get("draws")
    if not isinstance(draws, dict) or not draws:
        raise ScenarioError("give at least one key, e.g. \"events[0].factor\" = "
                            "{ uniform = [0.5, 2.0] }", source=source, key="sweep.random.draws")
    specs = []
    for key, spec in draws.items():
        _check_key(source, "sweep.random.draws", key, seen)
        specs.append(_checked_draw(source, key, spec))
    return (list(draws), Draws(source, specs, n, seed)), f"random {n}"


def _known(name: str, keys: tuple[str, ...], holds: str) -> str:
    """The fix of an unknown key ``name`` of a table of ``keys`` (``holds`` says which):
    the closest key first, if one is close."""
    close = difflib.get_close_matches(name, keys, n=1)
    return f"did you mean '{close[0]}'? ({holds})" if close else holds


def sweep_factors(scenario: Scenario) -> tuple[list[Factor], list[str]]:
    """The sweep's factors: ``[(keys, [value tuples])]`` and their description."""
    source, sweep = scenario.source, scenario.sweep
    unknown = [k for k in sweep if k not in ("grid", "zip", "random")]
    if unknown:
        raise ScenarioError("unknown key", source=source, key=f"sweep.{unknown[0]}",
                            fix=_known(unknown[0], ("grid", "zip", "random"), "[sweep] "
                                       "holds grid, zip and random tables"))
    seen: dict[str, str] = {}
    parts = _grid_factors(source, sweep.get("grid", {}), seen)
    parts += _zip_factors(source, sweep.get("zip", {}), seen)
    if "random" in sweep:
        parts.append(_random_factor(source, sweep["random"], seen))
    if not parts:
        raise ScenarioError("no axes", source=source, key="sweep", fix="add [sweep.grid] "
                            "\"dotted.key\" = [values], [sweep.zip.NAME] or [sweep.random]")
    return [factor for factor, _ in parts], [shape for _, shape in parts]


def column_type(rows: Sequence, j: int) -> str:
    """The type of column ``j`` of a factor's rows: ``"bool"``, ``"int"``, ``"float"``,
    ``"str"`` or ``"json"`` (draws are floats, and are not drawn to say so)."""
    if isinstance(rows, Draws):
        return "float"
    values = [row[j] for row in rows]
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(is_number(v) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return "json"
