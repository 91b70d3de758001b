"""A Dask client for a sweep: of a remote scheduler, or of a LocalCluster it owns.

A LocalCluster's workers keep every file (Dask's scratch space, the FMUs their child
processes extract) in one temporary folder, removed after the cluster is closed, even
if a worker was killed. SIGINT and SIGTERM are held back while the cluster starts, so
that a half-started cluster is never left behind, and the workers' stderr goes to a log
in that folder: a Ctrl-C sent to the whole process group interrupts them too, and their
tracebacks must not bury the one line the command prints.

Imports: errors, batch.run.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import shutil
import signal
import sys
import tempfile
import threading

from gpi_cosim.errors import GpiCosimError, one_line

#: Seconds to wait for a Dask scheduler to answer.
_SCHEDULER_TIMEOUT = 30.0
#: ``tcp://HOST:PORT`` or ``HOST:PORT`` (HOST a name, an IPv4 or a bracketed IPv6 address).
_ADDRESS = re.compile(r"(?:tcp://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})")


def check_scheduler(address: str, flag: str = "--scheduler") -> str:
    """Refuse a Dask scheduler address not of the form ``tcp://HOST:PORT`` or ``HOST:PORT``.

    Raises
    ------
    GpiCosimError
        One line naming ``flag`` and the expected form.
    """
    match = _ADDRESS.fullmatch(address) if isinstance(address, str) else None
    if match is None or not 0 < int(match.group(2)) < 65536:
        raise GpiCosimError(f"{address!r} is not a Dask scheduler address", key=flag,
                            fix="write tcp://HOST:PORT or HOST:PORT, e.g. tcp://10.0.0.5:8786")
    return address


@contextlib.contextmanager
def _stderr_to(path: str):
    """Point file descriptor 2 at ``path`` while the block runs.

    The worker processes a LocalCluster starts meanwhile inherit it: a Ctrl-C sent to
    the whole process group interrupts them too, and their tracebacks (and Dask's logs)
    must not bury the one line this process prints. What they report that matters
    reaches this process through their tasks.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    log = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    try:
        os.dup2(log, 2)
        yield
    finally:
        os.close(log)
        os.dup2(saved, 2)
        os.close(saved)


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT and SIGTERM back while the block runs; they arrive when it ends.

    So a Ctrl-C never leaves a half-started LocalCluster behind (that nothing closes),
    and the threads the cluster starts inherit the mask: only this thread gets them.
    """
    handled = {signal.SIGINT, signal.SIGTERM}
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, handled)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _local_client(local_workers: int, resources: contextlib.ExitStack):
    """A client of a LocalCluster on 127.0.0.1 that ``resources`` closes.

    Every file of the cluster (Dask's scratch space, the FMUs its workers' children
    extract) lies in one temporary folder, removed after the cluster is closed.
    """
    from distributed import Client, LocalCluster

    folder = tempfile.mkdtemp(prefix="gpi-cosim-dask-")
    resources.callback(shutil.rmtree, folder, ignore_errors=True)
    try:
        with _signals_deferred(), _stderr_to(os.path.join(folder, "workers.log")):
            cluster = LocalCluster(n_workers=local_workers, threads_per_worker=1,
                                   processes=True, host="127.0.0.1", dashboard_address=None,
                                   local_directory=folder, env={"TMPDIR": folder},
                                   silence_logs=logging.CRITICAL)  # errors reach us
            resources.callback(cluster.close)
            client = Client(cluster)
            resources.callback(client.close)
        return client
    except Exception as error:  # noqa: BLE001 - any start-up failure is one line
        raise GpiCosimError(f"cannot start a Dask LocalCluster of {local_workers} "
                            f"workers ({one_line(error)}); check --dask-local, or "
                            "run without Dask") from None


def _client(scheduler: str | None, local_workers: int, resources: contextlib.ExitStack):
    """A Dask client of ``scheduler``, or of a LocalCluster; ``resources`` closes it."""
    from distributed import Client

    if scheduler is None:
        return _local_client(local_workers, resources)
    try:
        client = Client(scheduler, timeout=_SCHEDULER_TIMEOUT)
    except Exception as error:  # noqa: BLE001 - OSError, TimeoutError, ValueError…
        raise GpiCosimError(f"cannot reach the Dask scheduler at {scheduler} "
                            f"({one_line(error)}); check --scheduler") from None
    resources.callback(client.close)
    return client


@contextlib.contextmanager
def dask_client(scheduler: str | None, local_workers: int | None):
    """A Dask client: of the scheduler at ``scheduler``, or of a LocalCluster of
    ``local_workers`` workers on 127.0.0.1 (closed on exit).

    Raises
    ------
    GpiCosimError
        If distributed is missing, the address is malformed, the scheduler cannot be
        reached or the LocalCluster cannot start: one line.
    """
    if scheduler is not None:
        check_scheduler(scheduler)
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise GpiCosimError("the Dask executor needs dask[distributed]: pip install "
                            "'dask[distributed]'") from None
    with contextlib.ExitStack() as resources:
        yield _client(scheduler, local_workers, resources)
