"""The documentation site's hand-written pages follow the code: every task is within two
clicks of the navigation, the metrics page defines exactly the registered metrics and
statuses, and the result-files page lists every column the code writes, with its unit."""

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from paper import paper_scenario

from gpi_cosim.batch.rows import FILLED_COLUMNS, RESULT_SCHEMA, Status
from gpi_cosim.batch.store import build_manifest
from gpi_cosim.sim.metrics import INPUT, METRIC_KEYS, METRICS, OUTPUT
from gpi_cosim.sim.recorder import Recorder
from gpi_cosim.sim.verdict import CRITERION

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: How the pages write the unit of a metric in the input's unit (N·m, V or N).
INPUT_UNIT = "input unit"
#: The tasks a new user looks for, and the page that holds each.
TASKS = {
    "run the paper": "tutorials/paper.md",
    "bring an FMU": "tutorials/own-fmu.md",
    "identify a model": "tutorials/identify.md",
    "sweep": "tutorials/sweeps.md",
    "report": "tutorials/reports.md",
    "tune": "tutorials/tuning.md",
    "export": "tutorials/export.md",
    "systems": "tutorials/systems.md",
}
#: The generated pages (docs-ref writes them) and where the nav must hold them.
GENERATED = {"Scenario keys": "reference/scenario.md", "CLI": "reference/cli.md",
             "Python API": "reference/api/index.md"}


def nav_pages(nav, depth=1, section=()):
    """(file, depth, titles) of every page in a mkdocs nav; depth 1 is the top level."""
    for item in nav:
        if isinstance(item, str):
            yield item, depth, section
            continue
        for title, value in item.items():
            if isinstance(value, str):
                yield value, depth, (*section, title)
            else:
                yield from nav_pages(value, depth + 1, (*section, title))


def config() -> dict:
    return yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))


def page(name: str) -> str:
    return (DOCS / name).read_text(encoding="utf-8")


def table_rows(text: str, heading: str) -> list[list[str]]:
    """The body rows of the first Markdown table after ``heading``, cells stripped."""
    section = text.split(heading, 1)[1]
    rows = []
    for line in section.split("\n| --- ", 1)[1].splitlines()[1:]:
        if not line.startswith("|"):
            break
        cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
        rows.append([cell.strip() for cell in cells])
    return rows


def code_names(cell: str) -> list[str]:
    return re.findall(r"`([^`]+)`", cell)


def test_every_task_is_a_page_at_most_two_clicks_deep():
    pages = {file: depth for file, depth, _ in nav_pages(config()["nav"])}
    for task, file in TASKS.items():
        assert file in pages, f"{task}: {file} is not in mkdocs.yml's nav"
        assert pages[file] <= 2, f"{task}: {file} is {pages[file]} levels deep"
        assert (DOCS / file).is_file(), f"{task}: docs/{file} does not exist"


def test_the_nav_lists_every_hand_written_page_once_and_each_exists():
    files = [file for file, _, _ in nav_pages(config()["nav"])]
    assert len(files) == len(set(files))
    ours = [file for file in files if not file.startswith("reference/")]
    assert [file for file in ours if not (DOCS / file).is_file()] == []
    written = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")
               if not str(p.relative_to(DOCS)).startswith("reference/")}
    assert written <= set(files), f"pages outside the nav: {sorted(written - set(files))}"


def test_the_reference_section_holds_the_generated_pages_at_their_paths():
    sections = {file: titles for file, _, titles in nav_pages(config()["nav"])}
    for title, file in GENERATED.items():
        assert sections.get(file) == ("Reference", title)
    assert sections["result-files.md"][0] == sections["metrics.md"][0] == "Reference"


def test_the_site_is_built_the_way_the_issue_asks():
    site = config()
    assert site["theme"]["name"] == "material"
    assert {"navigation.sections", "navigation.indexes"} <= set(site["theme"]["features"])
    plugins = {next(iter(p)) if isinstance(p, dict) else p: p for p in site["plugins"]}
    assert "search" in plugins
    python = plugins["mkdocstrings"]["mkdocstrings"]["handlers"]["python"]
    assert python["options"]["docstring_style"] == "numpy"
    assert "docs/hooks.py" in site["hooks"]


def test_every_relative_link_between_hand_written_pages_resolves():
    broken = []
    for path in DOCS.rglob("*.md"):
        if str(path.relative_to(DOCS)).startswith("reference/"):
            continue
        for target in re.findall(r"\]\(([^)#\s]+\.(?:md|png))(?:#[^)]*)?\)", path.read_text()):
            if target.startswith(("http:", "https:")):
                continue
            resolved = (path.parent / target).resolve()
            generated = resolved.is_relative_to(DOCS / "reference")
            if not generated and not resolved.is_file():
                broken.append(f"{path.relative_to(DOCS)} -> {target}")
    assert broken == []


# --- the metrics page --------------------------------------------------------------------

def page_unit(name: str) -> str:
    """A metric's unit as the result-files page writes it (a position loop's m is stated
    once, above its tables)."""
    return METRICS[name].unit.replace(INPUT, INPUT_UNIT).replace(OUTPUT, "rad")


def expected_unit(name: str) -> str:
    return METRICS[name].unit.replace(INPUT, f"{INPUT_UNIT} (N·m, V or N)").replace(
        OUTPUT, "rad")  # the page states a position loop's m once, above the table


def test_the_metrics_page_defines_exactly_the_registered_metrics_with_units_and_labels():
    rows = table_rows(page("metrics.md"), "## Metrics")
    names = [code_names(row[0])[0] for row in rows]
    assert names == list(METRIC_KEYS)  # every metric, in the registry's order, no other
    for row in rows:
        name, label, unit, definition = code_names(row[0])[0], row[1], row[2], row[3]
        assert label.replace("\\|", "|") == METRICS[name].label, name
        assert unit == expected_unit(name), name
        assert definition, name


def test_the_metrics_page_defines_every_status_and_the_columns_it_fills():
    rows = table_rows(page("metrics.md"), "## Statuses")
    statuses = [code_names(row[0])[0] for row in rows]
    assert statuses == [status.value for status in Status]
    for row in rows:
        status = Status(code_names(row[0])[0])
        filled = set(code_names(row[1]))
        if "the metrics" in row[1]:
            filled |= set(METRIC_KEYS)
        assert filled == set(FILLED_COLUMNS[status]), status.value
        assert row[2], status.value


def test_the_metrics_page_states_the_verdicts_criterion_as_the_code_does():
    assert CRITERION in " ".join(page("metrics.md").split())


# --- the result-files page ---------------------------------------------------------------

def result_table(heading: str) -> dict[str, list[str]]:
    """The first column's code name -> the row, of the table after ``heading``."""
    rows = table_rows(page("result-files.md"), heading)
    return {code_names(row[0])[0]: row for row in rows if code_names(row[0])}


def test_the_result_files_page_lists_every_column_of_the_row_schema_with_its_unit():
    table = result_table("### runs.parquet")
    assert set(RESULT_SCHEMA) <= set(table)
    for name, kind in RESULT_SCHEMA.items():
        assert table[name][1] == {"str": "string", "float": "float"}[kind], name
    for name in METRIC_KEYS:
        assert table[name][2] == page_unit(name), name
    assert table["diverged_at"][2] == "s"
    assert set(table) - set(RESULT_SCHEMA) == {"controller.sample_period"}  # the example key


def test_the_result_files_page_lists_every_key_of_metrics_json_with_its_unit():
    """The keys come from judging a real trace: a decaying error under a constant input."""
    from gpi_cosim.sim.loop import judge

    scenario = paper_scenario("single_link")
    t = np.linspace(0.0, 2.0, 201)
    trace = pd.DataFrame({"time": t, "error": 0.1 * np.exp(-5 * t), "control": np.ones_like(t)})
    metrics, _ = judge(scenario, trace, "ok", None)
    table = result_table("### metrics.json")
    assert set(table) == set(metrics)
    for name in METRIC_KEYS:
        assert table[name][1] == page_unit(name), name
    assert table["diverged_at"][1] == "s"


@pytest.mark.parametrize("sensor", [False, True])
@pytest.mark.parametrize("extra", [{}, {"disturbance": "N·m"}])
def test_the_result_files_page_lists_every_column_a_trace_records(sensor, extra):
    """The recorder's own columns, for a plant of some recorded variables, with and without
    the sensor and the disturbance columns; the plant's variables go by their FMU names."""
    table = result_table("### trace.csv")
    rows = 7
    times = np.linspace(0.0, 0.006, rows)
    reference = (np.zeros(rows), np.zeros(rows), np.zeros(rows))
    names = ["theta", "omega", "alpha"]
    recorder = Recorder(times, reference, names, (1.0, 0.0), sensor,
                        {name: np.zeros(rows) for name in extra})
    record = recorder.row_writer(np.zeros(len(names)))
    for j in range(rows):
        record(j, 0.0, 0.0, 0.0)
    columns = set(recorder.columns(rows)) - set(names[1:])
    assert columns <= set(table), sorted(columns - set(table))
    units = {"time": "s", "reference": "rad", "output": "rad", "error": "rad",
             "control": INPUT_UNIT, "velocity_estimate": "rad/s", "measured": "rad", **extra}
    for name in columns:
        assert table[name][1] == units[name], name


@pytest.mark.parametrize("scenario", ["paper_inertia_wheel", "dc_motor_link", "flexible_joint"])
def test_the_result_files_page_lists_every_derived_signal_of_the_built_in_models(scenario):
    """A model's flatness nominals are trace columns too; each is on the page."""
    from gpi_cosim import load_scenario
    from gpi_cosim.models.base import derived_signals

    s = load_scenario(ROOT / "scenarios" / f"{scenario}.toml")
    t = np.linspace(s.simulation.start_time, s.simulation.stop_time, 101)
    trace = pd.DataFrame({"time": t, "theta2": np.zeros_like(t)})
    signals = derived_signals(s.controller.model, s.reference, trace)
    assert signals  # each of these models derives some
    table = result_table("### trace.csv")
    assert set(signals) <= set(table), sorted(set(signals) - set(table))


def test_the_result_files_page_lists_every_key_of_the_manifest():
    from paper import paper_data

    from gpi_cosim import load_scenario
    from gpi_cosim.batch.plan import plan_sweep

    data = paper_data("single_link")
    data["sweep"] = {"grid": {"controller.sample_period": [1e-3, 2e-3, 5e-3]}}
    keys = set(build_manifest(plan_sweep(load_scenario(data)), [])) | {"complete", "counts"}
    rows = table_rows(page("result-files.md"), "### manifest.json")  # complete, counts: at
    listed = {name for row in rows for name in code_names(row[0])}    # the end
    assert keys == listed


def test_the_result_files_page_marks_the_sentence_on_the_unit_format():
    text = page("result-files.md")
    assert text.count("<!-- UNIT FORMAT:") == 1
