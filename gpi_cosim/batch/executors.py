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
    Batches of runs as Dask tasks (``scheduler`` address, or ``dask_local`` workers of a
    LocalCluster on 127.0.0.1), a bounded number in flight; each Dask worker thread
    runs them in the same kind of child process, so a crash or a hang never kills the
    Dask worker. FMUs and a user's model module travel by content (sha256), traces come
    back: the workers share no disk with this process
    (:mod:`gpi_cosim.batch.dask_executor`). A LocalCluster's workers keep their files in
    one temporary folder that this process removes when the cluster is closed, even
    after a kill.

``workers`` and ``dask_local`` are capped at the usable cores, with one warning line on
stderr, unless ``oversubscribe`` is set (:func:`capped_workers`).

:data:`EXECUTORS` is the only list of executors. An executor is a frozen dataclass of
its own options; its class adds its command-line flags (:meth:`Executor.add_arguments`),
says which were given (:meth:`Executor.chosen`), turns them into its fields of
:class:`~gpi_cosim.batch.sweep.SweepOptions` (:meth:`Executor.options_from_arguments`),
checks those fields (:meth:`Executor.check_options`) and is built from them
(:meth:`Executor.from_options`). Adding an executor is one class here and one line in
:data:`EXECUTORS`.

The Dask executor lives in :mod:`gpi_cosim.batch.dask_executor`, and
:class:`WorkerProcess` with the worker counts in :mod:`gpi_cosim.batch.worker_process`.

Imports: batch.dask_cluster, batch.dask_executor, batch.run, batch.worker_process.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from gpi_cosim.batch.dask_cluster import check_scheduler  # noqa: F401 - re-exported
from gpi_cosim.batch.dask_executor import DaskExecutor
from gpi_cosim.batch.run import PlantCache, RunContext, RunRequest, execute_run
from gpi_cosim.batch.worker_process import (  # noqa: F401 - re-exported
    MAX_PROCESSES,
    WorkerProcess,
    capped_workers,
    check_count,
    check_flag_count,
    usable_cores,
)

#: The executor of a sweep given no executor flag.
DEFAULT_EXECUTOR = "processes"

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
        plants = PlantCache()
        try:
            for request in requests:
                on_row(execute_run(context, request, plants))
        finally:
            plants.close()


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
        check_flag_count(args.workers, "--workers")
        return {"workers": args.workers}

    @classmethod
    def check_options(cls, options) -> None:
        check_count(options.workers, "workers")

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


#: Every executor, by the name SweepOptions.executor gives; the order of the flags.
EXECUTORS: dict[str, type[Executor]] = {
    SerialExecutor.name: SerialExecutor,
    ProcessesExecutor.name: ProcessesExecutor,
    DaskExecutor.name: DaskExecutor,
}
