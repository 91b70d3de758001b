"""The command line explains itself: --version, `list` read from the registries, and help
examples that parse."""

import argparse
import shlex
import sys
from pathlib import Path

import pytest

import gpi_cosim
from gpi_cosim.cli import main
from gpi_cosim.cli.app import build_parser
from gpi_cosim.cli.help import example_commands

ROOT = Path(__file__).resolve().parents[1]


def test_version_is_the_package_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.split() == ["gpi-cosim", gpi_cosim.__version__]


def test_the_package_version_has_one_source():
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {
        "attr": "gpi_cosim.version.__version__"}


def _subparsers(parser: argparse.ArgumentParser, path=()):
    """Every (command path, parser) below ``parser``, itself first."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subparsers(sub, (*path, name))


PARSERS = list(_subparsers(build_parser()))


@pytest.mark.parametrize("path, parser", PARSERS, ids=[" ".join(p) or "gpi-cosim"
                                                       for p, _ in PARSERS])
def test_every_help_ends_with_examples_that_parse(path, parser, capsys):
    commands = example_commands(parser.epilog)
    assert 2 <= len(commands) <= 3, f"{' '.join(path)}: {len(commands)} examples"
    assert parser.format_help().rstrip().endswith(parser.epilog.rstrip().splitlines()[-1])
    for command in commands:
        argv = shlex.split(command)
        args = build_parser().parse_args(argv)  # SystemExit (status 2) if it does not parse
        assert callable(args.handler)
        if path:  # an example of a command runs that command
            assert tuple(argv[:len(path)]) == path, command
            assert args.handler is parser.get_default("handler") or \
                parser.get_default("handler") is None
        for word in argv:  # the scenario files it names are the repository's
            if word.startswith("scenarios/"):
                assert (ROOT / word).is_file(), f"{command}: no {word}"


def test_help_tells_how_to_turn_on_completion(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert 'eval "$(register-python-argcomplete gpi-cosim)"' in out
    assert (ROOT / "gpi_cosim/cli/__init__.py").read_text().startswith(
        "# PYTHON_ARGCOMPLETE_OK")


def _listed(capsys, what: str) -> dict[str, list[str]]:
    """``gpi-cosim list WHAT`` as {entry name: [its line, its detail lines]}."""
    assert main(["list", what]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{what} (")
    entries: dict[str, list[str]] = {}
    for line in lines[1:]:
        if line.startswith("  ") and not line.startswith("   "):
            name, _, rest = line.strip().partition("  ")
            entries[name] = [rest.strip()]
            current = name
        elif line.strip():
            entries[current].append(line.strip())
    return entries


def _first_line(thing) -> str:
    import inspect

    return inspect.getdoc(thing).split("\n")[0].replace("``", "")


def test_list_controllers_is_the_registry(capsys):
    from gpi_cosim.control import CONTROLLERS

    listed = _listed(capsys, "controllers")
    assert list(listed) == list(CONTROLLERS)
    for name, cls in CONTROLLERS.items():
        assert listed[name][0].startswith(_first_line(cls))
        for key, option in cls.scenario_options.items():
            (line,) = [d for d in listed[name][1:] if d.startswith(f"controller.{key} =")]
            assert (f"[{option.unit}]" in line) == bool(option.unit)
            assert all(choice in line for choice in option.choices or ())


def test_list_metrics_gives_each_unit(capsys):
    from gpi_cosim.sim.metrics import METRICS, metric_unit

    listed = _listed(capsys, "metrics")
    assert list(listed) == list(METRICS)
    for name, metric in METRICS.items():
        assert listed[name][0].startswith(f"{metric.label} [")
        assert f"[{metric_unit(name, 'input unit')}]" in listed[name][0]


def test_list_models_gives_every_parameter_and_its_unit(capsys):
    import dataclasses

    from gpi_cosim.models import MODELS
    from gpi_cosim.models.plant_facts import plant_parameters

    listed = _listed(capsys, "models")
    assert list(listed) == list(MODELS)
    for name, cls in MODELS.items():
        fields = listed[name][1].removeprefix("controller.model: ").split(", ")
        assert [f.split()[0] for f in fields] == [f.name for f in dataclasses.fields(cls)]
        doc = cls.__doc__
        for text in fields:  # a unit shown is the one its docstring gives
            if "[" in text:
                unit = text[text.index("[") + 1:-1]
                assert f"[{unit}]" in doc
        # a parameter of the plant's model.toml is listed with the unit it declares there
        # (on every Python: 3.13 compiles docstrings dedented)
        facts = plant_parameters(cls.plant) if getattr(cls, "plant", None) else {}
        shown = {text.split()[0]: text for text in fields}
        for parameter in getattr(cls, "parameters", ()):
            if facts[parameter].unit:
                assert shown[parameter].endswith(f"[{facts[parameter].unit}]"), shown
        assert "[" not in shown.get("order", "")  # an integer, no unit


def test_list_perturbations_executors_and_plants_are_the_registries(capsys):
    from gpi_cosim.batch.executors import EXECUTORS
    from gpi_cosim.fmi.build import load_plant, plant_names, source_root
    from gpi_cosim.perturbations import PERTURBATIONS

    perturbations = _listed(capsys, "perturbations")
    tables = ["[[events]]", "[disturbance]", "[sensor]"]  # events is an array of tables
    assert list(perturbations) == tables == [
        f"[[{k.key}]]" if k.key == "events" else f"[{k.key}]" for k in PERTURBATIONS]
    for table, kind in zip(tables, PERTURBATIONS, strict=True):
        lines = perturbations[table]
        assert ":class:" not in lines[0]  # the summary as plain text
        assert [line.split(":")[0].split(" [")[0] for line in lines[1:]] == \
            list(kind.key_docs)  # every key it reads, not only those with a unit
        for key, unit in kind.key_units.items():
            assert any(line.startswith(f"{key} [{unit}]: ") for line in lines[1:])
    executors = _listed(capsys, "executors")
    assert list(executors) == list(EXECUTORS)
    for name, cls in EXECUTORS.items():
        parser = argparse.ArgumentParser(add_help=False)
        cls.add_arguments(parser)
        flags = [d.split(":")[0].split()[0] for d in executors[name][1:]]
        assert flags == [a.option_strings[0] for a in parser._actions]
    plants = _listed(capsys, "plants")
    assert list(plants) == plant_names()
    for name in plant_names():
        plant = load_plant(source_root() / name)
        assert plants[name][0] == plant.description
        if plant.loop is not None:
            unit = {v.name: v.unit for v in plant.variables}[plant.loop.input]
            assert f"input {plant.loop.input} [{unit}]" in " ".join(plants[name])


def test_every_manifest_names_the_version():
    from gpi_cosim.batch.plan import plan_sweep
    from gpi_cosim.batch.store import build_manifest

    plan = plan_sweep(ROOT / "scenarios/sweep_gains.toml", validate=False)
    manifest = build_manifest(plan, [])
    assert manifest["gpi_cosim_version"] == gpi_cosim.__version__
    assert manifest["packages"]["gpi-cosim"] == gpi_cosim.__version__  # not a stale install's
    assert manifest["runs"] == plan.count


@pytest.mark.parametrize("line, expected", [("gpi-cosim li", {"list"}),
                                            ("gpi-cosim list p", {"perturbations", "plants"}),
                                            ("gpi-cosim sweep x.toml --dry", {"--dry-run"})])
def test_the_shell_completes_commands_and_flags(line, expected, tmp_path):
    import os
    import subprocess

    env = {**os.environ, "_ARGCOMPLETE": "1", "_ARGCOMPLETE_IFS": "\n", "COMP_LINE": line,
           "COMP_POINT": str(len(line)), "PYTHONPATH": str(ROOT), "TMPDIR": str(tmp_path)}
    done = subprocess.run(["bash", "-c", f"{shlex.quote(sys.executable)} -m gpi_cosim.cli "
                           "8>&1 9>/dev/null"], env=env, capture_output=True, text=True,
                          timeout=120)
    assert {word.strip() for word in done.stdout.split("\n") if word.strip()} == expected
    assert done.returncode == 0 and list(tmp_path.iterdir()) == []  # nothing left behind


@pytest.mark.parametrize("argv, says", [
    (["run", "s.toml", "--out", "o", "--bogus"],
     "gpi-cosim: error: run: unrecognized arguments: --bogus (see gpi-cosim run --help)"),
    (["fmus", "build", "--nope"], "gpi-cosim: error: fmus build: unrecognized arguments: "
                                  "--nope (see gpi-cosim fmus build --help)"),
    (["fmus"], "gpi-cosim: error: fmus: name a command: build (see gpi-cosim fmus --help)"),
    ([], "gpi-cosim: error: gpi-cosim: name a command: run, sweep, tune, export, identify, "
         "analyze, report, fmus, inspect, check, list (see gpi-cosim --help)"),
    (["sweep", "s.toml", "--workers", "x"], "gpi-cosim: error: sweep: argument --workers: "
                                            "invalid int value: 'x' (see gpi-cosim sweep --help)"),
])
def test_a_bad_command_line_is_one_line_naming_the_command_and_its_help(argv, says, capsys):
    with pytest.raises(SystemExit) as exited:  # argparse's own refusal
        main(argv)
    assert exited.value.code == 2
    assert capsys.readouterr().err.strip() == says
