"""Runs in threads (:mod:`gpi_cosim.batch.threads`), which ``auto`` chooses where the loop in
C lets them share the cores and they save more than a pool would, after three runs: the
same bytes as ``--serial`` over every plant kind, the choice said in one line, never for
the Python loop or an FMU that may be instantiated once per process; FMUs loaded in
threads; the flag; an error of the caller's stops them; a tune's initial population in
them."""

from __future__ import annotations

import json
import os
import threading

import pytest
from paper import SCENARIOS, write_scenario
from test_plant_reuse import KINDS, _base

import gpi_cosim.batch.auto as auto
import gpi_cosim.batch.executors as executors
from gpi_cosim.batch.auto import THREAD_OVERHEAD, THREAD_STARTUP, thread_saving
from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.batch.run import PlantCache, RunRequest, execute_run
from gpi_cosim.batch.sweep import SweepOptions, _context
from gpi_cosim.batch.threads import ThreadSession, single_instance
from gpi_cosim.cli import main
from gpi_cosim.fmi.plant import Plant
from gpi_cosim.sim.native import released_seconds


def _notes(err: str) -> list[str]:
    return [line for line in err.replace("\r", "\n").splitlines()
            if line.startswith("gpi-cosim: ") and " runs: " in line]


@pytest.fixture
def threads_pay(monkeypatch):
    """The rule with a pool that never pays, threads that always do, two idle cores."""
    monkeypatch.setattr(auto, "POOL_STARTUP", 1e6)
    monkeypatch.setattr(auto, "THREAD_STARTUP", -1e3)
    monkeypatch.setattr(auto, "idle_cores", lambda workers, others: workers)
    monkeypatch.setattr(executors, "usable_cores", lambda: 2)


def _sweep(tmp_path, kind: str, runs: int = 12):
    data = _base(kind)
    _, _, values = KINDS[kind]
    key, levels = next(iter(values.items()))
    data["sweep"] = {"grid": {key: levels, "controller.design.wn": [
        1.5 + 0.1 * i for i in range(max(1, runs // len(levels)))]}}
    return write_scenario(tmp_path, data, f"{kind}.toml")


@pytest.mark.parametrize("kind", ["cs-fmi2", "me-fmi3", "system", "ssp"])
def test_threads_give_the_serial_bytes_over_every_plant_kind(tmp_path, capsys, threads_pay,
                                                             kind):
    """Runs and traces, to the bit, for CS and ME FMUs and systems of FMUs: each thread
    has its own plants, reset between runs."""
    path = _sweep(tmp_path, kind)
    if kind == "ssp":  # the SSD is beside the scenario it names
        (tmp_path / "motor_arm.ssd").write_bytes((SCENARIOS / "motor_arm.ssd").read_bytes())
    assert main(["sweep", str(path), "--out", str(tmp_path / "auto"), "--save-traces"]) == 0
    notes = _notes(capsys.readouterr().err)
    assert len(notes) == 1 and ": 2 threads (a run takes " in notes[0] and \
        "% of it in C" in notes[0], notes
    assert main(["sweep", str(path), "--out", str(tmp_path / "serial"), "--serial",
                 "--save-traces"]) == 0
    auto_dir, serial_dir = tmp_path / "auto", tmp_path / "serial"
    assert (auto_dir / "runs.parquet").read_bytes() == (serial_dir / "runs.parquet").read_bytes()
    traces = sorted(p.name for p in (serial_dir / "traces").glob("*.parquet"))
    assert traces and traces == sorted(p.name for p in (auto_dir / "traces").glob("*.parquet"))
    for name in traces:
        assert (auto_dir / "traces" / name).read_bytes() == \
            (serial_dir / "traces" / name).read_bytes(), name
    rows = [json.loads(line) for line in (auto_dir / "journal.jsonl").read_text().splitlines()]
    assert len(rows) == len(traces) and len({row["_worker"] for row in rows}) == 1
    # two threads: two copies of the plant, each extracted once
    assert len({row["_plant_dir"] for row in rows[auto.PROBE_RUNS:]}) == 2


def test_the_python_loop_is_not_run_in_threads(tmp_path, capsys, monkeypatch):
    """It holds the GIL all along: the share in C is 0, so threads would only add their
    overhead."""
    monkeypatch.setattr(auto, "POOL_STARTUP", 1e6)
    monkeypatch.setattr(auto, "idle_cores", lambda workers, others: workers)
    monkeypatch.setattr(executors, "usable_cores", lambda: 2)
    data = _base("cs-fmi2")
    data["simulation"]["engine"] = "python"
    data["sweep"] = {"grid": {"controller.design.wn": [1.5 + 0.02 * i for i in range(40)]}}
    path = write_scenario(tmp_path, data, "s.toml")
    assert main(["sweep", str(path), "--out", str(tmp_path / "auto")]) == 0
    assert _notes(capsys.readouterr().err) == [
        "gpi-cosim: 40 runs: serial (a pool would cost more than it saves)"]


def test_a_plant_instantiated_once_per_process_is_not_run_in_threads(tmp_path, capsys,
                                                                   threads_pay, monkeypatch):
    """(A user's model is not either: its runs go to a worker process,
    ``test_plugin_models.py``.)"""
    monkeypatch.setattr(auto, "single_instance", lambda plant: True)
    path = _sweep(tmp_path, "cs-fmi2")
    assert main(["sweep", str(path), "--out", str(tmp_path / "auto")]) == 0
    notes = _notes(capsys.readouterr().err)
    assert len(notes) == 1 and notes[0].endswith(": serial (a pool would cost more than it "
                                                 "saves)"), notes


def test_single_instance_reads_the_flag_of_the_fmu_and_of_each_component(fmu_cache):
    from types import SimpleNamespace

    from gpi_cosim.fmi.build import fmu_path

    plant = Plant(fmu_path("SingleLinkManipulator", 2), interface="cs")
    try:
        assert not single_instance(plant)  # our FMUs say false
    finally:
        plant.close()
    for interface in ("coSimulation", "modelExchange"):
        once = SimpleNamespace(description=SimpleNamespace(**{
            interface: SimpleNamespace(canBeInstantiatedOnlyOncePerProcess=True)}))
        assert single_instance(once)
        assert single_instance(SimpleNamespace(plants={"arm": once}))  # a system's component
    many = SimpleNamespace(description=SimpleNamespace(coSimulation=SimpleNamespace(
        canBeInstantiatedOnlyOncePerProcess=False)))
    assert not single_instance(SimpleNamespace(plants={"arm": many, "motor": many}))


def test_fmus_opened_in_threads_leave_the_working_folder_where_it_was(tmp_path, monkeypatch,
                                                                     fmu_cache):
    """fmpy changes into an FMU's binary folder to load it: four threads each opening and
    closing (so removing its extracted copy) plants over and over leave the process in the
    folder it was in, which still exists; relative paths keep their meaning."""
    from gpi_cosim.fmi.build import fmu_path

    monkeypatch.chdir(tmp_path)
    errors: list[BaseException] = []

    def open_close(version):
        try:
            for _ in range(20):
                Plant(fmu_path("SingleLinkManipulator", version), interface="cs").close()
        except BaseException as error:  # noqa: BLE001 - reported below
            errors.append(error)

    workers = [threading.Thread(target=open_close, args=(2 + i % 2,)) for i in range(4)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    assert not errors
    assert os.getcwd() == str(tmp_path)


def test_the_loop_in_c_is_timed_as_released_per_thread(tmp_path):
    """:func:`released_seconds` counts this thread's time in the C loop only."""
    plan = plan_sweep(_sweep(tmp_path, "cs-fmi2", 3))
    context = _context(plan, tmp_path / "out", SweepOptions())
    plants = PlantCache()
    try:
        before = released_seconds()
        row = execute_run(context, RunRequest.planned("r", {}, 0), plants)
        spent = released_seconds() - before
        assert 0 < spent < row["_wall_time"]
        seen = []
        other = threading.Thread(target=lambda: seen.append(released_seconds()))
        other.start()
        other.join()
        assert seen == [0.0]
    finally:
        plants.close()


def test_an_error_of_the_caller_stops_the_threads_and_goes_up(tmp_path):
    plan = plan_sweep(_sweep(tmp_path, "cs-fmi2", 24))
    context = _context(plan, tmp_path / "out", SweepOptions())
    requests = [RunRequest.planned(run_id, {}, i) for i, run_id in enumerate(plan.run_ids())]
    session = ThreadSession(2)
    rows = []

    def on_row(row):
        rows.append(row)
        if len(rows) == 3:
            raise KeyboardInterrupt

    try:
        with pytest.raises(KeyboardInterrupt):
            session.run(context, requests, on_row)
        assert len(rows) == 3  # the runs under way ended; no row was handed out after
        session.run(context, requests[:4], rows.append)  # the session still works
        assert sorted(row["run_id"] for row in rows[3:]) == \
            sorted(request.run_id for request in requests[:4])
    finally:
        session.close()
    assert not any(t.name.startswith("gpi-cosim run") for t in threading.enumerate())


@pytest.mark.parametrize("released", [0.0, 0.3, 0.5, 0.8, 1.0])
@pytest.mark.parametrize("threads", [1, 2, 4])
def test_the_thread_rule_weighs_the_gil_held_part_of_each_run(released, threads):
    runs, seconds = 1000, 0.003
    saving = thread_saving(runs, seconds, released, threads)
    if threads == 1:
        assert saving < 0
        return
    spent = runs * seconds * max(1 - released, 1 / threads) * (1 + THREAD_OVERHEAD)
    assert saving == pytest.approx(runs * seconds - spent - THREAD_STARTUP * (threads - 1))
    assert (saving > 0) == (released > 0)  # no gain without the loop in C


def test_a_tune_of_the_loop_in_c_runs_its_designs_in_threads(tmp_path, capsys, threads_pay):
    """One choice for the whole tune; its designs' runs in the same two threads."""
    from gpi_cosim.batch.tune import TuneOptions, tune
    from gpi_cosim.config.load import load_scenario

    data = _base("cs-fmi2")
    data["events"] = [{"time": 0.3, "parameter": "m", "factor": 1.0}]
    result = tune(load_scenario(data), tmp_path / "tune", TuneOptions(
        max_evaluations=4, over=(("events[0].factor", [0.8, 1.2, 1.5]),), progress=False))
    notes = _notes(capsys.readouterr().err)
    assert len(notes) == 1 and notes[0].startswith("gpi-cosim: 12 runs: 2 threads"), notes
    assert len(result.evaluations) == 4
    rows = [json.loads(line) for line in
            (tmp_path / "tune" / "evaluations" / "journal.jsonl").read_text().splitlines()]
    assert len(rows) == 12 and len({row["_plant_dir"] for row in rows}) == 2
    serial = tune(load_scenario(data), tmp_path / "serial", TuneOptions(
        max_evaluations=4, over=(("events[0].factor", [0.8, 1.2, 1.5]),), progress=False,
        sweep=SweepOptions(executor="serial", progress=False)))
    assert [e.objective for e in serial.evaluations] == [e.objective for e in result.evaluations]
    assert (tmp_path / "tune" / "evaluations" / "runs.parquet").read_bytes() == \
        (tmp_path / "serial" / "evaluations" / "runs.parquet").read_bytes()


def test_the_threads_flag_forces_threads_silently_and_refuses_a_bad_count(tmp_path, capsys):
    path = _sweep(tmp_path, "cs-fmi2")
    assert main(["sweep", str(path), "--out", str(tmp_path / "threads"), "--threads", "2"]) == 0
    assert _notes(capsys.readouterr().err) == []  # a forced executor says nothing
    assert main(["sweep", str(path), "--out", str(tmp_path / "serial"), "--serial"]) == 0
    assert (tmp_path / "threads" / "runs.parquet").read_bytes() == \
        (tmp_path / "serial" / "runs.parquet").read_bytes()
    rows = [json.loads(line) for line in
            (tmp_path / "threads" / "journal.jsonl").read_text().splitlines()]
    assert len({row["_plant_dir"] for row in rows}) == 2
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(tmp_path / "bad"), "--threads", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--threads must be from 1 to" in err[0], err
    assert main(["sweep", str(path), "--out", str(tmp_path / "bad"), "--threads", "2",
                 "--serial"]) == 2
    assert "choose one executor: --serial and --threads exclude each other" in \
        capsys.readouterr().err


@pytest.mark.parametrize("ours", [True, False])
def test_where_threads_save_more_than_a_pool_a_built_in_plant_takes_them(
        tmp_path, capsys, monkeypatch, fmu_cache, ours):
    """Our own FMUs need no isolation, so the faster wins; an FMU file's runs go to the
    pool, which survives their crashes and enforces --timeout."""
    from gpi_cosim.fmi.build import fmu_path

    monkeypatch.setattr(auto, "pool_saving", lambda *args: 1.0)
    monkeypatch.setattr(auto, "thread_saving", lambda *args: 2.0)
    monkeypatch.setattr(auto, "PROBE_SECONDS", 0.0)  # the choice after 3 runs, 9 left
    monkeypatch.setattr(auto, "idle_cores", lambda workers, others: workers)
    monkeypatch.setattr(executors, "usable_cores", lambda: 2)
    data = _base("cs-fmi2")
    if not ours:
        model = data["plant"].pop("model")
        data["plant"] |= {"fmu": str(fmu_path(model, 2)), "input": "T", "output": "theta",
                          "velocity": "omega"}
        data["controller"]["model"] = {"kind": "single_link"}
    data["sweep"] = {"grid": {"controller.design.wn": [1.5 + 0.1 * i for i in range(12)]}}
    path = write_scenario(tmp_path, data, "s.toml")
    assert main(["sweep", str(path), "--out", str(tmp_path / "auto")]) == 0
    notes = _notes(capsys.readouterr().err)
    chosen = ": 2 threads (" if ours else ": 2 worker processes ("
    assert len(notes) == 1 and chosen in notes[0], notes


def test_threads_are_chosen_without_waiting_for_the_probe_window(tmp_path, capsys,
                                                                 monkeypatch):
    """Only the pool's choice needs the busy cores measured over the window; a window
    shorter than the CPU counters' ticks says nothing (here it would say 5 busy cores)."""
    monkeypatch.setattr(auto, "POOL_STARTUP", 1e6)
    monkeypatch.setattr(auto, "THREAD_STARTUP", -1e3)
    monkeypatch.setattr(auto, "PROBE_SECONDS", 60.0)
    monkeypatch.setattr(auto.CpuWindow, "other_cores", lambda self: 5.0)
    monkeypatch.setattr(auto, "usable_cores", lambda: 2)
    monkeypatch.setattr(executors, "usable_cores", lambda: 2)
    path = _sweep(tmp_path, "cs-fmi2", 24)
    assert main(["sweep", str(path), "--out", str(tmp_path / "auto")]) == 0
    notes = _notes(capsys.readouterr().err)
    assert len(notes) == 1 and ": 2 threads (" in notes[0], notes
    rows = [json.loads(line) for line in
            (tmp_path / "auto" / "journal.jsonl").read_text().splitlines()]
    assert len({row["_plant_dir"] for row in rows[:auto.PROBE_RUNS]}) == 1
    assert len({row["_plant_dir"] for row in rows}) == 2
