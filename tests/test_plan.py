"""Large sweep plans: counted at once, validated through a memo of the scenario's parts,
equal to the plain path, lazy in memory; --yes beyond 10⁵ runs; swept names checked."""

import copy
import datetime
import gc
import io
import itertools
import math
import os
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
from gpi_cosim.errors import GpiCosimError, ScenarioError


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
    # the nominal model follows the plant's m: one controller per m and sample period
    assert calls == {"plant": 2 + 1, "controller": 2 * 50 + 1}  # + the base scenario's own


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


def test_monte_carlo_draws_of_a_jump_check_the_loop_once_and_each_draw_against_the_fmu(
        monkeypatch):
    """Draws of a jump's factor share the loop's checks (roles, units, parameters), the
    engine's preparation and the question whether code not ours runs: each is done once,
    not once a draw (10⁵ draws spent most of their planning there); each draw's own
    targets are still checked against the FMU, so a drawn new mass below its declared
    minimum (0 kg) is refused, naming its run."""
    from gpi_cosim.batch import child_calls
    from gpi_cosim.sim import loop, native

    calls = {"check_loop": 0, "_check_targets": 0, "prepare": 0, "runs_user_code": 0}
    for module, name in ((loop, "check_loop"), (loop, "_check_targets"),
                         (native, "prepare"), (loop, "runs_user_code")):
        real = getattr(module, name)

        def counting(*args, name=name, real=real):
            calls[name] += 1
            return real(*args)

        monkeypatch.setattr(module, name, counting)
    draws = {"n": 200, "seed": 4, "draws": {"events[0].factor": {"uniform": [0.5, 2.0]}}}
    plan = plan_sweep(sweep_scenario({"random": draws}, name="draws"))
    assert not child_calls.plan_runs_user_code(plan)
    check_plan(plan)
    assert calls == {"check_loop": 1, "_check_targets": 200, "prepare": 1,
                     "runs_user_code": 2}  # the base scenario's, and the one plant's
    data = paper_data("single_link")
    data["events"] = [{"time": 0.3, "parameter": "m", "value": 0.5}]
    data["sweep"] = {"random": {"n": 200, "seed": 4, "draws": {
        "events[0].value": {"uniform": [-1.0, 2.0]}}}}
    plan = plan_sweep(load_scenario(data, name="negative"))
    first = next(run for run in plan.runs if run.values["events[0].value"] < 0)
    with pytest.raises(GpiCosimError, match=r"events\[0\]\.value") as caught:
        check_plan(plan)
    assert f"{first.values['events[0].value']}" in str(caught.value)


def test_each_engine_of_a_sweep_is_prepared(monkeypatch):
    """The engine is prepared once per plant, controller and ``simulation.engine``: a
    sweep over the engine still refuses ``native`` where C cannot be built."""
    from gpi_cosim.errors import BuildError
    from gpi_cosim.sim import native

    def no_compiler(controller):
        raise BuildError("cannot build the native loop: no C compiler", fix="install gcc")

    monkeypatch.setattr(native, "compiled_loop", no_compiler)
    plan = plan_sweep(sweep_scenario({"grid": {"simulation.engine": ["python", "native"]}},
                                     name="engines"))
    with pytest.raises(GpiCosimError, match='"native" cannot run this loop: cannot build'):
        check_plan(plan)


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
            plain = str(plan_module.run_error(scenario, run, error))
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

    monkeypatch.setattr("gpi_cosim.batch.sweep.run_sweep", never)  # as the handler finds it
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
    assert len(built) == 2 and [fields[2] for fields in taken] == [0, 2]  # the indices
    pending.get_nowait()
    with pytest.raises(queue.Empty):
        pending.get_nowait()


@pytest.mark.parametrize("sweep, design", [
    ({"grid": {"controller.design.wn": [1.0, 1.5, 2.25], "controller.design.beta": [1.0, 3.0]}},
     None),
    ({"grid": {"controller.design.bandwidth": [2.0, 4.0], "plant.parameters.m": [0.5, 0.7]}},
     {"bandwidth": 3.0}),
    ({"grid": {"controller.design.wn": [1.0, 2.0], "controller.sample_period": [1e-3, 2e-3]},
      "random": {"n": 3, "seed": 4, "draws": {"events[0].factor": {"uniform": [0.5, 2.0]}}}},
     None),
    ({"zip": {"d": {"controller.design.gains[0]": [5.0, 6.0],
                    "controller.kind": ["gpi", "observer"]}}}, {"gains": [5.0, 20.0, 30.0]}),
])
def test_a_worker_builds_each_run_as_the_plan_does(sweep, design):
    """A pool's request is a run's index: a worker, from the plan's pickle alone, builds
    each run's scenario equal to the plan's own, and to a load of the run's data."""
    import pickle

    from gpi_cosim.batch import run as run_module

    plan = plan_sweep(sweep_scenario(sweep, **({"controller__design": design} if design
                                               else {})))
    # the designs' batch checks apply unless a controller's kind is swept with them:
    # its runs are then built from their template, without reading the controller again
    assert bool(plan.memo.checked_designs) == ("controller.kind" not in str(sweep))
    context = run_module.RunContext.of_plan(plan.memo, name="plan", source="<dict>",
                                            folder=None)
    requests = list(plan.pending(lambda run_id: True, run_module.RunRequest.planned))
    assert all(r.scenario is None and len(pickle.dumps(r)) < 300 for r in requests)
    run_module._PLANS.clear()  # as in a worker: only the context's bytes
    for index, request in enumerate(requests):
        built = run_module.run_scenario(context, request)
        assert built == plan.scenario_of(index)
        assert built == scenario_for(plan.scenario, plan.runs[index].values)
    # a worker's inbox builds the runs queued behind the one it hands out (those made
    # from a built template), the same scenarios and controllers as each run alone
    from gpi_cosim.batch.isolation import Channel
    from gpi_cosim.sim.loop import build_controller

    run_module._PLANS.clear()
    read_fd, write_fd = os.pipe()
    sender, inbox = Channel(-1, write_fd), run_module.Inbox(Channel(read_fd, -1))
    for request in requests:
        sender.send(request)
    sender.close_write()
    taken, ahead = [], 0
    while (request := inbox.take(context)) is not None:
        ahead += request.scenario is not None
        taken.append(request.run_id)
        built = run_module.run_scenario(context, request)
        assert built == plan.scenario_of(request.index)
        controller = inbox.controllers.pop(request.run_id, None)
        if controller is not None:
            alone = build_controller(built)
            assert type(controller) is type(alone) and (controller.gains, controller.options,
                    controller.sample_period) == (alone.gains, alone.options, alone.sample_period)
    inbox.channel.close()
    assert taken == [r.run_id for r in requests] and not inbox.controllers
    assert (ahead > 0) == bool(plan.memo.checked_designs)  # only from built templates


# --- sizes before work (issue 19.3): counts from the axes, flat dry runs, batched designs ---

def huge_grid(rng, exponent: int) -> dict:
    """Grid axes whose lengths multiply to at least 10**exponent (never materializable)."""
    axes, product = {}, 1
    keys = ["events[0].factor", "controller.sample_period", "plant.parameters.m",
            "reference.t_end", "simulation.stop_time", "sensor.noise_std", "description"]
    for i in itertools.count():
        length = int(rng.integers(50, 400))
        key = keys[i] if i < len(keys) else f"description_{i}"
        axes[key] = [0.5 + j / length for j in range(length)]
        product *= length
        if product >= 10 ** exponent:
            return axes


class Untouchable:
    """Patches what makes runs or scenarios so that a call fails the test."""

    def __init__(self, monkeypatch):
        from gpi_cosim.batch import runs

        def never(*args, **kwargs):
            raise AssertionError("a run was made, but only the count was asked")

        for name in ("run", "levels", "all_levels", "values", "identifier",
                     "identifier_chunks"):
            monkeypatch.setattr(runs.RunList, name, never, raising=False)
        monkeypatch.setattr(runs.PartMemo, "scenario", never)


@pytest.mark.parametrize("exponent", [7, 15, 25, 40])
@pytest.mark.parametrize("seed", [1, 2])
def test_a_plan_is_counted_from_its_axes_alone(monkeypatch, exponent, seed):
    import numpy as np

    axes = huge_grid(np.random.default_rng(seed), exponent)
    n = int(np.random.default_rng(seed).integers(2, 10 ** 6))
    Untouchable(monkeypatch)
    sweep = {"grid": axes, "random": {"n": n, "seed": seed,
                                      "draws": {"plant.parameters.c": {"normal": [0, 0.01]}}}}
    plan = plan_sweep(sweep_scenario(sweep), validate=False)
    expected = math.prod(len(values) for values in axes.values()) * n
    assert plan.count == expected >= 10 ** exponent
    assert plan_module.count_runs(sweep_scenario(sweep)) == expected


def test_counting_draws_nothing():
    # a Monte Carlo table of 10^7 draws of three keys is counted without drawing them
    import tracemalloc

    sweep = {"grid": {"controller.delay": [0, 1]},
             "random": {"n": 10 ** 7, "seed": 3, "draws": {
                 "events[0].factor": {"uniform": [0.5, 2.0]},
                 "plant.parameters.c": {"normal": [0.0, 0.01]},
                 "sensor.noise_std": {"log_uniform": [1e-5, 1e-3]}}}}
    scenario = sweep_scenario(sweep)
    tracemalloc.start()
    plan = plan_sweep(scenario, validate=False)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert plan.count == 2 * 10 ** 7 and peak < 2 ** 20  # 10^7 floats would be 80 MB


def test_draws_are_those_drawn_at_once():
    # drawn when read, the values (so the ids) are those of the seeded stream, key by key
    import numpy as np

    for seed, n in [(0, 1), (5, 7), (11, 40)]:
        draws = {"events[0].factor": {"uniform": [0.5, 2.0]},
                 "plant.parameters.c": {"normal": [0.0, 0.01]},
                 "sensor.noise_std": {"log_uniform": [1e-5, 1e-3]}}
        plan = plan_sweep(sweep_scenario({"random": {"n": n, "seed": seed, "draws": draws}}),
                          validate=False)
        rng = np.random.default_rng(seed)
        columns = [rng.uniform(0.5, 2.0, n), rng.normal(0.0, 0.01, n),
                   np.exp(rng.uniform(math.log(1e-5), math.log(1e-3), n))]
        for index, run in enumerate(plan.runs):
            assert list(run.values) == list(draws)
            assert list(run.values.values()) == pytest.approx([c[index] for c in columns],
                                                              rel=1e-15)


@pytest.mark.parametrize("exponent", [7, 9, 20])
def test_more_runs_than_confirmed_are_refused_from_the_count(tmp_path, capsys, monkeypatch,
                                                             exponent):
    import numpy as np

    data = paper_data("single_link")
    data["events"] = [{"time": 0.3, "parameter": "m", "factor": 1.0}]
    data["sweep"] = {"grid": huge_grid(np.random.default_rng(exponent), exponent)}
    path = write_scenario(tmp_path, data, name="huge.toml")
    Untouchable(monkeypatch)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    count = math.prod(len(v) for v in data["sweep"]["grid"].values())
    assert f"{count} runs" in line and "--yes" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("exponent", [8, 9, 20])
def test_a_dry_run_beyond_the_limit_lists_its_first_runs_then_refuses(tmp_path, capsys,
                                                                      monkeypatch, exponent):
    import numpy as np

    from gpi_cosim.batch import runs

    data = paper_data("single_link")
    data["events"] = [{"time": 0.3, "parameter": "m", "factor": 1.0}]
    data["sweep"] = {"grid": huge_grid(np.random.default_rng(exponent), exponent)}
    path = write_scenario(tmp_path, data, name="huge.toml")
    built = []
    monkeypatch.setattr(runs.PartMemo, "scenario", lambda *args: built.append(args))
    for extra in ([], ["--yes"]):
        assert main(["sweep", str(path), "--dry-run", *extra]) == 2
        captured = capsys.readouterr()
        out = captured.out.splitlines()
        count = math.prod(len(v) for v in data["sweep"]["grid"].values())
        shape = " × ".join(str(len(v)) for v in data["sweep"]["grid"].values())
        assert out[0].endswith(f": {count} runs ({shape})")
        first = plan_sweep(path, validate=False).runs[:10]
        assert [line.split()[0] for line in out[1:11]] == [run.run_id for run in first]
        assert out[11] == f"  … and {count - 10} more"
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and f"more than the {plan_module.RUN_LIMIT}" in lines[0]
    assert built == []  # refused before any run was validated
    assert main(["sweep", str(path), "--yes", "--out", str(tmp_path / "out")]) == 2
    assert f"more than the {plan_module.RUN_LIMIT}" in one_error_line(capsys)
    assert built == [] and not (tmp_path / "out" / "runs.parquet").exists()


def dry_run_peak(runs_per_design: int) -> int:
    """tracemalloc's peak [bytes] while a dry run validates 1000 × runs_per_design runs."""
    import tracemalloc

    sweep = {"grid": {"events[0].factor": [0.5 + 0.001 * i for i in range(1000)],
                      "controller.design.wn": [1.0 + 0.01 * i for i in range(runs_per_design)]}}
    plan = plan_sweep(sweep_scenario(sweep), validate=False)
    gc.collect()
    tracemalloc.start()
    plan.validate(keep_ids=False)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert plan.validated and plan.count == 1000 * runs_per_design
    return peak


def test_a_dry_run_validates_in_flat_memory():
    small, large = dry_run_peak(100), dry_run_peak(1000)  # 10^5 and 10^6 runs
    assert large < 1.3 * small  # 8 bytes a run would be 8 MB more


def test_ids_streamed_find_the_same_shared_ids_as_all_at_once(monkeypatch):
    # generated collisions: truncate the ids to a few bits so that runs share them
    import numpy as np

    from gpi_cosim.batch import identity

    for seed, count, bits in [(0, 10, 3), (1, 1000, 12), (2, 70000, 40), (3, 70000, 14),
                              (4, 200000, 48)]:
        rng = np.random.default_rng(seed)
        ids = rng.integers(0, 2 ** bits, count)
        order = rng.permutation(count)  # blocks in any order, with any strides

        def blocks(order=order, ids=ids):
            for runs in np.array_split(order, 7):
                yield runs, ids[runs]

        expected = identity._first_repeat(np.arange(count), ids)
        monkeypatch.setattr(identity, "FILTER_BITS", 1 << 10)  # many false suspects too
        assert identity.first_shared_id(blocks, count) == expected
        assert identity.first_shared_id(blocks, count, identifiers=ids) == expected
        if expected is not None:
            earlier, later, shared = expected
            assert ids[earlier] == ids[later] == shared and len(set(ids[:later])) == later


def hurwitz_cases(rng, count: int):
    """Generated monic polynomials of degree 1–7: stable, unstable, on the axis, at the
    margin, with a zero root, repeated roots, tiny and huge scales."""
    import numpy as np

    from gpi_cosim.control.design import HURWITZ_TOLERANCE

    for _ in range(count):
        degree = int(rng.integers(1, 8))
        scale = 10.0 ** rng.uniform(-3, 4)
        kind = rng.integers(0, 6)
        roots = []
        while len(roots) < degree:
            if len(roots) <= degree - 2 and rng.random() < 0.5:
                modulus = scale * rng.uniform(0.2, 2)
                if kind == 1:      # at the margin: Re = -tol |r| (1 ± δ)
                    real = -HURWITZ_TOLERANCE * modulus * (1 + rng.choice([-1, 1]) * 1e-3)
                elif kind == 2:    # on the axis
                    real = 0.0
                else:
                    real = -modulus * rng.uniform(-0.3, 1)
                imag = math.sqrt(max(modulus ** 2 - real ** 2, 0.0))
                roots += [complex(real, imag), complex(real, -imag)]
            else:
                root = 0.0 if kind == 3 and not roots else -scale * rng.uniform(-0.2, 2)
                roots += [root] * (int(rng.integers(1, 3)) if kind == 4 else 1)
        coefficients = np.real(np.poly(roots[:degree]))[1:]
        yield coefficients


def test_one_design_has_the_bits_of_its_row_in_a_batch():
    # the plan checks designs in batches (arrays) and a run computes its own (floats):
    # the same gains to the last bit, or a verdict could differ from its run's
    import numpy as np

    from gpi_cosim.control.design import damped_coefficients

    rng = np.random.default_rng(23)
    for order, integrals in ((2, 1), (2, 0), (1, 1), (3, 2), (4, 3)):
        chi, wn, beta = (rng.uniform(0.05, 3.0, 300), 10.0 ** rng.uniform(-3, 3, 300),
                         10.0 ** rng.uniform(-3, 3, 300))
        rows = damped_coefficients(chi, wn, beta, integrals, order)
        for i in range(300):
            one = damped_coefficients(float(chi[i]), float(wn[i]), float(beta[i]),
                                      integrals, order)
            assert one.shape == rows[i].shape and np.array_equal(one, rows[i])
    huge = damped_coefficients(1e200, 1e200, 1e200)  # overflows to inf, as an array does
    assert np.array_equal(huge, damped_coefficients(np.array([1e200]), 1e200, 1e200)[0])
    assert np.isinf(huge).all()


def test_stacked_hurwitz_checks_give_the_per_design_verdicts():
    import numpy as np

    from gpi_cosim.control.design import hurwitz_refusals, hurwitz_roots

    rng = np.random.default_rng(19)
    cases = list(hurwitz_cases(rng, 3000))
    for degree in range(1, 8):
        rows = np.array([c for c in cases if len(c) == degree])
        for tolerance in (1e-6, 0.0, 1e-2):
            expected = [hurwitz_roots(row, tolerance) is not None for row in rows]
            assert hurwitz_refusals(rows, tolerance, chunk=97).tolist() == expected
            assert 0 < sum(expected) < len(expected)  # both verdicts occur


def test_the_observer_states_its_own_gain_check():
    # observer_poles refuses exactly the gains whose leading part the stated check refuses
    import numpy as np

    from gpi_cosim.control import CONTROLLERS
    from gpi_cosim.control.design import hurwitz_refusals
    from gpi_cosim.control.observer import observer_poles

    rng = np.random.default_rng(4)
    for order in (2, 3, 4):
        (count, tolerance), = CONTROLLERS["observer"].gain_checks(order, None)
        assert CONTROLLERS["observer"].gain_checks(order, 10.0) == ()
        gains = np.array([c[:order + 1] for c in hurwitz_cases(rng, 400) if len(c) > order])
        expected = []
        for row in gains:
            try:
                observer_poles(row, order, 5.0)
                expected.append(False)
            except ScenarioError:
                expected.append(True)
        assert count == order
        assert hurwitz_refusals(gains[:, :count], tolerance).tolist() == expected


def plain_verdicts(scenario: Scenario, plan) -> list:
    """Each run's error line by the plain path (None if it validates)."""
    verdicts = []
    for run in plan.runs:
        try:
            scenario_for(scenario, run.values)
            verdicts.append(None)
        except ScenarioError as error:
            verdicts.append(str(plan_module.run_error(scenario, run, error)))
    return verdicts


def design_sweeps():
    """Generated design sweeps (two or three swept design keys) with Hurwitz and
    non-Hurwitz designs, some at the boundary; every first level valid."""
    import numpy as np

    rng = np.random.default_rng(7)
    chi = [0.85, *rng.uniform(-0.3, 1.5, 6), 0.0, 1e-7, 1e-6, -1e-9]
    wn = [2.0, *rng.uniform(0.3, 6, 5), 1e150, 1e-3]
    beta = [2.0, *rng.uniform(-1, 4, 3), 0.0]
    yield "gpi", {"controller.design.chi": chi, "controller.design.wn": wn}, {}
    yield "observer", {"controller.design.wn": wn, "controller.design.beta": beta}, {}
    yield "gpi", {"controller.design.chi": chi[:6], "controller.design.wn": wn[:5],
                  "controller.design.beta": beta}, {}
    # s^3 + k2 s^2 + k1 s + k0 with k1 = 11 is Hurwitz iff k2 > 0, k0 > 0 and 11 k2 > k0
    k2 = [6.0, *rng.uniform(-1, 8, 5), 1.0, 2.0]
    k0 = [6.0, 11.0, 11.0 * (1 - 1e-9), 11.0 * (1 - 1e-4), 22.0, 0.0, -1.0,
          *rng.uniform(0, 40, 4)]
    yield "gpi", {"controller.design.gains[0]": k2, "controller.design.gains[2]": k0}, \
        {"controller.design": {"time": "physical", "gains": [6.0, 11.0, 6.0]}}
    yield "measured_velocity", {"controller.design.gains[0]": k2,
                                "controller.design.gains[2]": k0}, \
        {"controller.design": {"gains": [6.0, 11.0, 6.0]}}
    yield "gpi_observer", {"controller.design.bandwidth": [10.0, *rng.uniform(1, 50, 5),
                                                           1e200, 1e-6]}, \
        {"controller.design": {"bandwidth": 10.0}}


@pytest.mark.parametrize("kind, grid, base", list(design_sweeps()))
def test_batched_design_checks_give_the_per_design_verdicts(kind, grid, base):
    from gpi_cosim.batch.designs import DesignBatch

    overrides = {"controller__kind": kind, "plant__velocity": "omega"} | {
        key.replace(".", "__"): value for key, value in base.items()}
    scenario = sweep_scenario({"grid": grid}, **overrides)
    plan = plan_sweep(scenario, validate=False)
    batch = DesignBatch.of(plan.runs, plan.memo)
    assert batch is not None
    levels = plan.runs.levels(0)
    verdicts = [None] * plan.count
    for runs, refused in batch.refusals(0, levels, plan.memo.scenario(levels)[0].controller):
        for run, no in zip(runs, refused, strict=True):
            verdicts[run] = no
    plain = plain_verdicts(scenario, plan)
    assert verdicts == [line is not None for line in plain]
    assert any(plain) and not all(plain)
    with pytest.raises(ScenarioError) as raised:  # the first refused run, its own line
        plan_sweep(scenario)
    assert str(raised.value) == next(line for line in plain if line)


@pytest.mark.parametrize("kind, grid, base", list(design_sweeps()))
def test_a_design_sweep_is_refused_as_the_plain_path_refuses_it(kind, grid, base, monkeypatch):
    # every order of the axes' values: the first refused run moves, and may be run 0
    import numpy as np

    overrides = {"controller__kind": kind, "plant__velocity": "omega"} | {
        key.replace(".", "__"): value for key, value in base.items()}
    rng = np.random.default_rng(len(grid))
    for _ in range(3):
        shuffled = {key: [values[i] for i in rng.permutation(len(values))]
                    for key, values in grid.items()}
        scenario = sweep_scenario({"grid": shuffled}, **overrides)
        plain = plain_verdicts(scenario, plan_sweep(scenario, validate=False))
        first = next((line for line in plain if line), None)
        if first is None:
            plan_sweep(scenario)
            continue
        with pytest.raises(ScenarioError) as raised:
            plan_sweep(scenario)
        assert str(raised.value) == first


def test_swept_designs_are_not_built_one_by_one(monkeypatch):
    calls = []
    real = gpi_cosim.config.load.read_controller
    monkeypatch.setattr(gpi_cosim.config.load, "read_controller",
                        lambda *args: calls.append(1) or real(*args))
    for sizes in [(40, 50), (7, 300), (1000, 3)]:
        calls.clear()
        sweep = {"grid": {"controller.design.wn": [1.0 + 0.001 * i for i in range(sizes[0])],
                          "controller.design.chi": [0.5 + 0.001 * i for i in range(sizes[1])]}}
        plan = plan_sweep(sweep_scenario(sweep))
        assert len(plan.runs) == math.prod(sizes) and len(calls) <= 2  # base and run 0
        last = plan.runs[-1]
        assert plan.scenario_of(last.index) == scenario_for(plan.scenario, last.values)


@pytest.mark.parametrize(("key", "value"), [("controller.design.bandwidth", 10.0),
                                            ("controller.design.gains", [30.0, 300.0, 1e3]),
                                            ("controller.design.poles", [-5.0, -6.0, -7.0])])
def test_an_override_of_one_design_form_replaces_the_files_other_form(key, value):
    """The paper scenario gives (chi, wn, beta); a --set (or a sweep's axis) of another
    design form is that form alone, as a design table holding only it would be: the same
    gains, by --set, by a sweep's run, and by the table written whole."""
    base = paper_data("single_link")
    name = key.rsplit(".", 1)[1]
    whole = copy.deepcopy(base)
    whole["controller"]["design"] = {"time": base["controller"]["design"].get(
        "time", "normalized"), name: value}
    expected = load_scenario(whole).controller.gains
    assert load_scenario(apply_overrides(copy.deepcopy(base), [(key, value)], "<test>")) \
        .controller.gains == expected
    assert load_scenario(with_overrides(base, [(key, value)], "<test>")).controller.gains \
        == expected
    swept = copy.deepcopy(base)
    swept["sweep"] = {"grid": {key: [value]}}
    (run,) = plan_sweep(load_scenario(swept)).runs
    assert scenario_for(load_scenario(swept), run.values).controller.gains == expected
    # a key of the same form keeps the others of its form
    kept = apply_overrides(copy.deepcopy(base), [("controller.design.wn", 3.0)], "<test>")
    assert {"chi", "wn", "beta"} <= set(kept["controller"]["design"])
    # two forms among the overrides, or wn alone over another form, are still refused
    both = copy.deepcopy(base)
    both["sweep"] = {"grid": {key: [value], "controller.design.wn": [2.0, 3.0]}}
    with pytest.raises(ScenarioError, match="give one of"):
        plan_sweep(load_scenario(both))
    other = load_scenario(whole).data
    with pytest.raises(ScenarioError, match="give one of"):
        load_scenario(apply_overrides(other, [("controller.design.wn", 3.0)], "<test>"))
