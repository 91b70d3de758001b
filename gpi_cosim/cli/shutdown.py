"""An orderly end of a ``gpi-cosim`` command on SIGINT (Ctrl-C) and on SIGTERM.

:func:`run_command` runs a command so that

- SIGTERM raises :class:`Terminated`, a :class:`KeyboardInterrupt`, wherever Ctrl-C
  would raise KeyboardInterrupt: every ``finally`` runs, so open FMUs are closed, worker
  processes are killed and the finished runs of a sweep stay in its store;
- a second signal while it cleans up is ignored, so the cleanup finishes;
- a signal that comes while the main thread holds it back (``pthread_sigmask``: a Dask
  LocalCluster starting) waits for the hold's end, even when the kernel gave it to
  another thread (whose C-level handler has Python run the handler in the main thread
  at once, mask or not);
- everything the command and its processes put in ``$TMPDIR`` (FMU extraction folders,
  Dask's scratch space) lands in one private folder of ``$TMPDIR``, removed at the end
  however the command ended, so that an interruption at any point leaves nothing;
- the exit status is 130 after SIGINT and 143 after SIGTERM, with one line on stderr,
  whatever the interruption became on its way up (an extension module being imported
  turns it into an ImportError);
- a signal that finds this process inside native code that does not return (an FMU that
  hangs in a run of ``--serial``, where no worker's timeout holds) still ends it: Python
  runs a signal's handler only between bytecodes, so :class:`_Watchdog` sees the signal
  through :func:`signal.set_wakeup_fd` and, if the handler has not run within
  :data:`GRACE` seconds, removes the private folder and exits with the same status and
  line (the runs finished so far are in the store's journal already). The grace does
  not run while the main thread holds the signal back on purpose (a Dask LocalCluster
  starting), up to :data:`DEFERRED` seconds, and the line goes to the stderr the command
  started with, wherever file descriptor 2 points meanwhile.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable

#: The signals handled, and the exit status each gives (128 + its number).
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


class Terminated(KeyboardInterrupt):
    """SIGTERM: an interruption like Ctrl-C, told apart by its type."""


_active = threading.Event()
#: Seconds a signal's handler has to run before :class:`_Watchdog` ends the process.
GRACE = 2.0
#: Seconds the main thread may hold a signal back (blocked) before the grace runs anyway.
DEFERRED = 60.0


class _Watchdog:
    """Ends the process when a signal's Python handler does not run within :data:`GRACE`
    seconds: the main thread is then in native code that does not return.

    Parameters
    ----------
    handled : list
        Filled by the handler when it runs (it is the handler's ``stopping``).
    folder : str or None
        The private temporary folder, removed before the exit.
    """

    def __init__(self, handled: list, folder: str | None):
        self.handled, self.folder = handled, folder
        try:  # where the line goes, should fd 2 be pointed elsewhere
            self.stderr: int | None = os.dup(2)
        except OSError:  # no stderr at all (closed by the caller)
            self.stderr = None
        self.main = threading.main_thread().native_id
        self.read, self.write = os.pipe()
        os.set_blocking(self.write, False)
        self.previous = signal.set_wakeup_fd(self.write, warn_on_full_buffer=False)
        self.thread = threading.Thread(target=self._watch, name="gpi-cosim-signals",
                                       daemon=True)
        self.thread.start()

    def _watch(self) -> None:
        try:
            while data := os.read(self.read, 64):  # empty at the end: the pipe is closed
                number = next((n for n in data if n in EXIT_STATUS), None)
                if number is None or self._handled_in_time(number):
                    continue
                name = "terminated (SIGTERM)" if number == signal.SIGTERM else \
                    "interrupted (SIGINT)"
                line = (f"gpi-cosim: {name} inside native code that did not return (a hung "
                        "FMU?); finished work is kept\n")
                with contextlib.suppress(OSError, TypeError):  # TypeError: no stderr
                    os.write(self.stderr, line.encode())
                if self.folder is not None:
                    shutil.rmtree(self.folder, ignore_errors=True)
                _exit_now(EXIT_STATUS[number])
        finally:
            os.close(self.read)

    def _handled_in_time(self, number: int) -> bool:
        """Whether the handler runs within :data:`GRACE` seconds of the main thread not
        holding signal ``number`` back (held back, the grace waits, up to :data:`DEFERRED`)."""
        start = last = time.monotonic()
        graced = 0.0
        while not self.handled and graced < GRACE:
            time.sleep(0.02)
            now = time.monotonic()
            if not (now - start < DEFERRED and _blocked_in(self.main, number)):
                graced += now - last
            last = now
        return bool(self.handled)

    def stop(self) -> None:
        signal.set_wakeup_fd(self.previous)
        os.close(self.write)  # the watching thread reads the end, and stops
        if self.stderr is not None:
            os.close(self.stderr)


def _blocked_in(thread: int | None, number: int) -> bool:
    """Whether native thread ``thread`` blocks signal ``number`` (its ``SigBlk`` mask in
    ``/proc``; False where there is no ``/proc``)."""
    try:
        with open(f"/proc/self/task/{thread}/status", encoding="ascii") as status:
            mask = next(line for line in status if line.startswith("SigBlk:"))
    except (OSError, StopIteration):
        return False
    return bool(int(mask.split()[1], 16) >> (number - 1) & 1)


def _private_folder() -> tuple[str | None, dict]:
    """Make the private temporary folder and point ``tempfile`` and ``TMPDIR`` at it.

    Returns the folder (None if ``$TMPDIR`` is not writable) and what to restore.
    """
    saved = {"tempdir": tempfile.tempdir, "TMPDIR": os.environ.get("TMPDIR")}
    try:
        folder = tempfile.mkdtemp(prefix="gpi-cosim-")
    except OSError:  # the command reports an unusable $TMPDIR where it needs one
        return None, saved
    tempfile.tempdir = folder
    os.environ["TMPDIR"] = folder
    return folder, saved


def _restore(folder: str | None, saved: dict) -> None:
    if folder is None:
        return
    shutil.rmtree(folder, ignore_errors=True)
    tempfile.tempdir = saved["tempdir"]
    if saved["TMPDIR"] is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = saved["TMPDIR"]


@contextlib.contextmanager
def orderly_shutdown(keep_handlers: bool = False):
    """Handle SIGINT and SIGTERM as described in the module docstring, inside the block.

    Parameters
    ----------
    keep_handlers : bool
        Ignore the signals after the block (``SIG_IGN``: for the ``gpi-cosim`` process
        itself, so that a signal during interpreter shutdown is ignored); otherwise the
        previous handlers are restored (for callers of :func:`gpi_cosim.cli.main`).

    A no-op outside the main thread, and inside an active block.

    Yields
    ------
    list of int
        The signal received, once one is (empty before, and in a no-op block).
    """
    received: list[int] = []
    if _active.is_set() or threading.current_thread() is not threading.main_thread():
        yield received
        return
    stopping: list[int] = []

    def handler(number, frame):
        if stopping:
            return  # cleaning up after the first one
        if number in signal.pthread_sigmask(signal.SIG_BLOCK, ()):
            # another thread took it while this one holds it back on purpose: sent to
            # this thread, it waits (pending) until the hold ends, and comes back here
            signal.pthread_kill(threading.get_ident(), number)
            return
        stopping.append(number)
        received.append(number)
        raise Terminated() if number == signal.SIGTERM else KeyboardInterrupt()

    handled = set(EXIT_STATUS)
    signal.pthread_sigmask(signal.SIG_BLOCK, handled)  # nothing between these lines
    previous = {number: signal.signal(number, handler) for number in handled}
    folder, saved, watchdog = None, {}, None
    try:
        folder, saved = _private_folder()
        watchdog = _Watchdog(stopping, folder)
        _active.set()
        signal.pthread_sigmask(signal.SIG_UNBLOCK, handled)
        yield received
    finally:
        stopping.append(0)  # from here on, signals are ignored
        if watchdog is not None:
            watchdog.stop()
        _restore(folder, saved)
        _active.clear()
        signal.pthread_sigmask(signal.SIG_UNBLOCK, handled)  # a set-up that failed
        for number, old in previous.items():
            # kept: ignored by the kernel, not by our handler, which the interpreter's
            # finalization resets to the default (a late Ctrl-C then killed the process
            # after its work was done); SIG_IGN it leaves alone
            signal.signal(number, signal.SIG_IGN if keep_handlers else old)


def run_command(command: Callable[[], int], keep_handlers: bool = False) -> int:
    """``command()``'s exit status, or 130 after SIGINT and 143 after SIGTERM.

    Parameters
    ----------
    command : callable
        ``command() -> int``; it runs inside :func:`orderly_shutdown`.
    keep_handlers : bool
        See :func:`orderly_shutdown`.
    """
    received: list[int] = []
    try:
        with orderly_shutdown(keep_handlers) as received:
            return command()
    except BaseException:
        if not received:  # no signal of ours (or an outer block handles it)
            raise
    _forget_keyboard_interrupt()
    if received[0] == signal.SIGTERM:
        print("gpi-cosim: terminated (SIGTERM); finished work is kept", file=sys.stderr)
    else:
        print("gpi-cosim: interrupted (SIGINT); finished work is kept", file=sys.stderr)
    if keep_handlers:
        _exit_now(EXIT_STATUS[received[0]])
    return EXIT_STATUS[received[0]]


def _exit_now(status: int) -> None:
    """End this process with ``status`` without the interpreter's finalization.

    The cleanup is done by now (every ``finally`` ran, the private folder is gone). An
    interruption can leave an extension module half imported, or a thread of a native
    library mid-call, and finalizing the interpreter over it can abort the process
    ("Fatal Python error: PyThreadState_Get") after the one line was printed.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(status)


def _forget_keyboard_interrupt() -> None:
    """Clear CPython's record of a KeyboardInterrupt that left code run by ``exec`` of a
    string (as numpy and scipy do while they are imported).

    CPython then ends the process by SIGINT, not with the status :func:`run_command`
    returns; each ``exec`` of a string resets that record first.
    """
    exec("pass", {})  # noqa: S102 - a constant, for its side effect
