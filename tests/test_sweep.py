"""Sweeps: expansion and run ids, executors that agree bit for bit, resume after SIGKILL,
isolation from crashing and hanging FMUs, and the stability limit of the sampled loop."""

from __future__ import annotations

import copy
import hashlib
import io
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from motor_arm import motor_arm_sweep
from paper import SCENARIOS, paper_data, write_scenario
from third_party_fmus import built

from gpi_cosim import FmuError, GpiCosimError, ScenarioError, load_scenario, simulate
from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.batch.sweep import SweepOptions, run_sweep
from gpi_cosim.cli import main

ROOT = Path(__file__).resolve().parents[1]
SERIAL = SweepOptions(executor="serial", progress=False)


def sweep_scenario(sweep: dict, **overrides):
    data = paper_data("single_link", **overrides)
    data["sweep"] = sweep
    return load_scenario(data, name="test_sweep")


def table(out) -> pd.DataFrame:
    frame = pq.read_table(Path(out) / "runs.parquet").to_pandas()
    return frame.sort_values("run_id").reset_index(drop=True)


def journal(out) -> list[dict]:
    return [json.loads(line) for line in (Path(out) / "journal.jsonl").read_text().splitlines()]


# --- expansion, without any FMU ---------------------------------------------------------

GRID = {"controller.sample_period": [1e-3, 2e-3, 5e-3],
        "controller.kind": ["gpi", "backward_difference"]}
ZIP = {"plant.parameters.m": [0.4, 0.6], "plant.parameters.l": [0.3, 0.5]}
RANDOM = {"n": 4, "seed": 7, "draws": {"events[0].factor": {"uniform": [0.5, 2.0]},
                                        "sensor.noise_std": {"log_uniform": [1e-5, 1e-3]},
                                        "plant.parameters.g": {"normal": [9.8, 0.1]}}}
EVENT = {"events": [{"time": 0.8, "parameter": "m", "factor": 1.0}],
         "sensor": {"noise_std": 0.0, "seed": 3}}


def full_sweep(grid=GRID, seed=7):
    data = paper_data("single_link") | copy.deepcopy(EVENT)
    data["sweep"] = {"grid": grid, "zip": {"link": ZIP}, "random": {**RANDOM, "seed": seed}}
    return load_scenario(data, name="expansion")


def test_grid_zip_and_random_give_the_product_of_their_counts_with_stable_ids():
    plan = plan_sweep(full_sweep())
    assert len(plan.runs) == 3 * 2 * 2 * 4
    assert plan.shape == "3 × 2 × zip 2 × random 4"
    ids = [r.run_id for r in plan.runs]
    assert len(set(ids)) == len(ids)
    # the id is the sha256 of the canonical JSON of the run's values, written here again
    first = plan.runs[0]
    text = json.dumps(first.values, sort_keys=True, separators=(",", ":"))
    assert first.run_id == hashlib.sha256(text.encode()).hexdigest()[:12]
    assert first.values["controller.sample_period"] == 1e-3
    assert first.values["plant.parameters.m"] == 0.4 and first.values["plant.parameters.l"] == 0.3
    # zipped keys move together; the last grid key varies fastest
    assert {(r.values["plant.parameters.m"], r.values["plant.parameters.l"])
            for r in plan.runs} == {(0.4, 0.3), (0.6, 0.5)}
    assert [r.values["controller.kind"] for r in plan.runs[:16:8]] == ["gpi",
                                                                        "backward_difference"]
    # Monte Carlo: in range, deterministic for a seed, different for another seed
    draws = [r.values["events[0].factor"] for r in plan.runs]
    assert len(set(draws)) == 4 and all(0.5 <= d <= 2.0 for d in draws)
    assert all(1e-5 <= r.values["sensor.noise_std"] <= 1e-3 for r in plan.runs)
    again = plan_sweep(full_sweep())
    assert [r.run_id for r in again.runs] == ids
    other = plan_sweep(full_sweep(seed=8))
    assert {r.run_id for r in other.runs}.isdisjoint(ids) and \
        {r.values["controller.kind"] for r in other.runs} == {"gpi", "backward_difference"}
    assert [r.values["events[0].factor"] for r in other.runs] != draws
    # the id does not depend on the order of the axes
    reordered = plan_sweep(full_sweep(grid=dict(reversed(list(GRID.items())))))
    assert sorted(r.run_id for r in reordered.runs) == sorted(ids)
    assert [r.run_id for r in reordered.runs] != ids
    # every run is validated: the kind and the drawn values reach the scenario
    assert plan.runs[8].values["controller.kind"] == "backward_difference"
    assert plan.scenarios[8].controller.kind == "backward_difference"
    assert plan.scenarios[0].events[0].factor == draws[0]


@pytest.mark.parametrize("sweep, match", [
    ({"zip": {"link": {"plant.parameters.m": [0.4, 0.6], "plant.parameters.l": [0.3]}}},
     r"sweep.zip.link: zipped keys need lists of equal length \(plant.parameters.m has 2, "
     r"plant.parameters.l has 1\)"),
    ({"grid": {"controller.sample_period": [1e-3, -1e-3]}},
     r"sweep.grid.\"controller.sample_period\" = -0.001: controller.sample_period: must be > 0"),
    ({"grid": {"controller.kind": ["gpi", "pid"]}},
     r"sweep.grid.\"controller.kind\" = \"pid\": controller.kind: must be one of"),
    ({"grid": {"controller.sample_perod": [1e-3]}},
     r"controller.sample_perod: unknown key; did you mean 'sample_period'"),
    ({"grid": {"controller.kind": ["gpi", "gpi"]}}, r"have the same values"),
    ({"random": {"n": 3, "draws": {"plant.parameters.m": {"uniform": [1.0, 0.5]}}}},
     r"sweep.random.draws.\"plant.parameters.m\".uniform: needs low < high"),
    ({"random": {"n": 0, "draws": {"plant.parameters.m": {"uniform": [0.4, 0.5]}}}},
     r"sweep.random.n: must be a positive integer"),
    ({"grids": {}}, r"sweep.grids: unknown key; did you mean 'grid'\? \(\[sweep\] holds "
                    r"grid, zip and random tables\)"),
    ({"random": {"n": 2, "sede": 3, "draws": {"plant.parameters.m": {"uniform": [0.4, 0.5]}}}},
     r"sweep.random.sede: unknown key; did you mean 'seed'\?"),
    ({"random": {"n": 2, "draws": {"sensor.noise_std": {"uniform": [0.01, math.inf]}}}},
     r"sweep.random.draws.\"sensor.noise_std\".uniform: needs two finite numbers"),
    ({"random": {"n": 2, "draws": {"sensor.noise_std": {"log_uniform": [1e-3, math.inf]}}}},
     r"sweep.random.draws.\"sensor.noise_std\".log_uniform: needs two finite numbers"),
    ({"random": {"n": 2, "draws": {"plant.parameters.m": {"normal": [0.01, math.inf]}}}},
     r"sweep.random.draws.\"plant.parameters.m\".normal: needs two finite numbers"),
    ({"random": {"n": 2, "draws": {"plant.parameters.m": {"normal": [math.nan, 0.1]}}}},
     r"sweep.random.draws.\"plant.parameters.m\".normal: needs two finite numbers"),
    ({"random": {"n": 2, "draws": {"plant.parameters.m": {"uniform": [-1e308, 1e308]}}}},
     r"sweep.random.draws.\"plant.parameters.m\".uniform: the range .* is too wide"),
    ({"grid": {"controller.kind": []}}, r"must be a non-empty list"),
    ({"grid": {"controller.design.wn": [1.0, math.nan]}},
     r"sweep.grid.\"controller.design.wn\": = nan: a swept value must be finite"),
    ({"zip": {"m": {"plant.parameters.m": [0.5, math.inf], "plant.parameters.l": [1, 2]}}},
     r"sweep.zip.m.\"plant.parameters.m\": = inf: a swept value must be finite"),
])
def test_bad_sweeps_are_refused_before_anything_runs_naming_file_and_axis(sweep, match):
    data = paper_data("single_link")
    data["sweep"] = sweep
    with pytest.raises(ScenarioError, match=r"^<dict>: .*" + match):
        plan_sweep(load_scenario(data))


def test_dry_run_prints_the_count_and_the_first_runs(capsys):
    assert main(["sweep", str(SCENARIOS / "sweep_mass_jump.toml"), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "sweep_mass_jump: 21 runs (7 × 3)"
    plan = plan_sweep(SCENARIOS / "sweep_mass_jump.toml")
    assert lines[1].split()[0] == plan.runs[0].run_id
    assert 'events[0].factor = 0.5, controller.kind = "gpi"' in lines[1]
    assert lines[-1] == "  … and 11 more"


# --- executors agree ---------------------------------------------------------------------

def forty_runs():
    """4 periods (the last diverges) × 2 controllers × 5 Monte Carlo payload factors."""
    data = paper_data("single_link", simulation__stop_time=1.5,
                      simulation__divergence_limit=5.0)
    data["events"] = [{"time": 0.8, "parameter": "m", "factor": 1.0}]
    data["sweep"] = {
        "grid": {"controller.sample_period": [1e-3, 4e-3, 2e-2, 0.15],
                 "controller.kind": ["gpi", "backward_difference"]},
        "random": {"n": 5, "seed": 11, "draws": {"events[0].factor": {"uniform": [0.5, 2.0]}}},
    }
    return load_scenario(data, name="forty")


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    yield cluster
    cluster.close()


def test_serial_processes_and_dask_give_bitwise_identical_tables(tmp_path, dask_cluster):
    plan = plan_sweep(forty_runs())
    assert len(plan.runs) == 40
    run_sweep(plan, tmp_path / "serial", SERIAL)
    run_sweep(plan, tmp_path / "processes",
              SweepOptions(executor="processes", workers=2, progress=False))
    run_sweep(plan, tmp_path / "dask", SweepOptions(
        executor="dask", scheduler=dask_cluster.scheduler_address, progress=False))
    serial = pq.read_table(tmp_path / "serial" / "runs.parquet")
    assert serial.num_rows == 40 and serial.column("run_id").to_pylist() == \
        sorted(r.run_id for r in plan.runs)
    statuses = set(serial.column("status").to_pylist())
    assert statuses == {"ok", "lost", "diverged"}  # lost: GPI m = 1's offsets after the jumps
    for name in ("processes", "dask"):
        other = pq.read_table(tmp_path / name / "runs.parquet")
        assert other.equals(serial), name
        assert (tmp_path / name / "runs.parquet").read_bytes() == \
            (tmp_path / "serial" / "runs.parquet").read_bytes()
    # each worker process extracted the FMU once and reused it for all its runs
    rows = journal(tmp_path / "processes")
    workers = {r["_worker"] for r in rows}
    assert len(workers) == 2
    assert len({r["_plant_dir"] for r in rows}) == len(workers)
    # diverged runs carry the time and the metrics of the part they ran
    frame = table(tmp_path / "serial")
    diverged = frame[frame.status == "diverged"]
    assert (diverged["controller.sample_period"] == 0.15).all()
    assert diverged["iae"].notna().all() and diverged["diverged_at"].notna().all()
    assert frame[frame.status == "ok"][["iae", "max_abs_error"]].notna().all().all()


USER_MODEL = """
from dataclasses import dataclass

from gpi_cosim.models import SingleLink


@dataclass(frozen=True)
class UserLink(SingleLink):
    \"\"\"The built-in single link, as a user's own model beside the scenario.\"\"\"
"""


def test_a_users_model_beside_the_scenario_reaches_every_worker(tmp_path, dask_cluster):
    """Workers get each run's validated scenario; a user's ``module:Class`` model in it
    unpickles in worker processes and, sealed, passes through Dask workers that cannot
    import it."""
    module = f"user_link_{os.getpid()}_{time.monotonic_ns()}"  # importable nowhere else
    (tmp_path / f"{module}.py").write_text(USER_MODEL)
    data = paper_data("single_link", simulation__stop_time=0.5)
    data["controller"]["model"] = {"kind": f"{module}:UserLink", "m": 0.5, "l": 0.4, "g": 9.8}
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]}}
    plan = plan_sweep(write_scenario(tmp_path, data, "user_model.toml"))
    assert type(plan.scenarios[0].controller.model).__module__ == module
    run_sweep(plan, tmp_path / "serial", SERIAL)
    run_sweep(plan, tmp_path / "processes", SweepOptions(workers=2, progress=False))
    run_sweep(plan, tmp_path / "dask", SweepOptions(
        executor="dask", scheduler=dask_cluster.scheduler_address, progress=False))
    serial = table(tmp_path / "serial")
    assert (serial.status == "ok").all(), serial.error.tolist()
    for name in ("processes", "dask"):
        pd.testing.assert_frame_equal(table(tmp_path / name), serial, check_exact=True)


# --- the store ---------------------------------------------------------------------------

def test_the_store_refuses_another_scenario_and_reruns_nothing(tmp_path, capsys):
    scenario = sweep_scenario({"grid": {"controller.design.wn": [1.5, 2.0]}},
                              simulation__stop_time=1.0)
    out = tmp_path / "store"
    first = run_sweep(scenario, out, SweepOptions(executor="serial", save_traces=True,
                                                  progress=False))
    assert first.ran == 2 and first.counts["ok"] == 2
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["runs"] == 2 and manifest["complete"] is True
    assert set(manifest["packages"]) >= {"python", "gpi-cosim", "fmpy", "numpy", "scipy",
                                         "pandas", "pyarrow", "dask"}
    (name, digest), = manifest["fmu_sha256"].items()
    fmu, = manifest["fmu_paths"]
    assert name == Path(fmu).name == "SingleLinkManipulator_fmi2.fmu"
    assert digest == hashlib.sha256(Path(fmu).read_bytes()).hexdigest()
    traces = sorted(p.stem for p in (out / "traces").glob("*.parquet"))
    assert traces == sorted(table(out).run_id)
    assert list(pd.read_parquet(out / "traces" / f"{traces[0]}.parquet").columns)[:5] == \
        ["time", "reference", "output", "error", "control"]
    again = run_sweep(scenario, out, SERIAL)
    assert again.ran == 0 and again.resumed == 2 and len(journal(out)) == 2
    other = sweep_scenario({"grid": {"controller.design.wn": [1.5, 2.5]}},
                           simulation__stop_time=1.0)
    with pytest.raises(ScenarioError, match=f"^{out}: holds the sweep of a different "
                       r"scenario \(<dict>; its sweep.grid.\"controller.design.wn\"\[1\] was 2.0, "
                       f"now 2.5\\); pass a new --out or delete {out}$"):
        run_sweep(other, out, SERIAL)  # the first key that differs, both its values
    # through the command line: one line, exit status 2
    path = tmp_path / "other.toml"
    path.write_text((SCENARIOS / "sweep_gains.toml").read_text())
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds the sweep of a different scenario" in err


def test_an_error_inside_a_run_is_recorded_as_failed_with_its_message(tmp_path, monkeypatch):
    import gpi_cosim.sim.loop

    real = gpi_cosim.sim.loop.simulate

    def simulate(scenario, plant=None, controller=None):
        if scenario.events[0].factor == 2.0:
            raise FmuError("plant.fmu: doStep returned fmi2Error at t = 0.3 s (test)")
        return real(scenario, plant, controller)

    monkeypatch.setattr(gpi_cosim.sim.loop, "simulate", simulate)
    data = paper_data("single_link", simulation__stop_time=0.5)
    data["events"] = [{"time": 0.3, "parameter": "m", "factor": 1.5}]
    data["sweep"] = {"grid": {"events[0].factor": [1.5, 2.0]}}
    summary = run_sweep(load_scenario(data, name="bad_step"), tmp_path / "s", SERIAL)
    assert summary.counts == {"ok": 1, "lost": 0, "diverged": 0, "failed": 1, "timeout": 0,
                              "killed": 0}
    frame = table(tmp_path / "s").set_index("events[0].factor")
    assert frame.loc[2.0, "status"] == "failed"
    assert frame.loc[2.0, "error"] == "plant.fmu: doStep returned fmi2Error at t = 0.3 s (test)"
    assert frame.loc[2.0, ["iae", "diverged_at"]].isna().all()
    assert frame.loc[1.5, "status"] == "ok" and pd.isna(frame.loc[1.5, "error"])
    # a run that cannot even start is refused with the whole sweep, before anything runs
    data["sweep"] = {"grid": {"events[0].parameter": ["m", "mass"]}}
    with pytest.raises(FmuError, match=r"^<dict>: sweep\.grid\.\"events\[0\]\.parameter\" = "
                       r"\"mass\": events\[0\]\.parameter: .*has no variable 'mass'"):
        run_sweep(load_scenario(data, name="bad_parameter"), tmp_path / "t", SERIAL)
    assert not (tmp_path / "t").exists()


def resume_toml(tmp_path) -> Path:
    """48 runs of 4000 steps: long enough to kill the sweep halfway."""
    text = (SCENARIOS / "paper_single_link.toml").read_text()
    text = text.replace('name = "paper_single_link"', 'name = "resume"')
    text = text.replace("sample_period = 1e-3", "sample_period = 5e-4")
    text += ('\n[sweep.grid]\n"controller.design.wn" = [1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0, '
             '3.25]\n"controller.design.beta" = [1.0, 1.5, 2.0, 2.5, 3.0, 3.5]\n')
    path = tmp_path / "resume.toml"
    path.write_text(text)
    return path


def cli(*args) -> list[str]:
    return [sys.executable, "-m", "gpi_cosim.cli.app", "sweep", *map(str, args)]


def test_a_sweep_killed_halfway_resumes_to_the_uninterrupted_table(tmp_path):
    path = resume_toml(tmp_path)
    out = tmp_path / "killed"
    env = os.environ | {"PYTHONPATH": str(ROOT), "TMPDIR": str(tmp_path)}  # SIGKILL: no cleanup
    process = subprocess.Popen(cli(path, "--out", out, "--workers", "1"), env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    lines = 0
    deadline = time.monotonic() + 120
    while lines < 20 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.01)
        if (out / "journal.jsonl").exists():
            lines = (out / "journal.jsonl").read_bytes().count(b"\n")
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert process.returncode == -signal.SIGKILL
    done = (out / "journal.jsonl").read_bytes().count(b"\n")
    assert 20 <= done < 48, "the sweep was not killed halfway"
    rerun = subprocess.run(cli(path, "--out", out, "--workers", "2"), env=env,
                           capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"ran {48 - done} in" in rerun.stdout and f"{done} resumed" in rerun.stdout
    rows = journal(out)
    assert len(rows) == 48 and len({r["run_id"] for r in rows}) == 48
    run_sweep(path, tmp_path / "whole", SERIAL)
    resumed, whole = table(out), table(tmp_path / "whole")
    assert len(resumed) == 48 and resumed.run_id.is_unique
    pd.testing.assert_frame_equal(resumed, whole, check_exact=True)


# --- isolation ---------------------------------------------------------------------------

@pytest.fixture(scope="session")
def faulty_fmu(fmu_cache):
    """FaultyLink: SIGSEGV in doStep when m > crash_above, an endless loop when hang = 1."""
    return built("FaultyLink")[2]


def faulty_scenario(fmu: Path, zipped: dict, name="faulty"):
    data = paper_data("single_link", simulation__stop_time=1.0)
    data["plant"] = {"fmu": str(fmu), "input": "T", "output": "theta", "velocity": "omega",
                     "parameters": {"m": 0.5, "l": 0.4, "g": 9.8, "theta0": "pi",
                                    "crash_above": 0.55}}
    data["controller"]["model"] = {"kind": "single_link"}  # an FMU file names no model
    data["sweep"] = {"zip": {"cases": zipped}}
    return load_scenario(data, name=name)


CASES = {"plant.parameters.m": [0.4, 0.5, 0.6, 0.45, 0.52, 0.7],
         "plant.parameters.hang": [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]}
#: m = 0.4 kg against the model's 0.5: GPI m = 1 ends with an offset past its tolerance
EXPECTED = {0.4: "lost", 0.5: "ok", 0.6: "failed", 0.45: "timeout", 0.52: "ok", 0.7: "failed"}


def check_isolated(out, fmu):
    frame = table(out).set_index("plant.parameters.m")
    assert frame["status"].to_dict() == EXPECTED
    assert frame.loc[[0.6, 0.7], "error"].str.contains("died of SIGSEGV").all()
    assert "took longer than" in frame.loc[0.45, "error"]
    assert frame.loc[[0.6, 0.7, 0.45], "iae"].isna().all()
    # the other runs are intact: the same metrics as a plain run of their scenario
    for m in (0.4, 0.5, 0.52):
        data = copy.deepcopy(faulty_scenario(fmu, CASES).data)
        data.pop("sweep")
        data["plant"]["parameters"] |= {"m": m, "hang": 0.0}
        metrics = simulate(load_scenario(data)).metrics
        assert frame.loc[m, "iae"] == metrics["iae"]
        assert frame.loc[m, "peak_abs_control"] == metrics["peak_abs_control"]


def test_crashing_and_hanging_runs_are_recorded_and_the_sweep_goes_on(tmp_path, faulty_fmu):
    plan = plan_sweep(faulty_scenario(faulty_fmu, CASES))
    summary = run_sweep(plan, tmp_path / "local",
                        SweepOptions(executor="processes", workers=2, timeout=3.0,
                                     progress=False))
    assert summary.counts == {"ok": 2, "lost": 1, "diverged": 0, "failed": 2, "timeout": 1,
                              "killed": 0}
    check_isolated(tmp_path / "local", faulty_fmu)
    # resuming tries the timed-out run again (a larger --timeout may let it finish),
    # and only that one; the table keeps one row per run
    again = run_sweep(plan, tmp_path / "local", SweepOptions(workers=1, timeout=2.0,
                                                             progress=False))
    assert (again.ran, again.resumed) == (1, 5)
    check_isolated(tmp_path / "local", faulty_fmu)
    assert len(table(tmp_path / "local")) == len(CASES["plant.parameters.m"])


def test_by_default_the_runs_of_an_fmu_file_are_isolated_in_a_worker(tmp_path, capsys,
                                                                     faulty_fmu):
    """The default executor (``auto``) runs no run of code not ours in its own process,
    not even the first ones it times: a crash or a hang is that run's row, and the sweep
    goes on and says so in one line."""
    path = write_scenario(tmp_path, faulty_scenario(faulty_fmu, CASES).data, "faulty.toml")
    out = tmp_path / "auto"
    assert main(["sweep", str(path), "--out", str(out), "--timeout", "3"]) == 0
    notes = [line for line in capsys.readouterr().err.replace("\r", "\n").splitlines()
             if line.startswith("gpi-cosim: 6 runs: ")]
    assert len(notes) == 1 and "1 worker process (the runs execute code not ours" in \
        notes[0], notes
    check_isolated(out, faulty_fmu)
    rows = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    assert all(row.get("_worker") != os.getpid() for row in rows)


def test_runs_that_crash_first_still_let_auto_choose_and_say_so(tmp_path, capsys,
                                                                faulty_fmu):
    """The first runs timed crash (no time): auto times the next ones, then chooses and
    says so in its one line, rather than staying on one worker without a word."""
    cases = {"plant.parameters.m": [0.6, 0.65, 0.7, 0.5, 0.51, 0.52],
             "plant.parameters.hang": [0.0] * 6}
    path = write_scenario(tmp_path, faulty_scenario(faulty_fmu, cases).data, "first.toml")
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 0
    notes = [line for line in capsys.readouterr().err.replace("\r", "\n").splitlines()
             if line.startswith("gpi-cosim: 6 runs: ")]
    assert len(notes) == 1, notes
    frame = table(tmp_path / "out").set_index("plant.parameters.m")
    assert frame["status"].to_dict() == {0.6: "failed", 0.65: "failed", 0.7: "failed",
                                         0.5: "ok", 0.51: "ok", 0.52: "ok"}


def test_by_default_no_command_opens_an_fmu_file_in_its_own_process(tmp_path, capsys,
                                                                    monkeypatch, faulty_fmu):
    """Neither the checks before a sweep (its dry run too) or a tune, nor their runs, nor
    ``run`` open a user's FMU in the command's process, where its crash would end the
    command; ``--serial`` does (so the watch below is live)."""
    import gpi_cosim.fmi.plant as plant_module

    real = plant_module.Plant.__init__

    def watched(self, path, *args, **kwargs):
        assert Path(path) != faulty_fmu, "the FMU file was opened in the command's process"
        real(self, path, *args, **kwargs)

    monkeypatch.setattr(plant_module.Plant, "__init__", watched)
    cases = {"plant.parameters.m": [0.5, 0.52], "plant.parameters.hang": [0.0, 0.0]}
    path = write_scenario(tmp_path, faulty_scenario(faulty_fmu, cases).data, "s.toml")
    assert main(["sweep", str(path), "--out", str(tmp_path / "sweep")]) == 0
    assert main(["sweep", str(path), "--out", str(tmp_path / "dry"), "--dry-run"]) == 0
    assert main(["tune", str(path), "--out", str(tmp_path / "tune"),
                 "--max-evaluations", "2"]) == 0
    data = faulty_scenario(faulty_fmu, cases).data
    data.pop("sweep")
    assert main(["run", str(write_scenario(tmp_path, data, "r.toml")), "--out",
                 str(tmp_path / "run"), "--no-plot"]) == 0
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(tmp_path / "serial"), "--serial"]) == 2
    assert "opened in the command's process" in capsys.readouterr().err


def test_the_first_worker_starts_beside_the_check_process(faulty_fmu):
    """For runs of code not ours the checks and the runs each have a process of their own;
    the worker is launched before the check waits, so the two start side by side."""
    from gpi_cosim.batch.pool import WorkerPool
    from gpi_cosim.batch.sweep import SweepSession

    cases = {"plant.parameters.m": [0.4, 0.5], "plant.parameters.hang": [0.0, 0.0]}
    plan = plan_sweep(faulty_scenario(faulty_fmu, cases))
    with SweepSession(SweepOptions(progress=False)) as session:
        assert session.check(plan) == [faulty_fmu]
        pool = session.session.pool
        assert isinstance(pool, WorkerPool) and len(pool.children) == 1
        assert pool.children[0].child is not None and pool.children[0].child.alive
        assert session._calls.child.process.pid != pool.children[0].child.process.pid


def test_run_of_an_fmu_file_is_the_run_here_and_a_crash_there_is_one_line(tmp_path, capsys,
                                                                           faulty_fmu):
    """``run`` executes an FMU file's loop in a process of its own: the same trace and
    metrics, to the bit, as the run in this process; a segfault in it is one line naming
    the FMU and the fix (exit 2), and nothing is written."""
    data = copy.deepcopy(faulty_scenario(faulty_fmu, CASES).data)
    data.pop("sweep")
    data["plant"]["parameters"] |= {"m": 0.5, "hang": 0.0}
    path = write_scenario(tmp_path, data, "fine.toml")
    assert main(["run", str(path), "--out", str(tmp_path / "fine"), "--no-plot"]) == 0
    here = simulate(load_scenario(path))
    trace = pd.read_csv(tmp_path / "fine" / "trace.csv")
    assert trace.equals(pd.read_csv(io.StringIO(here.trace.to_csv(index=False))))
    metrics = json.loads((tmp_path / "fine" / "metrics.json").read_text())
    assert metrics["iae"] == here.metrics["iae"]
    capsys.readouterr()
    data["plant"]["parameters"]["m"] = 0.6  # above crash_above: SIGSEGV in doStep
    path = write_scenario(tmp_path, data, "crash.toml")
    assert main(["run", str(path), "--out", str(tmp_path / "crash"), "--no-plot"]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines()
           if "warning" not in line]
    assert len(err) == 1 and str(faulty_fmu) in err[0] and "plant.fmu" in err[0], err
    assert "died of SIGSEGV" in err[0] and "gpi-cosim check" in err[0]
    assert not (tmp_path / "crash").exists()


def test_dask_workers_survive_crashing_and_hanging_runs(tmp_path, faulty_fmu, dask_cluster):
    plan = plan_sweep(faulty_scenario(faulty_fmu, CASES, name="faulty_dask"))
    run_sweep(plan, tmp_path / "dask", SweepOptions(
        executor="dask", scheduler=dask_cluster.scheduler_address, timeout=3.0,
        progress=False))
    check_isolated(tmp_path / "dask", faulty_fmu)


# --- the stability limit of the sampled loop ----------------------------------------------

def test_the_sampling_sweep_finds_the_stability_limit_of_both_paper_loops(tmp_path):
    summary = run_sweep(SCENARIOS / "sweep_sampling_period.toml", tmp_path / "h",
                        SweepOptions(workers=2, progress=False))
    assert summary.total == 36
    frame = table(tmp_path / "h")
    limits = {}
    for plant, runs in frame.groupby("plant.model"):
        runs = runs.sort_values("controller.sample_period")
        stable = runs[runs.status == "ok"]["controller.sample_period"]
        diverged = runs[runs.status == "diverged"]["controller.sample_period"]
        assert len(stable) and len(diverged), plant
        # one threshold: every h below it is stable, every h above it diverges
        assert stable.max() < diverged.min(), plant
        assert (runs[runs.status == "ok"]["final_abs_error"] < 0.2).all()
        limits[plant] = (stable.max(), diverged.min())
    # The threshold lies between 50 and 100 ms. Its exact grid point is not pinned: the
    # sampled loop linearized at the final angle (a double integrator, since a'(-pi/2) = 0,
    # under the GPI law with trapezoidal error integral) loses stability at h = 75 ms,
    # yet at 80 and 85 ms the unstable mode grows too slowly to diverge within the
    # run, so the sweep's threshold depends on the run's length, not on the loop alone.
    low, high = limits["SingleLinkManipulator"]
    assert 0.05 <= low < high <= 0.1
    assert limits["InertiaWheelPendulum"][1] <= 0.1


def test_worker_processes_remove_their_extracted_fmus(tmp_path, monkeypatch):
    """Each worker extracts its FMU once, and deletes it when the sweep ends."""
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))  # where the workers' fmpy.extract goes
    data = paper_data("single_link", simulation__stop_time=0.5)
    data["sweep"] = {"grid": {"controller.sample_period": [1e-3, 2e-3, 4e-3, 5e-3]}}
    summary = run_sweep(load_scenario(data, name="cleanup"), tmp_path / "out",
                        SweepOptions(workers=2, progress=False))
    assert summary.counts.get("ok") == 4
    assert list(scratch.iterdir()) == []


# --- bad input: one line on stderr, exit 2, nothing written --------------------------------

def one_error_line(capsys) -> str:
    """The only line on stderr (no progress bar, no traceback)."""
    err = capsys.readouterr().err
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("gpi-cosim: error: ")
    return lines[0]


def bad_fmu(folder: Path, kind: str) -> str:
    """The name, in ``folder``, of an FMU that cannot be used: ``kind`` says how."""
    from gpi_cosim.fmi.build import fmu_path

    if kind == "missing":
        return "missing.fmu"
    if kind == "text":
        (folder / "plant.txt").write_text("not an FMU\n")
        return "plant.txt"
    good = fmu_path("SingleLinkManipulator", 2)
    with zipfile.ZipFile(good) as source, zipfile.ZipFile(folder / f"{kind}.fmu", "w") as fmu:
        for info in source.infolist():
            name, data = info.filename, source.read(info)
            if kind == "other_platform":
                if name.startswith("sources/"):
                    continue  # no sources to build from either
                name = name.replace("/linux64/", "/darwin64/")
            elif name.endswith(".so"):  # "corrupt_binary"
                data = b"\x7fELF garbage" * 64
            fmu.writestr(name, data)
    return f"{kind}.fmu"


def fmu_sweep_file(folder: Path, fmu: str, grid=None, events=()) -> Path:
    data = paper_data("single_link", simulation__stop_time=0.5)
    if events:
        data["events"] = list(events)
    data["plant"] = {"fmu": fmu, "input": "T", "output": "theta", "velocity": "omega",
                     "parameters": {"m": 0.5, "l": 0.4, "g": 9.8, "theta0": "pi"}}
    data["controller"]["model"] = {"kind": "single_link"}  # an FMU file names no model
    data["sweep"] = {"grid": grid or {"controller.kind": ["gpi", "observer"]}}
    return write_scenario(folder, data, "bad_fmu.toml")


@pytest.mark.parametrize("kind, message", [
    ("text", r"plant\.txt: not an FMU \(not a zip archive\)"),
    ("other_platform", r"other_platform\.fmu: no binary for this platform"),
    ("corrupt_binary", r"corrupt_binary\.fmu: cannot load its binary"),
    ("missing", r"missing\.fmu: no such FMU file"),
])
@pytest.mark.parametrize("dry_run", [False, True])
def test_a_sweep_over_an_unusable_fmu_is_refused_before_anything_is_written(
        tmp_path, capsys, kind, message, dry_run):
    path = fmu_sweep_file(tmp_path, bad_fmu(tmp_path, kind))
    out = tmp_path / "out"
    flags = ["--dry-run"] if dry_run else ["--out", str(out), "--workers", "1"]
    assert main(["sweep", str(path), *flags]) == 2
    line = one_error_line(capsys)
    assert re.search(rf"^gpi-cosim: error: {re.escape(str(path))}: "
                     rf"sweep\.grid\.\"controller\.kind\" = \"gpi\": plant\.fmu: .*{message}",
                     line), line
    assert capsys.readouterr().out == ""
    assert not out.exists()


@pytest.mark.parametrize("grid, key", [
    ({"plant.parameters.nosuch": [1.0, 2.0]}, "plant.parameters.nosuch"),
    ({"events[0].parameter": ["m", "theta0"]}, "events[0].parameter"),
])
def test_an_axis_the_fmu_cannot_take_is_refused_naming_the_run(tmp_path, capsys, grid, key):
    from gpi_cosim.fmi.build import fmu_path

    path = fmu_sweep_file(tmp_path, str(fmu_path("SingleLinkManipulator", 2)), grid,
                          events=[{"time": 0.2, "parameter": "m", "factor": 1.5}])
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 2
    line = one_error_line(capsys)
    assert f"{path}: sweep.grid.\"{key}\" = " in line and f": {key}: " in line, line
    assert not out.exists()
    assert main(["sweep", str(path), "--dry-run"]) == 2
    assert one_error_line(capsys) == line


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize("address", ["notanaddress", "tcp://host", "host:port",
                                     "tcp://host:99999", ""])
def test_a_malformed_scheduler_address_is_refused_before_anything_is_written(
        tmp_path, capsys, address):
    out = tmp_path / "out"
    assert main(["sweep", str(SCENARIOS / "sweep_mass_jump.toml"), "--out", str(out),
                 "--scheduler", address]) == 2
    line = one_error_line(capsys)
    assert f"--scheduler: {address!r} is not a Dask scheduler address; write " \
        "tcp://HOST:PORT or HOST:PORT" in line
    assert not out.exists()


def test_an_unreachable_scheduler_leaves_no_store(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    import gpi_cosim.batch.dask_cluster

    monkeypatch.setattr(gpi_cosim.batch.dask_cluster, "_SCHEDULER_TIMEOUT", 1.0)
    out = tmp_path / "out"
    address = f"tcp://127.0.0.1:{free_port()}"
    assert main(["sweep", str(SCENARIOS / "sweep_mass_jump.toml"), "--out", str(out),
                 "--scheduler", address]) == 2
    line = one_error_line(capsys)
    assert f"cannot reach the Dask scheduler at {address}" in line
    assert line.endswith("; check --scheduler")
    assert not out.exists()
    # the same --out is then free for a sweep that works
    scenario = sweep_scenario({"grid": {"controller.kind": ["gpi", "observer"]}},
                              simulation__stop_time=0.2)
    assert run_sweep(scenario, out, SERIAL).counts["ok"] == 2


def test_an_error_during_a_sweep_closes_the_bar_and_removes_the_empty_store(
        tmp_path, capsys, monkeypatch):
    import gpi_cosim.batch.executors

    def broken(self):
        raise GpiCosimError("a sweep worker process failed to start (test); run with "
                            "--serial to see the error")

    monkeypatch.setattr(gpi_cosim.batch.executors.WorkerProcess, "ensure_started", broken)
    data = paper_data("single_link", simulation__stop_time=0.2)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]}}
    path = write_scenario(tmp_path, data)
    out = tmp_path / "new" / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    last = [line for line in err.replace("\r", "\n").splitlines() if line.strip()][-1]
    assert last == "gpi-cosim: error: a sweep worker process failed to start (test); run " \
        "with --serial to see the error"
    assert not (tmp_path / "new").exists()  # the folders it made go too
    # an error after some runs finished keeps them, and the rerun resumes
    monkeypatch.undo()
    import gpi_cosim.batch.run

    real, calls = gpi_cosim.batch.run.execute_run, []  # the serial executor's, at run time

    def second_fails(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise GpiCosimError("test: stopped at the second run")
        return real(*args, **kwargs)

    monkeypatch.setattr(gpi_cosim.batch.run, "execute_run", second_fails)
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 2
    err = capsys.readouterr().err
    last = [line for line in err.replace("\r", "\n").splitlines() if line.strip()][-1]
    assert last == "gpi-cosim: error: test: stopped at the second run"
    assert len(table(out)) == 1
    monkeypatch.undo()
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 0
    assert "ran 1 in" in capsys.readouterr().out and len(table(out)) == 2


@pytest.mark.parametrize("timeout", ["inf", "1e300", "nan", "0", "-1", "2e6"])
def test_the_timeout_must_be_finite_and_positive(tmp_path, capsys, timeout):
    out = tmp_path / "out"
    assert main(["sweep", str(SCENARIOS / "sweep_mass_jump.toml"), "--out", str(out),
                 "--timeout", timeout]) == 2
    line = one_error_line(capsys)
    assert line.startswith("gpi-cosim: error: --timeout must be a finite number of seconds "
                           "> 0 and <= 1000000, got "), line
    assert not out.exists()
    with pytest.raises(GpiCosimError, match=r"^timeout must be a finite number"):
        run_sweep(SCENARIOS / "sweep_mass_jump.toml", out,
                  SweepOptions(timeout=float(timeout), progress=False))
    assert not out.exists()


def test_out_naming_a_file_is_refused_before_anything_runs(tmp_path, capsys):
    afile = tmp_path / "results.txt"
    afile.write_text("keep me\n")
    for out, where in ((afile, "is a file"), (afile / "sub", f"is under {afile}, which is a file")):
        assert main(["sweep", str(SCENARIOS / "sweep_mass_jump.toml"), "--out", str(out)]) == 2
        assert one_error_line(capsys) == f"gpi-cosim: error: --out {out}: {where}, not a " \
            "folder; name a folder"
    assert afile.read_text() == "keep me\n"


@pytest.fixture(scope="module")
def small_store(tmp_path_factory):
    """A finished two-run store and its scenario file."""
    folder = tmp_path_factory.mktemp("small")
    data = paper_data("single_link", simulation__stop_time=0.2)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]}}
    path = write_scenario(folder, data, "small.toml")
    run_sweep(path, folder / "store", SERIAL)
    return path, folder / "store"


@pytest.mark.parametrize("name, text, message", [
    ("runs.parquet", "garbage\n", r"unreadable \(.*\); pass a new --out or "
     r"delete {out} \(or delete only {out}/runs\.parquet: the sweep run again rebuilds it "
     r"from journal\.jsonl\)"),
    ("manifest.json", "[]\n", r"not a sweep manifest \(a JSON object\); "
     r"pass a new --out or delete {out}"),
    ("manifest.json", "{\n", r"unreadable \(.*\); pass a new --out or "
     r"delete {out}"),
])
def test_a_corrupt_store_gives_one_line_on_resume_and_on_report(tmp_path, capsys, small_store,
                                                                name, text, message):
    path, store = small_store
    out = tmp_path / "store"
    shutil.copytree(store, out)
    (out / name).write_text(text)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    pattern = rf"^gpi-cosim: error: {re.escape(str(out / name))}: " + \
        message.format(out=re.escape(str(out))) + "$"
    assert main(["sweep", str(path), "--out", str(out), "--serial"]) == 2
    line = one_error_line(capsys)
    assert re.match(pattern, line), line
    assert main(["report", str(out)]) == 2
    line = one_error_line(capsys)  # the report names its own fix (tests/test_report_faults.py)
    assert line.startswith(f"gpi-cosim: error: {out / name}: ") and "--out or" not in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing touched


def test_serial_help_says_it_is_not_isolated(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "without isolation" in text and "a crashing FMU ends the sweep" in text
    assert "a rerun without --serial resumes" in text


def test_a_sweep_over_a_components_parameter_is_identical_in_processes_and_dask(
        tmp_path, dask_cluster):
    """The motor + arm system by voltage, its armature resistance swept: one system plant
    per worker, reset between runs; the manifest names both component FMUs."""
    data = motor_arm_sweep(0.2, 1.0, 1.5)
    plan = plan_sweep(load_scenario(data))
    run_sweep(plan, tmp_path / "processes",
              SweepOptions(executor="processes", workers=2, progress=False))
    run_sweep(plan, tmp_path / "dask", SweepOptions(
        executor="dask", scheduler=dask_cluster.scheduler_address, progress=False))
    frame = table(tmp_path / "processes")
    # only the exact model (R = 1) ends within tolerance: 0.34 to 0.96 rad off otherwise
    assert frame.set_index("plant.parameters.motor.R")["status"].to_dict() == \
        {0.8: "lost", 1.0: "ok", 1.2: "lost", 1.5: "lost"}
    errors = frame.sort_values("plant.parameters.motor.R")["max_abs_error"].to_numpy()
    assert errors[1] < min(errors[0], errors[2])  # the exact model (R = 1) tracks best
    assert (tmp_path / "dask" / "runs.parquet").read_bytes() == \
        (tmp_path / "processes" / "runs.parquet").read_bytes()
    manifest = json.loads((tmp_path / "processes" / "manifest.json").read_text())
    assert {Path(p).stem.split("_fmi")[0] for p in manifest["fmu_paths"]} == \
        {"DCMotorElectrics", "SingleLinkManipulator"}
    from gpi_cosim.report import build_report, load_store

    store = load_store(tmp_path / "processes")  # the report of a system sweep
    assert store.unit("plant.parameters.motor.R") == "Ohm"  # the component FMU's unit
    assert "plant.parameters.motor.R" in Path(build_report(tmp_path / "processes")).read_text()
