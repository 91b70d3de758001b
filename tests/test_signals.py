"""SIGINT and SIGTERM at any point leave nothing behind: no folder in $TMPDIR, no process.

Each case starts the real command (``python -m gpi_cosim.cli ...``) with ``TMPDIR`` set to
a fresh folder and a marker in its environment, which every process it starts inherits
(worker processes, Dask workers and their children). The signal comes at a random point
of the command's first seconds: while Python imports, while the sweep checks its FMUs
(opened in the parent), while workers start and extract their FMUs, with runs in
flight, or while the command writes its results. Afterwards, the folder must be empty
and no process may carry the marker.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import psutil
import pytest
from paper import paper_data, write_scenario

ROOT = Path(__file__).resolve().parents[1]
#: Cases per command: each signal, to the command and to its group, at early and late
#: points of the window (every combination twice, the points spread over the window).
REPETITIONS = 8
MARKER = "GPI_COSIM_SIGNAL_TEST"
#: command -> (arguments after the scenario, seconds within which the signal comes)
COMMANDS = {
    "run": (["--out", "{out}"], 1.2),
    "sweep-processes": (["--out", "{out}", "--workers", "2"], 2.0),
    "sweep-dask-local": (["--out", "{out}", "--dask-local", "1"], 2.6),
}
SIGNALS = {"SIGINT": (signal.SIGINT, 130), "SIGTERM": (signal.SIGTERM, 143)}


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory, fmu_cache) -> Path:
    """Six short runs of the paper's single link (the FMU built before any case)."""
    from gpi_cosim.fmi.build import fmu_path

    fmu_path("SingleLinkManipulator", 2)
    data = paper_data("single_link", simulation__stop_time=1.5)
    data["sweep"] = {"grid": {"controller.design.wn": [1.5, 1.75, 2.0, 2.25, 2.5, 2.75]}}
    return write_scenario(tmp_path_factory.mktemp("signals"), data, "signals.toml")


def marked_processes(marker: str) -> list[psutil.Process]:
    """The live processes whose environment carries ``marker``."""
    found = []
    for process in psutil.process_iter():
        try:
            if process.environ().get(MARKER) == marker and \
                    process.status() != psutil.STATUS_ZOMBIE:
                found.append(process)
        except (psutil.Error, OSError):
            continue
    return found


def interrupt_once(command: str, scenario: Path, folder: Path, signal_name: str,
                   delay: float, to_group: bool) -> dict:
    """Start ``command``, send it ``signal_name`` after ``delay`` [s] (to its process group
    if ``to_group``, as a terminal's Ctrl-C), wait for its end; what was left behind."""
    number = SIGNALS[signal_name][0]
    temp, out = folder / "tmp", folder / "out"
    temp.mkdir(parents=True)
    marker = uuid.uuid4().hex
    env = os.environ | {"TMPDIR": str(temp), MARKER: marker, "PYTHONPATH": str(ROOT)}
    arguments = [part.format(out=out) for part in COMMANDS[command][0]]
    verb = "run" if command == "run" else "sweep"
    process = subprocess.Popen([sys.executable, "-m", "gpi_cosim.cli", verb, str(scenario),
                                *arguments], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    time.sleep(delay)
    sent = process.poll() is None
    if sent:
        os.killpg(process.pid, number) if to_group else process.send_signal(number)
    try:
        _, err = process.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        _, err = process.communicate()
        return {"returncode": "hung", "stderr": err, "sent": sent, "left": [], "alive": [],
                "signal": signal_name}
    deadline = time.monotonic() + 15
    while (alive := marked_processes(marker)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return {"returncode": process.returncode, "stderr": err, "sent": sent, "delay": delay,
            "signal": signal_name, "to_group": to_group,
            "left": sorted(p.name for p in temp.iterdir()),
            "alive": [" ".join(p.cmdline())[:120] for p in alive]}


def check_results(results: list[dict]) -> None:
    """Nothing left, and each signal that reached gpi-cosim gave its status and one line."""
    for result in results:
        assert result["left"] == [], result
        assert result["alive"] == [], result
        assert result["returncode"] != "hung", result
    for name, (_, status) in SIGNALS.items():
        mine = [r for r in results if r["signal"] == name]
        interrupted = [r for r in mine if r["sent"] and r["returncode"] == status]
        for result in interrupted:
            lines = [line for line in result["stderr"].replace("\r", "\n").splitlines()
                     if line.strip()]
            assert lines == [lines[-1]] or "Traceback" not in result["stderr"], result
            assert lines[-1].startswith("gpi-cosim: ") and f"({name})" in lines[-1], result
        # The others came too late (the command had finished: 0) or too early (while
        # Python started, before any gpi-cosim code ran: no gpi-cosim line).
        for result in mine:
            if result not in interrupted:
                assert result["returncode"] == 0 or "gpi-cosim" not in result["stderr"], result
        assert len(interrupted) >= len(mine) // 2, [r["returncode"] for r in mine]


@pytest.mark.parametrize("command", COMMANDS)
def test_a_signal_at_any_point_leaves_no_temp_folder_and_no_process(
        command, scenario_file, tmp_path):
    """SIGINT and SIGTERM (in turn), to the command and (every other pair) to its process
    group, each at a random point of its own slice of the window, the slices in order."""
    rng = random.Random(command)
    within = COMMANDS[command][1]
    cases = [(tmp_path / f"case{i}", "SIGINT" if i % 2 else "SIGTERM",
              within * (i + rng.random()) / REPETITIONS, i // 2 % 2 == 1)
             for i in range(REPETITIONS)]
    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda case: interrupt_once(command, scenario_file, *case),
                                cases))
    check_results(results)


def test_after_its_work_the_command_leaves_its_signals_to_the_kernel_to_ignore():
    """The interpreter's finalization resets Python signal handlers to the default, so a
    Ctrl-C in the last moments of a finished ``gpi-cosim`` killed it (status −2). After
    its work the command sets SIG_IGN, which finalization leaves alone; a caller of
    ``main(argv)`` gets its own handlers back."""
    code = ("import signal, sys\n"
            "from gpi_cosim.cli import main\n"
            "sys.argv = ['gpi-cosim', 'list', 'models']\n"
            "status = main()\n"
            "ours = [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]\n"
            "print('RESULT', status, ours == [signal.SIG_IGN] * 2)\n"
            "mine = signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "main(['list', 'models'])\n"
            "print('RESULT', signal.getsignal(signal.SIGINT) is signal.default_int_handler)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=os.environ | {"PYTHONPATH": str(ROOT)}, check=True)
    results = [line.split()[1:] for line in done.stdout.splitlines()
               if line.startswith("RESULT ")]
    assert results == [["0", "True"], ["True"]], done.stdout[-500:]


#: A command that holds SIGINT and SIGTERM back in its main thread for ``HOLD`` seconds
#: with file descriptor 2 pointed at a log, as a starting Dask LocalCluster does, while
#: another thread (started before, the signals open in it) is the one the kernel hands a
#: signal to; then it lets them through and sleeps.
HELD_BACK = """\
import os, signal, sys, threading, time
from gpi_cosim.cli import shutdown
shutdown.DEFERRED = float(sys.argv[2])
def command():
    threading.Thread(target=time.sleep, args=(60,), daemon=True).start()
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    saved, log = os.dup(2), os.open(sys.argv[1], os.O_WRONLY | os.O_CREAT, 0o600)
    os.dup2(log, 2)
    print("held", flush=True)
    time.sleep(4.0)
    os.dup2(saved, 2)
    signal.pthread_sigmask(signal.SIG_SETMASK, held)
    time.sleep(30.0)
    return 0
sys.exit(shutdown.run_command(command, keep_handlers=True))
"""


@pytest.mark.parametrize("deferred, line", [
    (60.0, "gpi-cosim: terminated (SIGTERM); finished work is kept"),
    (0.5, "gpi-cosim: terminated (SIGTERM) inside native code that did not return (a hung "
          "FMU?); finished work is kept")])
def test_a_signal_held_back_on_purpose_is_handled_after_and_its_line_is_seen(
        tmp_path, deferred, line):
    """A signal the main thread holds back (a LocalCluster starting, 4 s here, longer than
    the watchdog's 2 s grace) is handled when it is let through: status 143 and the
    handler's line, not the watchdog's exit meanwhile, whose line went to the log fd 2
    pointed at (an exit with 143 and nothing on stderr, seen once in CI). Held back for
    longer than DEFERRED (0.5 s here), the watchdog ends it after its grace, its line on
    the stderr the command started with."""
    log = tmp_path / "workers.log"
    process = subprocess.Popen([sys.executable, "-c", HELD_BACK, str(log), str(deferred)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=os.environ | {"PYTHONPATH": str(ROOT)})
    assert process.stdout.readline() == "held\n"
    sent = time.monotonic()
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    took = time.monotonic() - sent
    assert process.returncode == 143, err
    assert err.strip().splitlines() == [line], err
    assert log.read_text() == ""
    # let through at 4 s, or the watchdog's 0.5 s + 2 s; both long before the 30 s sleep
    assert (took > 3.0) == (deferred > 4.0) and took < 25.0, took


def test_the_command_runs_with_its_stderr_closed():
    """A caller that closed file descriptor 2 (``2>&-``) still gets the command's work and
    status: the watchdog has no stderr to keep then (it failed before anything ran)."""
    done = subprocess.run([sys.executable, "-m", "gpi_cosim.cli", "--version"],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                          env=os.environ | {"PYTHONPATH": str(ROOT)},
                          preexec_fn=lambda: os.close(2), check=False)
    assert done.returncode == 0 and done.stdout.startswith("gpi-cosim "), done
