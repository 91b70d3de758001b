"""The ``auto`` executor's rule and session: the first runs timed in this process, then
serial or a :class:`~gpi_cosim.batch.pool.WorkerPool`, whichever is faster
(:func:`pool_saving`); :class:`~gpi_cosim.batch.executors.AutoExecutor` is its executor.

The idle cores are measured while the first runs are timed (:class:`CpuWindow`): the
machine's busy CPU time over that window, less this process's own. The 1-minute load
average, used before, lags by a minute and counts this process's own earlier work: right
after a burst it found one idle core of two and ran a 2000-run sweep serially.

Imports: batch.pool, batch.run.
"""

from __future__ import annotations

import contextlib
import sys
import time

from gpi_cosim.batch.pool import (
    OnRow,
    WorkerPool,
    each_request,
    feed,
    plant_session,
    pool_session,
    usable_cores,
)
from gpi_cosim.batch.run import PlantCache, RunContext, execute_run

#: [s] Starting the worker pool until its first run can start (imports, plant opened),
#: measured by ``bench/sweep_throughput.py`` on a 2-core machine: 1.1-2.2 s of wall time.
POOL_STARTUP = 1.5
#: [-] What a run costs more in a worker than in this process (pipe, pickles, the
#: parent's share of a core), as a fraction of the run.
POOL_OVERHEAD = 0.1
#: Runs timed in this process before the choice, at least.
PROBE_RUNS = 3
#: [s] How long the first runs are timed, at least (more of them, if they are short):
#: the kernel counts CPU time in 10 ms ticks, so a shorter window cannot say how busy
#: the other cores are.
PROBE_SECONDS = 0.25


def busy_seconds() -> float:
    """[s] The CPU time the cores this process may run on have been busy since boot
    (``psutil.cpu_times`` of each: user, nice, system, irq, softirq and steal; guest time
    is already in user). Only those cores: on a host whose other cores are busy with
    others' work (a container's cpuset, ``taskset``), theirs is not this sweep's loss."""
    import os

    import psutil

    cores = psutil.cpu_times(percpu=True)
    mine = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    if mine is not None and max(mine) < len(cores):
        cores = [cores[i] for i in mine]
    return sum(getattr(times, name, 0.0) for times in cores
               for name in ("user", "nice", "system", "irq", "softirq", "steal"))


class CpuWindow:
    """How many cores other processes keep busy, measured from now until asked."""

    def __init__(self):
        self.wall, self.busy, self.own = time.monotonic(), busy_seconds(), time.process_time()

    def elapsed(self) -> float:
        """[s] Wall time since the window opened."""
        return time.monotonic() - self.wall

    def other_cores(self) -> float:
        """The machine's busy CPU time in the window less this process's, per second
        of the window: the cores others used (0 for an empty window)."""
        wall = self.elapsed()
        if wall <= 0:
            return 0.0
        others = (busy_seconds() - self.busy) - (time.process_time() - self.own)
        return max(0.0, others / wall)


def idle_cores(workers: int, others: float) -> int:
    """How many of ``workers`` cores are idle: the usable cores less the ``others`` that
    other processes kept busy (:meth:`CpuWindow.other_cores`, rounded), at least 1.

    Examples
    --------
    >>> idle_cores(2, 0.3) == min(2, usable_cores()), idle_cores(2, 5.0)
    (True, 1)
    """
    return max(1, min(workers, usable_cores() - round(others)))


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
        self.plants: PlantCache = stack.enter_context(plant_session())
        self.pool: WorkerPool | None = None
        self.choice: str | None = None
        self.times: list[float] = []  # [s] of the runs timed here
        self.window = CpuWindow()

    def run(self, context: RunContext, requests, on_row: OnRow) -> None:
        todo, count = feed(requests), len(requests)
        total = self.expected if self.expected is not None else count
        while count and self.choice is None:
            request = todo.get_nowait().resolved(context)
            self.plants.get(request.scenario.plant)  # opened outside the timed run
            row = execute_run(context, request, self.plants)
            on_row(row)
            count -= 1
            self.times.append(row["_wall_time"])
            remaining = count if self.expected is None else total - len(self.times)
            probed = len(self.times) >= PROBE_RUNS and self.window.elapsed() >= PROBE_SECONDS
            if probed or remaining <= 0:
                self._choose(max(0, remaining))
        if self.choice == "processes":
            self.pool.run(context, todo, on_row, count)
        else:
            for request in each_request(todo):
                on_row(execute_run(context, request, self.plants))

    def _choose(self, remaining: int) -> None:
        """Serial or processes for the ``remaining`` runs, from the runs timed here (their
        median, and what those above it cost beyond it); one line on stderr."""
        seconds = sorted(self.times)[len(self.times) // 2]
        warm_up = sum(max(0.0, t - seconds) for t in self.times)
        workers = idle_cores(min(self.workers, max(1, remaining)), self.window.other_cores())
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
def auto_session(workers: int, expected: int | None):
    """An :class:`AutoSession` of ``workers`` cores at most, for a command of about
    ``expected`` runs (None: each plan's own), for the length of a ``with`` block."""
    with contextlib.ExitStack() as stack:
        yield AutoSession(workers, expected, stack)
