"""The README's examples are real: its scenario and sweep tables load and run."""

import re
from pathlib import Path

from paper import paper_data

from gpi_cosim import load_scenario, simulate
from gpi_cosim.sweep import plan_sweep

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
    data = toml_block("Scenario format")
    data["simulation"]["stop_time"] = 1.0
    scenario = load_scenario(data)
    assert scenario.controller.torque_limits == (-5.0, 5.0)
    assert scenario.events[0].factor == 1.5 and scenario.sensor.counts_per_revolution == 4096
    assert simulate(scenario).metrics["status"] in ("ok", "diverged")


def test_the_sweep_example_expands():
    data = paper_data("single_link")
    data["sweep"] = toml_block("Sweeps")["sweep"]
    data["events"] = [{"time": 0.8, "parameter": "m", "factor": 1.0}]
    data["plant"] = {"model": "SingleLinkManipulator"}  # the zip switches plants
    plan = plan_sweep(load_scenario(data), validate=False)
    assert len(plan.runs) == 3 * 3 * 2 * 20
