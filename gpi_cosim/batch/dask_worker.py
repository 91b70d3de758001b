"""The Dask worker's side of a sweep: one task runs a batch of runs, in isolated children.

:func:`run_batch` is the Dask task. It writes the FMUs and module archives it was sent
into the worker's cache folder (:mod:`gpi_cosim.batch.content`: each blob once per
worker, by sha256), then feeds the batch's runs to this worker thread's
:class:`~gpi_cosim.batch.pool.WorkerProcess`, so a crash or a hang never kills
the Dask worker. The child (:func:`serve_located`) puts the module archives on its
``sys.path``, opens each run's sealed scenario with its plant rewritten onto the cached
FMUs, and returns each trace's Parquet bytes in the run's row (:data:`TRACE`) for the
client to write: nothing is read or written by a path of the client's.

Imports: batch.content, batch.run, batch.pool.
"""

from __future__ import annotations

import atexit
import pickle
import sys
import tempfile
import threading
import zlib
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path

from gpi_cosim.batch.content import cache_folder, localized, store_blob
from gpi_cosim.batch.pool import WorkerProcess
from gpi_cosim.batch.run import RunContext, RunRequest, serve

#: The row key of a trace's Parquet bytes, on its way back to the client.
TRACE = "_trace"
#: ``RunContext.traces_dir`` of a child that returns its traces instead of writing them.
RETURNED = "<returned to the client>"
#: The child program of a Dask worker thread.
ENTRY = "gpi_cosim.batch.dask_worker:serve_located"
#: Runs queued in a child's pipe at a time.
_DEPTH = 2

_CHILDREN: dict = {}
_LOCK = threading.Lock()


@dataclass(frozen=True)
class LocatedRequest(RunRequest):
    """A sealed run with where its files are on this worker.

    Attributes
    ----------
    files : tuple of (str, str)
        :func:`~gpi_cosim.batch.content.fmu_key` -> the cached FMU file.
    modules : tuple of str
        Cached module archives to put on ``sys.path`` before the scenario unpickles.
    """

    files: tuple = ()
    modules: tuple = ()


def close_dask_children() -> None:
    """Kill this Dask worker's child processes and remove their FMUs (at the end of a
    sweep, and when the Dask worker exits)."""
    with _LOCK:
        children = list(_CHILDREN.values())
        _CHILDREN.clear()
    for child in children:
        child.kill()


def _child(context: RunContext, files: dict[str, str]) -> WorkerProcess:
    """This thread's child for this sweep (a previous sweep's is killed)."""
    key = (threading.get_ident(), context.digest)
    with _LOCK:
        if not _CHILDREN:  # once per worker process (and again after a close)
            atexit.unregister(close_dask_children)
            atexit.register(close_dask_children)
        child = _CHILDREN.get(key)
        if child is None:
            for other in [k for k in _CHILDREN if k[0] == key[0]]:
                _CHILDREN.pop(other).kill()
            local = replace(context, folder=None, warm_up=localized(context.warm_up, files),
                            traces_dir=RETURNED if context.traces_dir else None)
            child = _CHILDREN[key] = WorkerProcess(local, entry=ENTRY)
    return child


def _execute(child: WorkerProcess, requests: list[RunRequest]) -> list[dict]:
    """Every request's row, ``_DEPTH`` runs queued in the child; after a crash or a
    timeout the runs queued behind go to a fresh child."""
    todo, rows = deque(requests), []
    while todo or child.inflight:
        todo.extendleft(reversed(child.unsent))
        child.unsent = []
        while todo and len(child.inflight) < _DEPTH:
            child.submit(todo.popleft())
        rows.append(child.collect())
    return rows


def blob(data: bytes) -> bytes:
    """A Dask task whose result is the bytes it holds (an FMU or a module archive): the
    scheduler computes it again if the worker that held the result dies."""
    return data


def seal_batch(requests: list[RunRequest]) -> bytes:
    """A batch's requests, sealed (:meth:`~gpi_cosim.batch.run.RunRequest.sealed`),
    pickled together and compressed (zlib level 1): what a task carries."""
    sealed = [request.sealed() for request in requests]
    return zlib.compress(pickle.dumps(sealed, pickle.HIGHEST_PROTOCOL), 1)


def run_batch(context: RunContext, fmus: dict[str, str], modules: tuple[str, ...],
              blobs: dict[str, bytes], batch: bytes) -> list[dict]:
    """A Dask task: run a batch of sealed runs in this worker thread's isolated child.

    Parameters
    ----------
    context : RunContext
        The client's.
    fmus : dict of str to str
        :func:`~gpi_cosim.batch.content.fmu_key` -> sha256 of every FMU the batch needs.
    modules : tuple of str
        sha256 of the module archives the batch needs.
    blobs : dict of str to bytes
        sha256 -> bytes (the results of the client's :func:`blob` tasks, resolved here).
    batch : bytes
        The batch's requests (:func:`seal_batch`): unpickled here, their scenarios
        sealed still (the child opens them).

    Returns
    -------
    list of dict
        One row per request, a trace's bytes under :data:`TRACE`.
    """
    requests = pickle.loads(zlib.decompress(batch))
    folder = cache_folder()
    files = {key: str(store_blob(folder, digest, blobs[digest], ".fmu"))
             for key, digest in fmus.items()}
    archives = tuple(str(store_blob(folder, digest, blobs[digest], ".zip"))
                     for digest in modules)
    located = [LocatedRequest(r.run_id, r.values, r.scenario, files=tuple(files.items()),
                              modules=archives) for r in requests]
    return _execute(_child(context, files), located)


class _Locating:
    """The child's channel, seen by :func:`~gpi_cosim.batch.run.serve`: each request
    arrives opened onto this worker's files, each row leaves with its trace's bytes."""

    def __init__(self, channel, traces: Path | None):
        self.channel, self.traces = channel, traces

    def receive(self):
        request = self.channel.receive()
        if request is None:
            return None
        for archive in request.modules:
            if archive not in sys.path:
                sys.path.append(archive)
        try:
            opened = request.opened()
        except Exception:  # noqa: BLE001 - serve opens it again and records why it fails
            return RunRequest(request.run_id, request.values, request.scenario)
        scenario = opened.scenario
        plant = localized(scenario.plant, dict(request.files)) or scenario.plant
        return RunRequest(opened.run_id, opened.values, replace(scenario, plant=plant))

    def ready(self, timeout: float | None) -> bool:
        """Whether a request (or end of file) can be read within ``timeout`` [s]."""
        return self.channel.ready(timeout)

    def send(self, message) -> None:
        kind, row = message
        if kind == "done" and self.traces is not None:
            path = self.traces / f"{row['run_id']}.parquet"
            if path.is_file():
                row[TRACE] = path.read_bytes()
                path.unlink()
        self.channel.send(message)


def serve_located(channel, context: RunContext) -> None:
    """The program of a Dask worker's child: :func:`~gpi_cosim.batch.run.serve` on
    :class:`LocatedRequest` runs, its traces written to its private ``TMPDIR`` and sent
    back in the rows."""
    traces = None
    if context.traces_dir == RETURNED:
        traces = Path(tempfile.gettempdir()) / "traces"
        context = replace(context, traces_dir=str(traces))
    serve(_Locating(channel, traces), context)
