"""The public API refuses an argument of the wrong type in one line of its own errors.

An argument of a type a public function does not take is a :class:`GpiCosimError`
(:class:`ScenarioError` for the scenario) whose one line names the function and the
argument, what it got and what it takes, raised before anything runs or is written.
"""

from __future__ import annotations

import re

import pytest
from paper import paper_data

from gpi_cosim import GpiCosimError, ScenarioError, load_scenario, run_sweep, simulate
from gpi_cosim.batch.plan import count_runs, plan_sweep
from gpi_cosim.batch.sweep import SweepOptions
from gpi_cosim.sim.result import SimulationResult

SERIAL = SweepOptions(executor="serial", progress=False)


def sweep_data() -> dict:
    data = paper_data("single_link", simulation__stop_time=0.2)
    data["sweep"] = {"grid": {"controller.design.wn": [1.5, 2.0]}}
    return data


#: id -> (call as the error names it, the error's class, the call, what the line shows).
CALLS = {
    "load_scenario source": ("load_scenario(source)", ScenarioError,
                             lambda tmp: load_scenario(123), "123 (int)"),
    "load_scenario name": ("load_scenario(name)", ScenarioError,
                           lambda tmp: load_scenario(paper_data("single_link"), name=5),
                           "5 (int)"),
    "load_scenario folder": ("load_scenario(folder)", ScenarioError,
                             lambda tmp: load_scenario(paper_data("single_link"), folder=3.0),
                             "3.0 (float)"),
    "load_scenario label": ("load_scenario(label)", ScenarioError,
                            lambda tmp: load_scenario(paper_data("single_link"), label=b"x"),
                            "b'x' (bytes)"),
    "simulate scenario": ("simulate(scenario)", ScenarioError,
                          lambda tmp: simulate("paper.toml"), "'paper.toml' (str)"),
    "simulate plant": ("simulate(plant)", GpiCosimError,
                       lambda tmp: simulate(load_scenario(paper_data("single_link")), plant=7),
                       "7 (int)"),
    "simulate controller": ("simulate(controller)", GpiCosimError,
                            lambda tmp: simulate(load_scenario(paper_data("single_link")),
                                                 controller="gpi"), "'gpi' (str)"),
    "plan_sweep scenario": ("plan_sweep(scenario)", ScenarioError,
                            lambda tmp: plan_sweep(None), "None (NoneType)"),
    "plan_sweep validate": ("plan_sweep(validate)", GpiCosimError,
                            lambda tmp: plan_sweep(sweep_data(), validate="no"),
                            "'no' (str)"),
    "count_runs scenario": ("count_runs(scenario)", ScenarioError,
                            lambda tmp: count_runs([1, 2]), "[1, 2] (list)"),
    "run_sweep plan": ("run_sweep(plan)", ScenarioError,
                       lambda tmp: run_sweep(42, tmp / "out", SERIAL), "42 (int)"),
    "run_sweep out": ("run_sweep(out)", GpiCosimError,
                      lambda tmp: run_sweep(sweep_data(), 5, SERIAL), "5 (int)"),
    "run_sweep options": ("run_sweep(options)", GpiCosimError,
                          lambda tmp: run_sweep(sweep_data(), tmp / "out",
                                                {"executor": "serial"}),
                          "{'executor': 'serial'} (dict)"),
    "plot path": ("SimulationResult.plot(path)", GpiCosimError,
                  lambda tmp: SimulationResult(columns={}, metrics={}, scenario=None).plot(3),
                  "3 (int)"),
}


@pytest.mark.parametrize("case", list(CALLS))
def test_an_argument_of_the_wrong_type_is_one_line_naming_it(case, tmp_path):
    call, error, run, shown = CALLS[case]
    with pytest.raises(error) as raised:
        run(tmp_path)
    line = str(raised.value)
    assert re.fullmatch(rf"{re.escape(call)}: must be .+, got {re.escape(shown)}(; .+)?", line)
    assert "\n" not in line and raised.value.key == call
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_a_path_given_to_simulate_says_to_load_it_first():
    with pytest.raises(ScenarioError) as raised:
        simulate("scenarios/paper_single_link.toml")
    assert raised.value.fix == ("load it first: simulate(gpi_cosim.load_scenario("
                                "'scenarios/paper_single_link.toml'))")


def test_a_long_value_is_shown_shortened_on_one_line():
    with pytest.raises(ScenarioError) as raised:
        load_scenario(["x" * 500, "y\nz"])
    assert len(str(raised.value)) < 200 and "\n" not in str(raised.value)
