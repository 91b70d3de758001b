"""The child-process protocol: answers, crashes, exits and hangs, told apart by type; and
the calls made through it (:class:`~gpi_cosim.batch.child_calls.ChildCalls`)."""

from __future__ import annotations

import os
import signal
import time
import warnings

import pytest

from gpi_cosim.batch.child_calls import ChildCalls, ChildFailedError
from gpi_cosim.batch.isolation import Channel, Child, Died, Message, TimedOut, check_timeout
from gpi_cosim.errors import STRICT, ConformanceWarning, GpiCosimError, ScenarioError


def echo(channel, init):
    """Answer every message with (init, message) until the parent closes the pipe."""
    while (message := channel.receive()) is not None:
        channel.send((init, message))


def crash(channel, init):
    os.kill(os.getpid(), signal.SIGSEGV)


def fail(channel, init):
    raise RuntimeError(f"bad {init}")


def hang(channel, init):
    time.sleep(60)


def test_answers_in_order_and_closes_cleanly():
    child = Child(f"{__name__}:echo", "x")
    child.start()
    for value in range(3):
        assert child.send(value)
    assert [child.receive(10) for _ in range(3)] == [Message(("x", v)) for v in range(3)]
    child.close()
    assert child.process.returncode == 0


def test_a_crash_is_died_with_the_signal():
    child = Child(f"{__name__}:crash", None)
    child.start()
    outcome = child.receive(30)
    assert isinstance(outcome, Died) and outcome.signal == "SIGSEGV"
    assert "the worker process died of SIGSEGV" in outcome.reason
    child.kill()


def test_an_exception_is_died_with_its_stderr_tail():
    child = Child(f"{__name__}:fail", 7, what="the check process")
    child.start()
    outcome = child.receive(30)
    assert isinstance(outcome, Died) and outcome.exit_code == 1 and outcome.signal is None
    assert outcome.reason.startswith("the check process exited with status 1")
    assert "RuntimeError: bad 7" in outcome.reason
    child.kill()


def test_a_hang_times_out_and_kill_ends_it():
    child = Child(f"{__name__}:hang", None)
    child.start()
    assert child.receive(0.5) == TimedOut(0.5)
    child.kill()
    assert not child.alive and child.process.returncode == -signal.SIGKILL


@pytest.mark.parametrize("value", [0, -1, float("inf"), float("nan"), 2e6, True, "5"])
def test_bad_timeouts_are_one_line(value):
    with pytest.raises(GpiCosimError, match="--timeout must be a finite number"):
        check_timeout(value)


@pytest.mark.parametrize("sizes", [[3, 5], [1, 20_000, 2], [0, 0, 0], [40_000, 7]])
def test_frames_that_arrive_together_are_each_read_and_ready(sizes):
    """Frames sent before the reader reads (its first read then takes them all) come
    out whole and in order, each ready at once though the pipe is empty by then; then
    nothing is ready until the writer closes: end of file."""
    to_reader, from_writer = os.pipe()
    reader, writer = Channel(to_reader, -1), Channel(-1, from_writer)
    messages = [os.urandom(size) for size in sizes]
    try:
        for message in messages:  # less than a pipe's 64 KiB: none blocks
            writer.send(message)
        for message in messages:
            assert reader.ready(0.0)  # after the first, from the buffer: the pipe is empty
            assert reader.receive() == message
        assert not reader.ready(0.0)
        writer.close_write()
        assert reader.ready(0.0)  # end of file
        assert reader.receive() is None
    finally:
        reader.close()
        writer.close()


def test_a_send_with_a_timeout_ends_when_nothing_reads_and_arrives_whole_when_read():
    """A message larger than the pipe: unread, the send gives up after its timeout;
    read meanwhile, it arrives whole, and the pipe is left blocking as it was."""
    import threading

    message = b"x" * 500_000
    read_fd, write_fd = os.pipe()
    try:
        with pytest.raises(TimeoutError):
            Channel(-1, write_fd).send(message, timeout=0.2)
        assert os.get_blocking(write_fd)
    finally:
        os.close(read_fd)
        os.close(write_fd)
    read_fd, write_fd = os.pipe()
    received = []
    reader = threading.Thread(target=lambda: received.append(Channel(read_fd, -1).receive()))
    reader.start()
    try:
        Channel(-1, write_fd).send(message, timeout=60)
        reader.join(60)
        assert received == [message]
    finally:
        os.close(read_fd)
        os.close(write_fd)


def warned(text):
    warnings.warn(text, ConformanceWarning, stacklevel=1)
    return text.upper()


def refused(key):
    raise ScenarioError("bad value", source="s.toml", key=key, fix="set it right")


def strict_there():
    return STRICT.get(), os.getpid()


def test_child_calls_return_raise_and_warn_as_here_in_one_kept_child():
    """A call's value, its GpiCosimError (every attribute: the same one line) and its
    warnings come back; the child is kept between calls; --strict holds there."""
    token = STRICT.set(True)
    calls = ChildCalls(None, "the check process")
    try:
        with pytest.warns(ConformanceWarning, match="an odd file"):
            assert calls.call(f"{__name__}:warned", "an odd file") == "AN ODD FILE"
        with pytest.raises(ScenarioError) as raised:
            calls.call(f"{__name__}:refused", "plant.input")
        assert (raised.value.source, raised.value.key, raised.value.fix) == \
            ("s.toml", "plant.input", "set it right")
        strict, pid = calls.call(f"{__name__}:strict_there")
        assert strict is True and pid != os.getpid()
        assert calls.call(f"{__name__}:strict_there")[1] == pid  # the same child
    finally:
        calls.close()
        STRICT.reset(token)


def test_child_calls_tell_a_crash_and_a_hang_and_start_afresh():
    calls = ChildCalls(None, "the check process")
    try:
        with pytest.raises(ChildFailedError, match="the check process died of SIGSEGV"):
            calls.call(f"{__name__}:crash", None, None)
        with pytest.raises(ChildFailedError, match="gave no answer within 0.5 s"):
            calls.call("time:sleep", 30, timeout=0.5)
        assert calls.call("math:sqrt", 4.0) == 2.0
    finally:
        calls.close()


def test_a_call_abandoned_by_ctrl_c_kills_its_child_at_once():
    """Ctrl-C while the child works (a hang, say) kills it: no wait for it to finish."""
    import _thread
    import signal
    import threading

    # Python's own Ctrl-C, whatever handler a test before this one on the worker left
    # (a command's graceful stop turns SIGINT into a flag)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    calls = ChildCalls(None, "the run's process")
    try:
        assert calls.call("math:sqrt", 1.0) == 1.0
        child = calls.child
        threading.Timer(0.5, _thread.interrupt_main).start()
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            calls.call("time:sleep", 30)
        assert time.monotonic() - started < 5
        assert calls.child is None and not child.alive
    finally:
        calls.close()
        signal.signal(signal.SIGINT, previous)
