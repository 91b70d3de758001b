"""Runs in threads of this process: :class:`ThreadSession`.

The loop in C (:mod:`gpi_cosim.sim.native`) runs without the GIL (``ctypes`` releases it
around the call), so while one thread is in its loop the others build, judge and start
their runs: on 2 cores a sweep of native runs goes up to twice as fast, with no worker
to start, no pipe and no pickle. A run's Python part (its scenario, the metrics) still
takes the GIL, so runs of the Python loop gain nothing here.

Each thread has its own plants (:class:`~gpi_cosim.batch.run.PlantCache`: each FMU
extracted and loaded once per thread, so no two threads share an FMU's instance or its
library's globals); the runs' scenarios are built one at a time (the plan's memo is
shared); the rows go to the calling thread, which alone writes the store. As with
``serial`` there is no isolation: a crashing FMU ends the sweep (its finished runs kept)
and a run's timeout is not enforced.

Imports: batch.pool, batch.run.
"""

from __future__ import annotations

import contextlib
import queue
import threading

from gpi_cosim.batch.pool import OnRow, feed
from gpi_cosim.batch.run import PlantCache, RunContext, execute_run


def single_instance(plant) -> bool:
    """Whether an open plant's FMU (or a component's) may be instantiated only once per
    process (``canBeInstantiatedOnlyOncePerProcess``): then it does not run in threads."""
    plants = getattr(plant, "plants", None)
    for one in plants.values() if isinstance(plants, dict) else [plant]:
        description = getattr(one, "description", None)
        for interface in ("coSimulation", "modelExchange"):
            if getattr(getattr(description, interface, None),
                       "canBeInstantiatedOnlyOncePerProcess", False):
                return True
    return False


class ThreadSession:
    """``threads`` threads for every plan of one command, started on first use and kept
    (a tune's designs, 4 runs each, would otherwise start and join them per design): the
    first runs on ``plants`` (the session's own, which this process's first runs opened),
    the others each on a :class:`PlantCache` of their own, opened on first use; all
    closed by :meth:`close`.

    Parameters
    ----------
    threads : int
        At least 1.
    plants : PlantCache, optional
        The first thread's plants (default: a new cache, closed with the session).
    """

    def __init__(self, threads: int, plants: PlantCache | None = None):
        self.threads = max(1, threads)
        self.own = plants is None
        self.plants = [plants if plants is not None else PlantCache()] + \
            [PlantCache() for _ in range(self.threads - 1)]
        self._build = threading.Lock()  # one scenario built at a time: the memo is shared
        self._work: queue.SimpleQueue = queue.SimpleQueue()  # (context, request, rows, cancelled)
        self._started: list[threading.Thread] = []

    def run(self, context: RunContext, requests, on_row: OnRow,
            count: int | None = None) -> None:
        """Execute ``requests`` (a list, or a feed with ``get_nowait()`` of which ``count``
        are left), calling ``on_row`` in this thread as each finishes.

        Ctrl-C (or any error of ``on_row``) goes up once the runs under way have ended;
        the others are not run.
        """
        todo = feed(requests)
        count = len(requests) if count is None else count
        rows: queue.SimpleQueue = queue.SimpleQueue()
        while len(self._started) < min(self.threads, count):
            worker = threading.Thread(target=self._serve, args=(self.plants[len(self._started)],),
                                      name=f"gpi-cosim run {len(self._started)}", daemon=True)
            worker.start()
            self._started.append(worker)
        cancelled = threading.Event()
        queued = 0
        try:
            while queued < min(count, 2 * self.threads):  # a few ahead, the rest as rows come
                queued += self._queue(context, todo, rows, cancelled)
            while queued:
                try:
                    row = rows.get(timeout=0.2)  # a timeout, so that Ctrl-C is seen
                except queue.Empty:
                    continue
                queued -= 1
                if isinstance(row, BaseException):
                    raise row
                queued += self._queue(context, todo, rows, cancelled)
                if row is not None:
                    on_row(row)
        finally:
            cancelled.set()
            while queued:  # the runs under way end; the cancelled ones answer at once
                rows.get()
                queued -= 1

    def _queue(self, context, todo, rows, cancelled) -> int:
        """Hand the next request to the threads; 1, or 0 if there is none."""
        try:
            request = todo.get_nowait()
        except queue.Empty:
            return 0
        self._work.put((context, request, rows, cancelled))
        return 1

    def _serve(self, plants: PlantCache) -> None:
        """One thread: runs from the session's queue until :meth:`close`, each answered
        by its row (None for a cancelled one, or the exception that escaped it)."""
        while (work := self._work.get()) is not None:
            context, request, rows, cancelled = work
            if cancelled.is_set():
                rows.put(None)
                continue
            try:
                with self._build:
                    try:
                        request, row = request.resolved(context), None
                    except Exception:  # noqa: BLE001 - execute_run builds it again, says why
                        row = execute_run(context, request, plants)
                rows.put(row if row is not None else execute_run(context, request, plants))
            except BaseException as error:  # noqa: BLE001 - handed to the calling thread
                rows.put(error)

    def close(self) -> None:
        """Stop the threads and close their plants (the first's too if the session opened
        them)."""
        for _ in self._started:
            self._work.put(None)
        for worker in self._started:
            worker.join()
        self._started = []
        for plants in self.plants[0 if self.own else 1:]:
            plants.close()


@contextlib.contextmanager
def thread_session(threads: int, plants: PlantCache | None = None):
    """A :class:`ThreadSession` for the length of a ``with`` block."""
    session = ThreadSession(threads, plants)
    try:
        yield session
    finally:
        session.close()
