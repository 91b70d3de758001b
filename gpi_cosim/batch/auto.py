"""The ``auto`` executor's rule and session: the first runs timed in this process, then
threads where the runs' loop in C lets them share the cores and they save more than a
pool would (:func:`thread_saving`, :mod:`gpi_cosim.batch.threads`), else a
:class:`~gpi_cosim.batch.pool.WorkerPool` where it saves time (:func:`pool_saving`),
else serial; :class:`~gpi_cosim.batch.executors.AutoExecutor` is its executor.

While the pool's workers start (imports, plants), this process goes on running runs:
the start-up is hidden behind them. Runs that execute code not ours (an FMU file, a
user's model: :func:`~gpi_cosim.sim.loop.runs_user_code`), which may crash or hang,
never run in this process: the first are timed in one worker, and the rule grows the
pool or keeps that one worker.

The idle cores are measured while the first runs are timed (:class:`CpuWindow`): the
machine's busy CPU time over that window, less that of this process and its workers.
The 1-minute load average, used before, lags by a minute and counts this process's own
earlier work: right after a burst it found one idle core of two and ran a 2000-run sweep
serially.

Imports: batch.pool, batch.run, batch.threads, sim.native.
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
from gpi_cosim.batch.threads import ThreadSession, single_instance
from gpi_cosim.sim.native import released_seconds

#: [s] Starting the worker pool until its runs can start (imports, plant opened): 2
#: workers are ready in 0.39-0.52 s of wall time on a 2-core machine, 0.4 s of CPU each
#: (``bench/sweep_throughput.py --only shipped``), which this process's runs meanwhile
#: share the cores with.
POOL_STARTUP = 0.6
#: [-] What a run costs more in a worker than in this process (pipe, pickles, the
#: parent's share of a core), as a fraction of the run.
POOL_OVERHEAD = 0.1
#: [-] What a run costs more in threads than alone (the GIL handed over between them),
#: as a fraction of the run.
THREAD_OVERHEAD = 0.15
#: [s] A thread's plants opened (its own copy of each FMU extracted and loaded).
THREAD_STARTUP = 0.03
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


def own_seconds() -> float:
    """[s] The CPU time of this process and of its children, the live ones (the worker a
    sweep isolates its first runs in) and those waited for."""
    import resource

    import psutil

    ended = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = time.process_time() + ended.ru_utime + ended.ru_stime
    for child in psutil.Process().children(recursive=True):
        try:
            times = child.cpu_times()
        except psutil.Error:  # it ended meanwhile: counted once waited for
            continue
        total += times.user + times.system
    return total


class CpuWindow:
    """How many cores other processes keep busy, measured from now until asked: this
    sweep's own processes (this one, its workers) are not others."""

    def __init__(self):
        self.wall, self.busy, self.own = time.monotonic(), busy_seconds(), own_seconds()

    def elapsed(self) -> float:
        """[s] Wall time since the window opened."""
        return time.monotonic() - self.wall

    def other_cores(self) -> float:
        """The machine's busy CPU time in the window less this process's, per second
        of the window: the cores others used (0 for an empty window)."""
        wall = self.elapsed()
        if wall <= 0:
            return 0.0
        others = (busy_seconds() - self.busy) - (own_seconds() - self.own)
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
    -0.438
    >>> round(pool_saving(2000, 0.03, 2), 1)  # a large one: processes
    26.4
    >>> round(pool_saving(150, 0.08, 2, warm_up=2.1), 1)  # a model slow to derive
    2.7
    """
    if workers <= 1:
        return -POOL_STARTUP - warm_up
    return runs * seconds * (1 - (1 + POOL_OVERHEAD) / workers) - POOL_STARTUP - warm_up


def thread_saving(runs: int, seconds: float, released: float, threads: int) -> float:
    """[s] What ``threads`` threads save against one for ``runs`` runs of ``seconds``
    each, of which the share ``released`` [-] runs in C without the GIL: the GIL-held
    rest of every run is done one at a time, so the runs take ``runs·seconds·max(1 −
    released, 1/threads)·(1 + THREAD_OVERHEAD)``, and each thread but the first opens its
    plants (:data:`THREAD_STARTUP`).

    Examples
    --------
    >>> round(thread_saving(80, 0.0034, 0.8, 2), 3)  # a tune's runs of the loop in C
    0.086
    >>> thread_saving(80, 0.014, 0.0, 2) < 0  # the Python loop: the GIL all along
    True
    """
    if threads <= 1:
        return -THREAD_STARTUP
    spent = runs * seconds * max(1.0 - released, 1.0 / threads) * (1 + THREAD_OVERHEAD)
    return runs * seconds - spent - THREAD_STARTUP * (threads - 1)


class AutoSession:
    """What :class:`AutoExecutor` holds for one command: this process's plants, the times
    of the first runs, and a :class:`WorkerPool` or a :class:`ThreadSession` once the rule
    chooses one (kept for the later plans)."""

    def __init__(self, workers: int, expected: int | None, stack: contextlib.ExitStack):
        self.workers, self.expected, self.stack = workers, expected, stack
        self.plants: PlantCache = stack.enter_context(plant_session())
        self.pool: WorkerPool | ThreadSession | None = None
        self.choice: str | None = None
        self.times: list[float] = []  # [s] of the runs timed here
        self.released: list[float] = []  # [s] of each, in the loop in C (the GIL released)
        #: a run's plant may be instantiated only once per process: no threads
        self.one_at_a_time = False
        self.window = CpuWindow()

    def run(self, context: RunContext, requests, on_row: OnRow) -> None:
        todo, count = feed(requests), len(requests)
        if context.user_code:
            self._isolated(context, todo, count, on_row)
            return
        total = self.expected if self.expected is not None else count
        while count and self.choice is None:
            count -= self._probe(context, todo.get_nowait(), on_row)
            remaining = count if self.expected is None else total - len(self.times)
            probed = len(self.times) >= PROBE_RUNS and self.window.elapsed() >= PROBE_SECONDS
            # no pool could pay, or threads win even if one did: waiting for the window
            # (which only the pool's choice needs) would leave the cores idle
            early = len(self.times) >= PROBE_RUNS and \
                self._rule(remaining, 0.0)[0] != "processes"
            if probed or early or remaining <= 0:
                self._choose(max(0, remaining))
        if isinstance(self.pool, WorkerPool):
            self.pool.launch(context, count)
            while count and self.pool.starting():  # its start-up behind runs here
                count -= self._probe(context, todo.get_nowait(), on_row)
        if self.pool is not None:
            self.pool.run(context, todo, on_row, count)
        else:
            for request in each_request(todo):
                on_row(execute_run(context, request, self.plants))

    def start_isolated(self, context: RunContext) -> None:
        """Start the worker that the runs of code not ours will first run in (its
        imports, its plant opened) now, while the command checks their plan in a process
        of its own: the two start side by side, not one after the other. Once only."""
        if self.pool is None:
            self.pool = self.stack.enter_context(pool_session(1))
            self.pool.launch(context, 1)

    def _isolated(self, context: RunContext, todo, count: int, on_row: OnRow) -> None:
        """Every run in a worker process, since the runs execute code not ours that may
        crash or hang (``context.user_code``): the first ones in one worker, timed by
        their rows (more of them while every one crashed or hung, which gives no time),
        then the rest on as many workers as the rule says pay."""
        def timed(row: dict) -> None:
            if row.get("_wall_time") is not None:
                self.times.append(row["_wall_time"])
                self.released.append(0.0)  # never threads: their share in C is moot
            on_row(row)

        if not isinstance(self.pool, WorkerPool):
            self.pool = self.stack.enter_context(pool_session(1))
        pool, total = self.pool, self.expected if self.expected is not None else count
        if self.choice is None:
            while count and not self.times:  # runs that crashed or hung give no time
                first = min(count, PROBE_RUNS)
                pool.run(context, todo, timed, first)
                count -= first
            if self.times:  # else every run failed: they all ran in the one worker
                self._choose(max(0, total - len(self.times)), isolated=True)
        pool.run(context, todo, on_row, count)

    def _probe(self, context: RunContext, request, on_row: OnRow) -> int:
        """Run ``request`` here, timed (its plant opened outside the time); 1."""
        request = request.resolved(context)
        plant = self.plants.get(request.scenario.plant)[1]
        self.one_at_a_time = self.one_at_a_time or single_instance(plant)
        released = released_seconds()
        row = execute_run(context, request, self.plants)
        on_row(row)
        self.times.append(row["_wall_time"])
        self.released.append(released_seconds() - released)
        return 1

    def _rule(self, remaining: int, others: float,
              isolated: bool = False) -> tuple[str, int, str]:
        """``(choice, cores, why)`` for the ``remaining`` runs, from the runs timed so
        far (their median, what those above it cost beyond it, and the share of each in
        C) with ``others`` cores kept busy by other processes: threads where they save
        more than a pool (runs of our own code need no isolation); else the pool where it
        pays; else serial. ``isolated`` runs (code not ours, which may crash or hang) have
        neither threads nor serial: the pool, or one worker."""
        seconds = sorted(self.times)[len(self.times) // 2]
        warm_up = sum(max(0.0, t - seconds) for t in self.times)
        shares = sorted(r / t for r, t in zip(self.released, self.times, strict=True) if t > 0)
        released = shares[len(shares) // 2] if shares else 0.0
        workers = idle_cores(min(self.workers, max(1, remaining)), others)
        saving = pool_saving(remaining, seconds, workers, warm_up)
        threaded = thread_saving(remaining, seconds, released, workers)
        if threaded > max(0.0, saving) and not isolated and not self.one_at_a_time:
            return "threads", workers, (f"{workers} threads (a run takes {seconds * 1e3:.1f} "
                                        f"ms, {released:.0%} of it in C; they save about "
                                        f"{threaded:.2g} s)")
        if saving > 0:
            return "processes", workers, (f"{workers} worker processes (a run takes "
                                          f"{seconds * 1e3:.0f} ms; the pool saves about "
                                          f"{saving:.2g} s)")
        if isolated:
            return "processes", 1, ("1 worker process (the runs execute code not ours, an "
                                    "FMU file or a user's model: in a worker a crash or a "
                                    "hang is one run's; more workers would cost more than "
                                    "they save)")
        return "serial", workers, "serial (a pool would cost more than it saves)"

    def _choose(self, remaining: int, isolated: bool = False) -> None:
        """The :meth:`_rule`'s choice, the pool or the threads started (for ``isolated``
        runs, the pool of one worker they started in grown); one line on stderr. The
        cores other processes keep busy are measured over the window of the timed runs,
        if it is long enough for the CPU counters' ticks; else taken as none (a shorter
        window is an early choice of threads or serial, which a busy core does not make
        worse than serial)."""
        others = self.window.other_cores() if self.window.elapsed() >= PROBE_SECONDS else 0.0
        self.choice, workers, why = self._rule(remaining, others, isolated)
        if isolated:
            self.pool.workers = workers
        elif self.choice == "threads":
            self.pool = ThreadSession(workers, self.plants)
            self.stack.callback(self.pool.close)
        elif self.choice == "processes":
            self.pool = self.stack.enter_context(pool_session(workers))
        total = remaining + len(self.times)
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
