"""The documentation site: its generated references match the code, and it builds.

- The scenario reference lists exactly the keys the loader accepts. The accepted keys
  are found from the loader itself, not from the table the reference is rendered from:
  each table is fed a key it cannot know, and the loader's refusal lists the keys it
  allows. Every numeric key has a unit, and every default the reference states is the
  value the loader gives when the key is left out.
- The CLI reference has every command and every option that ``--help`` prints, and the
  examples of a command's epilog.
- ``mkdocs build --strict`` passes (a broken link, a missing page or a docstring
  mkdocstrings cannot render fails), offline, into a temporary folder.
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from gpi_cosim.config.keys import KEYS, scenario_keys
from gpi_cosim.config.load import load_scenario
from gpi_cosim.config.reader import REQUIRED
from gpi_cosim.control import CONTROLLERS
from gpi_cosim.errors import ScenarioError
from gpi_cosim.models import MODELS

ROOT = Path(__file__).resolve().parents[1]
HOOKS = ROOT / "docs" / "hooks.py"
#: A key no table can know, nor be close to (so the refusal lists every allowed key).
UNKNOWN = "qzxv_wkjy"


def hooks():
    """docs/hooks.py, imported by path as MkDocs does."""
    spec = importlib.util.spec_from_file_location("gpi_cosim_docs_hooks", HOOKS)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def base() -> dict:
    """The smallest scenario the loader accepts."""
    return {"reference": {"initial": 0.0, "final": 1.0, "t_start": 0.1, "t_end": 0.5},
            "simulation": {"stop_time": 1.0}}


def allowed(data: dict, dotted: str) -> set[str]:
    """The keys the loader allows in the table at ``dotted``, where ``data`` holds
    :data:`UNKNOWN`: from its refusal, ``dotted.UNKNOWN: unknown key; allowed keys: a, b``."""
    with pytest.raises(ScenarioError) as caught:
        load_scenario(data)
    message = str(caught.value)
    prefix = f"{dotted}.{UNKNOWN}" if dotted else UNKNOWN
    match = re.search(rf"<dict>: {re.escape(prefix)}: unknown key; allowed keys: (.+)$",
                      message)
    assert match, f"the loader did not refuse {prefix} as unknown: {message}"
    return set(match.group(1).split(", "))


def probes() -> list[tuple[str, str, dict]]:
    """``(documented prefix, dotted table, scenario)``: every table the loader checks,
    each scenario holding an unknown key in that table only."""
    cases = []

    def probe(prefix: str, dotted: str, edit) -> None:
        data = base()
        edit(data)
        cases.append((prefix, dotted, data))

    probe("", "", lambda d: d.update({UNKNOWN: 1}))
    for table in ("plant", "reference", "controller", "simulation", "disturbance", "sensor"):
        probe(table, table, lambda d, t=table: d.setdefault(t, {}).update({UNKNOWN: 1}))
    probe("controller.design", "controller.design",
          lambda d: d.update(controller={"design": {UNKNOWN: 1}}))
    for kind in MODELS:
        probe("controller.model", "controller.model",
              lambda d, k=kind: d.update(controller={"model": {"kind": k, UNKNOWN: 1}}))
    probe("events[]", "events[0]", lambda d: d.update(events=[{UNKNOWN: 1}]))
    probe("plant.components[]", "plant.components[0]",
          lambda d: d.update(plant={"components": [{UNKNOWN: 1}]}))
    probe("plant.connections[]", "plant.connections[0]", lambda d: d.update(plant={
        "components": [{"name": "arm", "model": "SingleLinkManipulator"}],
        "connections": [{UNKNOWN: 1}]}))
    return cases


def accepted_keys() -> set[str]:
    """Every dotted key the loader accepts, found by probing each of its tables."""
    keys = set()
    for prefix, dotted, data in probes():
        keys |= {f"{prefix}.{name}" if prefix else name for name in allowed(data, dotted)}
    return keys


def reference_rows() -> dict[str, list[str]]:
    """The rendered scenario reference's rows: dotted key -> its cells (a key documented
    for several models keeps its first row)."""
    rows = {}
    for line in hooks().scenario_page().splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if cells and cells[0].startswith("`"):
            rows.setdefault(cells[0].strip("`"), cells)
    return rows


def test_the_scenario_reference_lists_every_key_the_loader_accepts():
    documented = set(reference_rows())
    # [sweep]'s own keys are read when the sweep is planned (batch.axes), not at load
    documented = {key for key in documented if not key.startswith("sweep.")}
    accepted = accepted_keys()
    assert len(accepted) > 80
    assert documented - accepted == set(), "documented, but the loader refuses them"
    assert accepted - documented == set(), "the loader accepts them, undocumented"


def test_a_new_controller_option_appears_in_the_reference(monkeypatch):
    """A kind's option is documented from the registry: add one, and it is listed (and
    accepted by the loader)."""
    from gpi_cosim.control import GPIController
    from gpi_cosim.control.base import ScenarioOption

    class Tuned(GPIController):
        scenario_options = {**GPIController.scenario_options,
                            "test_only_gain": ScenarioOption(0.5, "a test option", "rad/s")}

        def __init__(self, model, gains, options, test_only_gain=0.5, **others):
            super().__init__(model, gains, options, **others)

    assert "controller.test_only_gain" not in reference_rows()
    monkeypatch.setitem(CONTROLLERS, "tuned", Tuned)
    row = reference_rows()["controller.test_only_gain"]
    assert row[2] == "rad/s" and "tuned only" in row[4] and "`0.5`" in row[3]
    assert "controller.test_only_gain" in accepted_keys()


#: The types whose values are numbers, so must have a unit ("-" for a pure number).
NUMERIC = ("number", "integer", "angle", "list of numbers", "list of poles",
           "number or [low, high]", "table of numbers", "0 | 1")


def test_every_numeric_key_has_its_unit():
    rows = scenario_keys()
    numeric = [row for row in rows if row.doc.type in NUMERIC]
    assert len(numeric) > 60
    assert [row.key for row in numeric if not row.unit] == []
    rendered = reference_rows()
    for row in numeric:
        if row.section.startswith("controller.model ("):
            continue  # several models share a key name; their first row is kept
        assert rendered[row.key][2] == hooks().cell(row.unit), row.key
    # the units are the schema's, which errors and reports quote too
    from gpi_cosim.config.schema import key_unit

    for row in rows:
        if key_unit(row.key) is not None:
            assert row.unit == key_unit(row.key), row.key


def _value(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _concrete(default) -> bool:
    """Whether a documented default is a value (not a sentence or "required")."""
    return isinstance(default, int | float) and not isinstance(default, bool)


def test_the_documented_defaults_are_what_the_loader_gives():
    """Each documented numeric default is the value the loader sets when the key is left
    out (for the tables, kinds and models that have defaults)."""
    scenario = load_scenario({**base(), "disturbance": {"amplitude": 0.1}, "sensor": {}})
    checked, elsewhere = [], set()
    for row in scenario_keys():
        default = row.doc.default
        if not _concrete(default) or row.section.startswith("controller.model ("):
            continue  # the models' defaults: test_the_documented_model_defaults_are_the_models
        try:
            value = _value(scenario, row.key)
        except AttributeError:
            elsewhere.add(row.key)
            continue
        assert value == default or (math.isinf(default) and math.isinf(value)), row.key
        checked.append(row.key)
    assert len(checked) >= 15
    # read elsewhere than the Scenario's attributes of the same dotted name
    assert elsewhere == {"plant.max_document_size", "plant.connections[].factor",
                         "plant.connections[].offset", "controller.design.chi",
                         "controller.design.wn", "controller.design.beta",
                         "sweep.random.seed"}


@pytest.mark.parametrize("kind", list(MODELS))
def test_the_documented_model_defaults_are_the_models(kind):
    """Each model's documented defaults are what the loader builds it with; required
    parameters are refused when left out."""
    rows = [row for row in scenario_keys() if row.section.endswith(f'"{kind}")')]
    assert rows
    required = {row.key.rsplit(".", 1)[1]: row.doc.type for row in rows
                if row.doc.default == REQUIRED}
    given = {"integer": 1, "list of numbers": [1.0, 2.0, 3.0]}
    table = {"kind": kind, **{name: given.get(kind_of, 1.0)
                              for name, kind_of in required.items()}}
    while True:  # a parameter required with the default of another (dc_motor's L)
        try:
            model = load_scenario({**base(), "controller": {"model": table}}).controller.model
            break
        except ScenarioError as error:
            needed = re.search(r"controller\.model\.(\w+): is required", str(error))
            assert needed and needed.group(1) not in table, error
            table[needed.group(1)] = 1.0
    for row in rows:
        name = row.key.rsplit(".", 1)[1]
        if _concrete(row.doc.default):
            assert getattr(model, name) == row.doc.default, row.key
        elif row.doc.default == "none" and name not in table:
            assert getattr(model, name) is None, row.key
    for name in required:
        without = {k: v for k, v in table.items() if k != name}
        with pytest.raises(ScenarioError, match=f"controller.model.{name}: is required"):
            load_scenario({**base(), "controller": {"model": without}})


@pytest.mark.parametrize("kind", list(CONTROLLERS))
def test_the_documented_option_defaults_are_the_kinds(kind):
    spec = load_scenario({**base(), "controller": {"kind": kind}}).controller
    rows = {row.key: row for row in scenario_keys()}
    for key in CONTROLLERS[kind].scenario_options:
        default = rows[f"controller.{key}"].doc.default
        value = spec.options[key]
        assert value == default or (default == "none" and value == ()), key


def test_every_table_key_is_documented_with_a_meaning():
    assert all(doc.meaning for doc in KEYS.values())
    assert all(row.doc.meaning for row in scenario_keys())


# --- the CLI reference -------------------------------------------------------------------

def _commands(parser, prefix="gpi-cosim"):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield f"{prefix} {name}", sub
                yield from _commands(sub, f"{prefix} {name}")


def _sections(page: str) -> dict[str, str]:
    parts = re.split(r"^## `(gpi-cosim[^`]*)`$", page, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def test_the_cli_reference_has_every_command_and_option():
    """Every command's options, as its parser declares them, are in its section."""
    from gpi_cosim.cli.app import build_parser

    sections = _sections(hooks().cli_page())
    parser = build_parser()
    commands = {"gpi-cosim": parser, **dict(_commands(parser))}
    assert set(sections) == set(commands) and len(commands) >= 9
    for path, parser in commands.items():
        options = {option for action in parser._actions for option in action.option_strings
                   if option.startswith("--") and option != "--help"}
        listed = set(re.findall(r"`(--[a-z][a-z0-9-]*)", sections[path]))
        assert options <= listed, (path, options - listed)
        assert "--help" not in listed


def test_a_commands_help_examples_and_defaults_appear(monkeypatch):
    """An epilog (the help examples) is shown, and a default is stated."""
    import argparse

    import gpi_cosim.cli.app as app

    examples = "examples:\n  gpi-cosim demo a.toml --depth 3\n  gpi-cosim demo b.toml"

    def build_parser():
        parser = argparse.ArgumentParser(prog="gpi-cosim")
        commands = parser.add_subparsers(dest="command")
        demo = commands.add_parser("demo", help="a demo command", epilog=examples,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
        demo.add_argument("scenario")
        demo.add_argument("--depth", type=int, default=7, help="how deep (default %(default)s)")
        return parser

    monkeypatch.setattr(app, "build_parser", build_parser)
    section = _sections(hooks().cli_page())["gpi-cosim demo"]
    for line in examples.splitlines():
        assert line in section
    depth = next(line for line in section.splitlines() if line.startswith("| `--depth"))
    assert "how deep (default 7)" in depth and "`7`" in depth


# --- the build ---------------------------------------------------------------------------

MINIMAL_CONFIG = """\
site_name: gpi-cosim reference check
docs_dir: {docs}
theme:
  name: material
hooks:
  - {hooks}
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [{root}]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
markdown_extensions:
  - tables
  - toc:
      permalink: true
nav:
  - reference/scenario.md
  - reference/cli.md
  - reference/api/index.md
"""


def mkdocs_build(config: Path, site: Path) -> subprocess.CompletedProcess:
    """``mkdocs build --strict`` of ``config`` into ``site``, this checkout's package first."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f",
                           str(config), "-d", str(site)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def test_the_references_build_strict(tmp_path):
    """The generated and API pages build with ``--strict``: every page, link and
    docstring resolves."""
    config = tmp_path / "mkdocs.yml"
    config.write_text(MINIMAL_CONFIG.format(docs=ROOT / "docs", hooks=HOOKS, root=ROOT),
                      encoding="utf-8")
    done = mkdocs_build(config, tmp_path / "site")
    assert done.returncode == 0, done.stderr[-3000:]
    page = (tmp_path / "site" / "reference" / "scenario" / "index.html").read_text("utf-8")
    assert "plant.max_unpacked_size" in page and "counts/rev" in page
    api = (tmp_path / "site" / "reference" / "api" / "scenarios" / "index.html").read_text(
        "utf-8")
    assert "load_scenario" in api and "ScenarioError" in api  # the docstring, rendered
    for html in (tmp_path / "site" / "reference" / "api").rglob("*.html"):
        text = html.read_text("utf-8")  # the docstrings' Sphinx roles are shown as code
        assert not re.search(r":(func|class|mod|data|attr|meth):<code>", text), html


def test_a_broken_link_fails_the_build(tmp_path):
    """The check can fail: a page linking to a page that does not exist is refused."""
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# Home\n\nSee [the keys](reference/nowhere.md).\n")
    config = tmp_path / "mkdocs.yml"
    config.write_text(f"site_name: broken\ndocs_dir: {docs}\nhooks:\n  - {HOOKS}\n",
                      encoding="utf-8")
    done = mkdocs_build(config, tmp_path / "site")
    assert done.returncode != 0 and "nowhere.md" in done.stderr


def test_the_site_builds_strict(tmp_path):
    """The documentation site as mkdocs.yml declares it."""
    done = mkdocs_build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert done.returncode == 0, done.stderr[-3000:]
    for page in ("reference/scenario", "reference/cli", "reference/api"):
        assert (tmp_path / "site" / page / "index.html").exists(), page
