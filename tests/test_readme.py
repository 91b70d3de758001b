"""The README's examples are real: its scenario and sweep tables load and run."""

import re
from pathlib import Path

import numpy as np
import pytest
from paper import paper_data

from gpi_cosim import load_scenario, simulate
from gpi_cosim.batch.plan import plan_sweep

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def toml_block(after_heading: str) -> dict:
    section = README.split(f"## {after_heading}", 1)[1]
    return tomllib.loads(re.search(r"```toml\n(.*?)```", section, re.S).group(1))


def test_the_quick_start_has_exactly_two_commands():
    section = README.split("## Quick start", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1).strip().splitlines()
    assert len(block) == 2
    assert "gpi-cosim run scenarios/paper_single_link.toml" in block[0]
    assert "pytest" in block[1]
    ci = (Path(__file__).resolve().parents[1] / ".ci" / "run").read_text()
    assert block[1] in ci


def test_the_scenario_format_example_loads_and_runs():
    """The example as written: its 5 N·m limit binds, the link lags, then recovers.

    The maneuver pi -> -pi/2 in 0.8 s asks the nominal link (m l² = 0.08 kg·m²,
    m g l = 1.96 N·m) for a feedforward torque m l² y*'' - m g l sin y* of up to 7.5 N·m,
    more than ``torque_limit = 5.0``: the torque saturates, the link falls behind its
    reference (but never by the whole 3π/2 maneuver), and once the torque leaves the
    limit the loop brings the error back within 2 % of the maneuver by 2 s, despite the
    mass jump at 0.8 s and the disturbance torque from 1.5 s.
    """
    data = toml_block("Scenario format")
    scenario = load_scenario(data)
    assert scenario.controller.torque_limits == (-5.0, 5.0)
    assert scenario.events[0].factor == 1.5 and scenario.sensor.counts_per_revolution == 4096
    model, reference = scenario.controller.model, scenario.reference
    r, _, ddr = reference.evaluate(np.linspace(reference.t_start, reference.t_end, 2001))
    feedforward = model.inertia * ddr - model.m * model.g * model.l * np.sin(r)
    assert np.max(np.abs(feedforward)) > 5.0  # the limit must bind
    span = abs(reference.final - reference.initial)
    metrics = simulate(scenario).metrics
    assert metrics["status"] == "ok"
    assert metrics["peak_abs_control"] == 5.0  # clipped at the limit
    assert 0.1 * span < metrics["max_abs_error"] < span
    assert metrics["final_abs_error"] < 0.02 * span


def test_the_sweep_example_expands():
    data = paper_data("single_link")
    data["sweep"] = toml_block("Sweeps")["sweep"]
    data["events"] = [{"time": 0.8, "parameter": "m", "factor": 1.0}]
    data["plant"] = {"model": "SingleLinkManipulator"}  # the zip switches plants
    plan = plan_sweep(load_scenario(data), validate=False)
    assert len(plan.runs) == 3 * 3 * 2 * 20


def test_the_add_a_controller_example_needs_only_its_module_and_one_registry_line(
        monkeypatch):
    """The tour's worked example, as written: its class plus one CONTROLLERS line give a
    kind that validates its option, runs and tracks. As its time constant goes to zero
    the filter passes the backward difference through, so the loop becomes that
    baseline's."""
    import types

    from gpi_cosim.control import CONTROLLERS
    from gpi_cosim.errors import ScenarioError

    section = README.split("### Worked example: add a controller", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    module = types.ModuleType("filtered_difference")
    exec(compile(code, "README.md", "exec"), module.__dict__)  # noqa: S102 - our README
    monkeypatch.setitem(CONTROLLERS, "filtered_difference",
                        module.FilteredDifferenceController)
    data = paper_data("single_link")
    data["controller"].update(kind="filtered_difference", filter_time=0.002)
    filtered = simulate(load_scenario(data)).metrics
    assert filtered["status"] == "ok" and filtered["final_abs_error"] < 1e-3
    data["controller"].update(filter_time=1e-12)
    unfiltered = simulate(load_scenario(data)).metrics
    data["controller"].update(kind="backward_difference")
    plain = simulate(load_scenario(data)).metrics
    assert unfiltered["max_abs_error"] == pytest.approx(plain["max_abs_error"], rel=1e-6)
    assert plain["max_abs_error"] < filtered["max_abs_error"]  # the filter's lag costs
    data["controller"].update(kind="filtered_difference", filter_time=-1.0)
    with pytest.raises(ScenarioError, match=r"controller\.filter_time: must be > 0"):
        load_scenario(data)
