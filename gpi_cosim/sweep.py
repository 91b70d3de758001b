"""Batch runs of one scenario: the ``[sweep]`` table, its executors and its result store.

The ``[sweep]`` table
---------------------
A sweep varies dotted scenario keys (any key :func:`gpi_cosim.scenario.set_dotted`
accepts: ``controller.sample_period``, ``controller.kind``, ``controller.design.wn``,
``plant.parameters.m``, ``events[0].factor``, …). It has three optional parts, which
combine as a Cartesian product (grid axes × zip groups × Monte Carlo draws)::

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

Every run is the base scenario with its values set, and is validated by
:func:`~gpi_cosim.load_scenario` before anything runs; a bad value raises a
:class:`~gpi_cosim.exceptions.ScenarioError` naming the file and the axis. A run's id
is the first 12 hex digits of the sha256 of the canonical JSON of its values, so it
does not depend on the order of the runs, on the executor or on the worker count.
Monte Carlo draws come from ``numpy.random.default_rng(seed)``, one key after the
other in the order written.

Executors
---------
``serial``
    In this process, one run after the other. No isolation: a crashing FMU takes the
    sweep down, and ``timeout`` is not enforced. Meant for debugging.
``processes`` (the default)
    ``workers`` child processes (default: the usable cores), each started once with
    ``python -c`` and fed runs over a private pipe. Each keeps its plants open and
    re-starts them (FMI reset) between runs; nothing is extracted twice. A child
    that dies (a segfault in the FMU) or exceeds ``timeout`` is killed, its run is
    recorded as ``failed`` or ``timeout`` with the reason, and a fresh child takes its
    place.
``dask``
    Runs are Dask tasks (``scheduler`` address, or ``dask_local`` workers of a
    LocalCluster on 127.0.0.1). Inside each Dask worker thread the run goes to the
    same kind of child process, so a crash or a hang never kills the Dask worker.
    Dask workers need the same environment and, with ``save_traces``, the same
    filesystem as this process.

Whatever the executor, a run executes :func:`execute_run`, so the rows are identical.

The result store (see :mod:`gpi_cosim.store`)
---------------------------------------------
``DIR/runs.parquet`` (one row per run: ``run_id``, one column per swept key, the
metrics, ``status``, ``error``, ``diverged_at``), ``DIR/manifest.json`` and, with
``save_traces``, ``DIR/traces/<run_id>.parquet``. Rows are journalled as runs finish,
and running the same sweep again runs only the missing ones (and those that timed
out, which a larger ``--timeout`` may let finish).

Examples
--------
>>> from gpi_cosim.sweep import plan_sweep
>>> plan = plan_sweep("scenarios/sweep_mass_jump.toml")        # doctest: +SKIP
>>> len(plan.runs), plan.runs[0].run_id                        # doctest: +SKIP
(21, '3f1c…')
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import itertools
import math
import os
import pickle
import queue
import re
import selectors
import signal
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .exceptions import FmuError, GpiCosimError, ScenarioError
from .metrics import METRIC_KEYS
from .scenario import Scenario, load_scenario, set_dotted
from .store import RESULT_COLUMNS, ResultStore, build_manifest, canonical_json, check_out

STATUSES = ("ok", "diverged", "failed", "timeout")
DEFAULT_TIMEOUT = 60.0
DISTRIBUTIONS = ("uniform", "normal", "log_uniform")
#: The largest accepted per-run timeout [s] (about 11.6 days).
MAX_TIMEOUT = 1e6
_STARTUP_TIMEOUT = 120.0
#: Seconds to wait for a Dask scheduler to answer.
_SCHEDULER_TIMEOUT = 30.0
#: ``tcp://HOST:PORT`` or ``HOST:PORT`` (HOST a name, an IPv4 or a bracketed IPv6 address).
_ADDRESS = re.compile(r"(?:tcp://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})")


# --- expansion -----------------------------------------------------------------------

@dataclass(frozen=True)
class Run:
    """One run of a sweep.

    Attributes
    ----------
    run_id : str
        12 hex digits of the sha256 of :func:`canonical_json` of ``values``.
    index : int
        Position in the expansion order.
    values : dict
        Dotted key -> value, in the order of the axes.
    """

    run_id: str
    index: int
    values: dict


@dataclass(frozen=True)
class SweepPlan:
    """A validated, expanded sweep.

    Attributes
    ----------
    scenario : Scenario
        The base scenario (with its ``[sweep]`` table).
    runs : tuple of Run
        In expansion order.
    keys : tuple of str
        The swept dotted keys, one column each in runs.parquet.
    column_types : dict of str to str
        ``"bool"``, ``"int"``, ``"float"``, ``"str"`` or ``"json"`` per key.
    shape : str
        How the runs were formed, e.g. ``"grid 4 × 3 × random 5"``.
    """

    scenario: Scenario
    runs: tuple[Run, ...]
    keys: tuple[str, ...]
    column_types: dict
    shape: str
    scenarios: tuple[Scenario, ...] = field(default=(), repr=False)


def run_id(values: dict) -> str:
    """The stable id of a run: 12 hex digits of the sha256 of its canonical JSON."""
    return hashlib.sha256(canonical_json(values).encode()).hexdigest()[:12]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _axis_list(source: str, key: str, values: Any) -> list:
    if not isinstance(values, list) or not values:
        raise ScenarioError(f"{source}: {key}: must be a non-empty list of values, "
                            f"got {values!r}")
    return values


def _check_key(source: str, table: str, key: str, seen: dict) -> None:
    if not isinstance(key, str) or not key or key.split(".")[0].split("[")[0] == "sweep":
        raise ScenarioError(f"{source}: {table}: {key!r} is not a dotted scenario key such as "
                            "\"controller.sample_period\"")
    if key in RESULT_COLUMNS:
        raise ScenarioError(f"{source}: {table}.{key}: the name is taken by a result column; "
                            "sweep a dotted key such as \"controller.kind\"")
    if key in seen:
        raise ScenarioError(f"{source}: {table}.\"{key}\": already swept in {seen[key]}; "
                            "sweep each key in one place")
    seen[key] = table


def _draw(source: str, key: str, spec: Any, rng, n: int) -> list[float]:
    where = f"{source}: sweep.random.draws.\"{key}\""
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise ScenarioError(f"{where}: write one of {{ uniform = [low, high] }}, "
                            "{ normal = [mean, std] }, { log_uniform = [low, high] }")
    (kind, args), = spec.items()
    if not isinstance(args, list) or len(args) != 2 or not all(_is_number(a) for a in args):
        raise ScenarioError(f"{where}.{kind}: must be a list of two numbers, got {args!r}")
    a, b = float(args[0]), float(args[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ScenarioError(f"{where}.{kind}: needs two finite numbers, got {args!r}; "
                            "write the bounds as numbers, not inf or nan")
    if kind == "uniform" and a < b and not math.isfinite(b - a):
        raise ScenarioError(f"{where}.uniform: the range [{a}, {b}] is too wide for a "
                            "float; narrow it")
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


def _factors(scenario: Scenario) -> tuple[list[tuple[list[str], list[tuple]]], list[str]]:
    """The sweep's factors: ``[(keys, [value tuples])]`` and their description."""
    import numpy as np

    source, sweep = scenario.source, scenario.sweep
    unknown = [k for k in sweep if k not in ("grid", "zip", "random")]
    if unknown:
        raise ScenarioError(f"{source}: sweep.{unknown[0]}: unknown key; the sweep table "
                            "holds grid, zip and random (see gpi_cosim.sweep)")
    seen: dict[str, str] = {}
    factors, shape = [], []
    grid = sweep.get("grid", {})
    if not isinstance(grid, dict):
        raise ScenarioError(f"{source}: sweep.grid: must be a table of \"dotted.key\" = [values]")
    for key, values in grid.items():
        _check_key(source, "sweep.grid", key, seen)
        values = _axis_list(source, f"sweep.grid.\"{key}\"", values)
        factors.append(([key], [(v,) for v in values]))
        shape.append(str(len(values)))
    groups = sweep.get("zip", {})
    if not isinstance(groups, dict) or not all(isinstance(g, dict) for g in groups.values()):
        raise ScenarioError(f"{source}: sweep.zip: must hold named groups, e.g. "
                            "[sweep.zip.plant] \"plant.model\" = [...]")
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
        factors.append((list(table), list(zip(*table.values(), strict=True))))
        shape.append(f"zip {next(iter(lengths.values()))}")
    if "random" in sweep:
        table = sweep["random"]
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
        factors.append((list(draws), list(zip(*columns, strict=True))))
        shape.append(f"random {n}")
    if not factors:
        raise ScenarioError(f"{source}: sweep: no axes; add [sweep.grid] \"dotted.key\" = "
                            "[values], [sweep.zip.NAME] or [sweep.random]")
    return factors, shape


def _column_type(values: list) -> str:
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(_is_number(v) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return "json"


def _base_data(scenario: Scenario) -> dict:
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
    data = _base_data(scenario)
    for key, value in values.items():
        set_dotted(data, key, value, source or scenario.source)
    return load_scenario(data, name=scenario.name, folder=scenario.folder)


def _axis_of(scenario: Scenario, key: str) -> str:
    sweep = scenario.sweep
    if key in sweep.get("grid", {}):
        return f"sweep.grid.\"{key}\""
    for group, table in sweep.get("zip", {}).items():
        if key in table:
            return f"sweep.zip.{group}.\"{key}\""
    return f"sweep.random.draws.\"{key}\""


def _run_error(scenario: Scenario, run: Run, error: BaseException) -> str:
    """``error`` as one line naming the sweep's file and the run's axis values (those the
    message mentions, else all of them)."""
    message = " ".join(str(error).split()).removeprefix("<dict>: ")
    message = message.removeprefix(f"{scenario.source}: ")
    axes = ", ".join(f"{_axis_of(scenario, k)} = {canonical_json(v)}"
                     for k, v in run.values.items()
                     if k.split("[")[0] in message or k in message) or \
        ", ".join(f"{_axis_of(scenario, k)} = {canonical_json(v)}"
                  for k, v in run.values.items())
    return f"{scenario.source}: {axes}: {message}"


def plan_sweep(scenario: Scenario | str | Path, validate: bool = True) -> SweepPlan:
    """Expand a scenario's ``[sweep]`` table into runs and validate every one.

    Parameters
    ----------
    scenario : Scenario or path
        A validated scenario, or its TOML file.
    validate : bool
        Load every run's scenario (default). A bad value raises before anything runs.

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
    keys = tuple(k for factor_keys, _ in factors for k in factor_keys)
    runs, ids = [], {}
    for index, combination in enumerate(itertools.product(*(rows for _, rows in factors))):
        values = {}
        for (factor_keys, _), row in zip(factors, combination, strict=True):
            values.update(zip(factor_keys, row, strict=True))
        try:
            identifier = run_id(values)
        except (TypeError, ValueError) as error:
            raise ScenarioError(f"{scenario.source}: sweep: run {index} has a value that is "
                                f"not plain data ({error}); use numbers, strings, lists or "
                                "tables") from None
        if identifier in ids:
            raise ScenarioError(f"{scenario.source}: sweep: runs {ids[identifier]} and {index} "
                                f"have the same values {canonical_json(values)}; remove the "
                                "repeated axis value")
        ids[identifier] = index
        runs.append(Run(identifier, index, values))
    scenarios = []
    if validate:
        for run in runs:
            try:
                scenarios.append(scenario_for(scenario, run.values, scenario.source))
            except ScenarioError as error:
                raise ScenarioError(_run_error(scenario, run, error)) from None
    column_types = {k: _column_type([r.values[k] for r in runs]) for k in keys}
    return SweepPlan(scenario=scenario, runs=tuple(runs), keys=keys,
                     column_types=column_types, shape=" × ".join(shape),
                     scenarios=tuple(scenarios))


# --- one run ---------------------------------------------------------------------------

@dataclass(frozen=True)
class RunContext:
    """What every worker needs to execute runs of one sweep (picklable, small).

    Attributes
    ----------
    data : dict
        The base scenario without its ``[sweep]`` table.
    name, source : str
    folder : str or None
        Where relative paths of the scenario point from.
    traces_dir : str or None
        Folder for ``<run_id>.parquet`` traces, or None.
    timeout : float or None
        Seconds a run may take in an isolated worker.
    """

    data: dict
    name: str
    source: str
    folder: str | None
    traces_dir: str | None = None
    timeout: float | None = DEFAULT_TIMEOUT

    @property
    def digest(self) -> str:
        return hashlib.sha256(canonical_json([self.data, self.name, self.folder,
                                              self.traces_dir]).encode()).hexdigest()


def failure_row(run: dict, status: str, error: str) -> dict:
    """The row of a run that produced no result (``failed`` or ``timeout``)."""
    row = {"run_id": run["run_id"], **run["values"]}
    row.update(dict.fromkeys(METRIC_KEYS))
    row.update(status=status, error=error, diverged_at=None, _wall_time=None)
    return row


class PlantCache:
    """The open plants of one worker, by FMU file and interface; each extracted once."""

    def __init__(self):
        self.plants: dict = {}
        self.paths: dict = {}

    def path(self, scenario: Scenario) -> Path:
        spec = scenario.plant
        if spec.fmu is not None:
            return Path(spec.fmu)
        key = (spec.model, spec.fmi_version)
        if key not in self.paths:
            from .fmu_build import fmu_path

            self.paths[key] = fmu_path(spec.model, spec.fmi_version)
        return self.paths[key]

    def get(self, scenario: Scenario):
        from .plant import Plant

        spec = scenario.plant
        key = (str(self.path(scenario)), spec.interface, spec.tolerance)
        if key not in self.plants:
            self.plants[key] = Plant(key[0], interface=key[1], tolerance=key[2])
        return key, self.plants[key]

    def discard(self, key) -> None:
        plant = self.plants.pop(key, None)
        if plant is not None:
            try:
                plant.close()
            except Exception:  # noqa: BLE001 - a broken instance must not stop the sweep
                pass

    def close(self) -> None:
        for key in list(self.plants):
            self.discard(key)


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return text if isinstance(error, GpiCosimError) else f"{type(error).__name__}: {text}"


def check_plan(plan: SweepPlan) -> list[Path]:
    """Check every planned run against its FMU, in this process, without simulating.

    Each distinct (FMU file, interface, tolerance) is opened once with
    :func:`gpi_cosim.master.open_plant`, and every run's scenario goes through
    :func:`gpi_cosim.master.check_perturbations` (loop variables, units, disturbance
    input, event and plant parameters). The plants are closed again.

    Returns
    -------
    list of Path
        The FMU files of the sweep, sorted (for the manifest).

    Raises
    ------
    FmuError, ScenarioError
        For the first run that cannot run: one line naming the sweep's file, the run's
        axis values, the key and the fix. Nothing is written.
    """
    from .master import check_perturbations, open_plant

    base = plan.scenario
    paths = PlantCache()
    plants: dict = {}
    try:
        for index, run in enumerate(plan.runs):
            try:
                scenario = plan.scenarios[index] if plan.scenarios else \
                    scenario_for(base, run.values, base.source)
                spec = scenario.plant
                key = (str(paths.path(scenario)), spec.interface, spec.tolerance)
                if key not in plants:
                    plants[key] = None
                    plants[key] = open_plant(scenario)
                check_perturbations(plants[key], scenario)
            except GpiCosimError as error:
                raise type(error)(_run_error(base, run, error)) from None
            except Exception as error:  # noqa: BLE001 - an FMU misbehaving in an odd way
                raise FmuError(_run_error(base, run, f"the plant cannot be opened or checked "
                                          f"({_one_line(error)}); run `gpi-cosim check` on "
                                          "the scenario")) from None
    finally:
        for plant in plants.values():
            if plant is not None:
                try:
                    plant.close()
                except Exception:  # noqa: BLE001 - closing must not hide the real error
                    pass
    return sorted({Path(key[0]) for key in plants})


def execute_run(context: RunContext, run: dict, plants: PlantCache,
                base: Scenario | None = None) -> dict:
    """Execute one run and return its row.

    Parameters
    ----------
    context : RunContext
    run : dict
        ``{"run_id": str, "values": {dotted key: value}}``.
    plants : PlantCache
        The worker's open plants; reused (reset) across runs.
    base : Scenario, optional
        The base scenario, to skip re-validating it.

    Returns
    -------
    dict
        ``run_id``, the swept values by dotted key, the metrics (None unless ``ok``),
        ``status``, ``error``, ``diverged_at`` and ``_wall_time`` [s] (not stored in
        runs.parquet), ``_worker`` (the process id) and ``_plant_dir`` (where the FMU
        was extracted) for the journal. A :class:`GpiCosimError` or other exception inside the run
        becomes status ``failed`` with its one-line message.
    """
    from .master import simulate

    started = time.perf_counter()
    key = None
    try:
        if base is None:
            base = load_scenario(context.data, name=context.name,
                                 folder=context.folder and Path(context.folder))
        scenario = scenario_for(base, run["values"], context.source)
        key, plant = plants.get(scenario)
        result = simulate(scenario, plant)
    except Exception as error:  # noqa: BLE001 - every failure is recorded, none stops the sweep
        if key is not None:
            plants.discard(key)
        row = failure_row(run, "failed", _one_line(error))
        row["_wall_time"] = time.perf_counter() - started
        return row
    metrics = result.metrics
    ok = metrics["status"] == "ok"
    row = {"run_id": run["run_id"], **run["values"]}
    for name in METRIC_KEYS:
        value = metrics.get(name)
        row[name] = float(value) if ok and value is not None else None
    row["status"] = metrics["status"]
    row["error"] = None
    at = metrics.get("diverged_at")
    row["diverged_at"] = None if at is None else float(at)
    if context.traces_dir:
        folder = Path(context.traces_dir)
        folder.mkdir(parents=True, exist_ok=True)
        partial = folder / f".{run['run_id']}.{os.getpid()}.partial"
        result.trace.to_parquet(partial, index=False)
        os.replace(partial, folder / f"{run['run_id']}.parquet")
    row["_wall_time"] = time.perf_counter() - started
    row["_worker"] = os.getpid()
    row["_plant_dir"] = str(plant.unzip_dir)
    return row


# --- isolated worker processes -----------------------------------------------------------

_HEADER = struct.Struct(">I")


def _send(fd: int, message: Any) -> None:
    payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    data = memoryview(_HEADER.pack(len(payload)) + payload)
    while data:
        written = os.write(fd, data)
        data = data[written:]


def _read_exactly(fd: int, size: int) -> bytes | None:
    chunks, left = [], size
    while left:
        chunk = os.read(fd, left)
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _receive(fd: int) -> Any:
    header = _read_exactly(fd, _HEADER.size)
    if header is None:
        return None
    payload = _read_exactly(fd, _HEADER.unpack(header)[0])
    return None if payload is None else pickle.loads(payload)


def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when its parent dies (best effort)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux
        pass


def worker_main(read_fd: int, write_fd: int) -> None:
    """The loop of an isolated worker process: init, then one row per run request."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    context: RunContext = _receive(read_fd)
    base = load_scenario(context.data, name=context.name,
                         folder=context.folder and Path(context.folder))
    plants = PlantCache()
    # Warm up before "ready", so that imports and the FMU's extraction do not count
    # against the first run's timeout.
    import gpi_cosim.master  # noqa: F401

    try:
        plants.get(base)
    except Exception:  # noqa: BLE001 - the first run that needs this plant reports it
        pass
    _send(write_fd, ("ready", os.getpid()))
    try:
        while True:
            run = _receive(read_fd)
            if run is None:
                break
            _send(write_fd, ("done", execute_run(context, run, plants, base)))
    finally:
        plants.close()


_CHILD_CODE = "import sys; from gpi_cosim.sweep import worker_main; " \
              "worker_main(int(sys.argv[1]), int(sys.argv[2]))"


class WorkerProcess:
    """A child process that executes runs; killed and replaced on crash or timeout.

    Parameters
    ----------
    context : RunContext
        Sent once at start.
    """

    def __init__(self, context: RunContext):
        self.context = context
        self.process = None
        self.ready = False
        self.inflight: deque = deque()
        self.unsent: list = []
        self.head_started = 0.0

    def _start(self) -> None:
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        env = dict(os.environ)
        package_root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH"))
                                            if p)
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-c", _CHILD_CODE, str(to_child_r), str(from_child_w)],
                pass_fds=(to_child_r, from_child_w), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, env=env)
        finally:
            os.close(to_child_r)
            os.close(from_child_w)
        self.write_fd, self.read_fd = to_child_w, from_child_r
        self.ready = False
        _send(self.write_fd, self.context)

    def _wait(self, timeout: float | None) -> tuple[str, Any]:
        """``("message", m)``, ``("died", reason)`` or ``("timeout", None)``."""
        with selectors.DefaultSelector() as selector:
            selector.register(self.read_fd, selectors.EVENT_READ)
            if not selector.select(timeout):
                return "timeout", None
        message = _receive(self.read_fd)
        if message is None:
            return "died", self._death_reason()
        return "message", message

    def _death_reason(self) -> str:
        try:
            code = self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.kill()
            code = self.process.returncode
        if code is not None and code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"the worker process died of {name} during the run (a crash in the FMU?)"
        return f"the worker process exited with status {code} during the run"

    def kill(self) -> None:
        """Kill the child and close its pipes; the next run starts a fresh one."""
        if self.process is not None:
            if self.process.poll() is None:
                self.process.kill()
            self.process.wait()
            for fd in (self.read_fd, self.write_fd):
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.process = None
        self.ready = False

    def close(self) -> None:
        """Let an idle child finish (it frees its FMUs and their folders), else kill it."""
        if self.process is not None and self.process.poll() is None and not self.inflight:
            try:
                _send(self.write_fd, None)
                self.process.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self.kill()

    def ensure_started(self) -> None:
        """Start the child if needed and wait until it is ready.

        Raises
        ------
        GpiCosimError
            If three children in a row fail to start.
        """
        for attempt in range(3):
            if self.process is None:
                self._start()
            if self.ready:
                return
            kind, message = self._wait(_STARTUP_TIMEOUT)
            if kind == "message" and message[0] == "ready":
                self.ready = True
                return
            self.kill()
            if attempt == 2:
                raise GpiCosimError(f"{self.context.source}: a sweep worker process failed to "
                                    f"start ({message or 'no answer'}); run with --serial "
                                    "to see the error")

    def submit(self, run: dict) -> None:
        """Queue ``run`` in the child (which reads it when it is done with the previous)."""
        self.ensure_started()
        if not self.inflight:
            self.head_started = time.monotonic()
        self.inflight.append(run)
        try:
            _send(self.write_fd, run)
        except OSError:
            pass  # the child is dead: collect() reports it

    def collect(self) -> dict:
        """The row of the oldest submitted run: its result, or ``failed``/``timeout``.

        After a crash or a timeout the child is killed; the runs queued behind the
        failed one stay in :attr:`unsent`, to be submitted to a fresh child.
        """
        run = self.inflight[0]
        timeout = self.context.timeout
        left = None if timeout is None else max(0.0, self.head_started + timeout -
                                                time.monotonic())
        kind, message = self._wait(left)
        if kind == "message":
            self.inflight.popleft()
            self.head_started = time.monotonic()
            return message[1]
        self.inflight.popleft()
        self.unsent = list(self.inflight)
        self.inflight.clear()
        self.kill()
        if kind == "timeout":
            return failure_row(run, "timeout", f"the run took longer than {timeout:g} s and "
                               "its worker was killed; raise --timeout if it is only slow")
        return failure_row(run, "failed", message)

    def run(self, run: dict) -> dict:
        """Execute ``run`` in the child and return its row, or a failure row."""
        self.submit(run)
        return self.collect()


# --- executors -------------------------------------------------------------------------

def _serial(context: RunContext, runs: list[dict], on_row) -> None:
    plants = PlantCache()
    base = load_scenario(context.data, name=context.name,
                         folder=context.folder and Path(context.folder))
    try:
        for run in runs:
            on_row(execute_run(context, run, plants, base))
    finally:
        plants.close()


def _processes(context: RunContext, runs: list[dict], on_row, workers: int,
               depth: int = 2) -> None:
    """One thread per child; each keeps ``depth`` runs queued in its child's pipe, so
    the child never waits for this process between runs."""
    todo: queue.SimpleQueue = queue.SimpleQueue()
    for run in runs:
        todo.put(run)
    results: queue.SimpleQueue = queue.SimpleQueue()
    stopping = threading.Event()
    children = [WorkerProcess(context) for _ in range(max(1, min(workers, len(runs))))]

    def drive(child: WorkerProcess) -> None:
        try:
            while not stopping.is_set():
                resend, child.unsent = child.unsent, []
                for run in resend:
                    child.submit(run)
                while len(child.inflight) < depth:
                    try:
                        child.submit(todo.get_nowait())
                    except queue.Empty:
                        break
                if not child.inflight:
                    # Close it from this thread: the child's parent-death signal fires
                    # when the thread that started it ends.
                    child.close()
                    return
                results.put(("row", child.collect()))
        except BaseException as error:  # noqa: BLE001 - handed to the main thread
            results.put(("error", error))

    threads = [threading.Thread(target=drive, args=(c,), daemon=True, name="gpi-sweep")
               for c in children]
    for thread in threads:
        thread.start()
    finished = False
    try:
        for _ in range(len(runs)):
            kind, value = results.get()
            if kind == "error":
                raise value
            on_row(value)
        finished = True
    finally:
        if finished:  # each thread closes its idle child and ends
            for thread in threads:
                thread.join(timeout=15)
        stopping.set()
        for child in children:
            child.kill()
        for thread in threads:
            thread.join(timeout=10)
        for child in children:  # a thread may have started one while we were stopping
            child.kill()


_DASK_CHILDREN: dict = {}
_DASK_LOCK = threading.Lock()


def dask_task(context: RunContext, run: dict) -> dict:
    """A Dask task: execute ``run`` in this Dask worker thread's isolated child process."""
    key = (threading.get_ident(), context.digest)
    with _DASK_LOCK:
        child = _DASK_CHILDREN.get(key)
        if child is None:
            for other in [k for k in _DASK_CHILDREN if k[0] == key[0]]:
                _DASK_CHILDREN.pop(other).kill()  # a previous sweep's child
            child = _DASK_CHILDREN[key] = WorkerProcess(context)
    return child.run(run)


@contextlib.contextmanager
def dask_client(scheduler: str | None, local_workers: int | None):
    """A Dask client: of the scheduler at ``scheduler``, or of a LocalCluster of
    ``local_workers`` workers on 127.0.0.1 (closed on exit).

    Raises
    ------
    GpiCosimError
        If distributed is missing, the address is malformed, the scheduler cannot be
        reached or the LocalCluster cannot start: one line.
    """
    if scheduler is not None:
        check_scheduler(scheduler)
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise GpiCosimError("the Dask executor needs dask[distributed]: pip install "
                            "'dask[distributed]'") from None
    cluster = None
    try:
        if scheduler is None:
            try:
                cluster = LocalCluster(n_workers=local_workers, threads_per_worker=1,
                                       processes=True, host="127.0.0.1",
                                       dashboard_address=None)
                client = Client(cluster)
            except Exception as error:  # noqa: BLE001 - any start-up failure is one line
                raise GpiCosimError(f"cannot start a Dask LocalCluster of {local_workers} "
                                    f"workers ({_one_line(error)}); check --dask-local, or "
                                    "run without Dask") from None
        else:
            try:
                client = Client(scheduler, timeout=_SCHEDULER_TIMEOUT)
            except Exception as error:  # noqa: BLE001 - OSError, TimeoutError, ValueError…
                raise GpiCosimError(f"cannot reach the Dask scheduler at {scheduler} "
                                    f"({_one_line(error)}); check --scheduler") from None
        with client:
            yield client
    finally:
        if cluster is not None:
            cluster.close()


def _dask(context: RunContext, runs: list[dict], on_row, client) -> None:
    from distributed import as_completed

    futures = {client.submit(dask_task, context, run, pure=False,
                             key=f"gpi-cosim-run-{run['run_id']}-{context.digest[:8]}"):
               run for run in runs}
    try:
        for future in as_completed(futures):
            try:
                row = future.result()
            except Exception as error:  # noqa: BLE001 - e.g. a lost Dask worker
                row = failure_row(futures[future], "failed", f"the Dask task failed: "
                                  f"{_one_line(error)}")
            on_row(row)
    finally:
        client.cancel(list(futures))


# --- the sweep -------------------------------------------------------------------------

@dataclass(frozen=True)
class SweepOptions:
    """How to run a sweep.

    Attributes
    ----------
    executor : {"processes", "serial", "dask"}
    workers : int or None
        Child processes for ``processes`` (default: usable cores).
    scheduler : str or None
        Dask scheduler address, e.g. ``tcp://10.0.0.5:8786``.
    dask_local : int or None
        Workers of a LocalCluster started on 127.0.0.1 when no scheduler is given.
    timeout : float or None
        Seconds per run before it is killed as ``timeout`` (isolated executors).
    save_traces : bool
        Write ``DIR/traces/<run_id>.parquet`` for each run.
    progress : bool
        Show a tqdm bar on stderr.
    """

    executor: str = "processes"
    workers: int | None = None
    scheduler: str | None = None
    dask_local: int | None = None
    timeout: float | None = DEFAULT_TIMEOUT
    save_traces: bool = False
    progress: bool = True


@dataclass(frozen=True)
class SweepSummary:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out : Path
    total : int
        Runs in the sweep.
    resumed : int
        Runs already in the store at the start.
    ran : int
        Runs executed now.
    counts : dict of str to int
        Rows per status in the final table.
    wall_time : float
        [s] for the runs executed now, start-up included.
    """

    out: Path
    total: int
    resumed: int
    ran: int
    counts: dict
    wall_time: float


def check_scheduler(address: str, flag: str = "--scheduler") -> str:
    """Refuse a Dask scheduler address not of the form ``tcp://HOST:PORT`` or ``HOST:PORT``.

    Raises
    ------
    GpiCosimError
        One line naming ``flag`` and the expected form.
    """
    match = _ADDRESS.fullmatch(address) if isinstance(address, str) else None
    if match is None or not 0 < int(match.group(2)) < 65536:
        raise GpiCosimError(f"{flag}: {address!r} is not a Dask scheduler address; write "
                            "tcp://HOST:PORT or HOST:PORT, e.g. tcp://10.0.0.5:8786")
    return address


def check_timeout(timeout: float | None, flag: str = "--timeout") -> None:
    """Refuse a per-run timeout that is not a finite number of seconds in (0, 1e6].

    Raises
    ------
    GpiCosimError
        One line naming ``flag``.
    """
    if timeout is None:
        return
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or \
            not math.isfinite(timeout) or not 0 < timeout <= MAX_TIMEOUT:
        raise GpiCosimError(f"{flag} must be a finite number of seconds > 0 and <= "
                            f"{MAX_TIMEOUT:.0f}, got {timeout!r}")


def check_options(options: SweepOptions) -> None:
    """Refuse bad :class:`SweepOptions` before anything is written.

    Raises
    ------
    GpiCosimError
        One line naming the option.
    """
    if options.executor not in ("processes", "serial", "dask"):
        raise GpiCosimError(f"unknown executor {options.executor!r}; use processes, serial "
                            "or dask")
    for name in ("workers", "dask_local"):
        value = getattr(options, name)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                  or value < 1):
            raise GpiCosimError(f"{name} must be an integer >= 1, got {value!r}")
    check_timeout(options.timeout, "timeout")
    if options.scheduler is not None:
        check_scheduler(options.scheduler, "scheduler")


def usable_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_sweep(plan: SweepPlan | Scenario | str | Path, out: str | Path,
              options: SweepOptions = SweepOptions()) -> SweepSummary:
    """Run the missing runs of a sweep into the result store at ``out``.

    Parameters
    ----------
    plan : SweepPlan, Scenario or path
        The sweep (expanded and validated here when not a plan).
    out : path
        The store folder (created). A store of the same sweep is resumed.
    options : SweepOptions

    Returns
    -------
    SweepSummary

    Raises
    ------
    ScenarioError
        If ``out`` holds the store of a different scenario or FMU, or a corrupt store.
    FmuError
        If a run's FMU cannot be opened or lacks a variable the run needs (checked by
        :func:`check_plan` before anything is written).
    GpiCosimError
        For bad options or ``out``, or if worker processes cannot start or the Dask
        scheduler cannot be reached. A store created by this call and still empty when
        it fails is removed again.
    """
    if not isinstance(plan, SweepPlan):
        plan = plan_sweep(plan)
    check_options(options)
    out = check_out(out)
    manifest = build_manifest(plan, check_plan(plan))
    with contextlib.ExitStack() as resources:
        # Connect to the scheduler (or start the cluster) before the store exists, so a
        # failure leaves nothing behind.
        client = resources.enter_context(dask_client(
            options.scheduler, options.dask_local or usable_cores())) \
            if options.executor == "dask" else None
        store = ResultStore.open(out, manifest, plan.keys, plan.column_types)
        started = time.perf_counter()
        try:
            missing = [{"run_id": r.run_id, "values": r.values} for r in plan.runs
                       if store.needs_run(r.run_id)]
            resumed = len(plan.runs) - len(missing)
            context = RunContext(data=_base_data(plan.scenario), name=plan.scenario.name,
                                 source=plan.scenario.source,
                                 folder=str(plan.scenario.folder) if plan.scenario.folder
                                 else None,
                                 traces_dir=str((out / "traces").resolve())
                                 if options.save_traces else None,
                                 timeout=options.timeout)
            bar = None
            if options.progress and missing:
                from tqdm import tqdm

                tqdm.monitor_interval = 0
                bar = tqdm(total=len(plan.runs), initial=resumed, unit="run",
                           file=sys.stderr, desc=plan.scenario.name, dynamic_ncols=True,
                           smoothing=0.1)

            def on_row(row: dict) -> None:
                store.append(row)
                if bar is not None:
                    bar.update(1)

            try:
                if not missing:
                    pass
                elif options.executor == "serial":
                    _serial(context, missing, on_row)
                elif options.executor == "dask":
                    _dask(context, missing, on_row, client)
                else:
                    _processes(context, missing, on_row, options.workers or usable_cores())
            except BaseException:
                if bar is not None:  # erase the bar: the error is the last line
                    bar.leave = False
                raise
            finally:
                if bar is not None:
                    bar.close()
            wall = time.perf_counter() - started
            table = store.compact(complete=True)
        except BaseException:
            if not store.discard_if_empty():  # a store made now and still empty goes
                try:
                    store.compact()  # keep what finished, even on Ctrl-C
                except Exception:  # noqa: BLE001 - the journal keeps the rows anyway
                    pass
            raise
        finally:
            store.close()
    counts = {status: int((table["status"] == status).sum()) for status in STATUSES}
    return SweepSummary(out=out, total=len(plan.runs), resumed=resumed, ran=len(missing),
                        counts=counts, wall_time=wall)


# --- the command line ------------------------------------------------------------------

def _format_values(values: dict) -> str:
    return ", ".join(f"{k} = {canonical_json(v)}" for k, v in values.items())


def run_sweep_command(args) -> int:
    """``gpi-cosim sweep SCENARIO``: see :mod:`gpi_cosim.cli`."""
    chosen = [flag for flag, on in (("--serial", args.serial), ("--scheduler", args.scheduler),
                                    ("--dask-local", args.dask_local is not None),
                                    ("--workers", args.workers is not None)) if on]
    if len(chosen) > 1:
        raise GpiCosimError(f"choose one executor: {' and '.join(chosen)} exclude each other")
    if args.workers is not None and args.workers < 1:
        raise GpiCosimError(f"--workers must be >= 1, got {args.workers}")
    if args.dask_local is not None and args.dask_local < 1:
        raise GpiCosimError(f"--dask-local must be >= 1, got {args.dask_local}")
    check_timeout(args.timeout, "--timeout")
    if args.scheduler is not None:
        check_scheduler(args.scheduler, "--scheduler")
    if args.out:
        check_out(args.out)
    plan = plan_sweep(args.scenario)
    if args.dry_run:
        check_plan(plan)
        shown = 10
        print(f"{plan.scenario.name}: {len(plan.runs)} runs ({plan.shape})")
        for run in plan.runs[:shown]:
            print(f"  {run.run_id}  {_format_values(run.values)}")
        if len(plan.runs) > shown:
            print(f"  … and {len(plan.runs) - shown} more")
        return 0
    executor = "serial" if args.serial else "dask" if (args.scheduler or args.dask_local) \
        else "processes"
    options = SweepOptions(executor=executor, workers=args.workers, scheduler=args.scheduler,
                           dask_local=args.dask_local,
                           timeout=args.timeout if args.timeout is not None else DEFAULT_TIMEOUT,
                           save_traces=args.save_traces)
    out = Path(args.out) if args.out else Path("results") / plan.scenario.name
    summary = run_sweep(plan, out, options)
    counts = ", ".join(f"{n} {status}" for status, n in summary.counts.items() if n)
    resumed = f", {summary.resumed} resumed from the store" if summary.resumed else ""
    print(f"{plan.scenario.name}: {summary.total} runs ({counts}); ran {summary.ran} in "
          f"{summary.wall_time:.1f} s{resumed} -> {out}/runs.parquet")
    if args.report:
        from .report import build_report

        print(f"report: {build_report(out)}")
    return 0
