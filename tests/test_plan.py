"""Large sweep plans: counted at once, validated through a memo of the scenario's parts,
equal to the plain path, lazy in memory; --yes beyond 10⁵ runs; swept names checked."""

import copy
import datetime
import gc
import io
import itertools
import queue

import pytest
from paper import paper_data, write_scenario

import gpi_cosim.config.load
from gpi_cosim import load_scenario
from gpi_cosim.batch import plan as plan_module
from gpi_cosim.batch.plan import plan_sweep, run_id, scenario_for
from gpi_cosim.batch.run import check_plan
from gpi_cosim.cli import main
from gpi_cosim.config.overrides import apply_overrides, with_overrides
from gpi_cosim.config.schema import Scenario
from gpi_cosim.errors import ScenarioError


def one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def sweep_scenario(sweep: dict, name: str = "plan", **overrides) -> Scenario:
    data = paper_data("single_link", **overrides)
    data["events"] = [{"time": 0.3, "parameter": "m", "factor": 1.0}]
    data["sensor"] = {"noise_std": 1e-4, "seed": 1}
    data["sweep"] = sweep
    return load_scenario(data, name=name)


#: Every part of the scenario swept at once: grid, zip and Monte Carlo, a whole table too.
EVERY_PART = {
    "grid": {"controller.sample_period": [1e-3, 2e-3],
             "plant.parameters.m": [0.4, 0.5, 0.6],
             "description": ["one", "two"]},
    "zip": {"end": {"reference.t_end": [1.0, 1.2], "simulation.stop_time": [1.5, 2.0]},
            "model": {"controller.model": [{"kind": "single_link", "m": 0.5, "l": 0.4},
                                           {"kind": "single_link", "m": 0.7, "l": 0.4}],
                      "controller.kind": ["gpi", "observer"]}},
    "random": {"n": 3, "seed": 2, "draws": {"events[0].factor": {"uniform": [0.5, 2.0]},
                                            "sensor.noise_std": {"log_uniform": [1e-5, 1e-3]}}},
}


def test_every_run_equals_the_plain_path_and_keeps_its_id():
    scenario = sweep_scenario(EVERY_PART)
    plan = plan_sweep(scenario)
    assert len(plan.runs) == 2 * 3 * 2 * 2 * 2 * 3
    for index, run in enumerate(plan.runs):
        assert run.index == index and run.run_id == run_id(run.values)
        assert plan.scenario_of(index) == scenario_for(scenario, run.values)
    assert list(plan.scenarios) == [scenario_for(scenario, r.values) for r in plan.runs]
    assert plan.runs[-1] == plan.runs[len(plan.runs) - 1]
    assert [r.run_id for r in plan.runs[3:9:2]] == [plan.runs[i].run_id for i in (3, 5, 7)]


def test_ids_of_interleaved_zipped_keys_are_the_canonical_ones():
    # "a.key" < "b.x" < "c.key": the zipped pair is not adjacent in sorted key order
    sweep = {"grid": {"b.x": [1, 2, 3]}, "zip": {"pair": {"a.key": [1, 2], "c.key": ["x", "y"]}}}
    plan = plan_sweep(sweep_scenario(sweep), validate=False)
    expected = [int(run_id(run.values), 16) for run in plan.runs]
    assert list(plan.runs.all_identifiers()) == expected
    grid = plan_sweep(sweep_scenario({"grid": {"b.x": [1, 2], "a.y": [3, 4, 5]}}),
                      validate=False)
    assert list(grid.runs.all_identifiers()) == [int(r.run_id, 16) for r in grid.runs]


def test_the_shared_parts_are_read_once(monkeypatch):
    calls = {"plant": 0, "controller": 0}
    readers = {"plant": "_plant", "controller": "read_controller"}
    for part in calls:
        real = getattr(gpi_cosim.config.load, readers[part])

        def counting(*args, part=part, real=real):
            calls[part] += 1
            return real(*args)

        monkeypatch.setattr(gpi_cosim.config.load, readers[part], counting)
    sweep = {"grid": {"events[0].factor": [0.5 + 0.05 * i for i in range(20)],
                      "plant.parameters.m": [0.4, 0.5],
                      "controller.sample_period": [1e-3 * (1 + i / 50) for i in range(50)]}}
    plan = plan_sweep(sweep_scenario(sweep))
    assert len(plan.runs) == 2000
    assert calls == {"plant": 2 + 1, "controller": 50 + 1}  # + the base scenario's own


def test_the_plan_holds_no_scenario_of_its_runs():
    sweep = {"grid": {"events[0].factor": [0.5 + 0.01 * i for i in range(100)],
                      "controller.sample_period": [1e-3 * (1 + i / 100) for i in range(100)]}}
    plan = plan_sweep(sweep_scenario(sweep))
    assert len(plan.runs) == 10_000 and plan.validated
    gc.collect()
    assert sum(isinstance(o, Scenario) for o in gc.get_objects()) < 100
    assert plan.scenarios[9_999].controller.sample_period == pytest.approx(1.99e-3)


def test_a_million_runs_are_counted_validated_and_checked():
    sweep = {"grid": {"plant.parameters.m": [0.3 + 0.001 * i for i in range(100)],
                      "events[0].factor": [0.5 + 0.01 * i for i in range(100)],
                      "controller.sample_period": [1e-3 + 1e-5 * i for i in range(100)]}}
    plan = plan_sweep(sweep_scenario(sweep), validate=False)
    assert len(plan.runs) == 10 ** 6 and not plan.validated
    checked = check_plan(plan)
    assert plan.validated and len(checked) == 1
    assert sum(1 for _ in plan.check_runs()) == 100 * 100  # one per plant × perturbations
    last = plan.runs[10 ** 6 - 1]
    assert plan.scenario_of(last.index) == scenario_for(plan.scenario, last.values)


def test_the_first_bad_run_is_reported_as_by_the_plain_path():
    # runs 2 and 3 have low > high; the plain path validates run after run and stops at 2
    sweep = {"grid": {"plant.parameters.m": [0.4, 0.5, 0.6],
                      "controller.torque_limit": [[-1.0, 1.0], [1.0, -1.0], [-2.0, 2.0]],
                      "controller.delay": [0, 1]}}
    scenario = sweep_scenario(sweep)
    plain = None
    for run in plan_sweep(scenario, validate=False).runs:
        try:
            scenario_for(scenario, run.values)
        except ScenarioError as error:
            plain = plan_module.run_error(scenario, run, error)
            break
    with pytest.raises(ScenarioError) as raised:
        plan_sweep(scenario)
    assert str(raised.value) == plain and 'sweep.grid."controller.torque_limit"' in plain


@pytest.mark.parametrize("sweep, message", [
    ({"grid": {"controller.delay": [0, 1], "controller.integrals": [1, 2, 1]}},
     "runs 0 and 2 have the same values"),
    ({"grid": {"controller.delay": [0, 1, 0], "controller.integrals": [1, 2]}},
     "runs 0 and 4 have the same values"),
    ({"grid": {"controller.delay": [0, 1, 0], "controller.integrals": [1, 2, 3, 2]}},
     "runs 1 and 3 have the same values"),
    ({"grid": {"controller.delay": [0, 1],
               "description": ["a", datetime.date(2020, 1, 1)]}},
     "run 1 has a value that is not plain data"),
])
def test_repeated_or_unplain_values_name_the_first_runs_as_before(sweep, message):
    with pytest.raises(ScenarioError, match=message):
        plan_sweep(sweep_scenario(sweep))


def test_with_overrides_copies_only_the_paths_it_sets():
    base = paper_data("single_link")
    base["events"] = [{"time": 0.3, "parameter": "m", "factor": 1.0}]
    frozen = copy.deepcopy(base)
    pairs = [("events[0].factor", 2.0), ("controller.design.wn", 3.0),
             ("plant", {"model": "SingleLinkManipulator"}), ("plant.fmi_version", 3),
             ("new.table.key", 1)]
    for count in range(1, len(pairs) + 1):
        new = with_overrides(base, pairs[:count], "<t>")
        assert new == apply_overrides(copy.deepcopy(base), pairs[:count], "<t>")
        assert base == frozen
    assert new["reference"] is base["reference"]
    for bad in ("events[3].factor", "reference.t_end.x", "..."):
        errors = []
        for setter in (lambda key: apply_overrides(copy.deepcopy(base), [(key, 1)], "<t>"),
                       lambda key: with_overrides(base, [(key, 1)], "<t>")):
            with pytest.raises(ScenarioError) as raised:
                setter(bad)
            errors.append(str(raised.value))
        assert errors[0] == errors[1]


class Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("terminal, progress, shown", [
    (True, True, True), (False, True, False), (True, False, False)])
def test_a_progress_bar_shows_the_validation_of_a_large_plan(monkeypatch, terminal, progress,
                                                            shown):
    monkeypatch.setattr(plan_module, "PROGRESS_RUNS", 10)
    stderr = Terminal() if terminal else io.StringIO()
    monkeypatch.setattr("sys.stderr", stderr)
    sweep = {"grid": {"controller.delay": [0, 1], "events[0].factor": list(range(1, 7))}}
    plan_sweep(sweep_scenario(sweep), progress=progress)
    assert ("validating" in stderr.getvalue()) is shown


def big_sweep_file(tmp_path, runs_per_axis=60):
    data = paper_data("single_link")
    data["events"] = [{"time": 0.3, "parameter": "m", "factor": 1.0}]
    data["sweep"] = {"grid": {
        "plant.parameters.m": [0.3 + 0.001 * i for i in range(runs_per_axis)],
        "events[0].factor": [0.5 + 0.01 * i for i in range(runs_per_axis)],
        "controller.sample_period": [1e-3 + 1e-5 * i for i in range(runs_per_axis)]}}
    return write_scenario(tmp_path, data, name="big.toml")


def test_more_than_1e5_runs_need_yes_before_anything_runs(tmp_path, capsys, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("nothing may run or be validated")

    monkeypatch.setattr("gpi_cosim.cli.sweep.run_sweep", never)
    monkeypatch.setattr(plan_module.SweepPlan, "validate", never)
    path = big_sweep_file(tmp_path)  # 216 000 runs
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert "216000 runs" in line and "--yes" in line and line.startswith("gpi-cosim: error: ")
    assert not (tmp_path / "out").exists()


def test_dry_run_needs_no_yes_and_prints_the_count(tmp_path, capsys):
    path = big_sweep_file(tmp_path)
    assert main(["sweep", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith(": 216000 runs (60 × 60 × 60)")
    assert len(out) == 12 and out[-1] == "  … and 215990 more"


def test_dry_run_prints_the_count_then_reports_a_bad_axis_value(tmp_path, capsys):
    data = paper_data("single_link")
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "nope"]}}
    path = write_scenario(tmp_path, data, name="bad.toml")
    assert main(["sweep", str(path), "--dry-run"]) == 2
    captured = capsys.readouterr()
    assert captured.out.splitlines()[0].endswith(": 2 runs (2)")
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and 'sweep.grid."controller.kind" = "nope"' in lines[0]


@pytest.mark.parametrize("names", [["a b", "x"], ["x", ""], ["ok", 3], ["ok", "../up"]])
def test_a_swept_name_is_checked_like_the_scenario_name(tmp_path, capsys, names):
    with pytest.raises(ScenarioError, match=r'sweep\.grid\."name" = .*must be a plain name'):
        plan_sweep(sweep_scenario({"grid": {"name": names}}))
    data = paper_data("single_link")
    data["sweep"] = {"grid": {"name": names}}
    path = write_scenario(tmp_path, data, name="named.toml")
    for extra in ([], ["--dry-run"]):
        assert main(["sweep", str(path), "--out", str(tmp_path / "o"), *extra]) == 2
        assert "must be a plain name" in one_error_line(capsys)


def test_a_plain_swept_name_plans():
    plan = plan_sweep(sweep_scenario({"grid": {"name": ["a", "b.c-d_1"]}}))
    assert [run.values["name"] for run in plan.runs] == ["a", "b.c-d_1"]
    assert all(s.name == "plan" for s in plan.scenarios)  # the runs keep the sweep's name


def test_executors_take_requests_built_one_at_a_time():
    plan = plan_sweep(sweep_scenario({"grid": {"controller.delay": [0, 1],
                                               "events[0].factor": [1.0, 2.0]}}))
    built = []
    pending = plan.pending(lambda run_id: run_id != plan.runs[1].run_id,
                           lambda *fields: built.append(fields) or fields)
    assert len(pending) == 3 and built == []
    taken = list(itertools.islice(iter(pending.get_nowait, None), 2))
    assert len(built) == 2 and taken[0][2] == plan.scenario_of(0)
    pending.get_nowait()
    with pytest.raises(queue.Empty):
        pending.get_nowait()
