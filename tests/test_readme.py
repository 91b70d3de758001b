"""The README and the docs' examples are real: the quick start is what CI runs, the README's
Python example runs, and the docs' scenario, sweep and controller examples load and run."""

import re
import sys
import types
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

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
DOCS = ROOT / "docs"
#: The README's size limit [bytes]: a landing page that links into the docs.
README_LIMIT = 12 * 1024


def page(name: str) -> str:
    return (DOCS / name).read_text(encoding="utf-8")


def code_block(text: str, language: str, after: str = "") -> str:
    """The first ``language`` fenced block of ``text`` after the heading ``after``."""
    if after:
        text = text.split(after, 1)[1]
    return re.search(rf"```{language}\n(.*?)```", text, re.S).group(1)


def quick_start_commands(text: str) -> list[str]:
    return code_block(text, "bash", "## Quick start" if "## Quick start" in text else
                      "# Quick start").strip().splitlines()


@pytest.mark.parametrize("where", ["README.md", "docs/quickstart.md"])
def test_the_quick_start_has_exactly_the_two_commands_ci_runs(where):
    block = quick_start_commands((ROOT / where).read_text(encoding="utf-8"))
    assert len(block) == 2
    assert "gpi-cosim run scenarios/paper_single_link.toml" in block[0]
    assert "pytest" in block[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert block[1] in ci
    assert block == quick_start_commands(README)  # the README and the docs say the same


def test_the_readme_is_a_landing_page_within_its_size_limit():
    size = len(README.encode("utf-8"))
    assert size <= README_LIMIT, f"README.md is {size} bytes, over {README_LIMIT}"


def test_every_link_of_the_readme_into_the_docs_names_a_page_that_exists():
    links = re.findall(r"\]\((docs/[^)#]+)(?:#[^)]*)?\)", README)
    assert len(links) >= 10
    ours = [link for link in links if not link.startswith("docs/reference/")]
    missing = [link for link in ours if not (ROOT / link).is_file()]
    assert not missing


def test_the_readme_python_example_runs_as_written(tmp_path, monkeypatch):
    """The example, as written, from a folder holding the scenarios: the pendulum's
    swing-up tracks, and the files it names are written."""
    code = code_block(README, "python", "## From Python")
    assert len(code.strip().splitlines()) <= 10
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - our README
    result = namespace["result"]
    assert result.metrics["status"] == "ok"
    assert result.metrics["max_abs_error"] < 0.01  # rad, against a maneuver of π
    assert (tmp_path / "trace.csv").stat().st_size > 0
    assert (tmp_path / "response.png").stat().st_size > 0


def test_the_scenario_format_example_loads_and_runs():
    """The example as written: its 5 N·m limit binds, the link lags, then recovers.

    The maneuver pi -> -pi/2 in 0.8 s asks the nominal link (m l² = 0.08 kg·m²,
    m g l = 1.96 N·m) for a feedforward torque m l² y*'' - m g l sin y* of up to 7.5 N·m,
    more than ``torque_limit = 5.0``: the torque saturates, the link falls behind its
    reference (but never by the whole 3π/2 maneuver), and once the torque leaves the
    limit the loop brings the error back within 2 % of the maneuver by 2 s, despite the
    mass jump at 0.8 s and the disturbance torque from 1.5 s.
    """
    data = tomllib.loads(code_block(page("tutorials/scenario.md"), "toml",
                                    "## An annotated example"))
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


def test_the_sweep_example_expands_to_the_count_the_page_states():
    text = page("tutorials/sweeps.md")
    data = paper_data("single_link")
    data["sweep"] = tomllib.loads(code_block(text, "toml", "## The [sweep] table"))["sweep"]
    data["events"] = [{"time": 0.8, "parameter": "m", "factor": 1.0}]
    plan = plan_sweep(load_scenario(data))  # every run validated: the example is valid
    assert len(plan.runs) == 3 * 3 * 2 * 20
    stated = re.search(r"expands to 3 × 3 × 2 × 20 = (\d+) runs", text)
    assert stated and int(stated.group(1)) == len(plan.runs)


def test_the_add_a_controller_example_needs_its_module_an_import_and_a_registry_line(
        monkeypatch):
    """The worked example, as written: its class, plus the import line and the
    CONTROLLERS entry the page gives for ``control/__init__.py``, make a kind that validates
    its option, runs and tracks. As its time constant goes to zero the filter passes the
    backward difference through, so the loop becomes that baseline's."""
    from gpi_cosim.control import CONTROLLERS
    from gpi_cosim.errors import ScenarioError

    text = page("architecture.md").split("## Worked example: add a controller", 1)[1]
    # the page includes its example file (pymdownx.snippets), as the site shows it
    text = re.sub(r'--8<-- "([^"]+)"', lambda m: (ROOT / m.group(1)).read_text(), text)
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    module_code, registry_code = blocks[0], blocks[1]
    path = module_code.splitlines()[0].lstrip("# ").strip()
    assert path == "gpi_cosim/control/filtered_difference.py"
    assert registry_code.splitlines()[0].lstrip("# ").strip() == "gpi_cosim/control/__init__.py"
    module = types.ModuleType("gpi_cosim.control.filtered_difference")
    exec(compile(module_code, "architecture.md", "exec"), module.__dict__)  # noqa: S102
    monkeypatch.setitem(sys.modules, module.__name__, module)
    imports = [line for line in registry_code.splitlines() if line.startswith("from ")]
    entries = [line.strip() for line in registry_code.splitlines()
               if line.strip().startswith('"')]
    assert len(imports) == 1 and len(entries) == 1  # two lines, nothing else to add
    namespace = {}
    exec(imports[0], namespace)  # noqa: S102 - the page's import line, as written
    registered = eval("{" + entries[0] + "}", namespace)  # noqa: S307 - its entry
    assert registered == {"filtered_difference": module.FilteredDifferenceController}
    for kind, cls in registered.items():
        monkeypatch.setitem(CONTROLLERS, kind, cls)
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
