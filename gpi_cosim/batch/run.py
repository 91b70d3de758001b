"""One run of a sweep, wherever it executes: its request, its row, its worker's program.

Whatever the executor, a run is a :class:`RunRequest` (its id, its swept values and its
index in the plan, or its scenario) executed by :func:`execute_run` against the
worker's :class:`PlantCache`, so the rows are identical. The plan travels once, in the
:class:`RunContext` of its runs (:attr:`RunContext.plan`, its
:class:`~gpi_cosim.batch.runs.PartMemo` without its memo), and each process that
executes a run builds its scenario from it (:func:`run_scenario`): a request is a few
dozen bytes, and the planning process, which a pool's workers wait for, does not build
nor pickle a scenario per run. This module also holds
:func:`check_plan` (every run against its FMU, before anything runs) and
:func:`serve`, the program of an isolated worker process
(:class:`gpi_cosim.batch.isolation.Child` entry ``gpi_cosim.batch.run:serve``).

Imports: errors, config, fmi, sim, system.master (on first use), batch.isolation,
batch.plan, batch.store.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import os
import pickle
import sys
import time
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from gpi_cosim.batch.isolation import DEFAULT_TIMEOUT
from gpi_cosim.batch.plan import SweepPlan, run_error
from gpi_cosim.batch.store import WRITE_ERROR, Status, canonical_json, result_row
from gpi_cosim.config.load import PlantSpec, Scenario
from gpi_cosim.errors import FmuError, GpiCosimError, one_line

if TYPE_CHECKING:
    from gpi_cosim.batch.runs import PartMemo

#: The :class:`~gpi_cosim.batch.isolation.Child` entry of a worker process.
WORKER_ENTRY = "gpi_cosim.batch.run:serve"


@dataclass(frozen=True)
class RunContext:
    """What every worker needs to execute the runs of one sweep (picklable, small).

    Attributes
    ----------
    name, source : str
        The sweep's scenario name and file (or ``"<dict>"``).
    folder : str or None
        The scenario's folder: a worker appends it to ``sys.path``, as loading the
        scenario did, so that a user's ``module:Class`` nominal model beside the
        scenario file unpickles there.
    scenario_sha256 : str
        Of the base scenario (tells sweeps apart in Dask's task keys).
    warm_up : PlantSpec or None
        The plant a worker opens before it says it is ready.
    traces_dir : str or None
        Folder for ``<run_id>.parquet`` traces, or None.
    timeout : float or None
        Seconds a run may take in an isolated worker.
    plan : bytes or None
        The pickled :class:`~gpi_cosim.batch.runs.PartMemo` of the plan (its base
        scenario and runs, not its memo), from which a request of a run's index is built
        (:func:`run_scenario`); None where every request carries its scenario (Dask).
    plan_sha256 : str
        Of ``plan`` (tells the plans apart; a process keeps a few by it).
    user_code : bool
        Whether a run executes code that is not ours
        (:func:`~gpi_cosim.sim.loop.runs_user_code`): the ``auto`` executor then runs
        every run in a worker process, where a crash or a hang is that run's alone.
    """

    name: str
    source: str
    folder: str | None
    scenario_sha256: str = ""
    warm_up: PlantSpec | None = None
    traces_dir: str | None = None
    timeout: float | None = DEFAULT_TIMEOUT
    plan: bytes | None = field(default=None, repr=False, compare=False)
    plan_sha256: str = ""
    user_code: bool = False

    @property
    def digest(self) -> str:
        """The sha256 of what tells this sweep's runs apart from another's (hex)."""
        return hashlib.sha256(canonical_json([self.scenario_sha256, self.name, self.folder,
                                              self.traces_dir, self.timeout,
                                              self.plan_sha256]).encode()).hexdigest()

    @classmethod
    def of_plan(cls, memo: PartMemo, **fields) -> RunContext:
        """The context of a plan's runs, ``memo`` its :class:`~gpi_cosim.batch.runs.PartMemo`
        (pickled into :attr:`plan`, and remembered in this process, whose runs then
        share its memo)."""
        plan = pickle.dumps(memo, pickle.HIGHEST_PROTOCOL)
        context = cls(**fields, plan=plan, plan_sha256=hashlib.sha256(plan).hexdigest())
        _remember(context.plan_sha256, memo)
        return context

    def without_plan(self) -> RunContext:
        """This context for requests that carry their scenario (a Dask task's)."""
        return replace(self, plan=None, plan_sha256="")


#: The plans whose runs this process builds, by :attr:`RunContext.plan_sha256`, the
#: latest last: a tune's designs come one after the other.
_PLANS: dict[str, PartMemo] = {}
_PLANS_KEPT = 4


def _remember(key: str, memo: PartMemo) -> PartMemo:
    _PLANS.pop(key, None)
    _PLANS[key] = memo
    while len(_PLANS) > _PLANS_KEPT:
        del _PLANS[next(iter(_PLANS))]
    return memo


def run_scenario(context: RunContext, request: RunRequest) -> Scenario:
    """The scenario of a request: its own, or that of its run in the context's plan.

    Raises
    ------
    GpiCosimError
        If the context has no plan, or the run's scenario does not build (a plan that
        validated builds every run).
    """
    if request.scenario is not None:
        return request.opened().scenario
    if not context.plan:
        raise GpiCosimError(f"run {request.run_id} has neither its scenario nor a plan")
    return _plan_of(context).scenario_of(request.index)


def _plan_of(context: RunContext) -> PartMemo:
    """The plan of a context's runs, unpickled once per process (the latest few kept)."""
    memo = _PLANS.get(context.plan_sha256)
    if memo is None:
        memo = _remember(context.plan_sha256, pickle.loads(context.plan))
    return memo


@dataclass(frozen=True)
class RunRequest:
    """One run as a worker receives it.

    Attributes
    ----------
    run_id : str
    values : dict
        Dotted key -> value, as planned.
    scenario : Scenario or bytes or None
        The run's validated scenario, or its pickle (:meth:`sealed`) for a host that
        may not import a user's nominal model, such as a Dask worker; None for a run
        that the executing process builds from its plan (:func:`run_scenario`).
    index : int or None
        The run's index in its plan (``plan.runs``).
    """

    run_id: str
    values: dict
    scenario: Scenario | bytes | None = None
    index: int | None = None

    def __reduce__(self):
        # its fields as the constructor's arguments: a fifth of a dataclass's pickle,
        # and every request crosses a pipe
        return type(self), tuple(self.__dict__.values())

    @classmethod
    def planned(cls, run_id: str, values: dict, index: int) -> RunRequest:
        """The request of run ``index`` of a plan, built where it executes."""
        return cls(run_id, values, index=index)

    def resolved(self, context: RunContext) -> RunRequest:
        """This request with its scenario (:func:`run_scenario`)."""
        if self.scenario is not None:
            return self
        return replace(self, scenario=run_scenario(context, self))

    def sealed(self) -> RunRequest:
        """This request with its scenario pickled (it must have one: :meth:`resolved`)."""
        if isinstance(self.scenario, bytes):
            return self
        return replace(self, scenario=pickle.dumps(self.scenario, pickle.HIGHEST_PROTOCOL))

    def opened(self) -> RunRequest:
        """This request with its scenario unpickled."""
        if not isinstance(self.scenario, bytes):
            return self
        return replace(self, scenario=pickle.loads(self.scenario))


def failure_row(request: RunRequest, status: Status, error: str) -> dict:
    """The row of a run that produced no result (``failed`` or ``timeout``)."""
    row = result_row(request.run_id, request.values, status, error=error)
    row["_wall_time"] = None
    return row


class PlantCache:
    """The open plants of one worker, by :meth:`key`; each FMU extracted once."""

    def __init__(self):
        self.plants: dict = {}
        self.paths: dict = {}
        self._last: tuple = (None, None)  # (spec, its key): a sweep's runs share one spec

    def path(self, spec: PlantSpec) -> Path:
        """The FMU file of a plant (a built-in one is built or found in the cache)."""
        if spec.fmu is not None:
            return Path(spec.fmu)
        key = (spec.model, spec.fmi_version)
        if key not in self.paths:
            from gpi_cosim.fmi.build import fmu_path

            self.paths[key] = fmu_path(spec.model, spec.fmi_version)
        return self.paths[key]

    def key(self, spec: PlantSpec) -> tuple:
        """(FMU file, interface, tolerance, unpacked-size limit), and for a system its
        description and coupling: plants with the same key are shared."""
        if spec.system is not None:
            return ("system", repr(spec.system), spec.interface, spec.tolerance,
                    spec.max_unpacked_size, spec.coupling, spec.fmi_version)
        return str(self.path(spec)), spec.interface, spec.tolerance, spec.max_unpacked_size

    def files(self, spec: PlantSpec) -> list[Path]:
        """The FMU files of a plant: its own, or each component's of a system."""
        if spec.system is None:
            return [self.path(spec)]
        from gpi_cosim.system.master import component_fmu

        return [component_fmu(c, spec.fmi_version) for c in spec.system.components]

    def get(self, spec: PlantSpec, source: str | None = None):
        """``(key, plant)``: the open plant for ``spec``, opened on first use.

        ``source`` (the scenario's file) is named by the error of a ``plant.fmu`` that
        cannot be opened, as :func:`gpi_cosim.sim.loop.open_plant` does.
        """
        from gpi_cosim.fmi.plant import Plant

        last, key = self._last
        if spec is not last:
            key = self.key(spec)
            self._last = spec, key
        if key not in self.plants:
            if spec.system is not None:
                from gpi_cosim.system.master import SystemPlant

                self.plants[key] = SystemPlant(spec.system, spec.interface, spec.tolerance,
                                               spec.max_unpacked_size, spec.coupling,
                                               spec.fmi_version)
            else:
                try:
                    self.plants[key] = Plant(key[0], interface=key[1], tolerance=key[2],
                                             max_unpacked_size=key[3])
                except FmuError as error:
                    if source is None or spec.fmu is None:
                        raise
                    raise error.within(source, "plant.fmu") from error
        return key, self.plants[key]

    def adopt(self, other: PlantCache) -> None:
        """Take ``other``'s open plants (those this cache has not opened itself), which
        ``other`` no longer holds: the plants a command's checks opened, run on after."""
        for key, plant in other.plants.items():
            if key in self.plants:
                _close_quietly(plant)
            else:
                self.plants[key] = plant
        self.paths = other.paths | self.paths
        other.plants, other._last = {}, (None, None)

    def discard(self, key) -> None:
        plant = self.plants.pop(key, None)
        if plant is not None:
            _close_quietly(plant)

    def close(self) -> None:
        for key in list(self.plants):
            self.discard(key)


def _close_quietly(plant) -> None:
    """Close a plant: a broken instance must not stop the sweep nor hide the real error."""
    try:
        plant.close()
    except Exception:  # noqa: BLE001
        pass


def check_plan(plan: SweepPlan, plants: PlantCache | None = None) -> list[Path]:
    """Check every planned run against its FMU, in this process, without simulating.

    The first run of each distinct plant and perturbations
    (:meth:`~gpi_cosim.batch.plan.SweepPlan.check_runs`; the other runs share its checks)
    goes through :func:`gpi_cosim.sim.loop.check_perturbations` (loop variables, units,
    disturbance input, event and plant parameters) and
    :func:`gpi_cosim.sim.native.prepare` (``simulation.engine``: the loop in C built once
    here, or refused), each distinct :meth:`PlantCache.key` opened once.

    Parameters
    ----------
    plan : SweepPlan
    plants : PlantCache, optional
        Where the plants are opened and left open (a session's, whose runs then reuse
        them); without one they are opened here and closed again.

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
    from gpi_cosim.sim.loop import check_once
    from gpi_cosim.sim.native import prepare

    base = plan.scenario
    cache = plants if plants is not None else PlantCache()
    files: set[Path] = set()
    prepared = None  # the plant, controller and engine prepared last
    try:
        for index, run in plan.check_runs():  # one run per distinct plant and perturbations
            try:
                scenario = plan.scenario_of(index)
                key, plant = cache.get(scenario.plant, scenario.source)
                files.update(cache.files(scenario.plant))
                check_once(plant, scenario)  # a tune's designs: the same checks, once
                this = (key, scenario.controller, scenario.simulation.engine)
                if prepared is None or prepared[0] != this[0] or \
                        any(a is not b for a, b in zip(prepared[1:], this[1:], strict=True)):
                    prepare(plant, scenario)  # Monte Carlo draws of a jump share it
                    prepared = this
            except GpiCosimError as error:
                raise run_error(base, run, error) from error
            except Exception as error:  # noqa: BLE001 - an FMU misbehaving in an odd way
                odd = FmuError(f"the plant cannot be opened or checked ({one_line(error)})",
                               fix="run `gpi-cosim check` on the scenario")
                raise run_error(base, run, odd) from None
    finally:
        if plants is None:
            cache.close()
    return sorted(files)


def write_trace(folder: Path, run_id: str, write) -> str | None:
    """Write a run's trace as ``folder/<run_id>.parquet``: ``write(path)`` writes it to a
    partial file, renamed when whole.

    Returns
    -------
    str or None
        None, or why the trace could not be written (a full disk), its partial file
        removed: the run is then not stored (:meth:`ResultStore.append` stops the sweep),
        so a resumed sweep runs it again and writes its trace.
    """
    partial = folder / f".{run_id}.{os.getpid()}.partial"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write(partial)
        os.replace(partial, folder / f"{run_id}.parquet")
    except OSError as error:
        with contextlib.suppress(OSError):
            partial.unlink(missing_ok=True)
        return f"cannot write traces/{run_id}.parquet ({error.strerror or one_line(error)})"
    return None


def _save_trace(context: RunContext, run_id: str, result) -> str | None:
    """:func:`write_trace` of ``result``'s trace, its units as field metadata."""
    import pyarrow.parquet as pq

    return write_trace(Path(context.traces_dir), run_id,
                       lambda partial: pq.write_table(result.to_arrow(), partial))


def execute_run(context: RunContext, request: RunRequest, plants: PlantCache,
                controller=None) -> dict:
    """Execute one run and return its row.

    Parameters
    ----------
    context : RunContext
    request : RunRequest
        With its scenario opened, or its plan's index (:func:`run_scenario`).
    plants : PlantCache
        The worker's open plants; reused (reset) across runs.
    controller : Controller, optional
        The scenario's controller, built already (:class:`Inbox`); built here if omitted.

    Returns
    -------
    dict
        :func:`~gpi_cosim.batch.store.result_row` plus ``_wall_time`` [s] (not stored in
        runs.parquet), ``_worker`` (the process id) and ``_plant_dir`` (where the FMU
        was extracted) for the journal. A :class:`GpiCosimError` or other exception
        inside the run becomes status ``failed`` with its one-line message.
    """
    from gpi_cosim.sim.loop import simulate

    started = time.perf_counter()
    key = None
    try:
        scenario = run_scenario(context, request)
        key, plant = plants.get(scenario.plant)
        result = simulate(scenario, plant, controller)
    except Exception as error:  # noqa: BLE001 - every failure is recorded, none stops the sweep
        if key is not None:
            plants.discard(key)
        row = failure_row(request, Status.FAILED, one_line(error))
        row["_wall_time"] = time.perf_counter() - started
        return row
    metrics = result.metrics
    row = result_row(request.run_id, request.values, Status(metrics["status"]), metrics=metrics,
                     error=None if result.verdict is None else result.verdict.reason,
                     diverged_at=metrics.get("diverged_at"))
    if context.traces_dir:
        problem = _save_trace(context, request.run_id, result)
        if problem is not None:
            row[WRITE_ERROR] = problem
    row["_wall_time"] = time.perf_counter() - started
    row["_worker"] = os.getpid()
    row["_plant_dir"] = str(plant.unzip_dir)
    return row


def serve(channel, context: RunContext) -> None:
    """The program of an isolated worker: ``("ready", pid)``, then one row per request.

    Answers each :class:`RunRequest` read from ``channel`` with ``("done", row)`` until
    the parent closes the pipe, then closes its plants (freeing their extraction
    folders). A :class:`RunContext` read instead (the next plan of the same session, such
    as a tune's next design) replaces the context of the requests after it; the plants
    stay open. Plants and imports are warmed up before "ready", so that they do not
    count against the first run's timeout.
    """
    import gpi_cosim.sim.loop  # noqa: F401 - warm up

    plants = PlantCache()
    _enter(context, plants)
    gc.freeze()  # what is loaded now lives as long as the worker: no collection walks it
    channel.send(("ready", os.getpid()))
    inbox = Inbox(channel)
    try:
        while (request := inbox.take(context)) is not None:
            if isinstance(request, RunContext):
                context = request
                _enter(context, plants)
                continue
            try:
                opened = request.opened()
            except Exception as error:  # noqa: BLE001 - e.g. the user's model is missing here
                channel.send(("done", failure_row(request, Status.FAILED, one_line(error))))
                continue
            channel.send(("done", execute_run(context, opened, plants,
                                              inbox.controllers.pop(request.run_id, None))))
    finally:
        plants.close()


#: The most messages a worker reads ahead of the run it executes (:class:`Inbox`).
AHEAD = 64


class Inbox:
    """What a worker has read from its pipe and not yet handled, oldest first.

    Each :meth:`take` reads every message already in the pipe, then builds together
    the scenarios (and, for a built-in model, the controllers) of the runs queued
    behind the one it hands out: one after the other their code is warm in the caches,
    where each built alone after a loop would run cold. Only the runs that their plan
    makes from a template already built
    (:meth:`~gpi_cosim.batch.runs.PartMemo.template_built`: arithmetic on checked
    numbers) are built ahead, so that no user code runs before its own run's turn and a
    hang or a crash is still that run's; the others are built when they execute.

    Attributes
    ----------
    controllers : dict
        The controllers built ahead, by run id, until their run takes them (cleared at
        each new plan: the runs of a plan are all taken before the next plan's context).
    """

    def __init__(self, channel):
        self.channel = channel
        self.queued: deque = deque()
        self.seen = 0  # the queued messages, from the oldest, looked at to build ahead
        self.controllers: dict = {}
        self.ended = False  # the parent closed the pipe

    def take(self, context: RunContext) -> RunRequest | RunContext | None:
        """The next message (``context`` is the one in force), or None at the end."""
        if not self.queued and not self._read():
            return None
        while len(self.queued) < AHEAD and not self.ended and self.channel.ready(0.0):
            self._read()
        message = self.queued.popleft()
        self.seen = max(0, self.seen - 1)
        if isinstance(message, RunContext):
            self.controllers.clear()
        elif context.plan:
            self._build_ahead(context)
        return message

    def _read(self) -> bool:
        """Queue the pipe's next message (waiting for it); False at the end."""
        if not self.ended:
            message = self.channel.receive()
            if message is not None:
                self.queued.append(message)
                return True
            self.ended = True
        return False

    def _build_ahead(self, context: RunContext) -> None:
        from gpi_cosim.sim.loop import build_controller, built_in_model

        memo = _plan_of(context)
        while self.seen < len(self.queued):  # each message once, in order
            i, request = self.seen, self.queued[self.seen]
            if isinstance(request, RunContext):
                return  # the runs behind it are another plan's: looked at under it
            built = memo.template_built(request.index) if request.scenario is None else None
            if built is False:
                return  # the first run of its template to execute here builds it
            self.seen += 1
            if built:
                try:
                    scenario = memo.scenario_of(request.index)
                    if built_in_model(scenario):
                        self.controllers[request.run_id] = build_controller(scenario)
                except Exception:  # noqa: BLE001 - its run builds it again and says why
                    continue
                self.queued[i] = replace(request, scenario=scenario)


def _enter(context: RunContext, plants: PlantCache) -> None:
    """Make a worker ready for ``context``'s runs: the scenario's folder on ``sys.path``
    (a user's model module beside it), its plant open."""
    if context.folder and context.folder not in sys.path:
        sys.path.append(context.folder)
    try:
        if context.warm_up is not None:
            plants.get(context.warm_up)
    except Exception:  # noqa: BLE001 - the first run that needs this plant reports it
        pass
