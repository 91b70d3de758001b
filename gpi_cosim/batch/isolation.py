"""The one child-process protocol: FMU code runs where its crash or hang is survivable.

Sweeps (one long-lived worker per core, fed run after run) and ``gpi-cosim check`` (one
child per check session) both run FMU code through :class:`Child`. The parent and the
child talk over a private pair of pipes in length-prefixed pickle frames; the child's
stdout is discarded and the tail of its stderr is kept for error messages. A child

- is a fresh ``python -c`` interpreter that imports only what its entry point needs,
  with the parent's ``sys.path`` (:func:`child_environment`);
- receives one ``init`` message, then runs ``entry(channel, init)``, where ``entry`` is a
  ``"package.module:function"`` name and ``channel`` a :class:`Channel`;
- dies with its parent (Linux ``PR_SET_PDEATHSIG``) and ignores Ctrl-C, which the
  parent handles;
- has a private temporary folder (its ``TMPDIR``, where its FMUs are extracted), which
  the parent creates before it starts the child and removes once the child is gone,
  however it ended: even a child killed with SIGKILL leaves nothing in ``$TMPDIR``.

:meth:`Child.receive` returns exactly one of three outcomes, told apart by type, never by
the text of a message: :class:`Message` (the child answered), :class:`Died` (it crashed
or exited; ``reason`` is the one-line explanation every caller shows, and
:attr:`Died.killed` tells a kill from outside, such as the OOM killer's SIGKILL, from a
crash) or :class:`TimedOut`.

Imports: errors.
"""

from __future__ import annotations

import math
import os
import pickle
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gpi_cosim.errors import GpiCosimError

#: The largest accepted timeout [s] (about 11.6 days).
MAX_TIMEOUT = 1e6
#: Seconds a run may take in an isolated worker, unless told otherwise.
DEFAULT_TIMEOUT = 60.0
#: The ``--timeout`` option's help, of the commands that run sweeps.
TIMEOUT_HELP = (f"seconds one run may take before it is recorded as timeout (finite, > 0 and "
                f"<= {MAX_TIMEOUT:.0f}; default {DEFAULT_TIMEOUT:g})")
_HEADER = struct.Struct(">I")
#: Bytes a channel asks the pipe for at a time (a pipe holds 64 KiB).
_READ_SIZE = 1 << 16
#: Seconds :meth:`Child.receive` waits at a time before it looks again.
_POLL = 0.25
_CHILD_CODE = "from gpi_cosim.batch.isolation import child_main; child_main()"
#: Signals that end a process from outside (the OOM killer, ``kill``, a job scheduler);
#: any other signal (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT...) is a crash.
OUTSIDE_SIGNALS = frozenset({"SIGKILL", "SIGTERM"})


@dataclass(frozen=True)
class Message:
    """The child answered with ``value``."""

    value: Any


@dataclass(frozen=True)
class Died:
    """The child ended without answering.

    Attributes
    ----------
    reason : str
        One line, e.g. "the worker process died of SIGSEGV (a crash in the FMU?)".
    signal : str or None
        The signal's name when a signal ended it.
    exit_code : int or None
        Its exit status otherwise.
    sent_by_parent : bool
        The parent sent the signal itself (it killed a child that did not answer).
    """

    reason: str
    signal: str | None = None
    exit_code: int | None = None
    sent_by_parent: bool = False

    @property
    def killed(self) -> bool:
        """Killed from outside (SIGKILL or SIGTERM the parent did not send), not crashed."""
        return self.signal in OUTSIDE_SIGNALS and not self.sent_by_parent


@dataclass(frozen=True)
class TimedOut:
    """No answer within ``seconds`` [s]."""

    seconds: float


Outcome = Message | Died | TimedOut


class Channel:
    """Length-prefixed pickle frames over two pipe file descriptors.

    Reads take what the pipe holds, up to :data:`_READ_SIZE` bytes, into a buffer: one
    system call per frame, or none for a frame that came with the one before.
    """

    def __init__(self, read_fd: int, write_fd: int):
        self.read_fd = read_fd
        self.write_fd = write_fd
        self._poll: select.poll | None = None  # of read_fd, made on first wait
        self._buffer = bytearray()

    def send(self, message: Any, timeout: float | None = None) -> None:
        """Write one message: it blocks while the pipe is full, for at most ``timeout``
        [s] in all if given (then :class:`TimeoutError`, with part of it written)."""
        payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        data = memoryview(_HEADER.pack(len(payload)) + payload)
        if timeout is None:
            while data:
                data = data[os.write(self.write_fd, data):]
            return
        deadline = time.monotonic() + timeout
        os.set_blocking(self.write_fd, False)  # a blocking write waits for all of it
        try:
            poll = select.poll()
            poll.register(self.write_fd, select.POLLOUT)
            while data:
                if not poll.poll(1000.0 * max(0.0, deadline - time.monotonic())):
                    raise TimeoutError(f"the other side read nothing for {timeout:g} s")
                try:
                    data = data[os.write(self.write_fd, data):]
                except BlockingIOError:  # writable by poll, yet full: wait again
                    continue
        finally:
            os.set_blocking(self.write_fd, True)

    def receive(self) -> Any:
        """The next message, or None when the other side closed its end."""
        if not self._fill(_HEADER.size):
            return None
        end = _HEADER.size + _HEADER.unpack_from(self._buffer)[0]
        if not self._fill(end):
            return None
        payload = bytes(memoryview(self._buffer)[_HEADER.size:end])
        del self._buffer[:end]
        return pickle.loads(payload)

    def ready(self, timeout: float | None) -> bool:
        """Whether a message (or end of file) can be read within ``timeout`` [s]."""
        buffered = self._buffer
        if len(buffered) >= _HEADER.size and \
                len(buffered) >= _HEADER.size + _HEADER.unpack_from(buffered)[0]:
            return True  # a whole frame came with the one before
        fd, poll = self.read_fd, self._poll  # another thread may close the channel
        if fd < 0:
            raise ValueError("the channel is closed")
        if poll is None:
            poll = self._poll = select.poll()
            poll.register(fd, select.POLLIN)
        return bool(poll.poll(None if timeout is None else 1000.0 * timeout))

    def _fill(self, size: int) -> bool:
        """Read until the buffer holds ``size`` bytes; False at end of file."""
        while len(self._buffer) < size:
            chunk = os.read(self.read_fd, max(_READ_SIZE, size - len(self._buffer)))
            if not chunk:
                return False
            self._buffer += chunk
        return True

    def close_write(self) -> None:
        """Close the writing end: the other side reads end of file."""
        if self.write_fd >= 0:
            os.close(self.write_fd)
            self.write_fd = -1

    def close(self) -> None:
        """Close both ends (each once: a file descriptor number is soon reused)."""
        self.close_write()
        if self.read_fd >= 0:
            self._poll = None  # its fd number is soon another file's
            os.close(self.read_fd)
            self.read_fd = -1


def check_timeout(timeout: float | None, flag: str = "--timeout") -> None:
    """Refuse a timeout that is not a finite number of seconds in (0, 1e6].

    Raises
    ------
    GpiCosimError
        One line naming ``flag``.
    """
    if timeout is None:
        return
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or \
            not math.isfinite(timeout) or not 0 < timeout <= MAX_TIMEOUT:
        raise GpiCosimError(f"{flag} must be a finite number of seconds > 0 and <= "
                            f"{MAX_TIMEOUT:.0f}, got {timeout!r}")


def child_environment(temp_folder: str | None = None) -> dict[str, str]:
    """The environment of a child: it imports what this process imports.

    ``PYTHONPATH`` starts with the folder holding ``gpi_cosim``, then every folder of
    this process's ``sys.path`` (user models beside a scenario, test helpers).
    ``TMPDIR`` is ``temp_folder`` when given.
    """
    env = dict(os.environ)
    package_root = str(Path(__file__).resolve().parents[2])
    paths = [p for p in sys.path if p and os.path.isdir(p)]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys([package_root, *paths]))
    if temp_folder is not None:
        env["TMPDIR"] = temp_folder
    return env


def exit_reason(code: int | None, what: str = "the worker process",
                sent_by_parent: bool = False) -> Died:
    """A child's exit status as a :class:`Died` with its one-line reason.

    Parameters
    ----------
    code : int or None
        ``Popen.returncode``: negative for a signal.
    what : str
        How the reason names the child.
    sent_by_parent : bool
        Whether this process sent the signal.
    """
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        if name in OUTSIDE_SIGNALS and not sent_by_parent:
            return Died(f"{what} was killed by {name} from outside (out of memory? the OOM "
                        "killer sends SIGKILL)", signal=name)
        return Died(f"{what} died of {name} (a crash in the FMU?)", signal=name,
                    sent_by_parent=sent_by_parent)
    return Died(f"{what} exited with status {code}", exit_code=code)


class Child:
    """A Python child process that runs ``entry(channel, init)``.

    Parameters
    ----------
    entry : str
        ``"package.module:function"``; the function takes a :class:`Channel` and the
        ``init`` message.
    init : object
        Picklable; sent first.
    what : str
        How messages name the child, e.g. "the worker process".
    """

    def __init__(self, entry: str, init: Any, what: str = "the worker process"):
        self.entry = entry
        self.init = init
        self.what = what
        self.process: subprocess.Popen | None = None
        self.channel: Channel | None = None
        self.temp_folder: str | None = None
        self._killed = False  # this process sent the child SIGKILL
        self._stderr: deque[str] = deque(maxlen=20)

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def start(self) -> None:
        """Make the child's temporary folder, start the process and send it ``init``."""
        self.temp_folder = tempfile.mkdtemp(prefix="gpi-cosim-child-")
        self._killed = False
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-c", _CHILD_CODE, str(to_child_r), str(from_child_w),
                 self.entry],
                pass_fds=(to_child_r, from_child_w), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                env=child_environment(self.temp_folder))
        except BaseException:
            for fd in (to_child_w, from_child_r):
                os.close(fd)
            self._remove_temp_folder()
            raise
        finally:
            os.close(to_child_r)
            os.close(from_child_w)
        self.channel = Channel(from_child_r, to_child_w)
        self._stderr.clear()
        threading.Thread(target=self._drain, args=(self.process.stderr,), daemon=True,
                         name="gpi-child-stderr").start()
        self.send(("init", self.init))  # a tuple: None means end of file

    def _drain(self, stream) -> None:
        for line in iter(stream.readline, b""):
            self._stderr.append(line.decode(errors="replace"))
        stream.close()

    def send(self, message: Any) -> bool:
        """Send ``message``; False if the child is gone (:meth:`receive` then says why)."""
        try:
            self.channel.send(message)
            return True
        except OSError:
            return False

    def receive(self, timeout: float | None = None) -> Outcome:
        """The child's next message, or why there is none.

        Parameters
        ----------
        timeout : float or None
            Seconds to wait; None waits for ever.

        It waits in slices of :data:`_POLL` seconds, so that a :meth:`kill` from another
        thread (which closes the pipes) ends the wait.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            channel = self.channel
            if channel is None:  # killed from another thread
                return self._death()
            left = _POLL if deadline is None else min(_POLL, deadline - time.monotonic())
            try:
                if channel.ready(max(0.0, left)):
                    break
            except (OSError, ValueError):  # closed meanwhile
                continue
            if deadline is not None and time.monotonic() >= deadline:
                return TimedOut(timeout)
        try:
            message = channel.receive()
        except OSError:  # closed by a kill from another thread
            message = None
        if message is None:
            return self._death()
        return Message(message)

    def _death(self) -> Died:
        process = self.process
        try:
            code = process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.kill()
            code = process.returncode
        died = exit_reason(code, self.what, sent_by_parent=self._killed)
        tail = " ".join("".join(self._stderr).split())[-300:]
        if died.signal is None and tail:
            return Died(f"{died.reason}: {tail}", exit_code=died.exit_code)
        return died

    def kill(self) -> None:
        """Kill the process (if alive), close the pipes and remove its temporary folder."""
        if self.process is not None:
            if self.process.poll() is None:
                self._killed = True
                self.process.kill()
            self.process.wait()
        if self.channel is not None:
            self.channel.close()
            self.channel = None
        self._remove_temp_folder()

    def _remove_temp_folder(self) -> None:
        """Remove the child's temporary folder (with the FMUs it extracted), once it is gone."""
        folder, self.temp_folder = self.temp_folder, None
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)

    def close(self, grace: float = 10.0) -> None:
        """Ask the child to finish (it frees its FMUs and their folders), else kill it.

        The child's entry reads None (end of its input) and returns.
        """
        if self.alive and self.channel is not None:
            try:
                self.channel.close_write()
                self.process.wait(timeout=grace)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self.kill()


def die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when its parent dies (best effort)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux
        pass


def child_main() -> None:
    """The child's program: ``python -c ... READ_FD WRITE_FD module:function``."""
    import importlib

    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    read_fd, write_fd, entry = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    channel = Channel(read_fd, write_fd)
    first = channel.receive()
    if first is None:  # the parent closed the pipe before it said anything
        return
    init = first[1]
    module, _, function = entry.partition(":")
    getattr(importlib.import_module(module), function)(channel, init)
