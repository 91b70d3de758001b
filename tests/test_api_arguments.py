"""The public API refuses an argument of the wrong type in one line of its own errors, and
a scenario dict may hold numpy scalars: each is read as the Python number it is.

An argument of a type a public function does not take is a :class:`GpiCosimError`
(:class:`ScenarioError` for the scenario) whose one line names the function and the
argument, what it got and what it takes, raised before anything runs or is written. A
numpy scalar in a scenario given as a dict is what its Python number would be, key by
key: accepted where that is, refused with the same line where that is.
"""

from __future__ import annotations

import math
import re

import numpy as np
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


# --- numpy scalars in a scenario dict ------------------------------------------------------

#: dotted key -> a numpy scalar the key takes, as its Python number would be.
ACCEPTED = {
    "simulation.substeps": np.int64(3),
    "plant.fmi_version": np.int32(3),
    "controller.integrals": np.uint8(0),
    "controller.delay": np.int16(1),
    "simulation.stop_time": np.float32(1.5),
    "controller.sample_period": np.float64(2e-3),
    "controller.design.wn": np.int64(3),
    "controller.torque_limit": np.float16(4.0),
    "plant.parameters.m": np.float32(0.75),
    "plant.parameters.c": np.bool_(True),  # a table of numbers reads true as 1
    "sensor.counts_per_revolution": np.int64(4096),
    "reference.final": np.float64(-1.0),
}


def with_value(key: str, value) -> dict:
    return paper_data("single_link", **{key.replace(".", "__"): value})


@pytest.mark.parametrize("key", list(ACCEPTED))
def test_a_numpy_scalar_is_read_as_the_python_number_it_is(key):
    value = ACCEPTED[key]
    plain = with_value(key, value.item())
    scenario = load_scenario(with_value(key, value))
    assert scenario == load_scenario(plain)
    assert scenario.data == plain and type(_at(scenario.data, key)) is type(value.item())


def _at(data: dict, key: str):
    for part in key.split("."):
        data = data[part]
    return data


#: dotted key -> a numpy scalar the key refuses, as it refuses its Python number.
REFUSED = {
    "simulation.substeps": np.float64(3.0),  # TOML's 3.0 is no integer either
    "plant.fmi_version": np.bool_(True),
    "controller.integrals": np.bool_(False),
    "simulation.stop_time": np.bool_(True),
    "controller.sample_period": np.float64(math.nan),
    "controller.design.wn": np.float32(math.inf),
    "controller.delay": np.int64(-1),
    "simulation.divergence_limit": np.float64(-2.0),
    "sensor.counts_per_revolution": np.float32(4096.0),
    "controller.torque_limit": np.uint64(2**64 - 1),
    "plant.model": np.int8(1),
}


@pytest.mark.parametrize("key", list(REFUSED))
def test_a_numpy_scalar_a_key_refuses_is_refused_as_its_python_number(key):
    value = REFUSED[key]
    with pytest.raises(ScenarioError) as python:
        load_scenario(with_value(key, value.item()))
    with pytest.raises(ScenarioError) as numpy:
        load_scenario(with_value(key, value))
    assert str(numpy.value) == str(python.value)


def test_a_float_wider_than_a_double_is_refused_as_no_number():
    with pytest.raises(ScenarioError, match=r"simulation.stop_time: must be a number \[s\]"):
        load_scenario(with_value("simulation.stop_time", np.longdouble(2.0)))


def test_numpy_values_of_a_sweep_plan_as_their_python_numbers():
    data = sweep_data()
    data["sweep"]["grid"]["controller.design.wn"] = list(np.array([1.5, 2.0]))
    data["sweep"]["grid"]["simulation.substeps"] = [np.int64(1), np.int64(2)]
    plan = plan_sweep(data, validate=False)
    plain = sweep_data()
    plain["sweep"]["grid"]["simulation.substeps"] = [1, 2]
    assert plan.run_ids() == plan_sweep(plain, validate=False).run_ids()
    assert plan.column_types == {"controller.design.wn": "float", "simulation.substeps": "int"}
