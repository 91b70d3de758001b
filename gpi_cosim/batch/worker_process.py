"""Isolated worker processes, and how many of them a sweep may start.

:class:`WorkerProcess` is one :class:`~gpi_cosim.batch.isolation.Child` fed runs over
its pipe, killed and replaced on a crash or a timeout; the ``processes`` executor runs
one per core, and each Dask worker thread one of its own. :func:`usable_cores`,
:func:`capped_workers` and :func:`check_count` say how many.

Imports: errors, batch.isolation, batch.run, batch.store.
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque

from gpi_cosim.batch.isolation import Child, Message, TimedOut
from gpi_cosim.batch.run import WORKER_ENTRY, RunContext, RunRequest, failure_row
from gpi_cosim.batch.store import Status
from gpi_cosim.errors import GpiCosimError

_STARTUP_TIMEOUT = 120.0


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


def check_count(value, name: str) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                              or not 1 <= value <= MAX_PROCESSES):
        raise GpiCosimError(f"{name} must be an integer from 1 to {MAX_PROCESSES}, got "
                            f"{value!r}")


def check_flag_count(value, flag: str) -> None:
    if value is not None and not 1 <= value <= MAX_PROCESSES:
        raise GpiCosimError(f"{flag} must be from 1 to {MAX_PROCESSES} processes, got {value}")


class WorkerProcess:
    """A child process that executes runs; killed and replaced on crash or timeout.

    Parameters
    ----------
    context : RunContext
        The child's ``init`` message.
    entry : str
        The child's program (a :class:`~gpi_cosim.batch.isolation.Child` entry):
        :data:`~gpi_cosim.batch.run.WORKER_ENTRY` unless the host needs its own.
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
