"""A plant kept open across runs gives the traces of a fresh plant, to the bit.

Each sweep worker keeps its plants open and restarts them between runs (FMI reset, or,
for an FMU whose reset fails, a new instance from the same extracted folder). Over every
plant kind (Co-Simulation and Model Exchange FMUs of FMI 2 and 3, a ``[system]`` of two
FMUs and the same system from an SSD), runs that change the plant's parameters and start
values between them must equal fresh-plant runs bit for bit, whatever came before.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from paper import SCENARIOS

from gpi_cosim.batch.executors import SerialExecutor, pool_session
from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.batch.run import PlantCache, RunContext, RunRequest, execute_run
from gpi_cosim.batch.store import scenario_sha256
from gpi_cosim.config.load import load_scenario
from gpi_cosim.config.overrides import with_overrides
from gpi_cosim.sim.loop import simulate

STOP = 0.6  # [s]: past the reference's start, so the controller and the plant both act

#: kind -> (scenario file, its overrides, {key: values a run may take})
KINDS = {
    "cs-fmi2": ("paper_single_link.toml", {"plant.interface": "cs"},
                {"plant.parameters.m": [0.5, 0.6, 0.45], "plant.parameters.theta0": [3.0, 3.1]}),
    "cs-fmi3": ("paper_single_link.toml", {"plant.interface": "cs", "plant.fmi_version": 3},
                {"plant.parameters.m": [0.5, 0.6, 0.45], "plant.parameters.omega0": [0.0, 0.2]}),
    "me-fmi2": ("paper_single_link.toml", {"plant.interface": "me"},
                {"plant.parameters.m": [0.5, 0.6], "plant.parameters.l": [0.4, 0.45]}),
    "me-fmi3": ("paper_single_link.toml", {"plant.interface": "me", "plant.fmi_version": 3},
                {"plant.parameters.m": [0.5, 0.6], "plant.parameters.theta0": [3.0, 3.1]}),
    "system": ("motor_arm.toml", {},
               {"plant.parameters.arm.m": [0.5, 0.6, 0.45],
                "plant.parameters.motor.R": [1.0, 1.2]}),
    "ssp": ("motor_arm_ssp.toml", {},
            {"plant.parameters.arm.m": [0.5, 0.6, 0.45],
             "plant.parameters.arm.theta0": [3.0, 3.1]}),
}


def _base(kind: str) -> dict:
    name, overrides, _ = KINDS[kind]
    data = tomllib.loads((SCENARIOS / name).read_text())
    data.pop("sweep", None)
    overrides = {**overrides, "simulation.stop_time": STOP}
    return with_overrides(data, overrides.items(), name)


def _runs(kind: str, count: int, seed: int) -> list:
    """``count`` scenarios, each with values drawn for every varied key; the first two
    differ only in the first key (m = 0.5, then 0.6: the brief's case)."""
    rng = random.Random(seed)
    varied = KINDS[kind][2]
    keys = list(varied)
    choices = [{k: varied[k][0] for k in keys}, {k: varied[k][0] for k in keys}]
    choices[1][keys[0]] = varied[keys[0]][1]
    choices += [{k: rng.choice(v) for k, v in varied.items()} for _ in range(count - 2)]
    base = _base(kind)
    return [load_scenario(with_overrides(base, c.items(), kind), folder=SCENARIOS)
            for c in choices]


def _same_bits(one, two) -> None:
    assert list(one.trace.columns) == list(two.trace.columns)
    for column in one.trace.columns:
        a = np.ascontiguousarray(one.trace[column].to_numpy(dtype=np.float64))
        b = np.ascontiguousarray(two.trace[column].to_numpy(dtype=np.float64))
        assert a.tobytes() == b.tobytes(), column
    assert one.metrics.keys() == two.metrics.keys()
    for key, value in one.metrics.items():
        other = two.metrics[key]
        assert value == other or (value != value and other != other), key


@pytest.fixture(scope="module")
def fresh():
    """Fresh-plant results, by the scenario's data."""
    memo = {}

    def result(scenario):
        key = scenario_sha256(scenario.data)
        if key not in memo:
            memo[key] = simulate(scenario)
        return memo[key]

    return result


@pytest.mark.parametrize("kind", list(KINDS))
def test_a_reused_plant_gives_a_fresh_plants_traces(kind, fresh):
    runs = _runs(kind, 5, seed=23)
    cache = PlantCache()
    try:
        folders = set()
        for scenario in runs:
            _, plant = cache.get(scenario.plant)
            folders.add(str(plant.unzip_dir))
            _same_bits(simulate(scenario, plant), fresh(scenario))
        assert len(cache.plants) == 1 and len(folders) == 1  # one plant, extracted once
    finally:
        cache.close()


@pytest.mark.parametrize("kind", ["cs-fmi2", "me-fmi3"])
def test_a_plant_that_cannot_reset_is_instantiated_again_not_extracted(kind, fresh):
    """As after a failed fmiXReset (``can_reset`` False): each restart frees the
    instance and instantiates it from the same extracted folder."""
    runs = _runs(kind, 4, seed=5)
    cache = PlantCache()
    try:
        _, plant = cache.get(runs[0].plant)
        plant.can_reset = False
        folder = plant.unzip_dir
        instances = []  # held, so that no id is reused
        for scenario in runs:
            _same_bits(simulate(scenario, plant), fresh(scenario))
            instances.append(plant.adapter)
            assert plant.unzip_dir == folder and Path(folder).is_dir()
        assert len({id(a) for a in instances}) == len(runs)  # a new instance each run
    finally:
        cache.close()


def _plans(kind: str):
    """Two plans of one kind, as a tune's two designs: a sweep of the varied keys, then
    the same sweep with another controller design."""
    base = _base(kind)
    varied = KINDS[kind][2]
    key = next(iter(varied))
    plans = []
    for wn in (2.0, 2.5):
        data = with_overrides(base, [("controller.design.wn", wn)], kind)
        data["sweep"] = {"grid": {key: varied[key]}}
        plans.append(plan_sweep(load_scenario(data, folder=SCENARIOS), progress=False))
    return plans


def _rows(plan, execute) -> dict:
    context = RunContext.of_plan(plan.memo, name=plan.scenario.name,
                                 source=plan.scenario.source, folder=str(SCENARIOS),
                                 warm_up=plan.scenario.plant)
    rows = {}
    requests = list(plan.pending(lambda run_id: True, RunRequest.planned))
    execute(context, requests, lambda row: rows.__setitem__(row["run_id"], row))
    return rows


def _alone(context, requests, on_row) -> None:
    """Execute each request on a fresh plant."""
    for request in requests:
        on_row(execute_run(context, request, cache := PlantCache()))
        cache.close()


def _stored(rows: dict) -> dict:
    return {k: {c: v for c, v in row.items() if not c.startswith("_")}
            for k, row in rows.items()}


@pytest.mark.parametrize("kind", ["cs-fmi2", "me-fmi2", "system"])
def test_one_session_over_two_plans_gives_the_rows_of_fresh_plants(kind):
    """The serial executor's session and a one-worker pool, each kept across two plans,
    give the rows of runs on fresh plants; the pool's worker is one process throughout."""
    plans = _plans(kind)
    expected = [_stored(_rows(plan, _alone)) for plan in plans]
    serial = SerialExecutor()
    with serial.session() as plants:
        got = [_rows(plan, lambda c, r, o: serial.run(plants, c, r, o)) for plan in plans]
    assert [_stored(rows) for rows in got] == expected
    with pool_session(1) as pool:
        got = [_rows(plan, pool.run) for plan in plans]
    assert [_stored(rows) for rows in got] == expected
    assert len({row["_worker"] for rows in got for row in rows.values()}) == 1


def test_a_two_worker_pool_shares_out_each_small_plan():
    """A tune's plans are a few runs each. Once the pool knows how long a run takes, it
    queues many in each worker (enough for its looks at the pipes to be rare), yet each
    plan's runs still go to both workers, and the rows are those of fresh plants."""
    base = _base("cs-fmi2")
    plans = []
    for wn in (2.0, 2.5, 3.0):
        data = with_overrides(base, [("controller.design.wn", wn)], "cs-fmi2")
        data["sweep"] = {"grid": {"plant.parameters.m": [0.5, 0.6, 0.45, 0.55]}}
        plans.append(plan_sweep(load_scenario(data, folder=SCENARIOS), progress=False))
    expected = [_stored(_rows(plan, _alone)) for plan in plans]
    with pool_session(2) as pool:
        got = [_rows(plan, pool.run) for plan in plans]
        assert pool.depth_for() > len(plans[0].runs)  # it would queue a whole plan in one
    assert [_stored(rows) for rows in got] == expected
    for rows in got:
        assert len({row["_worker"] for row in rows.values()}) == 2


@pytest.mark.parametrize("kind", ["cs-fmi2", "me-fmi3", "system"])
def test_a_serial_sweep_runs_on_the_plants_its_check_opened(kind, tmp_path, monkeypatch):
    """The serial executor's session takes the plants the sweep's check opened (it
    opened them twice), and its rows are those of runs on fresh plants."""
    from gpi_cosim.batch.sweep import SweepOptions, run_sweep
    from gpi_cosim.fmi import plant as plant_module

    data = with_overrides(_base(kind), [("sweep", {"grid": {
        key: values[:2] for key, values in list(KINDS[kind][2].items())[:1]}})], kind)
    plan = plan_sweep(load_scenario(data, folder=SCENARIOS))
    opened = []
    real = plant_module.Plant.__init__
    monkeypatch.setattr(plant_module.Plant, "__init__",
                        lambda self, *a, **k: opened.append(a[0]) or real(self, *a, **k))
    summary = run_sweep(plan, tmp_path / "s", SweepOptions(executor="serial", progress=False))
    components = 2 if kind == "system" else 1
    assert summary.ran == 2 and len(opened) == components
    rows = pd.read_parquet(tmp_path / "s" / "runs.parquet").set_index("run_id")
    for index, run_id in enumerate(plan.run_ids()):  # each on a plant of its own
        fresh = simulate(plan.scenario_of(index)).metrics
        assert [rows.loc[run_id, k] for k in ("iae", "max_abs_error", "rms_control")] == \
            [fresh[k] for k in ("iae", "max_abs_error", "rms_control")]
