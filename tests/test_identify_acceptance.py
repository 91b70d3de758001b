"""Issue 22's acceptance, end to end: ``gpi-cosim identify --write`` gives a model table,
and a scenario using it as its ``[controller.model]`` closes the loop.

- the paper's single link: the identified ``tabulated`` model reproduces the paper loop's
  max |e| within 1 %;
- the spring-mass FMU (position a local state): a GPI observer on ``chain`` and a GPI on
  ``linear`` track a step of the position, final |e| < 1e-6;
- the motor + arm system: n = 3 and b = k/(L J_total) to 1e-6, and ``chain`` with the GPI
  observer tracks it.

Parameters other than the defaults are used throughout.
"""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import pytest
import tomllib
from paper import PAPER
from third_party_fmus import test_fmus  # noqa: F401 (fixture)

from gpi_cosim import load_scenario, simulate
from gpi_cosim.cli import main
from gpi_cosim.fmi.roles import LocalOutput

ROOT = Path(__file__).resolve().parents[1]


def identified(capfd, tmp_path, *argv) -> dict:
    """The ``[controller.model]`` table ``gpi-cosim identify ARGV --write`` writes."""
    target = tmp_path / "model.toml"
    status = main(["identify", *map(str, argv), "--write", str(target)])
    _, err = capfd.readouterr()
    assert status == 0, err
    return tomllib.loads(target.read_text())["controller"]["model"]


def test_the_paper_loop_with_the_identified_tabulated_model(capfd, tmp_path):
    paper = copy.deepcopy(PAPER["single_link"])
    model = identified(capfd, tmp_path, ROOT / "scenarios" / "paper_single_link.toml",
                       "--model", "tabulated")
    assert model["kind"] == "tabulated" and model["b"] == pytest.approx(12.5, rel=1e-8)
    reference = simulate(load_scenario(paper)).metrics["max_abs_error"]
    paper["controller"]["model"] = model
    ours = simulate(load_scenario(paper)).metrics
    assert ours["status"] == "ok"
    assert ours["max_abs_error"] == pytest.approx(reference, rel=1e-2)


SPRING = {"m": 0.8, "k": 50.0, "d": 0.4}
STEP = {"kind": "smooth_step", "initial": 0.0, "final": 0.05, "t_start": 0.2, "t_end": 1.0}


def spring_scenario(fmu, model: dict, kind: str) -> dict:
    return {"name": "spring", "plant": {"fmu": str(fmu), "input": "F", "output": "mass.s",
                                        "parameters": SPRING},
            "reference": STEP,
            "controller": {"kind": kind, "sample_period": 1e-3, "model": model,
                           "design": {"time": "physical", "chi": 0.85, "wn": 10.0,
                                      "beta": 10.0}},
            "simulation": {"stop_time": 4.0}}


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize(("kind", "controller"), [("chain", "gpi_observer"),
                                                  ("linear", "gpi")])
def test_the_spring_mass_local_position_is_tracked(test_fmus, capfd, tmp_path, version,  # noqa: F811
                                                   kind, controller):
    fmu = test_fmus["SpringMass"][version]
    sets = [f"--set={k}={v}" for k, v in SPRING.items()]
    model = identified(capfd, tmp_path, fmu, "--input", "F", "--output", "mass.s", *sets,
                       "--model", kind)
    assert model["b"] == pytest.approx(1 / SPRING["m"], rel=1e-8)
    if kind == "linear":
        assert model["a"] == pytest.approx([-SPRING["k"] / SPRING["m"],
                                            -SPRING["d"] / SPRING["m"]], rel=1e-8)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = simulate(load_scenario(spring_scenario(fmu, model, controller)))
    assert any(issubclass(w.category, LocalOutput) for w in caught)  # said, not refused
    assert result.metrics["status"] == "ok"
    assert result.metrics["final_abs_error"] < 1e-6


@pytest.mark.parametrize("L,k,m", [(0.04, 0.5, 0.5), (0.02, 0.7, 0.6)])
def test_the_motor_arm_system_has_order_three_and_chain_tracks_it(capfd, tmp_path, L, k, m):
    scenario = ROOT / "scenarios" / "motor_arm_ssp.toml"
    model = identified(capfd, tmp_path, scenario, "--set", f"motor.L={L}", "--set",
                       f"motor.k={k}", "--set", f"arm.m={m}", "--model", "chain")
    assert model["order"] == 3 and model["input_quantity"] == "voltage"
    assert model["b"] == pytest.approx(k / (L * m * 0.4 ** 2), rel=1e-6)
    data = tomllib.loads(scenario.read_text())
    data["plant"]["system"] = str(scenario.parent / data["plant"]["system"])
    data["plant"]["parameters"] = {"motor.L": L, "motor.k": k, "arm.m": m}
    data["controller"] = {"kind": "gpi_observer", "sample_period": 1e-3,
                          "torque_limit": 12.0, "model": model,
                          "design": {"time": "physical", "chi": 0.85, "wn": 30.0,
                                     "beta": 30.0}}
    result = simulate(load_scenario(data))  # the 12 V supply saturates it in the maneuver
    assert result.metrics["status"] == "ok", result.metrics
    assert result.metrics["final_abs_error"] < 1e-6
