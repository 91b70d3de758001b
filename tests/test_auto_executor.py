"""The default executor, ``auto``: the first runs timed here, then serial or processes by
:func:`~gpi_cosim.batch.auto.pool_saving` (its threads are ``test_threads.py``'s); the
choice in one line; the same bytes either way; the flags still force an executor."""

from __future__ import annotations

import json

import pytest
from paper import paper_data, write_scenario

import gpi_cosim.batch.auto as auto
import gpi_cosim.batch.executors as executors
from gpi_cosim.batch.auto import POOL_OVERHEAD, POOL_STARTUP, PROBE_RUNS, pool_saving
from gpi_cosim.batch.executors import AutoExecutor, DaskExecutor, ProcessesExecutor
from gpi_cosim.batch.sweep import SweepOptions
from gpi_cosim.cli import main


def _sweep_file(tmp_path, runs: int):
    data = paper_data("single_link")
    data["simulation"]["stop_time"] = 0.3
    data["sweep"] = {"grid": {"controller.design.wn": [1.5 + 0.1 * i for i in range(runs)]}}
    return write_scenario(tmp_path, data, "s.toml")


def _notes(err: str) -> list[str]:
    return [line for line in err.replace("\r", "\n").splitlines()
            if line.startswith("gpi-cosim: ") and (" runs: " in line or " run: " in line)]


@pytest.mark.parametrize("runs", [1, 2, 3, 4, 7])
def test_a_small_sweep_runs_serially_says_so_once_and_gives_the_serial_bytes(tmp_path,
                                                                            capsys, runs):
    path = _sweep_file(tmp_path, runs)
    assert main(["sweep", str(path), "--out", str(tmp_path / "auto")]) == 0
    notes = _notes(capsys.readouterr().err)
    noun = "run" if runs == 1 else "runs"
    assert notes == [f"gpi-cosim: {runs} {noun}: serial (a pool would cost more than it "
                     "saves)"], notes
    assert main(["sweep", str(path), "--out", str(tmp_path / "serial"), "--serial"]) == 0
    assert _notes(capsys.readouterr().err) == []  # a forced executor says nothing
    assert (tmp_path / "auto" / "runs.parquet").read_bytes() == \
        (tmp_path / "serial" / "runs.parquet").read_bytes()
    pids = {json.loads(line)["_worker"] for line in
            (tmp_path / "auto" / "journal.jsonl").read_text().splitlines()}
    assert len(pids) == 1  # all in this process


@pytest.mark.parametrize("behind", [0, 5])
def test_when_the_pool_pays_the_rest_goes_to_worker_processes(tmp_path, capsys, monkeypatch,
                                                              behind):
    """With a free start-up and two idle cores, the runs after the timed ones go to two
    workers, once they have started: meanwhile runs go on here (``behind`` of them, the
    start-up's length made exact); the bytes are still the serial ones."""
    import gpi_cosim.batch.pool as pool

    monkeypatch.setattr(auto, "POOL_STARTUP", -1e3)
    monkeypatch.setattr(auto, "PROBE_SECONDS", 0.0)  # exactly PROBE_RUNS timed here
    monkeypatch.setattr(auto, "idle_cores", lambda workers, others: workers)
    monkeypatch.setattr(executors, "usable_cores", lambda: 2)
    looks = iter([True] * behind)
    monkeypatch.setattr(pool.WorkerPool, "starting", lambda self: next(looks, False))
    path = _sweep_file(tmp_path, 24)
    assert main(["sweep", str(path), "--out", str(tmp_path / "auto")]) == 0
    notes = _notes(capsys.readouterr().err)
    assert len(notes) == 1 and \
        notes[0].startswith("gpi-cosim: 24 runs: 2 worker processes ("), notes
    monkeypatch.undo()
    assert main(["sweep", str(path), "--out", str(tmp_path / "serial"), "--serial"]) == 0
    assert (tmp_path / "auto" / "runs.parquet").read_bytes() == \
        (tmp_path / "serial" / "runs.parquet").read_bytes()
    workers = [json.loads(line)["_worker"] for line in
               (tmp_path / "auto" / "journal.jsonl").read_text().splitlines()]
    here = workers[0]
    assert workers[:PROBE_RUNS + behind] == [here] * (PROBE_RUNS + behind)
    there = workers[PROBE_RUNS + behind:]
    assert here not in there and len(set(there)) == 2


@pytest.mark.parametrize("runs, seconds, workers, warm_up", [
    (r, c, w, u) for r in (0, 1, 10, 100, 2000) for c in (0.001, 0.03, 1.0)
    for w in (1, 2, 4) for u in (0.0, 2.0)])
def test_the_rule_weighs_what_the_pool_saves_against_its_start_up(runs, seconds, workers,
                                                                   warm_up):
    saving = pool_saving(runs, seconds, workers, warm_up)
    serial = runs * seconds
    pool = POOL_STARTUP + warm_up + runs * seconds * (1 + POOL_OVERHEAD) / workers
    if workers == 1:
        assert saving < 0  # one core: a pool never saves
    else:
        assert saving == pytest.approx(serial - pool)
    assert (pool_saving(runs + 1, seconds, workers, warm_up) >= saving)  # more runs, more


def test_the_flags_and_the_fields_still_force_an_executor():
    assert isinstance(AutoExecutor.from_options(SweepOptions()), AutoExecutor)
    assert isinstance(AutoExecutor.from_options(SweepOptions(workers=1)), ProcessesExecutor)
    assert isinstance(AutoExecutor.from_options(SweepOptions(dask_local=1)), DaskExecutor)
    assert isinstance(AutoExecutor.from_options(SweepOptions(scheduler="tcp://h:8786")),
                      DaskExecutor)


def test_short_runs_are_timed_here_for_at_least_the_probe_window(tmp_path, capsys,
                                                                 monkeypatch):
    """Three runs of a 0.3 s loop (a few ms each) cannot fill a 0.5 s window (the CPU
    counters' ticks need one): more runs execute here first, then the rest in the pool
    (the runs here while it starts left out: their number is the machine's)."""
    import gpi_cosim.batch.pool as pool

    monkeypatch.setattr(auto, "POOL_STARTUP", -1e3)
    monkeypatch.setattr(auto, "PROBE_SECONDS", 0.5)
    monkeypatch.setattr(pool.WorkerPool, "starting", lambda self: False)
    monkeypatch.setattr(auto, "idle_cores", lambda workers, others: workers)
    monkeypatch.setattr(executors, "usable_cores", lambda: 2)
    data = paper_data("single_link")
    data["simulation"] |= {"stop_time": 0.3, "engine": "python"}  # C would run all 400 in it
    data["sweep"] = {"grid": {"controller.design.wn": [1.5 + 0.01 * i for i in range(400)]}}
    path = write_scenario(tmp_path, data, "s.toml")
    assert main(["sweep", str(path), "--out", str(tmp_path / "auto")]) == 0
    capsys.readouterr()
    workers = [json.loads(line)["_worker"] for line in
               (tmp_path / "auto" / "journal.jsonl").read_text().splitlines()]
    here = workers[0]
    timed = workers.index(next(w for w in workers if w != here))
    assert timed > PROBE_RUNS and here not in workers[timed:]


def test_the_idle_cores_are_the_usable_ones_less_what_others_keep_busy(monkeypatch):
    monkeypatch.setattr(auto, "usable_cores", lambda: 4)
    assert [auto.idle_cores(4, others) for others in (0.0, 0.4, 0.6, 1.4, 2.6, 9.0)] == \
        [4, 4, 3, 3, 1, 1]
    assert auto.idle_cores(2, 0.0) == 2 and auto.idle_cores(1, 0.0) == 1


def test_the_cpu_window_sees_another_process_burn_a_core():
    """A child spinning for 0.8 s is at least a third of a core of others' load, however
    busy the machine is otherwise (more load only adds to it)."""
    import subprocess
    import sys

    window = auto.CpuWindow()
    subprocess.run([sys.executable, "-c", "import time\nend = time.time() + 0.8\n"
                    "while time.time() < end: pass"], check=True)
    assert window.elapsed() >= 0.8 and window.other_cores() >= 0.33


def test_the_cores_of_this_sweeps_own_workers_are_not_counted_as_others():
    """A worker's CPU time (live, then waited for) is the sweep's own: the window's
    ``others`` leaves it out, so that one busy worker does not read as a busy core."""
    import subprocess
    import sys
    import time

    before, own = auto.own_seconds(), time.process_time()
    # it spins 0.6 s by its own clock; the kernel's count, in ticks, may read a little
    # less, so the wait is for 0.5 s of it
    child = subprocess.Popen([sys.executable, "-c", "import time\nt = time.process_time()\n"
                              "while time.process_time() - t < 0.6: pass\ninput()"],
                             stdin=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        live = 0.0
        while live < 0.5 and time.monotonic() < deadline:
            time.sleep(0.05)
            live = auto.own_seconds() - before - (time.process_time() - own)
    finally:
        child.communicate(b"\n")
    ended = auto.own_seconds() - before - (time.process_time() - own)
    assert 0.5 <= live < 3.0
    assert live <= ended < 3.0  # waited for: counted once, in the children's usage
