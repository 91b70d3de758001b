"""The ``dask`` executor: runs as Dask tasks, each in an isolated child of its Dask worker.

Runs are Dask tasks (``scheduler`` address, or ``dask_local`` workers of a LocalCluster
on 127.0.0.1). Inside each Dask worker thread the run goes to the same kind of child
process as the ``processes`` executor's, so a crash or a hang never kills the Dask
worker.

Imports: errors, batch.dask_cluster, batch.run, batch.store, batch.worker_process.
"""

from __future__ import annotations

import atexit
import contextlib
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

from gpi_cosim.batch.dask_cluster import check_scheduler, dask_client
from gpi_cosim.batch.run import RunContext, RunRequest, failure_row
from gpi_cosim.batch.store import Status
from gpi_cosim.batch.worker_process import (
    WorkerProcess,
    capped_workers,
    check_count,
    check_flag_count,
    usable_cores,
)
from gpi_cosim.errors import one_line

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
        check_flag_count(args.dask_local, "--dask-local")
        if args.scheduler is not None:
            check_scheduler(args.scheduler, "--scheduler")
        return {"scheduler": args.scheduler, "dask_local": args.dask_local}

    @classmethod
    def check_options(cls, options) -> None:
        check_count(options.dask_local, "dask_local")
        if options.scheduler is not None:
            check_scheduler(options.scheduler, "scheduler")

    @classmethod
    def from_options(cls, options) -> DaskExecutor:
        return cls(scheduler=options.scheduler, local_workers=capped_workers(
            options.dask_local, options.oversubscribe, "--dask-local"))

    def session(self) -> contextlib.AbstractContextManager:
        return dask_client(self.scheduler, self.local_workers or usable_cores())

    def run(self, session, context: RunContext, requests: list[RunRequest],
            on_row: Callable[[dict], None]) -> None:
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
