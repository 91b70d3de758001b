"""``run``'s figure drawn by a process forked before the loop, on the machine's other core.

Importing matplotlib and drawing the first figure of a process take about as long as
importing pandas and FMPy and running the paper's loop (0.4 to 0.6 s each). A process
forked once the scenario is loaded imports matplotlib while this one imports the loop's
libraries and runs it; it then receives the run's trace columns (NumPy arrays: it imports
no pandas), metrics and verdict, draws :meth:`~gpi_cosim.sim.result.SimulationResult.plot`
of the same scenario (its copy from the fork) and sends the PNG back, which this
process writes.

Nothing is lost and no error changes: if the figure process cannot be used (no
``fork``: not Linux; a thread of this process could hold a lock the copy needs; the
fork failed; the figure process died, timed out or raised), :func:`figure_drawer`'s
``finish`` draws in this process, exactly as without a figure process, and so raises
what that raises. The figure process talks over a
:class:`~gpi_cosim.batch.isolation.Channel`, ignores Ctrl-C (this process handles it),
dies with this process, writes no file and nothing to stdout, and ends by ``os._exit``:
it runs none of this process's clean-up, which stays this process's.

``plot`` draws the trace's columns there as everywhere, the arrays a mapping of names,
which the built-in models' figure hooks read as such; a run whose model has a hook of
its own (a plug-in's ``response_style``, which gets the DataFrame) is drawn here
(:func:`~gpi_cosim.sim.result.drawn_by_the_package`).

Imports: batch.isolation (its Channel and die_with_parent), sim.result.
"""

from __future__ import annotations

import contextlib
import gc
import io
import os
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

from gpi_cosim.batch.isolation import Channel, die_with_parent
from gpi_cosim.sim.result import SimulationResult, drawn_by_the_package

#: Seconds this process waits for the figure process to read the run, and then for its
#: answer, before it kills it and draws itself [s]: a first figure takes under a second;
#: matplotlib's font cache, built once per user, can take tens of seconds.
ANSWER_TIMEOUT = 120.0

#: ``draw(result, path) -> finish`` (:func:`figure_drawer`).
Draw = Callable[[SimulationResult, Path], Callable[[], None]]


def can_fork() -> bool:
    """Whether a figure process may be forked now: on Linux, with no thread but this one
    (a fork copies only the calling thread, and a lock another holds stays held)."""
    return sys.platform.startswith("linux") and threading.active_count() == 1


class FigureProcess:
    """A forked process that imports matplotlib at once, then draws one run's figure.

    Parameters
    ----------
    scenario : Scenario
        The loaded scenario whose run it will draw (the process keeps its copy).
    """

    def __init__(self, scenario):
        from_parent, to_child = os.pipe()  # (read end, write end)
        from_child, to_parent = os.pipe()
        for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
            stream.flush()
        try:
            with warnings.catch_warnings():  # Python 3.12+ counts native threads too: the
                # BLAS pool numpy starts, which is idle and handles a fork (pthread_atfork)
                warnings.filterwarnings("ignore", ".*multi-threaded.*fork",
                                        DeprecationWarning)
                self.pid = os.fork()
        except OSError:  # no process to spare (EAGAIN, ENOMEM): the caller draws
            for fd in (from_parent, to_child, from_child, to_parent):
                os.close(fd)
            raise
        if self.pid == 0:
            try:
                os.close(to_child)
                os.close(from_child)
                _serve(Channel(from_parent, to_parent), scenario)
            finally:
                os._exit(0)
        os.close(from_parent)
        os.close(to_parent)
        self.channel = Channel(from_child, to_child)

    def send(self, result: SimulationResult) -> None:
        """Give the process ``result`` to draw; returns once it has the run, which it
        draws meanwhile (:meth:`done` returns the figure)."""
        columns = dict(result.columns)
        try:
            self.channel.send((columns, result.metrics, result.verdict), ANSWER_TIMEOUT)
            self.channel.close_write()
        except OSError:  # it died (a broken pipe) or hangs (TimeoutError) before reading
            self.close()

    def done(self) -> bytes | None:
        """Wait for the process's answer (at most :data:`ANSWER_TIMEOUT`) and end it: the
        figure as PNG bytes, or None if the process did not draw it."""
        try:
            ready = self.pid > 0 and self.channel.ready(ANSWER_TIMEOUT)
            answer = self.channel.receive() if ready else None
        finally:
            self.close()
        return answer[1] if isinstance(answer, tuple) and answer[0] == "png" else None

    def close(self) -> None:
        """End the figure process (SIGKILL unless it has ended) and reap it; idempotent."""
        if self.pid <= 0:
            return
        with contextlib.suppress(ProcessLookupError, ChildProcessError):
            if os.waitpid(self.pid, os.WNOHANG) == (0, 0):
                os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
        self.pid = -1
        self.channel.close()


def _serve(channel: Channel, scenario) -> None:
    """The figure process: import matplotlib, then draw the one run it receives,
    ``(columns, metrics, verdict)``, and answer ``("png", bytes)``; on an error, end with
    no answer (the parent draws, and so reports the error as it always did). It writes
    no file: the parent writes the figure where its other files go.

    The collector is off: the process's work is bounded, it ends at once, and the
    matplotlib import alone would otherwise spend 0.1 s in collections.
    """
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    gc.disable()
    try:
        import matplotlib.backends.backend_agg  # noqa: F401 - what plot imports, now
        import matplotlib.figure  # noqa: F401

        request = channel.receive()
        if request is None:  # the parent ended without a run to draw
            return
        columns, metrics, verdict = request
        png = io.BytesIO()
        SimulationResult(columns=columns, metrics=metrics, scenario=scenario,
                         verdict=verdict).plot(png)
        channel.send(("png", png.getvalue()))
    except Exception:  # noqa: BLE001, S110 - the parent draws again and reports it
        pass


@contextlib.contextmanager
def figure_drawer(scenario, enabled: bool = True) -> Iterator[Draw | None]:
    """``draw(result, path) -> finish``, for the block: ``finish()`` returns once
    ``result``'s figure is saved as ``path`` [PNG]; None if not ``enabled``
    (``--no-plot``).

    Entered before the loop runs: where a fork is safe (:func:`can_fork`) and the figure
    is the package's own (:func:`~gpi_cosim.sim.result.drawn_by_the_package`), a
    :class:`FigureProcess` imports matplotlib meanwhile, and draws between ``draw`` and
    ``finish`` while the caller writes its other files; otherwise, or if it fails,
    ``finish`` calls :meth:`~gpi_cosim.sim.result.SimulationResult.plot` in this process
    (and raises what that raises). The figure process is ended when the block ends,
    however it ends.

    Parameters
    ----------
    scenario : Scenario
        The loaded scenario that the block runs.
    enabled : bool
        Whether the block draws a figure at all.
    """
    if not enabled:
        yield None
        return
    try:
        forked = can_fork() and drawn_by_the_package(scenario)
        process = FigureProcess(scenario) if forked else None
    except OSError:  # the fork failed: this process draws
        process = None

    def draw(result: SimulationResult, path: Path) -> Callable[[], None]:
        if process is not None:
            process.send(result)

        def finish() -> None:
            png = process.done() if process is not None else None
            if png is None:
                result.plot(path)
            else:
                path.write_bytes(png)
        return finish

    try:
        yield draw
    finally:
        if process is not None:
            process.close()
