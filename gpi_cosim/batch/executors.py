"""Executors: how the missing runs of a sweep are executed, behind one protocol.

``auto`` (the default)
    ``processes``, threads of this process (where the runs' loop is in C,
    :mod:`~gpi_cosim.batch.threads`) or ``serial``, whichever the first runs' measured
    cost says is fastest (:class:`AutoExecutor` states the rule), but always processes
    for runs of code not ours (an FMU file, a user's model), which may crash or hang;
    one line on stderr says the choice.
``serial``
    In this process, one run after the other. No isolation: a crashing FMU takes the
    sweep down, and ``timeout`` is not enforced. The plants stay open for the whole
    session (a tune's every design).
``threads``
    ``threads`` threads of this process (default: the usable cores), each with its own
    plants, kept for the session (:class:`~gpi_cosim.batch.threads.ThreadSession`): the
    loop in C runs without the GIL, so its runs share the cores with no worker to start.
    No isolation, as ``serial``.
``processes``
    ``workers`` child processes (default: the usable cores), each a
    :class:`~gpi_cosim.batch.isolation.Child` started once per session
    (:class:`WorkerPool`: a tune's designs share it) and fed runs over its pipe, at
    least ``depth`` runs queued at a time; a new plan's :class:`~gpi_cosim.batch.run.RunContext`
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

``workers``, ``threads`` and ``dask_local`` are capped at the usable cores, with one warning line on
stderr, unless ``oversubscribe`` is set (:func:`capped_workers`).

:data:`EXECUTORS` is the only list of executors. An executor is a frozen dataclass of
its own options; its class adds its command-line flags (:meth:`Executor.add_arguments`),
says which were given (:meth:`Executor.chosen`), turns them into its fields of
:class:`~gpi_cosim.batch.sweep.SweepOptions` (:meth:`Executor.options_from_arguments`),
checks those fields (:meth:`Executor.check_options`) and is built from them
(:meth:`Executor.from_options`). Adding an executor is one class here and one line in
:data:`EXECUTORS`.

Imports: errors, batch.auto, batch.dask_cluster, batch.pool, batch.run, batch.store,
batch.threads.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from gpi_cosim.batch.counts import capped_workers, check_count, check_flag_count, usable_cores
from gpi_cosim.batch.dask_executor import DaskExecutor

if TYPE_CHECKING:  # imported where used: the CLI's parser imports this module
    from gpi_cosim.batch.auto import AutoSession
    from gpi_cosim.batch.pool import OnRow
    from gpi_cosim.batch.run import PlantCache, RunContext, RunRequest


def __getattr__(name: str):
    """``pool_session``, ``plant_session`` and ``WorkerPool`` of :mod:`gpi_cosim.batch.pool`,
    imported on first use (re-exported for the executors' callers)."""
    if name in ("pool_session", "plant_session", "WorkerPool", "WorkerProcess"):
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
    #: Whether its runs of code not ours (an FMU file, a user's model) execute in this
    #: process (serial, threads): then so do the checks before them.
    in_process: ClassVar[bool] = False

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


# --- serial ------------------------------------------------------------------------------

@dataclass(frozen=True)
class SerialExecutor:
    """In this process, one run after the other, without isolation (for debugging)."""

    name: ClassVar[str] = "serial"
    in_process: ClassVar[bool] = True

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


# --- local threads or processes: a count flag ------------------------------------------

class _CountFlag:
    """An executor of N local threads or processes: its flag ``--FLAG N`` is its
    SweepOptions field (``workers`` or ``threads``), capped at the usable cores; its
    session (a :class:`WorkerPool` or a ThreadSession, kept for every plan) runs the
    requests, the calling thread driving them."""

    field: ClassVar[str]
    flag: ClassVar[str]
    help: ClassVar[str]

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument(cls.flag, type=int, help=cls.help)

    @classmethod
    def chosen(cls, args) -> list[str]:
        return [cls.flag] if getattr(args, cls.field, None) is not None else []

    @classmethod
    def options_from_arguments(cls, args) -> dict:
        check_flag_count(getattr(args, cls.field), cls.flag)
        return {cls.field: getattr(args, cls.field)}

    @classmethod
    def check_options(cls, options) -> None:
        check_count(getattr(options, cls.field), cls.field)

    @classmethod
    def from_options(cls, options):
        return cls(**{cls.field: capped_workers(getattr(options, cls.field),
                                                options.oversubscribe, cls.flag)})

    def run(self, session, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        session.run(context, requests, on_row)


# --- threads of this process (batch.threads) ---------------------------------------------

@dataclass(frozen=True)
class ThreadsExecutor(_CountFlag):
    """Threads of this process, each with its own plants: for runs whose loop is in C."""

    name: ClassVar[str] = "threads"
    in_process: ClassVar[bool] = True
    field: ClassVar[str] = "threads"
    flag: ClassVar[str] = "--threads"
    help: ClassVar[str] = ("N threads of this process, each with its own copy of the FMUs "
                           "(at most the usable cores, unless --oversubscribe): runs whose "
                           "loop is in C share the cores (its GIL released); no isolation, as "
                           "with --serial")
    threads: int | None = None

    def session(self) -> contextlib.AbstractContextManager:
        """A :class:`~gpi_cosim.batch.threads.ThreadSession` for every plan."""
        from gpi_cosim.batch.threads import thread_session

        return thread_session(self.threads or usable_cores())


# --- isolated worker processes (batch.pool) ----------------------------------------------

@dataclass(frozen=True)
class ProcessesExecutor(_CountFlag):
    """Isolated worker processes on this machine."""

    name: ClassVar[str] = "processes"
    field: ClassVar[str] = "workers"
    flag: ClassVar[str] = "--workers"
    help: ClassVar[str] = ("N local worker processes (at most the usable cores, unless "
                           "--oversubscribe); without an executor flag, auto chooses")
    workers: int | None = None
    depth: int = 2

    def session(self) -> contextlib.AbstractContextManager:
        """A :class:`WorkerPool` of ``workers`` (default: usable cores) for every plan: the
        calling thread drives every child, keeping runs queued in each child's pipe (at
        least ``depth``), so that no child waits for this process between runs."""
        from gpi_cosim.batch.pool import pool_session

        return pool_session(self.workers or usable_cores(), self.depth)


# --- auto: processes, threads or serial, whichever is fastest (batch.auto) --------------

@dataclass(frozen=True)
class AutoExecutor:
    """The fastest of ``processes``, threads and ``serial`` (the default).

    The first runs are timed, their plants opened beforehand, outside the time:
    :data:`~gpi_cosim.batch.auto.PROBE_RUNS` (3) of them and at least
    :data:`~gpi_cosim.batch.auto.PROBE_SECONDS` (0.25 s), unless the first three already
    show that no pool could pay, or that threads would beat it (the window measures the
    busy cores, which only the pool's choice needs). With ``c`` their median [s], ``w``
    what they cost beyond ``c`` each (a first run's imports, a nominal model's
    derivatives, which each worker would pay again), ``R`` runs left and ``W`` idle cores
    (the usable cores less those other processes kept busy meanwhile,
    :func:`~gpi_cosim.batch.auto.idle_cores`):

    - a pool saves ``R·c·(1 − 1.1/W) − 0.6 s − w``
      (:func:`~gpi_cosim.batch.auto.pool_saving`; 0.6 s is
      :data:`~gpi_cosim.batch.auto.POOL_STARTUP`, 0.1
      :data:`~gpi_cosim.batch.auto.POOL_OVERHEAD`);
    - if the runs' loop is in C for a share ``r`` of each (its GIL released), ``W``
      threads of this process (:mod:`~gpi_cosim.batch.threads`) save
      ``R·c·(1 − max(1 − r, 1/W)·1.15) − 0.03 s·(W − 1)``
      (:func:`~gpi_cosim.batch.auto.thread_saving`).

    The runs go to whichever saves more (this process runs on while the workers start),
    else on here one by one, as with ``--serial``. Threads and serial have no isolation
    (a crashing FMU would end the sweep, and ``--timeout`` is not enforced), which our
    own code does not need; runs that execute code not ours (a ``plant.fmu``, a system
    with one, a user's model: :func:`~gpi_cosim.sim.loop.runs_user_code`) never run in
    this process: the first three are timed in one worker process, and the rest go to
    ``W`` workers if the pool pays, else on in that one worker. An FMU that may be
    instantiated only once per process never runs in threads. One line on stderr says
    the choice, e.g. ``gpi-cosim: 12 runs: serial (a pool would cost more than it
    saves)`` or ``gpi-cosim: 80 runs: 2 threads (a run takes 3.0 ms, 84% of it in C; they
    save about 0.068 s)``. On 2 idle cores the pool pays from about 1.4 s of runs (e.g.
    45 runs of 30 ms); on a machine busy with other work, later. ``tune`` chooses once,
    for all its designs' runs. ``--serial``, ``--workers N``, ``--threads N``,
    ``--scheduler`` and ``--dask-local`` force an executor (so do the ``workers``,
    ``threads``, ``scheduler`` and ``dask_local`` fields of SweepOptions).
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
        if options.threads is not None:
            return ThreadsExecutor.from_options(options)
        if options.scheduler is not None or options.dask_local is not None:
            return DaskExecutor.from_options(options)
        return cls(workers=usable_cores())

    def expecting(self, runs: int) -> AutoExecutor:
        """This executor for a command that will execute about ``runs`` runs in all (a
        tune's designs × its set), which the rule then weighs instead of one plan's."""
        return replace(self, expected=runs)

    def session(self) -> contextlib.AbstractContextManager:
        from gpi_cosim.batch.auto import auto_session
        return auto_session(self.workers or usable_cores(), self.expected)

    def run(self, session: AutoSession, context: RunContext, requests: list[RunRequest],
            on_row: OnRow) -> None:
        session.run(context, requests, on_row)


#: Every executor, by the name SweepOptions.executor gives; the order of the flags.
EXECUTORS: dict[str, type[Executor]] = {
    AutoExecutor.name: AutoExecutor,
    SerialExecutor.name: SerialExecutor,
    ThreadsExecutor.name: ThreadsExecutor,
    ProcessesExecutor.name: ProcessesExecutor,
    DaskExecutor.name: DaskExecutor,
}
