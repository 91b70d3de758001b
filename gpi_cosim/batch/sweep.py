"""Batch runs of one scenario: :func:`run_sweep` runs a ``[sweep]`` into its result store.

The ``[sweep]`` table
---------------------
A sweep varies dotted scenario keys through three optional parts, combined as a
Cartesian product (grid axes × zip groups × Monte Carlo draws)::

    [sweep.grid]                        # every combination; the last key varies fastest
    "controller.sample_period" = [0.001, 0.01, 0.05]
    [sweep.zip.plant]                   # a named group of keys that vary together
    "plant.model" = ["SingleLinkManipulator", "InertiaWheelPendulum"]
    "simulation.stop_time" = [2.0, 4.0]
    [sweep.random]                      # Monte Carlo: n draws of every key, seeded
    n = 20
    seed = 1
    [sweep.random.draws]
    "events[0].factor" = { uniform = [0.5, 2.0] }   # also normal, log_uniform

:mod:`gpi_cosim.batch.plan` holds the whole grammar, the expansion and the run ids;
:mod:`gpi_cosim.batch.executors` the executors (``serial``, ``processes``, ``dask``);
:mod:`gpi_cosim.batch.run` what every executor executes (so the rows are identical).

The result store (see :mod:`gpi_cosim.batch.store`)
---------------------------------------------------
``DIR/runs.parquet`` (one row per run: ``run_id``, one column per swept key, the
metrics, ``status``, ``error``, ``diverged_at``), ``DIR/manifest.json`` and, with
``save_traces``, ``DIR/traces/<run_id>.parquet``. Rows are journalled as runs finish,
and running the same sweep again runs only the missing ones (and those that timed
out, which a larger ``--timeout`` may let finish, or whose worker was killed from
outside; with ``retry_failed`` the failed ones too). Ctrl-C and SIGTERM keep the
finished runs.

This module owns :class:`SweepOptions`, :class:`SweepSummary`, :class:`SweepSession`
(one executor session for every plan of a command: a tune's designs share its workers
and their open plants) and :func:`run_sweep` (one plan in its own session), and
re-exports the names that lived here before the split.

Imports: errors, config.load, batch.executors, batch.isolation, batch.plan, batch.run,
batch.store, batch.child_calls.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from gpi_cosim.batch.counts import usable_cores  # noqa: F401 - re-exported
from gpi_cosim.batch.dask_cluster import check_scheduler  # noqa: F401 - re-exported
from gpi_cosim.batch.executors import DEFAULT_EXECUTOR, EXECUTORS, Executor  # noqa: F401
from gpi_cosim.batch.isolation import MAX_TIMEOUT, check_timeout  # noqa: F401 - re-exported
from gpi_cosim.batch.plan import (  # noqa: F401 - re-exported
    Run,
    SweepPlan,
    plan_sweep,
    run_id,
    scenario_argument,
    scenario_for,
)
from gpi_cosim.batch.pool import WorkerProcess  # noqa: F401 - re-exported
from gpi_cosim.batch.run import (  # noqa: F401 - re-exported
    DEFAULT_TIMEOUT,
    PlantCache,
    RunContext,
    RunRequest,
    check_plan,
    execute_run,
    failure_row,
)
from gpi_cosim.batch.store import (
    RETRIED,
    ResultStore,
    Status,
    build_manifest,
    check_out,
    scenario_sha256,
)
from gpi_cosim.config.load import Scenario
from gpi_cosim.errors import GpiCosimError, argument_error

#: The stored status strings, in the order of :attr:`SweepSummary.counts`.
STATUSES = tuple(status.value for status in Status)


@dataclass(frozen=True)
class SweepOptions:
    """How to run a sweep.

    Attributes
    ----------
    executor : str
        A name of :data:`~gpi_cosim.batch.executors.EXECUTORS`: ``"auto"``,
        ``"serial"``, ``"threads"``, ``"processes"`` or ``"dask"``.
    workers : int or None
        Child processes for ``processes`` (default: usable cores).
    threads : int or None
        Threads of this process for ``threads`` (default: usable cores).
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
    retry_failed : bool
        Also run again the runs stored as ``failed`` (``timeout`` and ``killed`` ones
        always are).
    oversubscribe : bool
        Start ``workers`` (or ``dask_local``) processes even beyond the usable cores.
    """

    executor: str = DEFAULT_EXECUTOR
    workers: int | None = None
    threads: int | None = None
    scheduler: str | None = None
    dask_local: int | None = None
    timeout: float | None = DEFAULT_TIMEOUT
    save_traces: bool = False
    progress: bool = True
    retry_failed: bool = False
    oversubscribe: bool = False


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


def check_options(options: SweepOptions) -> Executor:
    """Refuse bad :class:`SweepOptions` before anything is written; the executor they name.

    Raises
    ------
    GpiCosimError
        One line naming the option.
    """
    if options.executor not in EXECUTORS:
        raise GpiCosimError(f"unknown executor {options.executor!r}; use "
                            f"{', '.join(list(EXECUTORS)[:-1])} or {list(EXECUTORS)[-1]}")
    for executor in EXECUTORS.values():
        executor.check_options(options)
    check_timeout(options.timeout, "timeout")
    return EXECUTORS[options.executor].from_options(options)


def _context(plan: SweepPlan, out: Path, options: SweepOptions) -> RunContext:
    """The plan's :class:`RunContext` (whether its runs execute code not ours:
    :func:`~gpi_cosim.batch.child_calls.plan_runs_user_code`)."""
    from gpi_cosim.batch.child_calls import plan_runs_user_code

    scenario = plan.scenario
    return RunContext.of_plan(plan.memo, name=scenario.name, source=scenario.source,
                              folder=str(scenario.folder) if scenario.folder else None,
                              scenario_sha256=scenario_sha256(scenario.data),
                              warm_up=scenario.plant,
                              traces_dir=str((out / "traces").resolve())
                              if options.save_traces else None, timeout=options.timeout,
                              user_code=plan_runs_user_code(plan))


@contextlib.contextmanager
def _progress(plan: SweepPlan, resumed: int, enabled: bool):
    """A progress bar on stderr (:func:`~gpi_cosim.batch.progress.progress_bar`; or
    None), erased if an error ends the sweep."""
    bar = None
    if enabled:
        from gpi_cosim.batch.progress import progress_bar

        bar = progress_bar(total=len(plan.runs), initial=resumed, unit="run",
                           desc=plan.scenario.name, dynamic_ncols=True, smoothing=0.1)
    try:
        yield bar
    except BaseException:
        if bar is not None:  # erase the bar: the error is the last line
            bar.leave = False
        raise
    finally:
        if bar is not None:
            bar.close()


def keep_finished(store: ResultStore) -> None:
    """After an error: remove a store made now and still empty, else compact what finished
    (even on Ctrl-C)."""
    if not store.discard_if_empty():
        try:
            store.compact()
        except Exception:  # noqa: BLE001 - the journal keeps the rows anyway
            pass


class SweepSession:
    """One executor session for the plans of one command: workers started once, plants
    opened once per worker, then reset between runs.

    ``run_sweep`` is one plan in its own session; ``tune`` runs every design's plan in
    one session, into one store. Use as a context manager.

    Parameters
    ----------
    options : SweepOptions
    expected : int, optional
        The runs the whole command will execute about (a tune's designs × its set), for
        the ``auto`` executor's choice (:class:`~gpi_cosim.batch.executors.AutoExecutor`).
    checks : PlantCache, optional
        Plants the command opened already to check its scenario: the session checks its
        plans on them, and runs on them where it runs in this process.

    Raises
    ------
    GpiCosimError
        For bad options (:func:`check_options`).
    """

    def __init__(self, options: SweepOptions = SweepOptions(), expected: int | None = None,
                 checks: PlantCache | None = None):
        self.options = options
        self.executor = check_options(options)
        if expected is not None and hasattr(self.executor, "expecting"):
            self.executor = self.executor.expecting(expected)
        self.session = None
        self._stack = contextlib.ExitStack()
        #: Plants opened here to check plans, kept for the session (the serial and auto
        #: executors run on them too).
        self.checks = PlantCache() if checks is None else checks
        self._calls = None  # the check process of plans of code not ours, once needed

    def __enter__(self) -> SweepSession:
        """Acquire the executor's session (a Dask client, a pool started on first use)."""
        with self._stack as stack:
            stack.callback(self.checks.close)
            self.session = stack.enter_context(self.executor.session())
            self._stack = stack.pop_all()
        plants = self.session if isinstance(self.session, PlantCache) else \
            getattr(self.session, "plants", None)  # (a PlantCache's .plants is its dict)
        if isinstance(plants, PlantCache):  # runs in this process share the checked plants
            plants.adopt(self.checks)
            self.checks = plants
        return self

    def __exit__(self, *exc_info) -> None:
        self._stack.__exit__(*exc_info)

    def check(self, plan: SweepPlan) -> list[Path]:
        """:func:`check_plan` on this session's plants, or, for runs of code not ours
        that the executor isolates, in the session's check process (its plants kept
        there for the next plans), which may take the runs' timeout but at least
        :data:`~gpi_cosim.batch.run.DEFAULT_TIMEOUT`: the plan's FMU files."""
        from gpi_cosim.batch.child_calls import ChildCalls, check_isolated, plan_runs_user_code

        if getattr(self.executor, "in_process", False) or not plan_runs_user_code(plan):
            return check_plan(plan, self.checks)
        if self._calls is None:
            self._calls = ChildCalls.of(plan.scenario, "the check process")
            self._stack.callback(self._calls.close)
            start = getattr(self.session, "start_isolated", None)
            if start is not None:  # the first worker starts beside the check process
                start(_context(plan, Path("."), replace(self.options, save_traces=False)))
        timeout = self.options.timeout  # a run's; the check also starts its process,
        if timeout is not None:          # opens each FMU and may build the loop in C
            timeout = max(timeout, DEFAULT_TIMEOUT)
        return check_isolated(plan, self._calls, timeout)

    def run(self, plan: SweepPlan, store: ResultStore, out: Path, bar=None,
            request=RunRequest.planned, store_id=None) -> tuple[int, int]:
        """Run the plan's runs that ``store`` still needs into it.

        Parameters
        ----------
        plan : SweepPlan
            Validated.
        store : ResultStore
            Open; rows go in as runs finish.
        out : Path
            The store's folder (its ``traces/``).
        bar : tqdm or None
            Updated once per row.
        request : callable
            ``request(run_id, values, index) -> RunRequest`` (:meth:`RunRequest.planned`).
        store_id : callable, optional
            ``store_id(run_id) -> str``: the store's id of a plan's run, which the
            requests carry (a tune prefixes the design); the plan's own by default.

        Returns
        -------
        (int, int)
            Runs found done in the store, and runs executed now.
        """
        store_id = store_id or (lambda plan_id: plan_id)
        missing = plan.pending(lambda plan_id: store.needs_run(store_id(plan_id)), request)
        resumed = len(plan.runs) - len(missing)
        if resumed and self.options.save_traces:
            _say_untraced(plan, out, store, store_id)

        def on_row(row: dict) -> None:
            store.append(row)
            if bar is not None:
                bar.update(1)

        if missing:
            self.executor.run(self.session, _context(plan, out, self.options), missing,
                              on_row)
        return resumed, len(missing)


def _say_untraced(plan: SweepPlan, out: Path, store: ResultStore, store_id) -> None:
    """One line if runs finished before are resumed without a trace in ``traces/``
    (they ran without ``--save-traces``): a resume does not run them again."""
    folder = out / "traces"
    have = {p.stem for p in folder.glob("*.parquet")} if folder.is_dir() else set()
    traced = (Status.OK.value, Status.LOST.value, Status.DIVERGED.value)  # a trace each
    untraced = sum(1 for plan_id in plan.run_ids() if store_id(plan_id) not in have
                   and store.done.get(store_id(plan_id), {}).get("status") in traced)
    if untraced:
        print(f"gpi-cosim: warning: {out}: {untraced} runs finished before have no trace "
              "(they ran without --save-traces), and a resume does not run them again; "
              "sweep into a new --out for every trace", file=sys.stderr)


def open_store(out: Path, manifest: dict, keys, column_types: dict, options: SweepOptions,
               run_ids=None) -> ResultStore:
    """Open the store at ``out`` with the retries ``options`` ask for; its warnings are
    printed, one line each, on stderr."""
    retry = RETRIED | ({Status.FAILED.value} if options.retry_failed else set())
    store = ResultStore.open(out, manifest, keys, column_types, retry=retry, run_ids=run_ids)
    for warning in store.warnings:
        print(f"gpi-cosim: warning: {warning}", file=sys.stderr)
    return store


def run_sweep(plan: SweepPlan | Scenario | str | Path, out: str | Path,
              options: SweepOptions = SweepOptions()) -> SweepSummary:
    """Run the missing runs of a sweep into the result store at ``out``.

    Parameters
    ----------
    plan : SweepPlan, Scenario, path or dict
        The sweep (expanded and validated here when not a validated plan).
    out : path
        The store folder (created). A store of the same sweep is resumed.
    options : SweepOptions

    Returns
    -------
    SweepSummary

    Raises
    ------
    ScenarioError
        If ``out`` holds the store of a different scenario or FMU, or a corrupt store; if
        ``plan`` is of another type (naming ``run_sweep(plan)``).
    FmuError
        If a run's FMU cannot be opened or lacks a variable a run needs (checked by
        :func:`check_plan` before anything is written).
    GpiCosimError
        For bad options or ``out`` (or either of another type), or if worker processes
        cannot start or the Dask scheduler cannot be reached. A store created by this call
        and still empty when it fails is removed again.
    """
    if not isinstance(out, (str, os.PathLike)):
        raise argument_error("run_sweep(out)", out, "the store's folder (str or os.PathLike)")
    if not isinstance(options, SweepOptions):
        raise argument_error("run_sweep(options)", options, "a SweepOptions",
                             fix="pass SweepOptions(...) of gpi_cosim.batch.sweep")
    plan = plan.validate() if isinstance(plan, SweepPlan) else \
        plan_sweep(scenario_argument("run_sweep(plan)", plan))
    session = SweepSession(options)
    out = check_out(out)
    with session:  # before the store: a failure leaves nothing
        manifest = build_manifest(plan, session.check(plan))
        store = open_store(out, manifest, plan.keys, plan.column_types, options,
                           run_ids=plan.run_ids())
        started = time.perf_counter()
        try:
            pending = sum(map(store.needs_run, plan.run_ids()))
            with _progress(plan, len(plan.runs) - pending, options.progress and bool(pending)) \
                    as bar:
                resumed, ran = session.run(plan, store, out, bar)
            wall = time.perf_counter() - started
            table = store.compact(complete=True)
        except BaseException:
            session.__exit__(*sys.exc_info())  # workers end first: no trace after the close
            keep_finished(store)
            raise
        finally:
            store.close()
    counts = {status: int((table["status"] == status).sum()) for status in STATUSES}
    return SweepSummary(out=out, total=len(plan.runs), resumed=resumed, ran=ran,
                        counts=counts, wall_time=wall)
