"""Dask as a real cluster uses it: no shared disk, batches, bounded work in flight, lost
workers.

The cluster is a real ``dask scheduler`` and two ``dask worker`` processes
(:mod:`dask_processes`), run as a user who cannot read the client's scenario, FMU or
plug-in module (mode 0700 under a root-only folder): whatever a run needs travels by
content, and the traces come back. The sweeps must give the bytes of ``--serial``.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import threading
import time
import zlib
from pathlib import Path

import pytest
from dask_processes import dask_cluster, missing_requirement
from motor_arm import motor_arm_sweep
from paper import paper_data, write_scenario

from gpi_cosim.batch import dask_executor, dask_worker
from gpi_cosim.batch.content import Shipment, module_archive, sha256_hex
from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.batch.sweep import SweepOptions, run_sweep
from gpi_cosim.fmi.build import fmu_path

pytest.importorskip("distributed")
SERIAL = SweepOptions(executor="serial", progress=False)

USER_MODEL = """
from dataclasses import dataclass

from gpi_cosim.models import SingleLink


@dataclass(frozen=True)
class PrivateLink(SingleLink):
    \"\"\"The built-in single link, as a module only the client can read.\"\"\"
"""


@pytest.fixture(scope="module")
def cluster():
    reason = missing_requirement()
    if reason is not None:
        pytest.skip(reason)
    with dask_cluster(workers=2) as running:
        yield running


def private_sweep(folder: Path, module: str, runs: int, stop_time: float) -> Path:
    """A sweep whose scenario, FMU copy and plug-in model lie in a 0700 folder of root's:
    2 controllers × ``runs // 2`` Monte Carlo mass jumps."""
    folder.mkdir(mode=0o700)
    (folder / "fmus").mkdir(mode=0o700)
    shutil.copy(fmu_path("SingleLinkManipulator", 2), folder / "fmus" / "link.fmu")
    (folder / f"{module}.py").write_text(USER_MODEL)
    data = paper_data("single_link", simulation__stop_time=stop_time)
    data["plant"] = {**data["plant"], "fmu": "fmus/link.fmu", "input": "T", "output": "theta",
                     "velocity": "omega"}
    data["plant"].pop("model", None)
    data["controller"]["model"] = {"kind": f"{module}:PrivateLink", "m": 0.5, "l": 0.4,
                                   "g": 9.8}
    data["events"] = [{"time": stop_time / 2, "parameter": "m", "factor": 1.0}]
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]},
                     "random": {"n": runs // 2, "seed": 3,
                                "draws": {"events[0].factor": {"uniform": [0.6, 1.6]}}}}
    return write_scenario(folder, data, "private.toml")


def unreadable_by(cluster, path: Path) -> bool:
    """Whether the cluster's user cannot read ``path``."""
    probe = subprocess.run(["runuser", "-u", cluster.user, "--", "cat", str(path)],
                           capture_output=True)
    return probe.returncode != 0


def journal(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]


def traces(out: Path) -> dict[str, bytes]:
    return {p.stem: p.read_bytes() for p in sorted((out / "traces").glob("*.parquet"))}


@pytest.mark.timeout(240)
def test_a_cluster_without_the_clients_files_gives_the_bytes_of_serial(tmp_path, cluster):
    module = f"private_link_{os.getpid()}_{time.monotonic_ns()}"
    scenario = private_sweep(tmp_path / "private", module, runs=24, stop_time=0.6)
    for path in (scenario, tmp_path / "private" / "fmus" / "link.fmu",
                 tmp_path / "private" / f"{module}.py"):
        assert unreadable_by(cluster, path), path
    plan = plan_sweep(scenario)
    run_sweep(plan, tmp_path / "serial", SweepOptions(executor="serial", save_traces=True,
                                                      progress=False))
    summary = run_sweep(plan, tmp_path / "dask", SweepOptions(
        executor="dask", scheduler=cluster.address, save_traces=True, progress=False))
    assert summary.ran == 24 and summary.counts["failed"] == 0, \
        [r["error"] for r in journal(tmp_path / "dask")]
    assert (tmp_path / "dask" / "runs.parquet").read_bytes() == \
        (tmp_path / "serial" / "runs.parquet").read_bytes()
    assert traces(tmp_path / "dask") == traces(tmp_path / "serial")
    assert len(traces(tmp_path / "dask")) == 24
    # each worker keeps the FMU and the module archive once, by sha256, in its own folder
    fmu_digest = sha256_hex((tmp_path / "private" / "fmus" / "link.fmu").read_bytes())
    for name in ("worker-0", "worker-1"):
        cached = sorted(p.name for p in (cluster.base / name).rglob("gpi-cosim-cache/*"))
        assert f"{fmu_digest}.fmu" in cached, cached
        assert len([c for c in cached if c.endswith(".zip")]) == 1, cached
    # the client wrote the traces: nothing of a worker's went by a path of the client's
    assert not list((cluster.base).rglob("*.parquet"))


# --- what travels, without a cluster ---------------------------------------------------

def test_a_module_archive_depends_only_on_the_files(tmp_path, monkeypatch):
    """The archive of a user's package holds its .py files and nothing of when they were
    written; gpi-cosim's own models and installed distributions do not travel."""
    import importlib
    import sys

    from gpi_cosim.models import SingleLink

    package = tmp_path / f"pkg_{os.getpid()}_{time.monotonic_ns()}"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("")
    (package / "sub" / "model.py").write_text(USER_MODEL)
    (package / "sub" / "__pycache__").mkdir()
    (package / "sub" / "__pycache__" / "junk.pyc").write_bytes(b"x")
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = importlib.import_module(f"{package.name}.sub.model").PrivateLink
    top, first = module_archive(cls)
    os.utime(package / "sub" / "model.py", (1, 1))
    assert top == package.name and module_archive(cls)[1] == first
    import io
    import zipfile

    names = zipfile.ZipFile(io.BytesIO(first)).namelist()
    assert names == sorted(f"{package.name}/{n}" for n in
                           ("__init__.py", "sub/__init__.py", "sub/model.py"))
    assert module_archive(SingleLink) is None
    assert module_archive(type(pytest.importorskip("numpy").float64(1))) is None
    assert sys.modules[cls.__module__]


def test_each_blob_is_read_once_per_sweep_and_keyed_by_its_sha256(tmp_path):
    module = f"private_link_{os.getpid()}_{time.monotonic_ns()}"
    plan = plan_sweep(private_sweep(tmp_path / "private", module, runs=8, stop_time=0.2))
    shipment = Shipment()
    needs = [shipment.needs(plan.scenario_of(index))
             for _, _, index in plan.pending(lambda run_id: True, lambda *fields: fields)]
    assert len(shipment.blobs) == 2  # the FMU and the module archive
    assert all(sha256_hex(data) == digest for digest, data in shipment.blobs.items())
    assert all(n == needs[0] for n in needs)


@pytest.mark.parametrize("per_run", [1e-5, 1e-3, 0.02, 0.4, 3.0])
def test_a_batch_holds_about_a_second_of_runs(per_run):
    size = dask_executor.BatchSize(per_run)
    assert 1 <= size.runs <= dask_executor.MAX_BATCH
    if 1 < size.runs < dask_executor.MAX_BATCH:
        assert abs(size.runs * per_run - dask_executor.BATCH_SECONDS) <= per_run
    size.measured([{"_wall_time": per_run * 2}] * 3 + [{"_wall_time": None}])
    assert size.per_run == pytest.approx(per_run * 2)


@pytest.mark.timeout(240)
def test_a_system_of_built_in_components_reaches_workers_without_a_build_cache(tmp_path,
                                                                                cluster):
    """The workers' build cache is empty: each component FMU of a system comes by content."""
    data = motor_arm_sweep(0.1, 0.4, 0.5)
    from gpi_cosim import load_scenario

    plan = plan_sweep(load_scenario(data))
    run_sweep(plan, tmp_path / "serial", SERIAL)
    run_sweep(plan, tmp_path / "dask", SweepOptions(executor="dask", scheduler=cluster.address,
                                                    progress=False))
    assert {r["status"] for r in journal(tmp_path / "dask")} <= {"ok", "lost"}
    assert (tmp_path / "dask" / "runs.parquet").read_bytes() == \
        (tmp_path / "serial" / "runs.parquet").read_bytes()
    cached = {p.name for p in cluster.base.rglob("gpi-cosim-cache/*.fmu")}
    for model in ("DCMotorElectrics", "SingleLinkManipulator"):
        assert f"{sha256_hex(fmu_path(model, 2).read_bytes())}.fmu" in cached


class _Future:
    def __init__(self, rows):
        self._rows = rows

    def result(self):
        return self._rows


class _Client:
    """Records what a sweep keeps in flight; each batch 'runs' at once, 1 ms a run."""

    def __init__(self, threads: int):
        self.threads, self.inflight, self.most, self.blobs = threads, 0, 0, 0
        self.sizes: list[int] = []

    loop = None

    def nthreads(self):
        return {f"w{i}": 1 for i in range(self.threads)}

    def submit(self, function, *arguments, pure, key):
        if function is dask_worker.blob:
            self.blobs += 1
            return arguments[0]
        context, fmus, modules, blobs, batch = arguments
        assert function is dask_worker.run_batch and set(blobs) == set(fmus.values())
        requests = pickle.loads(zlib.decompress(batch))
        assert all(isinstance(r.scenario, bytes) for r in requests)  # sealed
        self.inflight += 1
        self.most = max(self.most, self.inflight)
        self.sizes.append(len(requests))
        return _Future([{"run_id": r.run_id, "_wall_time": 1e-3} for r in requests])

    def cancel(self, futures):
        pass

    def run(self, function):
        pass


class _Completed:
    def __init__(self, client):
        self.client, self.queue = client, []

    def add(self, future):
        self.queue.append(future)

    def __iter__(self):
        while self.queue:
            self.client.inflight -= 1
            yield self.queue.pop(0)


@pytest.mark.parametrize("runs, threads", [(1, 1), (50, 2), (300, 3), (4000, 1)])
def test_work_in_flight_is_bounded_whatever_the_sweeps_size(monkeypatch, runs, threads):
    distributed = pytest.importorskip("distributed")
    data = paper_data("single_link", simulation__stop_time=0.01)
    data["sweep"] = {"random": {"n": runs, "seed": 1,
                                "draws": {"controller.design.wn": {"uniform": [1.0, 3.0]}}}}
    from gpi_cosim import load_scenario
    from gpi_cosim.batch.run import RunContext, RunRequest

    plan = plan_sweep(load_scenario(data))
    client = _Client(threads)
    monkeypatch.setattr(distributed, "as_completed", lambda loop: _Completed(client))
    rows = []
    context = RunContext.of_plan(plan.memo, name="x", source="<dict>", folder=None)
    dask_executor.DaskExecutor().run(client, context,
                                     plan.pending(lambda r: True, RunRequest.planned),
                                     rows.append)
    window = dask_executor.BATCHES_PER_THREAD * threads
    assert client.most <= window  # batches in flight, never more
    assert sorted(r["run_id"] for r in rows) == sorted(plan.run_ids())  # each once
    assert client.blobs == 1  # the FMU, once
    # a small sweep still spreads over the whole window; the first batches are sized
    # from the plan (stop_time / sample_period), the next from the measured 1 ms a run
    assert max(client.sizes) <= max(1, -(-runs // window))
    if runs == 4000:
        estimate = dask_executor.BatchSize.of(plan.scenario).runs
        assert client.sizes[:window] == [estimate] * window
        assert client.sizes[window] == round(dask_executor.BATCH_SECONDS / 1e-3)


@pytest.mark.timeout(240)
def test_a_sweep_ends_when_a_later_client_of_the_caller_closes(tmp_path, cluster,
                                                              monkeypatch):
    """The sweep waits on its own client's loop: another client made after it (the
    process's default client then) and closed mid-sweep must not stall it."""
    from distributed import Client

    from gpi_cosim.batch.run import RunContext, RunRequest

    monkeypatch.setattr(dask_executor, "BATCH_SECONDS", 0.01)  # batches of a run or two
    data = paper_data("single_link", simulation__stop_time=0.05)
    data["sweep"] = {"grid": {"controller.design.wn": [1.0 + 0.05 * i for i in range(40)]}}
    plan = plan_sweep(write_scenario(tmp_path, data, "later_client.toml"))
    context = RunContext.of_plan(plan.memo, name=plan.scenario.name,
                                 source=plan.scenario.source, folder=None)
    rows = []
    # neither is the current client of a ``with`` block: the default is the latest made
    session = Client(cluster.address, timeout=30, set_as_default=False)
    later = Client(cluster.address, timeout=30)
    try:
        def on_row(row: dict) -> None:
            rows.append(row)
            if later.status == "running":
                later.close()

        dask_executor.DaskExecutor().run(session, context,
                                         plan.pending(lambda run_id: True, RunRequest.planned),
                                         on_row)
    finally:
        later.close()
        session.close()
    assert sorted(row["run_id"] for row in rows) == sorted(plan.run_ids())
    assert {row["status"] for row in rows} == {"ok"}


# --- last: it kills one of the module's workers -------------------------------------------

@pytest.mark.timeout(240)  # a stall must not hold the suite for pytest's 900 s
def test_a_lost_workers_batch_is_rerun_and_nothing_is_lost_or_duplicated(tmp_path, cluster):
    module = f"private_link_{os.getpid()}_{time.monotonic_ns()}"
    plan = plan_sweep(private_sweep(tmp_path / "private", module, runs=160, stop_time=0.5))
    run_sweep(plan, tmp_path / "serial", SERIAL)
    out = tmp_path / "dask"
    outcome = {}

    def sweep():
        try:
            outcome["summary"] = run_sweep(plan, out, SweepOptions(
                executor="dask", scheduler=cluster.address, progress=False))
        except BaseException as error:  # noqa: BLE001 - reported below
            outcome["error"] = error

    thread = threading.Thread(target=sweep, daemon=True)  # a stalled one must not block exit
    thread.start()
    from distributed import Client

    with Client(cluster.address, timeout=30) as client:
        deadline = time.monotonic() + 120
        victim = None
        while victim is None and time.monotonic() < deadline and thread.is_alive():
            rows = len(journal(out)) if (out / "journal.jsonl").exists() else 0
            info = client.scheduler_info()["workers"]
            busy = {info[a]["name"]: keys for a, keys in client.processing().items()
                    if keys and a in info}
            if rows >= 10 and "worker-1" in busy:
                victim = busy["worker-1"]
                cluster.kill("worker-1")
            time.sleep(0.05)
    thread.join(timeout=600)
    assert victim, "worker-1 never held a batch while the sweep ran"
    assert "error" not in outcome, outcome.get("error")
    rows = journal(out)
    assert len(rows) == len({r["run_id"] for r in rows}) == 160  # nothing duplicated, or lost
    assert {r["status"] for r in rows} <= {"ok", "lost", "diverged"}
    assert (out / "runs.parquet").read_bytes() == \
        (tmp_path / "serial" / "runs.parquet").read_bytes()
