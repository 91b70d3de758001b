"""Executors: how the missing runs of a sweep are executed, behind one protocol.

``serial``
    In this process, one run after the other. No isolation: a crashing FMU takes the
    sweep down, and ``timeout`` is not enforced. Meant for debugging.
``processes`` (the default)
    ``workers`` child processes (default: the usable cores), each a
    :class:`~gpi_cosim.batch.isolation.Child` started once and fed runs over its pipe,
    ``depth`` runs queued at a time. Each keeps its plants open and re-starts them (FMI
    reset) between runs; nothing is extracted twice. A child that dies (a segfault in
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

Imports: errors, batch.dask_cluster, batch.isolation; batch.run and batch.store on use, so
that the CLI's parser (which every executor adds its flags to) imports no numpy, pandas or
fmpy.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from gpi_cosim.batch.dask_cluster import check_scheduler, dask_client
from gpi_cosim.batch.isolation import Child, Message, TimedOut
from gpi_cosim.errors import GpiCosimError, one_line

if TYPE_CHECKING:
    from gpi_cosim.batch.run import RunContext, RunRequest

#: The executor of a sweep given no executor flag.
DEFAULT_EXECUTOR = "processes"
_STARTUP_TIMEOUT = 120.0

OnRow = Callable[[dict], None]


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


def usable_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def capped_workers(requested: int | None, oversubscribe: bool, flag: str) -> int | None:
    """``requested`` workers, capped at :func:`usable_cores` unless ``oversubscribe``.

    A capped count prints one warning line on stderr naming ``flag``.
    """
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
        return contextlib.nullcontext()

    def run(self, session, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        from gpi_cosim.batch.run import PlantCache, execute_run

        plants = PlantCache()
        try:
            for request in requests:
                on_row(execute_run(context, request, plants))
        finally:
            plants.close()


# --- isolated worker processes -----------------------------------------------------------

class WorkerProcess:
    """A child process that executes runs; killed and replaced on crash or timeout.

    Parameters
    ----------
    context : RunContext
        The child's ``init`` message.
    """

    def __init__(self, context: RunContext):
        self.context = context
        self.child: Child | None = None
        self.ready = False
        self.inflight: deque[RunRequest] = deque()
        self.unsent: list[RunRequest] = []
        self.head_started = 0.0
        self.stopped = False

    def stop(self) -> None:
        """Kill the child for good: the sweep is ending, and no fresh one may start."""
        self.stopped = True
        self.kill()

    def kill(self) -> None:
        """Kill the child and close its pipes; the next run starts a fresh one."""
        if self.child is not None:
            self.child.kill()
        self.child = None
        self.ready = False

    def close(self) -> None:
        """Let an idle child finish (it frees its FMUs and their folders), else kill it."""
        if self.child is not None and not self.inflight:
            self.child.close()
        self.kill()

    def ensure_started(self) -> None:
        """Start the child if needed and wait until it is ready.

        Raises
        ------
        GpiCosimError
            If three children in a row fail to start, or after :meth:`stop`.
        """
        for attempt in range(3):
            if self.stopped:
                raise GpiCosimError("the sweep is stopping")
            if self.child is None:
                from gpi_cosim.batch.run import WORKER_ENTRY

                self.child = Child(WORKER_ENTRY, self.context, what="the worker process")
                self.child.start()
            if self.ready:
                return
            outcome = self.child.receive(_STARTUP_TIMEOUT)
            if isinstance(outcome, Message) and outcome.value[0] == "ready":
                self.ready = True
                return
            self.kill()
            if attempt == 2:
                reason = "no answer" if isinstance(outcome, TimedOut) else \
                    outcome.value if isinstance(outcome, Message) else outcome.reason
                raise GpiCosimError(f"a sweep worker process failed to start ({reason})",
                                    source=self.context.source,
                                    fix="run with --serial to see the error")

    def submit(self, request: RunRequest) -> None:
        """Queue a run in the child (which reads it when it is done with the previous)."""
        self.ensure_started()
        if not self.inflight:
            self.head_started = time.monotonic()
        self.inflight.append(request)
        self.child.send(request)  # False if the child is dead: collect() reports it

    def collect(self) -> dict:
        """The row of the oldest submitted run: its result, or ``failed``/``timeout``.

        After a crash or a timeout the child is killed; the runs queued behind the
        failed one stay in :attr:`unsent`, to be submitted to a fresh child.
        """
        from gpi_cosim.batch.run import failure_row
        from gpi_cosim.batch.store import Status

        request = self.inflight[0]
        timeout = self.context.timeout
        left = None if timeout is None else max(0.0, self.head_started + timeout -
                                                time.monotonic())
        outcome = self.child.receive(left)
        self.inflight.popleft()
        if isinstance(outcome, Message):
            self.head_started = time.monotonic()
            return outcome.value[1]
        self.unsent = list(self.inflight)
        self.inflight.clear()
        self.kill()
        if isinstance(outcome, TimedOut):
            return failure_row(request, Status.TIMEOUT, f"the run took longer than "
                               f"{timeout:g} s and its worker was killed; raise --timeout if "
                               "it is only slow")
        if outcome.killed:
            return failure_row(request, Status.KILLED, f"{outcome.reason}; the sweep runs "
                               "it again when resumed")
        return failure_row(request, Status.FAILED, outcome.reason)

    def run(self, request: RunRequest) -> dict:
        """Execute a run in the child and return its row, or a failure row."""
        self.submit(request)
        return self.collect()


def _drive(child: WorkerProcess, todo: queue.SimpleQueue, results: queue.SimpleQueue,
           stopping: threading.Event, depth: int) -> None:
    """One child's thread: keep ``depth`` runs queued in it, hand each row over."""
    try:
        while not stopping.is_set():
            resend, child.unsent = child.unsent, []
            for request in resend:
                child.submit(request)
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


@dataclass(frozen=True)
class ProcessesExecutor:
    """Isolated worker processes on this machine (the default)."""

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
        return contextlib.nullcontext()

    def run(self, session, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        """One thread per child; each keeps ``depth`` runs queued in its child's pipe, so
        the child never waits for this process between runs."""
        todo = requests  # an OnDemand feed: each request built when taken
        if not hasattr(requests, "get_nowait"):
            todo = queue.SimpleQueue()
            for request in requests:
                todo.put(request)
        results: queue.SimpleQueue = queue.SimpleQueue()
        stopping = threading.Event()
        count = max(1, min(self.workers or usable_cores(), len(requests)))
        children = [WorkerProcess(context) for _ in range(count)]
        threads = [threading.Thread(target=_drive, args=(c, todo, results, stopping,
                                                          self.depth),
                                    daemon=True, name="gpi-sweep") for c in children]
        for thread in threads:
            thread.start()
        finished = False
        try:
            for _ in range(len(requests)):
                kind, value = results.get()
                if kind == "error":
                    raise value
                on_row(value)
            finished = True
        finally:
            _stop(children, threads, stopping, finished)


def _stop(children: list[WorkerProcess], threads: list[threading.Thread],
          stopping: threading.Event, finished: bool) -> None:
    if finished:  # each thread closes its idle child and ends
        for thread in threads:
            thread.join(timeout=15)
    stopping.set()
    for child in children:
        child.stop()
    for thread in threads:
        thread.join(timeout=10)
    for child in children:  # a thread may have started one while we were stopping
        child.stop()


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
    SerialExecutor.name: SerialExecutor,
    ProcessesExecutor.name: ProcessesExecutor,
    DaskExecutor.name: DaskExecutor,
}
