"""The worker processes of one session: :class:`WorkerPool`, started on first use and
kept for every plan of a command, each worker a :class:`WorkerProcess`.

A :class:`WorkerProcess` is an isolated :class:`~gpi_cosim.batch.isolation.Child`
running :func:`gpi_cosim.batch.run.serve`, fed runs over its pipe, several queued at a
time, killed and replaced on a crash or a timeout; a new plan's
:class:`~gpi_cosim.batch.run.RunContext` goes down the same pipe, and the child keeps its
plants open. The thread that runs a plan drives every child (no thread per child, no
hand-over between threads), and looks at the pipes once per several rows
(:data:`GATHER`). This module also holds :func:`usable_cores` and the helpers that turn a
list or an on-demand feed of requests into what the executors take.

Imports: errors, batch.isolation, batch.run, batch.store.
"""

from __future__ import annotations

import contextlib
import math
import queue
import select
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

    def launch(self) -> None:
        """Start the child if there is none, without waiting for it to be ready (so that
        several start at once); :meth:`ensure_started` waits."""
        if self.child is None and not self.stopped:
            self.child = Child(self.entry, self.context, what="the worker process")
            self.child.start()
            self.sent = self.context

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
            self.launch()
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

    @property
    def deadline(self) -> float | None:
        """[s, ``time.monotonic``] When the oldest submitted run times out, if it can."""
        if not self.inflight or self.context.timeout is None:
            return None
        return self.head_started + self.context.timeout

    def answered(self) -> bool:
        """Whether :meth:`collect` would return at once with an answer: the oldest run's
        row, or the end of file of a child that died."""
        try:
            return self.child.channel.ready(0.0)
        except (AttributeError, OSError, ValueError):  # no child, or its pipes closed
            return True

    def overdue(self) -> bool:
        """Whether the oldest run has outlived its timeout (:meth:`collect` says so)."""
        deadline = self.deadline
        return deadline is not None and time.monotonic() >= deadline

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


#: [s] The longest the pool lets rows gather in its children's pipes between two looks,
#: while every busy child has that much work queued: one wake-up of this process for
#: many rows, not one per row (on a virtual machine a wake-up costs 0.05–0.15 ms of CPU,
#: and the code after it runs with cold caches: 0.73 ms a row with a wake per row,
#: 0.1 ms with this). A run's timeout counts from when the row before it is read, so a
#: hung run is stopped up to this much later than its timeout.
GATHER = 0.5
#: [-] The share of its queued work a child is left to drain while this process sleeps
#: (:meth:`WorkerPool._next_row`), reckoned at the fastest run seen: the rest is the
#: margin to stock it again before it idles.
DRAIN = 0.5
#: Rows seen, per child, before the pool sleeps between looks: a child's first runs are
#: slow (cold caches), and a sleep sized by them outlasts the queue they stock.
WARM_ROWS = 2
#: The most runs queued in one child.
MAX_DEPTH = 64


class WorkerPool:
    """The worker processes of one session, started on first use and kept across plans:
    each keeps its plants open, so a tune's designs share one pool and one set of plants.

    The thread that calls :meth:`run` drives every child itself (there is no thread per
    child): it keeps each child's pipe stocked with runs, ``depth`` of them or enough for
    :data:`GATHER` seconds of work, whichever is more (:meth:`depth_for`), and reads the
    rows that gathered in the pipes, sleeping between looks while every busy child has
    work queued. The children die with that thread (their parent-death signal); a call
    from another thread starts fresh children.

    Parameters
    ----------
    workers : int
        The most child processes; a plan of fewer runs uses only as many.
    depth : int
        The fewest runs queued in each child's pipe.
    """

    def __init__(self, workers: int, depth: int = 2):
        self.workers, self.depth = max(1, workers), max(1, depth)
        self.children: list[WorkerProcess] = []
        self.owner: int | None = None  # the thread that started the children
        self.run_seconds: float | None = None  # [s] a run's wall time, smoothed
        self.fastest: float | None = None  # [s] the shortest run's wall time
        self.rows = 0  # rows read

    def run(self, context: RunContext, requests, on_row: OnRow,
            count: int | None = None) -> None:
        """Execute ``requests`` (a list, or a feed with ``get_nowait()`` of which
        ``count`` are left), calling ``on_row`` in this thread as each finishes."""
        todo = feed(requests)
        count = len(requests) if count is None else count
        if count <= 0:
            return
        busy = self.launch(context, count)
        for _ in range(count):
            child = self._next_row(busy, todo)
            row = child.collect()
            wall = row.get("_wall_time")
            if wall is not None:
                self.run_seconds = wall if self.run_seconds is None else \
                    0.8 * self.run_seconds + 0.2 * wall
                self.fastest = wall if self.fastest is None else min(self.fastest, wall)
            self.rows += 1
            on_row(row)

    def launch(self, context: RunContext, count: int) -> list[WorkerProcess]:
        """Start the children that ``count`` runs under ``context`` use, without waiting
        for them (every child starts at once; :meth:`run` waits for each); those children."""
        if self.owner not in (None, threading.get_ident()):
            self.close(finished=True)  # they would die with the thread that started them
        self.owner = threading.get_ident()
        while len(self.children) < min(self.workers, count):
            self.children.append(WorkerProcess(context))
        busy = self.children[:min(self.workers, count)]
        for child in busy:
            child.use(context)
            child.launch()
        return busy

    def starting(self) -> bool:
        """Whether a launched child has not answered yet (it is still importing and
        opening its plants): meanwhile this process can run runs itself."""
        return any(child.child is not None and not child.ready and not child.answered()
                   for child in self.children)

    def depth_for(self) -> int:
        """Runs to keep queued in each child: :attr:`depth`, or enough for the child to
        stay busy for :data:`GATHER` seconds besides the run it is executing."""
        if not self.run_seconds:
            return self.depth
        return min(MAX_DEPTH, max(self.depth, 2 + math.ceil(GATHER / self.run_seconds)))

    def _next_row(self, busy: list[WorkerProcess], todo) -> WorkerProcess:
        """The child whose oldest run has finished or timed out, once every child's pipe
        has been stocked."""
        depth = self.depth_for()
        for child in busy:
            resend, child.unsent = child.unsent, []
            for request in resend:
                child.submit(request)
        try:  # one run each in turn, so that a plan of a few runs is shared out
            while hungry := [child for child in busy if len(child.inflight) < depth]:
                for child in hungry:
                    child.submit(todo.get_nowait())
        except queue.Empty:
            pass
        waiting = [child for child in busy if child.inflight]
        if not waiting:
            raise GpiCosimError("the sweep's feed of runs ended before its count")
        while True:
            for child in waiting:
                if child.answered() or child.overdue():
                    return child
            queued = min(len(child.inflight) for child in waiting) - 1
            warm = self.rows >= WARM_ROWS * len(busy)
            gather = min(GATHER, DRAIN * queued * (self.fastest or 0.0)) if warm else 0.0
            deadline = min((c.deadline for c in waiting if c.deadline is not None),
                           default=None)
            if deadline is not None:
                gather = min(gather, deadline - time.monotonic())
            if gather >= 1e-3:
                time.sleep(gather)  # every child is busy meanwhile
                continue
            poll = select.poll()
            for child in waiting:
                poll.register(child.child.channel.read_fd, select.POLLIN)
            wait = 1.0 if deadline is None else min(1.0, deadline - time.monotonic())
            poll.poll(max(0.0, wait) * 1000.0)  # a row, a death (end of file) or 1 s

    def close(self, finished: bool) -> None:
        """End the session: idle children finish (freeing their FMUs) when ``finished``;
        otherwise every child is killed."""
        for child in self.children:
            if finished:
                child.close()
            child.stop()
        self.children = []
        self.owner = None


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
