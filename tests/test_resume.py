"""Resuming a sweep: runs killed from outside are retried, crashes only on request, a
journal row that breaks the row schema is dropped and its run redone, worker counts
are capped at the cores, and a store is resumed by its own scenario, whose description
alone may have changed."""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest
from paper import paper_data, write_scenario
from third_party_fmus import built

from gpi_cosim import ScenarioError, load_scenario
from gpi_cosim.batch.isolation import Child, Died, TimedOut, exit_reason
from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.batch.sweep import SweepOptions, check_options, run_sweep, usable_cores
from gpi_cosim.cli import main

ROOT = Path(__file__).resolve().parents[1]
SERIAL = SweepOptions(executor="serial", progress=False)


def kill_myself(channel, init):
    os.kill(os.getpid(), getattr(signal, init))


def hang(channel, init):
    time.sleep(60)


@pytest.mark.parametrize("name, killed", [("SIGKILL", True), ("SIGTERM", True),
                                          ("SIGSEGV", False), ("SIGABRT", False),
                                          ("SIGBUS", False), ("SIGFPE", False)])
def test_a_kill_from_outside_is_told_from_a_crash(name, killed):
    child = Child(f"{__name__}:kill_myself", name)
    child.start()
    outcome = child.receive(30)
    child.kill()
    assert isinstance(outcome, Died) and outcome.signal == name
    assert outcome.killed is killed
    assert ("from outside" in outcome.reason) is killed
    assert not exit_reason(3).killed


def test_a_child_the_parent_kills_is_not_killed_from_outside():
    child = Child(f"{__name__}:hang", None)
    child.start()
    assert isinstance(child.receive(0.5), TimedOut)
    folder = child.temp_folder
    assert os.path.isdir(folder)
    child.process.kill()
    child._killed = True  # as Child.kill marks it
    outcome = child.receive(10)
    assert outcome.signal == "SIGKILL" and not outcome.killed
    child.kill()
    assert not os.path.exists(folder), "the child's temporary folder outlived it"


@pytest.fixture(scope="module")
def faulty_fmu(fmu_cache):
    """FaultyLink: SIGSEGV in doStep when m > crash_above, an endless loop when hang = 1."""
    return built("FaultyLink")[2]


def faulty_sweep(fmu: Path, masses, hangs, name):
    data = paper_data("single_link", simulation__stop_time=0.5)
    data["plant"] = {"fmu": str(fmu), "input": "T", "output": "theta", "velocity": "omega",
                     "parameters": {"m": 0.5, "l": 0.4, "g": 9.8, "theta0": "pi",
                                    "crash_above": 0.55}}
    data["controller"]["model"] = {"kind": "single_link"}  # an FMU file names no model
    data["sweep"] = {"zip": {"cases": {"plant.parameters.m": masses,
                                       "plant.parameters.hang": hangs}}}
    return plan_sweep(load_scenario(data, name=name))


def statuses(out: Path) -> dict:
    import pyarrow.parquet as pq

    frame = pq.read_table(out / "runs.parquet").to_pandas()
    return dict(zip(frame["plant.parameters.m"], frame["status"], strict=True))


def worker_pids(busy: float) -> list[int]:
    """The sweep's worker processes that have used more than ``busy`` seconds of CPU."""
    found = []
    for process in psutil.Process().children():
        try:
            times = process.cpu_times()
            if "child_main" in " ".join(process.cmdline()) and \
                    times.user + times.system > busy:
                found.append(process.pid)
        except psutil.Error:
            continue
    return found


@pytest.mark.parametrize("number", [signal.SIGKILL, signal.SIGTERM])
def test_a_worker_killed_from_outside_is_recorded_as_killed_and_retried(
        tmp_path, faulty_fmu, number):
    """The OOM killer's SIGKILL (or a SIGTERM the sweep did not send) says nothing about
    the run: it is ``killed``, and a resumed sweep runs it again; a crash is ``failed``
    and is run again only with retry_failed."""
    plan = faulty_sweep(faulty_fmu, [0.4, 0.6, 0.45], [0.0, 0.0, 1.0], "killed")
    out = tmp_path / "s"
    done: dict = {}

    def run() -> None:
        try:
            done["summary"] = run_sweep(plan, out, SweepOptions(workers=1, timeout=20,
                                                                progress=False))
        except BaseException as error:  # noqa: BLE001 - shown by the assertion
            done["error"] = error

    sweep = threading.Thread(target=run)
    sweep.start()
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
            journal.exists() and journal.read_bytes().count(b"\n") == 2):
        time.sleep(0.05)
    # the (fresh) worker is in the endless loop of the third run once it has burnt more
    # CPU time than a start takes
    pids: list[int] = []
    while time.monotonic() < deadline and not (pids := worker_pids(busy=1.5)):
        time.sleep(0.05)
    assert len(pids) == 1, (pids, done)
    os.kill(pids[0], number)
    sweep.join(30)
    assert "summary" in done, done
    summary = done["summary"]
    assert summary.counts["killed"] == 1 and summary.counts["failed"] == 1
    assert statuses(out) == {0.4: "ok", 0.6: "failed", 0.45: "killed"}
    error = json.loads(journal.read_text().splitlines()[-1])["error"]
    assert f"killed by {signal.Signals(number).name} from outside" in error
    # resumed: the killed run again (here it hangs again, past a short timeout)
    again = run_sweep(plan, out, SweepOptions(workers=1, timeout=1.0, progress=False))
    assert (again.ran, again.resumed) == (1, 2)
    assert statuses(out) == {0.4: "ok", 0.6: "failed", 0.45: "timeout"}


def test_retry_failed_reruns_the_crashed_runs_and_nothing_else(tmp_path, faulty_fmu, capsys):
    plan = faulty_sweep(faulty_fmu, [0.4, 0.6, 0.7], [0.0, 0.0, 0.0], "retry")
    out = tmp_path / "s"
    first = run_sweep(plan, out, SweepOptions(workers=1, progress=False))
    assert first.counts["failed"] == 2
    again = run_sweep(plan, out, SweepOptions(workers=1, progress=False))
    assert again.ran == 0
    retried = run_sweep(plan, out, SweepOptions(workers=1, progress=False, retry_failed=True))
    assert (retried.ran, retried.resumed) == (2, 1)
    assert statuses(out) == {0.4: "ok", 0.6: "failed", 0.7: "failed"}
    lines = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    assert len(lines) == 5  # 3 rows, then the two failed runs once more


# --- the journal is validated on reopening ----------------------------------------------

def small_plan():
    data = paper_data("single_link", simulation__stop_time=0.3)
    data["sweep"] = {"grid": {"controller.design.wn": [1.5, 2.0, 2.5, 3.0, 3.5, 4.0]}}
    return plan_sweep(load_scenario(data, name="journal"))


BREAKAGES = {
    "ok without metrics": lambda row: {k: v for k, v in row.items() if k != "iae"},
    "unknown status": lambda row: row | {"status": "fine"},
    "no run_id": lambda row: {k: v for k, v in row.items() if k != "run_id"},
    "a metric as text": lambda row: row | {"ise": "0.1"},
    "a swept value of the wrong type": lambda row: row | {"controller.design.wn": "2"},
    "failed with metrics": lambda row: row | {"status": "failed", "error": "x"},
}


def test_journal_rows_that_break_the_row_schema_are_dropped_and_their_runs_redone(
        tmp_path, capsys):
    plan = small_plan()
    out = tmp_path / "s"
    run_sweep(plan, out, SERIAL)
    import pyarrow.parquet as pq

    whole = pq.read_table(out / "runs.parquet").to_pandas()
    lines = (out / "journal.jsonl").read_text().splitlines()
    rows = [json.loads(line) for line in lines]
    broken = [json.dumps(breakage(row)) for row, breakage in zip(rows, BREAKAGES.values(),
                                                                 strict=True)]
    (out / "journal.jsonl").write_text("\n".join(broken[:5] + [lines[5], "not json"]) + "\n")
    (out / "runs.parquet").unlink()  # the journal is all there is
    capsys.readouterr()
    summary = run_sweep(plan, out, SERIAL)
    assert (summary.ran, summary.resumed) == (5, 1)
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1, warnings
    assert "journal.jsonl: dropped 6 rows" in warnings[0]
    pd.testing.assert_frame_equal(pq.read_table(out / "runs.parquet").to_pandas(), whole)
    assert len((out / "journal.rejected.jsonl").read_text().splitlines()) == 6
    # no second warning: the rejected lines left the journal
    run_sweep(plan, out, SERIAL)
    assert "warning" not in capsys.readouterr().err


def test_a_row_of_another_run_is_not_kept(tmp_path, capsys):
    plan = small_plan()
    out = tmp_path / "s"
    run_sweep(plan, out, SERIAL)
    row = json.loads((out / "journal.jsonl").read_text().splitlines()[0])
    with open(out / "journal.jsonl", "a") as journal:
        journal.write(json.dumps(row | {"run_id": "0123456789ab"}) + "\n")
    capsys.readouterr()
    summary = run_sweep(plan, out, SERIAL)
    assert summary.ran == 0 and summary.total == 6
    assert "not a run of this sweep" in capsys.readouterr().err


# --- worker counts are capped at the cores -------------------------------------------------

@pytest.mark.parametrize("field, flag", [("workers", "--workers"),
                                         ("dask_local", "--dask-local")])
def test_worker_counts_beyond_the_cores_are_capped_with_one_warning(field, flag, capsys):
    executor = "processes" if field == "workers" else "dask"
    built = check_options(SweepOptions(executor=executor, **{field: 4000}))
    count = built.workers if field == "workers" else built.local_workers
    assert count == usable_cores()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"gpi-cosim: warning: {flag} 4000 ")
    assert "--oversubscribe" in err[0]
    built = check_options(SweepOptions(executor=executor, oversubscribe=True,
                                       **{field: 4000}))
    assert (built.workers if field == "workers" else built.local_workers) == 4000
    assert capsys.readouterr().err == ""
    built = check_options(SweepOptions(executor=executor, **{field: 1}))
    assert capsys.readouterr().err == ""


# A full disk: one line, exit 2, the journal intact, no partial file, and a resume on a
# disk with room ends the sweep with the same results.

#: The disk: room for the store's first files and a few traces (each about 40 kB).
SMALL_DISK = "160k"


@pytest.fixture
def small_disk(tmp_path, monkeypatch):
    """``(folder, grow)``: a tmpfs of :data:`SMALL_DISK` (as root, as CI runs), else a
    folder whose trace writes fail with ENOSPC after three; ``grow()`` gives it room."""
    import errno
    import subprocess

    folder = tmp_path / "disk"
    folder.mkdir()
    mounted = os.geteuid() == 0 and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={SMALL_DISK}", "tmpfs", str(folder)],
        capture_output=True).returncode == 0
    if mounted:
        def grow():
            subprocess.run(["mount", "-o", "remount,size=64m", str(folder)], check=True)
    else:  # not root: the writes themselves fail, as a full disk makes them
        written = []
        real = pd.DataFrame.to_parquet

        def full(self, path, *args, **kwargs):
            written.append(path)
            if len(written) > 3:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return real(self, path, *args, **kwargs)

        monkeypatch.setattr(pd.DataFrame, "to_parquet", full)

        def grow():
            monkeypatch.setattr(pd.DataFrame, "to_parquet", real)
    try:
        yield folder, grow, mounted
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(folder)], check=False)


def _full_disk_scenario(tmp_path) -> Path:
    from paper import write_scenario

    data = paper_data("single_link", simulation__stop_time=1.0)
    data["sweep"] = {"grid": {"controller.design.wn": [1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5,
                                                       5.0, 5.5, 6.0, 6.5, 7.0]}}
    return write_scenario(tmp_path, data, "full_disk.toml")


@pytest.mark.parametrize("executor", [["--serial"], ["--workers", "2"]])
def test_a_full_disk_is_one_line_keeps_the_journal_and_resumes(executor, tmp_path, capsys,
                                                               small_disk):
    from gpi_cosim.cli import main

    folder, grow, mounted = small_disk
    if not mounted:
        executor = ["--serial"]  # the failing write is patched in this process only
    path = _full_disk_scenario(tmp_path)
    out = folder / "sweep"
    argv = ["sweep", str(path), "--out", str(out), "--save-traces", *executor]
    assert main(argv) == 2
    text = capsys.readouterr().err
    err = [line for line in text.replace("\r", "\n").splitlines()  # not the progress bar
           if line.strip() and "run/s" not in line and "s/run" not in line]
    assert len(err) == 1 and err[0].startswith("gpi-cosim: error: ") and str(out) in err[0]
    assert "Traceback" not in text
    assert "No space left on device" in err[0] and "resume" in err[0], err
    assert not list(folder.rglob("*.partial"))
    journal = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    assert journal and all(row["status"] != "failed" for row in journal)  # none failed of it
    assert all((out / "traces" / f"{row['run_id']}.parquet").is_file() for row in journal)
    assert len(journal) < 12  # the disk was full before the end

    grow()
    assert main(argv) == 0, capsys.readouterr().err
    resumed = pd.read_parquet(out / "runs.parquet")
    reference = tmp_path / "reference"
    assert main(["sweep", str(path), "--out", str(reference), "--serial"]) == 0
    expected = pd.read_parquet(reference / "runs.parquet")
    pd.testing.assert_frame_equal(resumed, expected)
    assert sorted(p.stem for p in (out / "traces").iterdir()) == sorted(resumed["run_id"])
    assert not list(folder.rglob("*.partial"))


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_a_serial_sweep_stuck_in_a_hung_fmu(tmp_path, faulty_fmu, number):
    """Python runs a signal's handler between bytecodes only, so a run hung inside the
    FMU (in this process: --serial, where no timeout holds) never let Ctrl-C end the
    command. The watchdog does: exit 130 (143) and its one line within seconds, the runs
    finished before it kept, the private temporary folder removed."""
    import subprocess
    import sys

    from paper import write_scenario

    plan = faulty_sweep(faulty_fmu, [0.5, 0.51, 0.52], [0.0, 0.0, 1.0], "stuck")
    path = write_scenario(tmp_path, plan.scenario.data, "stuck.toml")
    out, scratch = tmp_path / "out", tmp_path / "tmp"
    scratch.mkdir()
    process = subprocess.Popen(
        [sys.executable, "-m", "gpi_cosim.cli", "sweep", str(path), "--out", str(out),
         "--serial"], stderr=subprocess.PIPE, text=True,
        env={**os.environ, "TMPDIR": str(scratch)})
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 120
    while not (journal.is_file() and len(journal.read_text().splitlines()) >= 2):
        assert process.poll() is None and time.monotonic() < deadline, "no two runs"
        time.sleep(0.1)
    time.sleep(1.0)  # the third run is in the FMU's endless loop by now
    sent = time.monotonic()
    process.send_signal(number)
    _, err = process.communicate(timeout=60)
    assert process.returncode == {signal.SIGINT: 130, signal.SIGTERM: 143}[number]
    assert time.monotonic() - sent < 30
    assert err.strip().splitlines()[-1].endswith(
        "inside native code that did not return (a hung FMU?); finished work is kept")
    assert [json.loads(line)["status"] for line in journal.read_text().splitlines()] == \
        ["ok", "ok"]
    assert list(scratch.iterdir()) == []


def test_save_traces_on_a_resume_says_which_runs_have_none(tmp_path, capsys):
    """Runs finished without --save-traces are not run again by a resume that asks for
    traces: one line says how many have none and how to get them all."""
    data = paper_data("single_link", simulation__stop_time=1.3, reference__t_end=1.2)
    data["sweep"] = {"grid": {"controller.design.wn": [1.5, 2.0, 2.5]}}
    plan = plan_sweep(load_scenario(data, name="traces"))
    out, keep = tmp_path / "out", len(plan.runs)
    run_sweep(plan, out, SweepOptions(executor="serial", progress=False))
    capsys.readouterr()
    again = run_sweep(plan, out, SweepOptions(executor="serial", progress=False,
                                              save_traces=True))
    assert (again.resumed, again.ran) == (keep, 0)
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert warned == [f"gpi-cosim: warning: {out}: {keep} runs finished before have no "
                      "trace (they ran without --save-traces), and a resume does not run "
                      "them again; sweep into a new --out for every trace"]


# --- what a resume must match: every key that can change a run's result -----------------

def described_sweep(folder: Path, description: str, chi: float = 0.85,
                    name: str = "described") -> Path:
    """A scenario file of a two-run sweep, with its description and design's chi."""
    data = paper_data("single_link", simulation__stop_time=0.3, controller__design__chi=chi,
                      name=name, description=description)
    data["sweep"] = {"grid": {"controller.design.wn": [1.5, 2.5]}}
    return write_scenario(folder, data, f"{name}.toml")


def test_a_changed_description_resumes_the_store_and_keeps_its_runs(tmp_path, capsys):
    out = tmp_path / "s"
    path = described_sweep(tmp_path, "first words")
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 0
    journal = (out / "journal.jsonl").read_bytes()
    path = described_sweep(tmp_path, "other words, same runs")
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 0
    assert "ran 0" in capsys.readouterr().out
    assert (out / "journal.jsonl").read_bytes() == journal  # no run was run again
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scenario_data"]["description"] == "other words, same runs"
    summary = run_sweep(load_scenario(path), out, SERIAL)  # the API, as the command
    assert (summary.ran, summary.resumed, summary.counts["ok"]) == (0, 2, 2)


@pytest.mark.parametrize("change, key, was, now", [
    ({"chi": 0.9}, "controller.design.chi", "0.85", "0.9"),
    ({"name": "renamed"}, "name", "'described'", "'renamed'"),  # it names the results
])
def test_a_change_of_a_run_is_refused_in_one_line_naming_it(change, key, was, now, tmp_path,
                                                            capsys):
    out = tmp_path / "s"
    path = described_sweep(tmp_path, "first words")
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 0
    journal = (out / "journal.jsonl").read_bytes()
    path = described_sweep(tmp_path, "changed as well", **change)  # not the first named
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds the sweep of a different scenario" in err
    assert f"its {key} was {was}, now {now}" in err and "description" not in err
    assert (out / "journal.jsonl").read_bytes() == journal
    with pytest.raises(ScenarioError, match=re.escape(f"its {key} was {was}, now {now}")):
        run_sweep(load_scenario(path), out, SERIAL)


def test_a_store_of_an_older_manifest_without_scenario_data_is_matched_whole(tmp_path):
    """A store written before manifest.json held ``scenario_data`` resumes by the whole
    scenario's sha256, as it did."""
    out = tmp_path / "s"
    path = described_sweep(tmp_path, "first words")
    run_sweep(load_scenario(path), out, SERIAL)
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["scenario_data"]
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert run_sweep(load_scenario(path), out, SERIAL).resumed == 2
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["scenario_data"]
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ScenarioError, match="holds the sweep of a different scenario"):
        run_sweep(load_scenario(described_sweep(tmp_path, "other words")), out, SERIAL)
