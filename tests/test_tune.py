"""``gpi-cosim tune``: a known optimum found within 2 %, determinism, resume, the mass-jump
set, the outputs and one-line errors for bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from gpi_cosim.batch.sweep import SweepOptions
from gpi_cosim.batch.tune import (
    Parameter,
    TuneOptions,
    parse_over,
    reduce_objective,
    scenario_toml,
    tune,
)
from gpi_cosim.cli.app import main
from gpi_cosim.config.load import load_scenario
from gpi_cosim.errors import GpiCosimError

SERIAL = SweepOptions(executor="serial", progress=False)
CHI, STOP = 0.3, 0.5  # [-], [s]

#: An exact model (measured velocity, the link's own m, l, g) and no integral: the error
#: obeys e'' + 2 chi wn e' + wn^2 e = 0 from e(0) = theta0, e'(0) = 0, the reference at 0.
KNOWN = f"""
name = "known_optimum"
[plant]
model = "SingleLinkManipulator"
[plant.parameters]
theta0 = 0.2
[reference]
kind = "smooth_step"
initial = 0.0
final = 0.0
t_start = 0.4
t_end = 0.45
[controller]
kind = "measured_velocity"
sample_period = 2e-3
integrals = 0
[controller.design]
time = "physical"
chi = {CHI}
wn = 10.0
[simulation]
stop_time = {STOP}
settle_tolerance = 1.0  # every design's runs count: the test is of the search
"""

MASS_JUMP = """
name = "mass_jump"
[plant]
model = "SingleLinkManipulator"
[plant.parameters]
theta0 = "pi"
[reference]
initial = "pi"
final = "-pi/2"
t_start = 0.4
t_end = 1.2
[controller]
kind = "gpi"
sample_period = 2e-3
integrals = 1
[controller.design]
time = "normalized"
chi = 0.85
wn = 2.0
beta = 2.0
[[events]]
time = 0.8
parameter = "m"
factor = 1.0
[simulation]
stop_time = 2.0
divergence_limit = 5.0
[sweep.grid]
"events[0].factor" = [0.5, 1.0, 1.5]
"""


def _scenario(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_scenario(path)


def _known_options(n, **extra):
    fields = dict(objective="final_abs_error", max_evaluations=n, seed=1,
                  parameters=(Parameter("controller.design.wn", 2.0, 8.0),),
                  over=(("plant.parameters.theta0", [0.1, 0.2]),), sweep=SERIAL,
                  progress=False)
    return TuneOptions(**(fields | extra))


def test_known_optimum_within_two_percent(tmp_path):
    """e(T) = e0 exp(-chi wn T) [cos(wd T) + chi / sqrt(1 - chi^2) sin(wd T)] is zero,
    whatever e0, where wd T = pi - arccos(chi): the worst final |e| over two initial
    errors is 0 there, the only zero in [2, 8] rad/s (the next is at wn = 10.5 rad/s)."""
    wd = (math.pi - math.acos(CHI)) / STOP
    optimum = wd / math.sqrt(1 - CHI ** 2)  # 3.93 rad/s
    following = (2 * math.pi - math.acos(CHI)) / STOP / math.sqrt(1 - CHI ** 2)
    assert 2.0 < optimum < 8.0 < following
    result = tune(_scenario(tmp_path, KNOWN), tmp_path / "t", _known_options(80))
    wn = result.best.values["controller.design.wn"]
    assert abs(wn - optimum) / optimum < 0.02, (wn, optimum)
    assert result.initial.values == {"controller.design.wn": 8.0}  # 10 clipped to the bound
    assert result.best.objective < 1e-3 * result.initial.objective
    assert len(result.evaluations) == 80
    for name in ("best.toml", "designs.csv", "convergence.png", "tune.jsonl"):
        assert (tmp_path / "t" / name).stat().st_size > 0
    best = tomllib.loads((tmp_path / "t" / "best.toml").read_text())
    assert best["controller"]["design"]["wn"] == wn
    assert best["sweep"] == {"grid": {"plant.parameters.theta0": [0.1, 0.2]}}
    assert load_scenario(tmp_path / "t" / "best.toml").controller.kind == "measured_velocity"


def test_same_seed_same_result(tmp_path):
    scenario = _scenario(tmp_path, KNOWN)
    one = tune(scenario, tmp_path / "a", _known_options(12))
    two = tune(scenario, tmp_path / "b", _known_options(12))
    assert one.best.values == two.best.values and one.best.objective == two.best.objective
    assert (tmp_path / "a" / "designs.csv").read_text() == \
        (tmp_path / "b" / "designs.csv").read_text()
    other = tune(scenario, tmp_path / "c", _known_options(12, seed=2))
    assert [e.values for e in other.evaluations] != [e.values for e in one.evaluations]


def _journal_rows(folder):
    return [json.loads(line) for line in (folder / "evaluations" / "journal.jsonl")
            .read_text().splitlines()]


def test_an_interrupted_tune_resumes_from_its_journal(tmp_path):
    scenario = _scenario(tmp_path, KNOWN)
    whole = tune(scenario, tmp_path / "whole", _known_options(15))
    tune(scenario, tmp_path / "cut", _known_options(6))
    first = (tmp_path / "cut" / "evaluations" / "journal.jsonl").read_bytes()
    resumed = tune(scenario, tmp_path / "cut", _known_options(15))
    # the 6 designs journalled are not run again: their rows stay, 9 designs x 2 follow
    journal = (tmp_path / "cut" / "evaluations" / "journal.jsonl").read_bytes()
    assert journal.startswith(first) and len(journal.splitlines()) == 15 * 2
    assert len((tmp_path / "cut" / "tune.jsonl").read_text().splitlines()) == 15  # 6 + 9 new
    assert resumed.best == whole.best
    assert (tmp_path / "cut" / "designs.csv").read_text() == \
        (tmp_path / "whole" / "designs.csv").read_text()
    assert (tmp_path / "cut" / "evaluations" / "runs.parquet").read_bytes() == \
        (tmp_path / "whole" / "evaluations" / "runs.parquet").read_bytes()
    with pytest.raises(GpiCosimError, match="different tune .*: its objective was "
                                            "'final_abs_error', now 'max_abs_error'"):
        tune(scenario, tmp_path / "cut", _known_options(15, objective="max_abs_error"))


def test_a_tune_opens_its_plant_once_for_its_checks_and_its_runs(tmp_path, monkeypatch):
    """The plant the tune's checks open (before anything is written) is the one its runs
    in this process reset and run on: one FMU instance, not one per check."""
    from gpi_cosim.fmi import plant as plant_module

    opened = []
    real = plant_module.Plant.__init__
    monkeypatch.setattr(plant_module.Plant, "__init__",
                        lambda self, *a, **k: opened.append(a[0]) or real(self, *a, **k))
    result = tune(_scenario(tmp_path, KNOWN), tmp_path / "t", _known_options(3))
    assert len(opened) == 1
    # the same designs on a worker's plant, which no check opened
    elsewhere = tune(_scenario(tmp_path, KNOWN), tmp_path / "again", _known_options(
        3, sweep=SweepOptions(workers=1, progress=False)))
    assert [e.objective for e in result.evaluations] == \
        [e.objective for e in elsewhere.evaluations]


def test_a_tune_resumes_after_an_edit_of_its_description_only(tmp_path):
    """The description changes no run: the designs journalled are not run again, and
    the settings record the edited scenario; a changed gain is still another tune."""
    whole = tune(_scenario(tmp_path, KNOWN), tmp_path / "whole", _known_options(10))
    tune(_scenario(tmp_path, KNOWN), tmp_path / "cut", _known_options(4))
    first = (tmp_path / "cut" / "evaluations" / "journal.jsonl").read_bytes()
    before = json.loads((tmp_path / "cut" / "tune.json").read_text())
    edited = _scenario(tmp_path, 'description = "the same runs, told otherwise"\n' + KNOWN,
                       "edited.toml")
    resumed = tune(edited, tmp_path / "cut", _known_options(10))
    journal = (tmp_path / "cut" / "evaluations" / "journal.jsonl").read_bytes()
    assert journal.startswith(first) and len(journal.splitlines()) == 10 * 2
    assert resumed.best == whole.best
    settings = json.loads((tmp_path / "cut" / "tune.json").read_text())
    assert settings["results_sha256"] == before["results_sha256"]
    assert settings["scenario_sha256"] != before["scenario_sha256"]  # the edit recorded
    other = _scenario(tmp_path, KNOWN.replace("theta0 = 0.2", "theta0 = 0.25"), "other.toml")
    with pytest.raises(GpiCosimError, match="holds a different tune .*: its "
                                            "plant.parameters.theta0 was 0.2, now 0.25;"):
        tune(other, tmp_path / "cut", _known_options(10))


def test_a_tune_json_of_before_its_results_digest_is_matched_whole(tmp_path):
    """A tune.json written without results_sha256 (0.8.1) resumes with the same scenario,
    and refuses another description, as it did."""
    tune(_scenario(tmp_path, KNOWN), tmp_path / "cut", _known_options(3))
    path = tmp_path / "cut" / "tune.json"
    settings = json.loads(path.read_text())
    del settings["results_sha256"]
    path.write_text(json.dumps(settings))
    tune(_scenario(tmp_path, KNOWN), tmp_path / "cut", _known_options(4))
    assert "results_sha256" in json.loads(path.read_text())  # written anew, whole
    settings = json.loads(path.read_text())
    del settings["results_sha256"]
    path.write_text(json.dumps(settings))
    edited = _scenario(tmp_path, 'description = "x"\n' + KNOWN, "edited.toml")
    with pytest.raises(GpiCosimError, match="holds a different tune .*: its description was "
                                            "unset, now 'x';"):
        tune(edited, tmp_path / "cut", _known_options(4))
    with pytest.raises(GpiCosimError, match="holds a different tune .*: its seed was 1, "
                                            "now 2;") as refused:
        tune(_scenario(tmp_path, KNOWN), tmp_path / "cut", _known_options(4, seed=2))
    assert "\n" not in str(refused.value)


def test_a_resumed_tune_weighs_only_the_runs_of_the_designs_left(tmp_path, capsys):
    """The default executor's line counts the runs still to do: 9 designs x 2 runs after
    6 of 15 journalled, not all 15 designs' 30."""
    scenario = _scenario(tmp_path, KNOWN)
    auto = SweepOptions(progress=False)
    tune(scenario, tmp_path / "cut", _known_options(6, sweep=auto))
    assert "gpi-cosim: 12 runs: " in capsys.readouterr().err
    tune(scenario, tmp_path / "cut", _known_options(15, sweep=auto))
    notes = [line for line in capsys.readouterr().err.splitlines() if " runs: " in line]
    assert len(notes) == 1 and notes[0].startswith("gpi-cosim: 18 runs: "), notes


@pytest.mark.parametrize("stop_at", [1, 2, 5, 8])
def test_a_tune_cut_inside_a_design_resumes_to_the_same_bytes(tmp_path, monkeypatch,
                                                              stop_at):
    """A tune stopped after any run (inside a design or between two) and run again gives
    the uninterrupted tune's designs.csv, tune.jsonl and runs.parquet, and runs each run
    once."""
    import gpi_cosim.batch.executors

    scenario = _scenario(tmp_path, KNOWN)
    whole = tune(scenario, tmp_path / "whole", _known_options(5))
    real, calls = gpi_cosim.batch.run.execute_run, []

    def stops(*args, **kwargs):
        calls.append(1)
        if len(calls) > stop_at:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(gpi_cosim.batch.run, "execute_run", stops)  # imported where used
    with pytest.raises(KeyboardInterrupt):
        tune(scenario, tmp_path / "cut", _known_options(5))
    monkeypatch.undo()
    again = tune(scenario, tmp_path / "cut", _known_options(5))
    assert again.evaluations == whole.evaluations
    for name in ("designs.csv", "tune.jsonl", "evaluations/runs.parquet"):
        assert (tmp_path / "cut" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes()
    ids = [row["run_id"] for row in _journal_rows(tmp_path / "cut")]
    assert sorted(ids) == sorted(set(ids)) and len(ids) == 5 * 2


def test_a_tune_keeps_one_worker_and_one_plant_for_all_its_designs(tmp_path):
    """One session for the whole tune: every run of every design in the same worker
    process, on the same extracted plant; one store whose rows hold each design's values
    and the set's."""
    options = _known_options(4, sweep=SweepOptions(executor="processes", workers=1,
                                                   progress=False))
    result = tune(_scenario(tmp_path, KNOWN), tmp_path / "t", options)
    rows = _journal_rows(tmp_path / "t")
    assert len(rows) == 4 * 2
    assert len({row["_worker"] for row in rows}) == 1
    assert len({row["_plant_dir"] for row in rows}) == 1
    table = pd.read_parquet(tmp_path / "t" / "evaluations" / "runs.parquet")
    for e in result.evaluations:
        mine = table[table["run_id"].str.startswith(f"{e.index:06d}-")]
        assert (mine["controller.design.wn"] == e.values["controller.design.wn"]).all()
        assert sorted(mine["plant.parameters.theta0"]) == [0.1, 0.2]
        assert reduce_objective(mine["final_abs_error"], mine["status"]) == e.objective


def test_tuned_gpi_beats_the_paper_design_on_a_mass_jump_set(tmp_path, capsys):
    options = TuneOptions(max_evaluations=15, sweep=SERIAL, progress=False)
    result = tune(_scenario(tmp_path, MASS_JUMP), tmp_path / "t", options)
    keys = [p.key for p in result.parameters]
    assert keys == ["controller.design.chi", "controller.design.wn", "controller.design.beta"]
    assert result.initial.values == {k: v for k, v in zip(keys, (0.85, 2.0, 2.0), strict=True)}
    paper, tuned = result.initial.objective, result.best.objective
    with capsys.disabled():
        print(f"\nmass jump 0.5-1.5: worst max |e| paper {paper:.4g} rad, tuned {tuned:.4g} "
              f"rad ({result.best.values})")
    # the paper's design leaves offsets past the tolerance after the jumps: lost, +inf;
    # the tune finds a design that tracks every run
    assert paper == math.inf and result.initial.counts["lost"] == 2
    assert math.isfinite(tuned) and result.best.counts["ok"] == 3


def test_reduce_objective_counts_bad_runs_as_infinite():
    assert reduce_objective([0.1, 0.2], ["ok", "diverged"]) == math.inf
    assert reduce_objective([0.1, float("nan")], ["ok", "ok"]) == math.inf
    values = [0.1 * k for k in range(1, 11)]
    assert reduce_objective(values, ["ok"] * 10, 0.9) == pytest.approx(0.9)
    assert reduce_objective(values, ["ok"] * 10, 1.0) == reduce_objective(values, ["ok"] * 10)


def test_parse_over_and_the_toml_writer():
    assert parse_over("events[0].factor=0.5:1.5:3") == ("events[0].factor", [0.5, 1.0, 1.5])
    data = {"name": "x", "controller": {"design": {"wn": 2.0}, "kind": "gpi"},
            "events": [{"time": 0.8, "factor": 1.0}],
            "sweep": {"zip": {"p": {"plant.model": ["A", "B"]}}}}
    assert tomllib.loads(scenario_toml(data, "a header")) == data


@pytest.mark.parametrize("flags, message", [
    (["--objective", "nope"], "unknown metric"),
    (["--over", "events[0].factor=1:0.5:3"], "KEY=LOW:HIGH:N"),
    (["--over", "events[0].factor=0.5:1.5"], "KEY=LOW:HIGH:N"),
    (["--quantile", "1.5"], "(0, 1]"),
    (["--param", "controller.design.wn=3"], "KEY=LOW:HIGH"),
    ([], "no perturbation set"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, flags, message):
    path = tmp_path / "k.toml"
    path.write_text(KNOWN)
    assert main(["tune", str(path), "--out", str(tmp_path / "o"), "--serial", *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_the_command_prints_both_designs(tmp_path, capsys):
    path = tmp_path / "k.toml"
    path.write_text(KNOWN)
    assert main(["tune", str(path), "--out", str(tmp_path / "o"), "--serial",
                 "--over", "plant.parameters.theta0=0.1:0.2:2", "--max-evaluations", "4",
                 "--param", "controller.design.wn=2:8", "--objective", "final_abs_error",
                 "--set", "simulation.stop_time=0.3"]) == 0
    out = capsys.readouterr().out
    assert "scenario's design: wn = 8" in out and "best (design" in out
    best = tomllib.loads((tmp_path / "o" / "best.toml").read_text())
    assert best["simulation"]["stop_time"] == 0.3  # --set is kept


def test_a_tune_whose_every_design_fails_says_why_in_one_line(tmp_path, capsys):
    """Exit 1, and one line: no design has every run ok, what their runs ended as, and
    what to do (it printed only "best ... inf")."""
    path = tmp_path / "k.toml"
    path.write_text(KNOWN)
    assert main(["tune", str(path), "--out", str(tmp_path / "o"), "--serial",
                 "--over", "plant.parameters.theta0=0.1:0.2:2", "--max-evaluations", "3",
                 "--param", "controller.design.wn=2:8", "--set", "simulation.stop_time=0.3",
                 "--set", "simulation.settle_tolerance=1e-15"]) == 1
    err = [line for line in capsys.readouterr().err.splitlines()
           if line.startswith("gpi-cosim: ")]  # not the progress line
    assert len(err) == 1, err
    assert err[0].startswith("gpi-cosim: no design of the 3 tried has every run of the set ok "
                             "(their runs: 6 lost); see "), err
    assert "designs.csv" in err[0] and "settle_tolerance" in err[0]


def test_a_journal_line_cut_short_is_run_again(tmp_path):
    scenario = _scenario(tmp_path, KNOWN)
    whole = tune(scenario, tmp_path / "t", _known_options(4))
    journal = tmp_path / "t" / "tune.jsonl"
    journal.write_text(journal.read_text()[:-20])  # the last line cut by a crash
    again = tune(scenario, tmp_path / "t", _known_options(4))
    assert again.evaluations == whole.evaluations
    assert len(journal.read_text().splitlines()) == 4


# Bad tune flags: one line, exit 2, nothing written (generated from the schema).

def _numeric_keys_of(data, prefix=""):
    """The dotted keys of the scenario's numbers and of its words (two lists)."""
    numbers, words = [], []
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            more = _numeric_keys_of(value, f"{dotted}.")
            numbers += more[0]
            words += more[1]
        elif isinstance(value, str):
            words.append(dotted)
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            numbers.append(dotted)
    return numbers, words


def _bad_tune_flags():
    from gpi_cosim.batch.tune_space import MAX_EVALUATIONS, MAX_SEED, MAX_SET_RUNS
    from gpi_cosim.control import CONTROLLERS

    data = tomllib.loads(KNOWN)
    numbers, words = _numeric_keys_of(data)
    numbers = [k for k in numbers if k != "name"]
    cases = []
    for seed in (-1, -2 ** 70, MAX_SEED + 1, 2 ** 70):
        cases.append((["--seed", str(seed)], "--seed"))
    for budget in (0, -1, MAX_EVALUATIONS + 1, 2 ** 70):
        cases.append((["--max-evaluations", str(budget)], "--max-evaluations"))
    for key in numbers:  # a letter dropped, or one added: a key the scenario does not have
        for unknown in (key[:-1], key + "x"):
            cases.append((["--param", f"{unknown}=1:2"], unknown))
            cases.append((["--over", f"{unknown}=1:2:3"], unknown))
    for key in words:  # not a number
        cases.append((["--param", f"{key}=1:2"], key))
    kind = data["controller"]["kind"]
    for name, cls in CONTROLLERS.items():  # another kind's option: changes nothing (fixed)
        for key, option in cls.scenario_options.items():
            if name != kind and key not in CONTROLLERS[kind].scenario_options and \
                    option.choices is None and not option.poles:
                cases.append((["--param", f"controller.{key}=1:2"], f"controller.{key}"))
    for low, high in ((2, 2), (3, 1), (-1, -5)):
        cases.append((["--param", f"controller.design.wn={low}:{high}"], "--param"))
        cases.append((["--over", f"plant.parameters.theta0={low}:{high}:3"], "--over"))
    for n in (-3, 0, 1, MAX_SET_RUNS + 1, 10 ** 11, 10 ** 30):
        cases.append((["--over", f"plant.parameters.theta0=0.1:0.2:{n}"], "--over"))
    side = int(MAX_SET_RUNS ** 0.5) + 1  # each axis allowed, their product not
    cases.append((["--over", f"plant.parameters.theta0=0.1:0.2:{side}",
                   "--over", f"plant.parameters.omega0=0:1:{side}"], "--over"))
    cases.append((["--over", "plant.parameters.theta0=0.1:0.2:2",
                   "--over", "plant.parameters.theta0=0.1:0.3:2"], "given twice"))
    for value in ("1e308", "-1e308", "1e13"):  # out of the key's own range
        cases.append((["--param", f"controller.design.wn=1:{value}"], "controller.design.wn")
                     if not value.startswith("-") else
                     (["--param", f"controller.design.wn={value}:1"], "controller.design.wn"))
    return cases


@pytest.mark.parametrize("flags, named", _bad_tune_flags())
def test_a_bad_tune_flag_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, flags,
                                                              named):
    path = tmp_path / "k.toml"
    path.write_text(KNOWN)
    out = tmp_path / "o"
    default_set = [] if "--over" in flags else ["--over", "plant.parameters.theta0=0.1:0.2:2"]
    assert main(["tune", str(path), "--out", str(out), "--serial", "--max-evaluations", "3",
                 *default_set, *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0], err
    assert "Traceback" not in err[0]
    assert not out.exists()


def test_best_toml_finds_a_third_party_fmu_from_its_own_folder(tmp_path, capsys):
    """best.toml lives in the tune's folder, not the scenario's: a plant.fmu written
    relative to the scenario must still name the same file there (made absolute)."""
    from gpi_cosim.fmi.build import fmu_path

    (tmp_path / "plants").mkdir()
    fmu = tmp_path / "plants" / "link.fmu"
    fmu.write_bytes(fmu_path("SingleLinkManipulator", 2).read_bytes())
    text = KNOWN.replace('model = "SingleLinkManipulator"',
                         'fmu = "plants/link.fmu"\ninput = "T"\noutput = "theta"\n'
                         'velocity = "omega"')
    text += '[controller.model]\nkind = "single_link"\n'  # a third-party FMU names one
    path = tmp_path / "s.toml"
    path.write_text(text)
    out = tmp_path / "elsewhere" / "o"
    assert main(["tune", str(path), "--out", str(out), "--serial", "--max-evaluations", "2",
                 "--over", "plant.parameters.theta0=0.1:0.2:2",
                 "--param", "controller.design.wn=2:8"]) == 0
    capsys.readouterr()
    best = tomllib.loads((out / "best.toml").read_text())
    assert best["plant"]["fmu"] == str(fmu)
    assert load_scenario(out / "best.toml").plant.fmu == fmu


@pytest.mark.parametrize(("low", "high"), [(1e-4, 3e-1), (0.12, 0.26)])
def test_the_convergence_axis_labels_each_tick_in_plain_text(low, high):
    # matplotlib labels the same ticks; decades read 10⁻³, others 0.15 (no mathtext)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from gpi_cosim.batch.tune import _decade_labels

    figure = Figure()
    FigureCanvasAgg(figure)
    axes = figure.subplots()
    axes.plot([0, 1], [low, high])
    axes.set_yscale("log")
    axes.yaxis.set_major_formatter(_decade_labels(labelOnlyBase=True))
    axes.yaxis.set_minor_formatter(_decade_labels(labelOnlyBase=False))
    figure.canvas.draw()
    shown = {}
    for tick in axes.yaxis.get_major_ticks() + axes.yaxis.get_minor_ticks():
        text = tick.label1.get_text()
        if text and low <= tick.get_loc() <= high:
            shown[tick.get_loc()] = text
    assert shown and not any("$" in text for text in shown.values())
    for value, text in shown.items():
        exponent = round(math.log10(value))
        if math.isclose(value, 10.0 ** exponent):
            assert text == "10" + str(exponent).translate(str.maketrans("-0123456789",
                                                                        "⁻⁰¹²³⁴⁵⁶⁷⁸⁹"))
        else:
            assert float(text) == pytest.approx(value, rel=5e-3)
    if high / low > 100:
        assert {"10⁻³", "10⁻²", "10⁻¹"} <= set(shown.values())
    else:  # less than a decade: the minor ticks are labelled
        assert len(shown) >= 3


# --- the initial population in one batch (batch.tune_batch) ------------------------------

def _tune_bytes(folder) -> dict:
    return {name: (folder / name).read_bytes()
            for name in ("tune.jsonl", "designs.csv", "evaluations/runs.parquet")}


@pytest.mark.parametrize("refuse", [False, True])
def test_the_initial_population_runs_in_one_batch_to_the_bytes_of_one_design_at_a_time(
        tmp_path, monkeypatch, refuse):
    """Its designs do not depend on the objective, so their runs go out as one plan; the
    search then finds them done, in its own order: the journal, the table and the outputs
    are those of the tune without the batch, designs the scenario refuses included (here
    every wn in (4, 6) rad/s, as a scenario refuses gains that overflow)."""
    import gpi_cosim.batch.sweep as sweep
    import gpi_cosim.batch.tune as tune_module
    import gpi_cosim.batch.tune_batch as tune_batch
    from gpi_cosim.errors import ScenarioError

    real_load = load_scenario

    def loads(data, *args, **kwargs):
        wn = data["controller"]["design"]["wn"]
        if refuse and 4.0 < wn < 6.0:
            raise ScenarioError(f"wn = {wn} refused", key="controller.design.wn")
        return real_load(data, *args, **kwargs)

    for module in (tune_module, tune_batch):
        monkeypatch.setattr(module, "load_scenario", loads)
    options = _known_options(12)
    scenario = _scenario(tmp_path, KNOWN)
    real, sizes = sweep.SweepSession.run, []

    def counted(self, plan, *args, **kwargs):
        sizes.append(len(plan.runs))
        return real(self, plan, *args, **kwargs)

    monkeypatch.setattr(sweep.SweepSession, "run", counted)
    batched = tune(scenario, tmp_path / "batch", options)
    members = tune_module.POPSIZE  # one parameter: 8 members, the first the scenario's
    refused = [e for e in batched.evaluations[:members] if e.error]
    assert (len(refused) > 0) == refuse
    assert all("refused" in e.error and e.objective == math.inf for e in refused)
    # design 0 alone, then the rest of the population at once, then one design at a time
    later = [e for e in batched.evaluations[members:] if not e.error]
    assert sizes == [2, 2 * (members - 1 - len(refused))] + [2] * len(later), sizes
    monkeypatch.setattr(tune_module, "run_first_designs", lambda search, designs: None)
    plain = tune(scenario, tmp_path / "plain", options)
    assert plain.evaluations == batched.evaluations
    assert _tune_bytes(tmp_path / "batch") == _tune_bytes(tmp_path / "plain")


def test_a_batch_the_scenario_refuses_whole_leaves_each_design_to_run_alone(tmp_path,
                                                                             monkeypatch):
    import gpi_cosim.batch.tune_batch as tune_batch
    from gpi_cosim.errors import ScenarioError

    scenario = _scenario(tmp_path, KNOWN)
    whole = tune(scenario, tmp_path / "whole", _known_options(10))

    def refused(*args, **kwargs):
        raise ScenarioError("refused")

    monkeypatch.setattr(tune_batch, "plan_sweep", refused)
    alone = tune(scenario, tmp_path / "alone", _known_options(10))
    assert alone.evaluations == whole.evaluations
    assert _tune_bytes(tmp_path / "alone") == _tune_bytes(tmp_path / "whole")


def test_the_convergence_figure_says_how_many_designs_it_leaves_out(tmp_path):
    """Designs whose objective is +inf have no point on the log axis: a note says how
    many, so that an empty start of the curve is not a mystery."""
    from types import SimpleNamespace

    from gpi_cosim.batch.tune import _plot_convergence

    evaluations = [SimpleNamespace(index=i, objective=math.inf if i < 3 else 1.0 / i)
                   for i in range(8)]
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" /
                             "tune_single_link.toml")
    options = TuneOptions()
    figure = _plot_convergence(SimpleNamespace(evaluations=evaluations), scenario, options,
                               tmp_path / "convergence.png")
    notes = [t.get_text() for t in figure.axes[0].texts]
    assert notes == ["3 of 8 designs not shown: objective +inf (a run of theirs was not "
                     "ok, or refused)"]
    finite = [SimpleNamespace(index=i, objective=1.0 / (i + 1)) for i in range(4)]
    figure = _plot_convergence(SimpleNamespace(evaluations=finite), scenario, options,
                               tmp_path / "all.png")
    assert len(figure.axes[0].texts) == 0
    assert (tmp_path / "convergence.png").stat().st_size > 0


@pytest.mark.parametrize("key", ["controller.integrals", "controller.delay"])
def test_an_integer_key_given_to_param_says_it_cannot_be_tuned_and_what_can(tmp_path,
                                                                             capsys, key):
    """The search is over real numbers: an integer key is refused as one, naming --over
    (it said "must be an integer, got 0.0", though 0 is one)."""
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "tune_single_link.toml"
    assert main(["tune", str(scenario), "--out", str(tmp_path / "t"), "--param",
                 f"{key}=0:1"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith(f"gpi-cosim: error: --param {key}: an integer key, which the "
                                "search (over real numbers) cannot tune; give its values to "
                                f"--over {key}=LOW:HIGH:N"), lines
