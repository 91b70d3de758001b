"""The ``dask`` executor: batches of runs as Dask tasks, on a cluster without a shared disk.

Runs go to a Dask scheduler (``scheduler``), or to ``dask_local`` workers of a
LocalCluster on 127.0.0.1, as Dask's own best practices ask:

- **Batches.** A task holds many runs, about :data:`BATCH_SECONDS` of work: the first
  batches are sized from the plan (``stop_time / sample_period`` steps at an assumed cost
  per step, :class:`BatchSize`), the next ones from the measured wall time of the runs
  that came back.
- **Bounded work in flight.** At most :data:`BATCHES_PER_THREAD` batches per worker
  thread are submitted at a time; the next is submitted as one finishes, and runs (and
  their scenarios) are built only then. The client's and the scheduler's memory stay
  flat whatever the sweep's size.
- **By content, never by path.** Every FMU of a run's plant and a user's plug-in model
  module travel as bytes keyed by sha256 (:mod:`gpi_cosim.batch.content`): each is
  the result of a task that holds the bytes (:func:`~gpi_cosim.batch.dask_worker.blob`),
  submitted once, fetched once per worker and cached in its ``local_directory``. Not
  scattered: scattered data dies with the one worker that holds it, and the batches
  that need it then wait for ever (dask/distributed#3149); a task's result the
  scheduler computes again. Traces come back
  in the rows and this process writes them. A worker needs gpi-cosim and its
  dependencies installed, and nothing else of the client's.
- **Small tasks on the scheduler.** A batch's sealed runs travel as one zlib-compressed
  pickle (:func:`~gpi_cosim.batch.dask_worker.seal_batch`): the runs of a sweep differ
  in a few values, so it is some 40 times smaller than the runs' own pickles, and the
  scheduler, through which every task passes, holds little per task.
- **Lost workers.** A batch whose worker dies is run again by Dask on another worker
  (the rows of a batch reach this process only when the batch is whole, so nothing is
  duplicated); the rows already received are journalled run by run, as always. A batch
  Dask gives up on (``KilledWorker``) records its runs as ``killed``, which a resumed
  sweep runs again.

Inside a Dask worker each thread runs its batches in an isolated child process
(:mod:`gpi_cosim.batch.dask_worker`), so a crash or a hang never kills the Dask worker.

Imports: errors, batch.dask_cluster, batch.dask_worker, batch.content, batch.run,
batch.store, batch.counts (the run machinery on use).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

from gpi_cosim.batch.counts import capped_workers, check_count, check_flag_count, usable_cores
from gpi_cosim.batch.dask_cluster import check_scheduler, dask_client
from gpi_cosim.errors import one_line

if TYPE_CHECKING:  # the run machinery is imported where used: the CLI's parser imports
    # this module (EXECUTORS), and must not pay for NumPy and FMPy
    from gpi_cosim.batch.run import RunContext, RunRequest

#: Seconds of work a batch should hold (Dask's advice: tasks of a second or more).
BATCH_SECONDS = 1.0
#: Batches in flight per Dask worker thread: one running, the next ones waiting there.
BATCHES_PER_THREAD = 3
#: The most runs in one batch.
MAX_BATCH = 2000
#: The assumed cost of a run before any has been measured: fixed [s] and per step [s].
_RUN_COST, _STEP_COST = 5e-3, 5e-6


@dataclass
class BatchSize:
    """How many runs make a batch of about :data:`BATCH_SECONDS`.

    Attributes
    ----------
    per_run : float
        The estimated wall time of one run [s]: from the plan, then measured.
    """

    per_run: float

    @classmethod
    def of(cls, scenario) -> BatchSize:
        """The plan's estimate: a fixed cost plus ``stop_time / sample_period`` steps."""
        steps = scenario.simulation.stop_time / scenario.controller.sample_period
        return cls(_RUN_COST + _STEP_COST * steps)

    @property
    def runs(self) -> int:
        """Runs in the next batch, from 1 to :data:`MAX_BATCH`."""
        return max(1, min(MAX_BATCH, round(BATCH_SECONDS / self.per_run)))

    def measured(self, rows: list[dict]) -> None:
        """Learn from a finished batch: the mean wall time of its runs."""
        walls = [row["_wall_time"] for row in rows if row.get("_wall_time")]
        if walls:
            self.per_run = max(sum(walls) / len(walls), 1e-6)


class _Flight:
    """The batches in flight of one sweep, and the blobs' tasks they depend on.

    Attributes
    ----------
    window : int
        Batches kept in flight: :data:`BATCHES_PER_THREAD` per Dask worker thread.
    """

    def __init__(self, client, context: RunContext, size: BatchSize,
                 feed: Iterator[RunRequest], total: int):
        self.client, self.context, self.size, self.feed = client, context, size, feed
        self.window = BATCHES_PER_THREAD * max(1, sum(client.nthreads().values()))
        #: So that a small sweep still gives every batch of the window some runs.
        self.spread = max(1, math.ceil(total / self.window))
        from gpi_cosim.batch.content import Shipment

        self.shipment = Shipment()
        self.blobs: dict = {}  # sha256 -> future of its bytes
        self.batches: dict = {}  # future -> its requests
        self.tag = f"{context.digest[:8]}-{uuid.uuid4().hex[:8]}"
        self.count = 0

    def _blobs(self, digests) -> dict:
        import dask

        from gpi_cosim.batch.dask_worker import blob

        for digest in digests:
            if digest not in self.blobs:
                # once per file and sweep, on purpose: not the warning of a big graph
                with dask.config.set({"distributed.admin.large-graph-warning-threshold":
                                      "1 TiB"}):
                    self.blobs[digest] = self.client.submit(
                        blob, self.shipment.blobs[digest], pure=False,
                        key=f"gpi-cosim-blob-{self.tag}-{digest[:16]}")
        return {digest: self.blobs[digest] for digest in digests}

    def submit(self, done) -> None:
        """Submit the next batch (none when the runs are all out) and add it to ``done``."""
        from gpi_cosim.batch.dask_worker import run_batch, seal_batch

        batch = [request.resolved(self.context) for request in
                 itertools.islice(self.feed, min(self.size.runs, self.spread))]
        if not batch:
            return
        fmus, modules = {}, set()
        for request in batch:
            files, archives = self.shipment.needs(request.scenario)
            fmus.update(files)
            modules.update(archives)
        self.count += 1
        future = self.client.submit(
            run_batch, self.context.without_plan(), fmus, tuple(sorted(modules)),
            self._blobs([*fmus.values(), *sorted(modules)]), seal_batch(batch), pure=False,
            key=f"gpi-cosim-batch-{self.tag}-{self.count}")
        self.batches[future] = batch
        done.add(future)

    def rows(self, future) -> list[dict]:
        """The rows of a finished batch: its runs', or ``killed``/``failed`` rows."""
        batch = self.batches.pop(future)
        try:
            rows = future.result()
        except Exception as error:  # noqa: BLE001 - e.g. a Dask worker lost too often
            return [_dask_failure(request, error) for request in batch]
        self.size.measured(rows)
        return rows

    def close(self) -> None:
        """Cancel what is still in flight, release the blobs, free the workers' FMUs."""
        with contextlib.suppress(Exception):
            self.client.cancel([*self.batches, *self.blobs.values()])
        from gpi_cosim.batch.dask_worker import close_dask_children

        with contextlib.suppress(Exception):  # best effort
            self.client.run(close_dask_children)


def _received(context: RunContext, row: dict) -> dict:
    """A row from a worker, its trace (if any) written to ``traces_dir`` here."""
    from gpi_cosim.batch.dask_worker import TRACE
    from gpi_cosim.batch.run import write_trace
    from gpi_cosim.batch.store import WRITE_ERROR

    data = row.pop(TRACE, None)
    if data is not None and context.traces_dir:
        problem = write_trace(Path(context.traces_dir), row["run_id"],
                              lambda partial: partial.write_bytes(data))
        if problem is not None:
            row[WRITE_ERROR] = problem
    return row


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
        """Batches of runs as Dask tasks, at most :data:`BATCHES_PER_THREAD` per worker
        thread in flight; each row (its trace written here) goes to ``on_row``."""
        from distributed import as_completed

        feed = iter(requests)
        first = next(feed, None)
        if first is None:
            return
        first = first.resolved(context)
        flight = _Flight(session, context, BatchSize.of(first.scenario),
                         itertools.chain([first], feed), len(requests))
        # on this sweep's client's loop: by default as_completed takes the process's
        # default client, another one if the caller made one since (and its futures
        # then never complete once that client closes)
        done = as_completed(loop=session.loop)
        try:
            for _ in range(flight.window):
                flight.submit(done)
            for future in done:
                for row in flight.rows(future):
                    on_row(_received(context, row))
                flight.submit(done)
        finally:
            flight.close()


def _dask_failure(request: RunRequest, error: Exception) -> dict:
    """The row of a Dask task that raised: ``killed`` if its Dask worker died."""
    from distributed import KilledWorker

    from gpi_cosim.batch.run import failure_row
    from gpi_cosim.batch.store import Status

    if isinstance(error, KilledWorker):
        return failure_row(request, Status.KILLED, f"its Dask worker died "
                           f"({one_line(error)}); the sweep runs it again when resumed")
    return failure_row(request, Status.FAILED, f"the Dask task failed: {one_line(error)}")
