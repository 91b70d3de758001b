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

Imports: errors, batch.dask_cluster, batch.isolation, batch.run, batch.store.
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
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Protocol

from gpi_cosim.batch.dask_cluster import check_scheduler, dask_client
from gpi_cosim.batch.isolation import Child, Message, TimedOut
from gpi_cosim.batch.run import (
    WORKER_ENTRY,
    PlantCache,
    RunContext,
    RunRequest,
    execute_run,
    failure_row,
)
from gpi_cosim.batch.store import Status
from gpi_cosim.errors import GpiCosimError, one_line

#: The executor of a sweep given no executor flag.
DEFAULT_EXECUTOR = "auto"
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
        """A :class:`~gpi_cosim.batch.run.PlantCache` kept open for every plan of the
        session (closed at its end)."""
        return _plant_session()

    def run(self, session: PlantCache, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        for request in _requests(requests):
            on_row(execute_run(context, request, session))


@contextlib.contextmanager
def _plant_session():
    plants = PlantCache()
    try:
        yield plants
    finally:
        plants.close()


def _requests(requests):
    """Iterate a list, or an OnDemand feed (each request built when taken)."""
    if not hasattr(requests, "get_nowait"):
        yield from requests
        return
    while True:
        try:
            yield requests.get_nowait()
        except queue.Empty:
            return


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
        self.sent: RunContext | None = None  # the context the running child holds

    def use(self, context: RunContext) -> None:
        """Run the next requests under ``context`` (another plan of the same session): a
        running child is sent it before them and keeps its plants open."""
        self.context = context
        if self.child is not None and self.sent != context:
            self.child.send(context)  # False if the child is dead: collect() reports it
            self.sent = context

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
                self.child = Child(WORKER_ENTRY, self.context, what="the worker process")
                self.child.start()
                self.sent = self.context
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


def _drive(child: WorkerProcess, todo, results: queue.SimpleQueue,
           stopping: threading.Event, depth: int) -> None:
    """One child's share of one plan: keep ``depth`` runs queued in it, hand each row
    over, until ``todo`` is empty and nothing is in flight (the child stays open)."""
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
            return
        results.put(("row", child.collect()))


class _Driver(threading.Thread):
    """The thread that owns one worker process for a whole session: it takes one job (a
    plan's context, its feed of requests and the queue its rows go to) after the other,
    and closes its child when the session ends. The child is started and closed from this
    thread: its parent-death signal fires when the thread that started it ends."""

    def __init__(self, stopping: threading.Event, depth: int):
        super().__init__(daemon=True, name="gpi-sweep")
        self.stopping, self.depth = stopping, depth
        self.jobs: queue.SimpleQueue = queue.SimpleQueue()
        self.worker: WorkerProcess | None = None

    def run(self) -> None:
        try:
            while (job := self.jobs.get()) is not None:
                context, todo, results = job
                try:
                    if self.worker is None:
                        self.worker = WorkerProcess(context)
                    self.worker.use(context)
                    _drive(self.worker, todo, results, self.stopping, self.depth)
                except BaseException as error:  # noqa: BLE001 - handed to the main thread
                    results.put(("error", error))
                    return
        finally:
            if self.worker is not None:
                self.worker.close()

    def stop(self) -> None:
        if self.worker is not None:
            self.worker.stop()


class WorkerPool:
    """The worker processes of one session, started on first use and kept across plans:
    each keeps its plants open, so a tune's designs share one pool and one set of plants.

    Parameters
    ----------
    workers : int
        The most child processes; a plan of fewer runs starts only as many.
    depth : int
        Runs queued in each child's pipe.
    """

    def __init__(self, workers: int, depth: int = 2):
        self.workers, self.depth = max(1, workers), depth
        self.drivers: list[_Driver] = []
        self.stopping = threading.Event()

    def run(self, context: RunContext, requests, on_row: OnRow,
            count: int | None = None) -> None:
        """Execute ``requests`` (a list, or a feed with ``get_nowait()`` of which
        ``count`` are left), calling ``on_row`` in this thread as each finishes."""
        todo = _feed(requests)
        count = len(requests) if count is None else count
        if count <= 0:
            return
        results: queue.SimpleQueue = queue.SimpleQueue()
        while len(self.drivers) < min(self.workers, count):
            driver = _Driver(self.stopping, self.depth)
            driver.start()
            self.drivers.append(driver)
        for driver in self.drivers:
            driver.jobs.put((context, todo, results))
        for _ in range(count):
            kind, value = results.get()
            if kind == "error":
                raise value
            on_row(value)

    def close(self, finished: bool) -> None:
        """End the session: idle children finish (freeing their FMUs) when ``finished``;
        otherwise, and after 15 s, every child is killed."""
        if finished:
            for driver in self.drivers:
                driver.jobs.put(None)
            for driver in self.drivers:
                driver.join(timeout=15)
        self.stopping.set()
        for driver in self.drivers:
            driver.stop()
            driver.jobs.put(None)
        for driver in self.drivers:
            driver.join(timeout=10)
        for driver in self.drivers:  # a thread may have started one while we were stopping
            driver.stop()


@contextlib.contextmanager
def pool_session(workers: int, depth: int = 2):
    """A :class:`WorkerPool` for the length of a ``with`` block."""
    pool = WorkerPool(workers, depth)
    finished = False
    try:
        yield pool
        finished = True
    finally:
        pool.close(finished)


def _feed(requests):
    """``requests`` as something with ``get_nowait()`` (an OnDemand feed already is)."""
    if hasattr(requests, "get_nowait"):
        return requests
    todo = queue.SimpleQueue()
    for request in requests:
        todo.put(request)
    return todo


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
        return pool_session(self.workers or usable_cores(), self.depth)

    def run(self, session: WorkerPool, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        """One thread per child; each keeps ``depth`` runs queued in its child's pipe, so
        the child never waits for this process between runs."""
        session.run(context, requests, on_row)


# --- auto: serial or processes, whichever is faster ---------------------------------------

#: [s] Starting the worker pool until its first run can start (imports, plant opened),
#: measured by ``bench/sweep_throughput.py`` on a 2-core machine: 1.1-2.2 s of wall time.
POOL_STARTUP = 1.5
#: [-] What a run costs more in a worker than in this process (pipe, pickles, the
#: parent's share of a core), as a fraction of the run.
POOL_OVERHEAD = 0.1
#: Runs timed in this process before the choice.
PROBE_RUNS = 3


def idle_cores(workers: int) -> int:
    """How many of ``workers`` cores are idle now: the usable cores less the 1-minute
    load average beyond this process's own run (at least 1)."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # not POSIX
        return workers
    return max(1, min(workers, int(usable_cores() - max(0.0, load - 1.0))))


def pool_saving(runs: int, seconds: float, workers: int, warm_up: float = 0.0) -> float:
    """[s] What a pool of ``workers`` saves against this process for ``runs`` runs of
    ``seconds`` each: ``runs·seconds·(1 − (1 + POOL_OVERHEAD)/workers) − POOL_STARTUP −
    warm_up`` (negative: the pool costs more than it saves).

    ``warm_up`` [s] is what this process's first runs cost beyond ``seconds`` (imports,
    a nominal model's derivatives): each worker pays it again, in parallel.

    Examples
    --------
    >>> round(pool_saving(12, 0.03, 2), 3)   # a small sweep: serial
    -1.338
    >>> round(pool_saving(2000, 0.03, 2), 1)  # a large one: processes
    25.5
    >>> round(pool_saving(150, 0.08, 2, warm_up=2.1), 1)  # a model slow to derive
    1.8
    """
    if workers <= 1:
        return -POOL_STARTUP - warm_up
    return runs * seconds * (1 - (1 + POOL_OVERHEAD) / workers) - POOL_STARTUP - warm_up


class AutoSession:
    """What :class:`AutoExecutor` holds for one command: this process's plants, the times
    of the first runs, and a :class:`WorkerPool` once the rule chooses it (kept for the
    later plans)."""

    def __init__(self, workers: int, expected: int | None, stack: contextlib.ExitStack):
        self.workers, self.expected, self.stack = workers, expected, stack
        self.plants: PlantCache = stack.enter_context(_plant_session())
        self.pool: WorkerPool | None = None
        self.choice: str | None = None
        self.times: list[float] = []  # [s] of the runs timed here

    def run(self, context: RunContext, requests, on_row: OnRow) -> None:
        todo, count = _feed(requests), len(requests)
        total = self.expected if self.expected is not None else count
        while count and self.choice is None:
            request = todo.get_nowait()
            self.plants.get(request.scenario.plant)  # opened outside the timed run
            row = execute_run(context, request, self.plants)
            on_row(row)
            count -= 1
            self.times.append(row["_wall_time"])
            remaining = count if self.expected is None else total - len(self.times)
            if len(self.times) >= PROBE_RUNS or remaining <= 0:
                self._choose(max(0, remaining))
        if self.choice == "processes":
            self.pool.run(context, todo, on_row, count)
        else:
            for request in _requests(todo):
                on_row(execute_run(context, request, self.plants))

    def _choose(self, remaining: int) -> None:
        """Serial or processes for the ``remaining`` runs, from the runs timed here (their
        median, and what they cost beyond it); one line on stderr."""
        seconds = sorted(self.times)[len(self.times) // 2]
        warm_up = sum(self.times) - seconds * len(self.times)
        workers = idle_cores(min(self.workers, max(1, remaining)))
        saving = pool_saving(remaining, seconds, workers, warm_up)
        total = remaining + len(self.times)
        if saving > 0:
            self.choice = "processes"
            self.pool = self.stack.enter_context(pool_session(workers))
            why = (f"{workers} worker processes (a run takes {seconds * 1e3:.0f} ms; the "
                   f"pool saves about {saving:.0f} s)")
        else:
            self.choice = "serial"
            why = "serial (a pool would cost more than it saves)"
        line = f"gpi-cosim: {total} run{'s' if total != 1 else ''}: {why}"
        if "tqdm" in sys.modules:  # above a progress bar, which is drawn again below
            sys.modules["tqdm"].tqdm.write(line, file=sys.stderr)
        else:
            print(line, file=sys.stderr)


@contextlib.contextmanager
def _auto_session(workers: int, expected: int | None):
    with contextlib.ExitStack() as stack:
        yield AutoSession(workers, expected, stack)


@dataclass(frozen=True)
class AutoExecutor:
    """The faster of ``serial`` and ``processes`` (the default).

    The first :data:`PROBE_RUNS` (3) runs execute in this process and are timed, their
    plants opened beforehand, outside the time. With ``c`` their median [s], ``w`` what
    they cost beyond ``3c`` (a first run's imports, a nominal model's derivatives, which
    each worker would pay again), ``R`` runs left and ``W`` idle cores (the usable cores
    less the 1-minute load average beyond this process, :func:`idle_cores`), a pool saves
    ``R·c·(1 − 1.1/W) − 1.5 s − w`` (:func:`pool_saving`; 1.5 s is
    :data:`POOL_STARTUP`, 0.1 :data:`POOL_OVERHEAD`). If that is positive the other runs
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
        return cls(workers=usable_cores())

    def expecting(self, runs: int) -> AutoExecutor:
        """This executor for a command that will execute about ``runs`` runs in all (a
        tune's designs × its set), which the rule then weighs instead of one plan's."""
        return replace(self, expected=runs)

    def session(self) -> contextlib.AbstractContextManager:
        return _auto_session(self.workers or usable_cores(), self.expected)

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
