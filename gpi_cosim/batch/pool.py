"""The worker processes of one session: :class:`WorkerPool`, started on first use and
kept for every plan of a command, each worker a :class:`WorkerProcess`.

A :class:`WorkerProcess` is an isolated :class:`~gpi_cosim.batch.isolation.Child`
running :func:`gpi_cosim.batch.run.serve`, fed runs over its pipe, ``depth`` at a time,
killed and replaced on a crash or a timeout; a new plan's
:class:`~gpi_cosim.batch.run.RunContext` goes down the same pipe, and the child keeps its
plants open. Each child belongs to one driver thread for the whole session (its
parent-death signal fires when the thread that started it ends). This module also holds
:func:`usable_cores` and the helpers that turn a list or an on-demand feed of requests
into what the executors take.

Imports: errors, batch.isolation, batch.run, batch.store.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections import deque
from collections.abc import Callable

from gpi_cosim.batch.counts import usable_cores  # noqa: F401 - re-exported
from gpi_cosim.batch.isolation import Child, Message, TimedOut
from gpi_cosim.batch.run import WORKER_ENTRY, PlantCache, RunContext, RunRequest, failure_row
from gpi_cosim.batch.store import Status
from gpi_cosim.errors import GpiCosimError

_STARTUP_TIMEOUT = 120.0

OnRow = Callable[[dict], None]


@contextlib.contextmanager
def plant_session():
    """A :class:`~gpi_cosim.batch.run.PlantCache` for the length of a ``with`` block (its
    plants closed, their folders removed, at the end)."""
    plants = PlantCache()
    try:
        yield plants
    finally:
        plants.close()


def each_request(requests):
    """Iterate a list, or an OnDemand feed (each request built when taken)."""
    if not hasattr(requests, "get_nowait"):
        yield from requests
        return
    while True:
        try:
            yield requests.get_nowait()
        except queue.Empty:
            return


class WorkerProcess:
    """A child process that executes runs; killed and replaced on crash or timeout.

    Parameters
    ----------
    context : RunContext
        The child's ``init`` message.
    entry : str
        The child's program (a :class:`~gpi_cosim.batch.isolation.Child` entry):
        :data:`~gpi_cosim.batch.run.WORKER_ENTRY` unless the host needs its own (a Dask
        worker's, :mod:`gpi_cosim.batch.dask_worker`).
    """

    def __init__(self, context: RunContext, entry: str = WORKER_ENTRY):
        self.context = context
        self.entry = entry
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
                self.child = Child(self.entry, self.context, what="the worker process")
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
        todo = feed(requests)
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


def feed(requests):
    """``requests`` as something with ``get_nowait()`` (an OnDemand feed already is)."""
    if hasattr(requests, "get_nowait"):
        return requests
    todo = queue.SimpleQueue()
    for request in requests:
        todo.put(request)
    return todo
