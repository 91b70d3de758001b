"""Executors: how the missing runs of a sweep are executed, behind one protocol.

``auto`` (the default)
    ``serial`` or ``processes``, whichever the first runs' measured cost says is faster
    (:class:`AutoExecutor` states the rule); one line on stderr says the choice.
``serial``
    In this process, one run after the other. No isolation: a crashing FMU takes the
    sweep down, and ``timeout`` is not enforced. The plants stay open for the whole
    session (a tune's every design).
``processes``
    ``workers`` child processes (default: the usable cores), each a
    :class:`~gpi_cosim.batch.isolation.Child` started once per session
    (:class:`WorkerPool`: a tune's designs share it) and fed runs over its pipe,
    ``depth`` runs queued at a time; a new plan's :class:`~gpi_cosim.batch.run.RunContext`
    is sent down the same pipe. Each keeps its plants open and re-starts them (FMI
    reset, or a new instance from the same extracted folder where the reset fails)
    between runs; nothing is extracted twice. A child that dies (a segfault in
    the FMU) or exceeds ``timeout`` is killed, its run is recorded as ``failed`` or
    ``timeout`` with the reason (``killed`` if a SIGKILL or SIGTERM from outside the
    sweep ended it), and a fresh child takes its place.
``dask``
    Runs are Dask tasks (``scheduler`` address, or ``dask_local`` workers of a
    LocalCluster on 127.0.0.1). Inside each Dask worker thread the run goes to the
    same kind of child process, so a crash or a hang never kills the Dask worker.
    Dask workers need the same environment and, with ``save_traces``, the same
    filesystem as this process. A LocalCluster's workers keep their files (Dask's
    scratch space, their children's FMUs) in one temporary folder that this process
    removes when the cluster is closed, even after a kill.

``workers`` and ``dask_local`` are capped at the usable cores, with one warning line on
stderr, unless ``oversubscribe`` is set (:func:`capped_workers`).

:data:`EXECUTORS` is the only list of executors. An executor is a frozen dataclass of
its own options; its class adds its command-line flags (:meth:`Executor.add_arguments`),
says which were given (:meth:`Executor.chosen`), turns them into its fields of
:class:`~gpi_cosim.batch.sweep.SweepOptions` (:meth:`Executor.options_from_arguments`),
checks those fields (:meth:`Executor.check_options`) and is built from them
(:meth:`Executor.from_options`). Adding an executor is one class here and one line in
:data:`EXECUTORS`.

Imports: errors, batch.auto, batch.dask_cluster, batch.pool, batch.run, batch.store.
"""

from __future__ import annotations

import atexit
import contextlib
import sys
import threading
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from gpi_cosim.batch.dask_cluster import check_scheduler, dask_client
from gpi_cosim.errors import GpiCosimError, one_line

if TYPE_CHECKING:  # imported where used: the CLI's parser imports this module
    from gpi_cosim.batch.auto import AutoSession
    from gpi_cosim.batch.pool import OnRow, WorkerPool
    from gpi_cosim.batch.run import PlantCache, RunContext, RunRequest


def __getattr__(name: str):
    """``pool_session``, ``plant_session`` and ``WorkerPool`` of :mod:`gpi_cosim.batch.pool`,
    imported on first use (re-exported for the executors' callers)."""
    if name in ("pool_session", "plant_session", "WorkerPool", "WorkerProcess",
                "usable_cores"):
        from gpi_cosim.batch import pool

        return getattr(pool, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

#: The executor of a sweep given no executor flag.
DEFAULT_EXECUTOR = "auto"


class Executor(Protocol):
    """How the runs of a sweep execute.

    ``session()`` acquires what the runs need (a Dask client) before the store exists,
    so that a failure leaves nothing behind; ``run(session, context, requests, on_row)``
    then calls ``on_row(row)`` once per request, in any order, as runs finish.
    """

    name: ClassVar[str]

    @classmethod
    def add_arguments(cls, parser) -> None:
        """Add this executor's flags to the ``gpi-cosim sweep`` parser."""

    @classmethod
    def chosen(cls, args) -> list[str]:
        """The flags of this executor given on the command line."""

    @classmethod
    def options_from_arguments(cls, args) -> dict:
        """This executor's fields of SweepOptions from parsed flags (one line naming a bad
        flag)."""

    @classmethod
    def check_options(cls, options) -> None:
        """Refuse bad values of this executor's fields of SweepOptions (one line)."""

    @classmethod
    def from_options(cls, options) -> Executor:
        """The executor that SweepOptions describe."""

    def session(self) -> contextlib.AbstractContextManager: ...

    def run(self, session: Any, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None: ...


def capped_workers(requested: int | None, oversubscribe: bool, flag: str) -> int | None:
    """``requested`` workers, capped at :func:`usable_cores` unless ``oversubscribe``.

    A capped count prints one warning line on stderr naming ``flag``.
    """
    from gpi_cosim.batch.pool import usable_cores

    cores = usable_cores()
    if requested is None or requested <= cores or oversubscribe:
        return requested
    print(f"gpi-cosim: warning: {flag} {requested} is more than the {cores} usable cores; "
          f"starting {cores} (add --oversubscribe to start {requested})", file=sys.stderr)
    return cores


#: The most worker processes one sweep may start, --oversubscribe or not.
MAX_PROCESSES = 4096


def _check_count(value, name: str) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                              or not 1 <= value <= MAX_PROCESSES):
        raise GpiCosimError(f"{name} must be an integer from 1 to {MAX_PROCESSES}, got "
                            f"{value!r}")


def _check_flag_count(value, flag: str) -> None:
    if value is not None and not 1 <= value <= MAX_PROCESSES:
        raise GpiCosimError(f"{flag} must be from 1 to {MAX_PROCESSES} processes, got {value}")


# --- serial ------------------------------------------------------------------------------

@dataclass(frozen=True)
class SerialExecutor:
    """In this process, one run after the other, without isolation (for debugging)."""

    name: ClassVar[str] = "serial"

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--serial", action="store_true",
                            help="run in this process, one by one, without isolation (for "
                            "debugging): a crashing FMU ends the sweep and --timeout is not "
                            "enforced; the finished runs are kept, and a rerun without "
                            "--serial resumes")

    @classmethod
    def chosen(cls, args) -> list[str]:
        return ["--serial"] if args.serial else []

    @classmethod
    def options_from_arguments(cls, args) -> dict:
        return {}

    @classmethod
    def check_options(cls, options) -> None:
        pass

    @classmethod
    def from_options(cls, options) -> SerialExecutor:
        return cls()

    def session(self) -> contextlib.AbstractContextManager:
        """A :class:`~gpi_cosim.batch.run.PlantCache` kept open for every plan of the
        session (closed at its end)."""
        from gpi_cosim.batch.pool import plant_session

        return plant_session()

    def run(self, session: PlantCache, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        from gpi_cosim.batch.pool import each_request
        from gpi_cosim.batch.run import execute_run

        for request in each_request(requests):
            on_row(execute_run(context, request, session))



# --- isolated worker processes (batch.pool) ----------------------------------------------

@dataclass(frozen=True)
class ProcessesExecutor:
    """Isolated worker processes on this machine."""

    name: ClassVar[str] = "processes"
    workers: int | None = None
    depth: int = 2

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--workers", type=int,
                            help="local worker processes (default: cores)")

    @classmethod
    def chosen(cls, args) -> list[str]:
        return ["--workers"] if args.workers is not None else []

    @classmethod
    def options_from_arguments(cls, args) -> dict:
        _check_flag_count(args.workers, "--workers")
        return {"workers": args.workers}

    @classmethod
    def check_options(cls, options) -> None:
        _check_count(options.workers, "workers")

    @classmethod
    def from_options(cls, options) -> ProcessesExecutor:
        return cls(workers=capped_workers(options.workers, options.oversubscribe,
                                          "--workers"))

    def session(self) -> contextlib.AbstractContextManager:
        """A :class:`WorkerPool` of ``workers`` (default: usable cores) for every plan."""
        from gpi_cosim.batch.pool import pool_session, usable_cores

        return pool_session(self.workers or usable_cores(), self.depth)

    def run(self, session: WorkerPool, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        """One thread per child; each keeps ``depth`` runs queued in its child's pipe, so
        the child never waits for this process between runs."""
        session.run(context, requests, on_row)


# --- auto: serial or processes, whichever is faster (batch.auto) -------------------------

@dataclass(frozen=True)
class AutoExecutor:
    """The faster of ``serial`` and ``processes`` (the default).

    The first :data:`~gpi_cosim.batch.auto.PROBE_RUNS` (3) runs execute in this process
    and are timed, their plants opened beforehand, outside the time. With ``c`` their
    median [s], ``w`` what they cost beyond ``3c`` (a first run's imports, a nominal
    model's derivatives, which each worker would pay again), ``R`` runs left and ``W``
    idle cores (the usable cores less the 1-minute load average beyond this process,
    :func:`~gpi_cosim.batch.auto.idle_cores`), a pool saves ``R·c·(1 − 1.1/W) − 1.5 s −
    w`` (:func:`~gpi_cosim.batch.auto.pool_saving`; 1.5 s is
    :data:`~gpi_cosim.batch.auto.POOL_STARTUP`, 0.1
    :data:`~gpi_cosim.batch.auto.POOL_OVERHEAD`). If that is positive the other runs
    go to ``W`` isolated worker processes, else they run here one by one, as with
    ``--serial`` (so without isolation: a crashing FMU ends the sweep, and ``--timeout``
    is not enforced; the finished runs are kept). One line on stderr says the choice,
    e.g. ``gpi-cosim: 12 runs: serial (a pool would cost more than it saves)``. On 2 idle
    cores the pool pays from about 3.5 s of runs (e.g. 120 runs of 30 ms); on a machine
    busy with other work, later. ``tune`` chooses once, for all its designs' runs.
    ``--serial``, ``--workers N``, ``--scheduler`` and ``--dask-local`` force an executor
    (so do the ``workers``, ``scheduler`` and ``dask_local`` fields of SweepOptions).
    """

    name: ClassVar[str] = "auto"
    workers: int | None = None
    expected: int | None = None

    @classmethod
    def add_arguments(cls, parser) -> None:
        pass

    @classmethod
    def chosen(cls, args) -> list[str]:
        return []

    @classmethod
    def options_from_arguments(cls, args) -> dict:
        return {}

    @classmethod
    def check_options(cls, options) -> None:
        pass

    @classmethod
    def from_options(cls, options) -> Executor:
        """This executor, or the one that a field of ``options`` forces."""
        if options.workers is not None:
            return ProcessesExecutor.from_options(options)
        if options.scheduler is not None or options.dask_local is not None:
            return DaskExecutor.from_options(options)
        from gpi_cosim.batch.pool import usable_cores

        return cls(workers=usable_cores())

    def expecting(self, runs: int) -> AutoExecutor:
        """This executor for a command that will execute about ``runs`` runs in all (a
        tune's designs × its set), which the rule then weighs instead of one plan's."""
        return replace(self, expected=runs)

    def session(self) -> contextlib.AbstractContextManager:
        from gpi_cosim.batch.auto import auto_session
        from gpi_cosim.batch.pool import usable_cores

        return auto_session(self.workers or usable_cores(), self.expected)

    def run(self, session: AutoSession, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        session.run(context, requests, on_row)


# --- Dask --------------------------------------------------------------------------------

_DASK_CHILDREN: dict = {}
_DASK_LOCK = threading.Lock()


def close_dask_children() -> None:
    """Kill this Dask worker's child processes and remove their FMUs (at the end of a
    sweep, and when the Dask worker exits)."""
    with _DASK_LOCK:
        children = list(_DASK_CHILDREN.values())
        _DASK_CHILDREN.clear()
    for child in children:
        child.kill()


def dask_task(context: RunContext, request: RunRequest) -> dict:
    """A Dask task: execute a run in this Dask worker thread's isolated child process.

    ``request`` comes sealed (its scenario pickled), so that the Dask worker never
    needs to import a user's nominal model; the child opens it.
    """
    key = (threading.get_ident(), context.digest)
    with _DASK_LOCK:
        if not _DASK_CHILDREN:  # once per worker process (and again after a close)
            atexit.unregister(close_dask_children)
            atexit.register(close_dask_children)
        child = _DASK_CHILDREN.get(key)
        if child is None:
            for other in [k for k in _DASK_CHILDREN if k[0] == key[0]]:
                _DASK_CHILDREN.pop(other).kill()  # a previous sweep's child
            from gpi_cosim.batch.pool import WorkerProcess

            child = _DASK_CHILDREN[key] = WorkerProcess(context)
    return child.run(request)


@dataclass(frozen=True)
class DaskExecutor:
    """Dask tasks, each run in an isolated child of its Dask worker."""

    name: ClassVar[str] = "dask"
    scheduler: str | None = None
    local_workers: int | None = None

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--scheduler", metavar="ADDRESS",
                            help="a Dask scheduler, e.g. tcp://HOST:8786")
        parser.add_argument("--dask-local", type=int, metavar="N",
                            help="start a Dask LocalCluster with N workers")

    @classmethod
    def chosen(cls, args) -> list[str]:
        return [flag for flag, on in (("--scheduler", args.scheduler),
                                      ("--dask-local", args.dask_local is not None)) if on]

    @classmethod
    def options_from_arguments(cls, args) -> dict:
        _check_flag_count(args.dask_local, "--dask-local")
        if args.scheduler is not None:
            check_scheduler(args.scheduler, "--scheduler")
        return {"scheduler": args.scheduler, "dask_local": args.dask_local}

    @classmethod
    def check_options(cls, options) -> None:
        _check_count(options.dask_local, "dask_local")
        if options.scheduler is not None:
            check_scheduler(options.scheduler, "scheduler")

    @classmethod
    def from_options(cls, options) -> DaskExecutor:
        return cls(scheduler=options.scheduler, local_workers=capped_workers(
            options.dask_local, options.oversubscribe, "--dask-local"))

    def session(self) -> contextlib.AbstractContextManager:
        from gpi_cosim.batch.pool import usable_cores

        return dask_client(self.scheduler, self.local_workers or usable_cores())

    def run(self, session, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        from distributed import as_completed

        sweep = context.digest[:8]
        futures = {session.submit(dask_task, context, request.sealed(), pure=False,
                                  key=f"gpi-cosim-run-{request.run_id}-{sweep}"):
                   request for request in requests}
        try:
            for future in as_completed(futures):
                try:
                    row = future.result()
                except Exception as error:  # noqa: BLE001 - e.g. a lost Dask worker
                    row = _dask_failure(futures[future], error)
                on_row(row)
        finally:
            session.cancel(list(futures))
            with contextlib.suppress(Exception):  # best effort: free the workers' FMUs
                session.run(close_dask_children)


def _dask_failure(request: RunRequest, error: Exception) -> dict:
    """The row of a Dask task that raised: ``killed`` if its Dask worker died."""
    from distributed import KilledWorker

    from gpi_cosim.batch.run import failure_row
    from gpi_cosim.batch.store import Status

    if isinstance(error, KilledWorker):
        return failure_row(request, Status.KILLED, f"its Dask worker died "
                           f"({one_line(error)}); the sweep runs it again when resumed")
    return failure_row(request, Status.FAILED, f"the Dask task failed: {one_line(error)}")


#: Every executor, by the name SweepOptions.executor gives; the order of the flags.
EXECUTORS: dict[str, type[Executor]] = {
    AutoExecutor.name: AutoExecutor,
    SerialExecutor.name: SerialExecutor,
    ProcessesExecutor.name: ProcessesExecutor,
    DaskExecutor.name: DaskExecutor,
}
