"""Plant facts once: a built-in nominal model takes its plant's names, units and defaults
from the plant's ``fmus/<Plant>/model.toml``, no other file of the package, the scenarios
or the plants states a plant's default again, and a model that differs from the plant
says so.

The model.toml files are read here with ``tomllib`` (not through the package's reader),
and the scan matches a value as a literal next to its name, in every spelling the
package's files use: ``m = 0.5``, ``m: float = 0.5``, ``"m": 0.5``, ``"arm.m" = 5e-1``,
``m=0.5`` and an SSP binding ``name="arm.m"><ssv:Real value="0.5"``.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
from paper import paper_data

from gpi_cosim import load_scenario
from gpi_cosim.config.reader import parameter_unit
from gpi_cosim.errors import ScenarioError
from gpi_cosim.fmi.build import loop_roles
from gpi_cosim.models import MODELS

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def plant_folders() -> list[str]:
    return sorted(p.parent.name for p in (ROOT / "fmus").glob("*/model.toml")
                  if p.parent.name != "controller")


def nominal_models() -> dict[str, str]:
    """Each plant's nominal model (its model.toml's ``[loop] nominal_model``) -> the plant."""
    out = {}
    for plant in plant_folders():
        loop = tomllib.loads((ROOT / "fmus" / plant / "model.toml").read_text()).get("loop")
        if loop:
            out[loop["nominal_model"]] = plant
    return out


#: Each built-in model that models a built-in plant, and that plant.
PLANT_OF = nominal_models()
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: What the scan reads: the package, the scenarios and the plants (not tests, not docs).
SCANNED = (".py", ".toml", ".c", ".h", ".ssd", ".ssv", ".xml", ".txt")


def declared(plant: str) -> dict[str, dict]:
    """The parameters with a start value of ``fmus/<plant>/model.toml``, by name."""
    data = tomllib.loads((ROOT / "fmus" / plant / "model.toml").read_text())
    return {v["name"]: v for v in data["variables"]
            if v.get("causality") == "parameter" and "start" in v}


def stated(name: str) -> re.Pattern:
    """``name`` (or ``component.name``) followed by a number it is set to."""
    key = rf"(?<![\w.])[\"']?(?:\w+\.)?{re.escape(name)}[\"']?"
    setting = r"\s*(?::\s*float\s*)?(?:=|:|\"?>\s*<ssv:Real value=\")\s*\"?"
    return re.compile(key + setting + rf"({NUMBER})(?![\w.])")


def statements(text: str, name: str, value: float) -> list[int]:
    """The lines of ``text`` that set ``name`` to ``value``."""
    return [text.count("\n", 0, m.start()) + 1 for m in stated(name).finditer(text)
            if float(m.group(1)) == value]


def test_the_scan_finds_a_value_in_every_spelling():
    """The scan itself: each spelling is found, and another name or value is not."""
    text = ('m: float = 0.5\n"m": 0.5\n"arm.m" = 5e-1\nSingleLink(m=0.5)\n'
            '<ssv:Parameter name="arm.m"><ssv:Real value="0.5" unit="kg"/>\n'
            'mass = 0.5\nm = 0.55\nm1 = 0.5\nterm = 0.5\n')
    assert statements(text, "m", 0.5) == [1, 2, 3, 4, 5]


def test_each_built_in_model_names_its_plant():
    assert {kind: MODELS[kind].plant for kind in PLANT_OF} == PLANT_OF
    assert all(loop_roles(plant).nominal_model == kind for kind, plant in PLANT_OF.items())
    # a third-party drive's model, and the kinds `gpi-cosim identify` proposes
    assert set(MODELS) - set(PLANT_OF) == {"rigid_inertia", "chain", "linear", "tabulated"}


@pytest.mark.parametrize("kind", sorted(PLANT_OF))
def test_a_models_names_units_and_defaults_are_its_plants(kind):
    cls = MODELS[kind]
    facts = declared(PLANT_OF[kind])
    model = cls()
    numbers = [f for f in dataclasses.fields(cls) if f.type not in ("int", int)]
    assert numbers, kind
    for field in numbers:
        fact = facts[field.name]  # the FMU's name
        assert getattr(model, field.name) == float(fact["start"]), field.name
        assert parameter_unit(cls, field.name) == fact.get("unit"), field.name


@pytest.mark.parametrize("plant", plant_folders())
def test_no_file_but_its_model_toml_states_a_plants_default(plant):
    own = ROOT / "fmus" / plant / "model.toml"
    files = [p for base in ("gpi_cosim", "scenarios", "fmus") for p in (ROOT / base).rglob("*")
             if p.is_file() and p.suffix in SCANNED and "fmu_sources" not in p.parts
             and "__pycache__" not in p.parts and p != own]
    found = []
    for name, variable in declared(plant).items():
        value = float(variable["start"])
        for path in files:
            found += [f"{path.relative_to(ROOT)}:{line}: {name} = {value!r}"
                      for line in statements(path.read_text(errors="replace"), name, value)]
    assert found == [], f"{plant}'s defaults stated again (give them once, in {own.name})"


@pytest.mark.parametrize("kind", [k for k, cls in MODELS.items()
                                  if getattr(cls, "renamed_parameters", None)])
def test_a_renamed_parameter_is_one_line_naming_the_new_name(kind):
    cls = MODELS[kind]
    for old, new in cls.renamed_parameters.items():
        data = paper_data("single_link", controller__model={"kind": kind, old: 0.01})
        with pytest.raises(ScenarioError) as raised:
            load_scenario(data)
        message = str(raised.value)
        assert "\n" not in message
        assert f"controller.model.{old}: renamed to {new} in 0.3" in message


def changed(value: float) -> float:
    """A value of the same sign class that differs from ``value``."""
    return value * 1.5 + 0.125


def plant_scenario(plant: str, parameters: dict, model: dict):
    return load_scenario({
        "plant": {"model": plant, "parameters": parameters},
        "reference": {"initial": "pi", "final": 0.0, "t_start": 0.2, "t_end": 1.2},
        "controller": {"kind": "gpi", "model": model},
        "simulation": {"stop_time": 1.5}})


@pytest.mark.parametrize("kind", sorted(PLANT_OF))
def test_the_nominal_model_follows_the_plant_and_a_difference_is_stated(kind):
    cls, plant = MODELS[kind], PLANT_OF[kind]
    facts = declared(plant)
    for field in dataclasses.fields(cls):
        if field.type in ("int", int):
            continue
        name, start = field.name, float(facts[field.name]["start"])
        value = changed(start)
        follows = plant_scenario(plant, {name: value}, {}).controller
        assert getattr(follows.model, name) == value and follows.model_mismatch == ()
        for model in ({name: value}, {"kind": kind, name: value}):
            mismatch = plant_scenario(plant, {}, model).controller
            assert getattr(mismatch.model, name) == value
            assert mismatch.model_mismatch == (
                f"controller.model.{name} = {value!r} differs from the plant's {name} = "
                f"{start!r} (a nominal-model mismatch)",)
        same = plant_scenario(plant, {name: value}, {name: value}).controller
        assert same.model_mismatch == ()


def test_a_mismatch_is_stated_by_run_check_and_in_a_sweeps_manifest(tmp_path, capsys):
    import json

    from paper import write_scenario

    from gpi_cosim.cli import main

    data = paper_data("single_link", controller__model__m=0.55)
    path = write_scenario(tmp_path, data)
    assert main(["run", str(path), "--out", str(tmp_path / "run")]) == 0
    line = ("controller.model.m = 0.55 differs from the plant's m = 0.5 (a nominal-model "
            "mismatch)")
    assert capsys.readouterr().err.count(line) == 1
    main(["check", str(path), "--json"])
    assert line in json.loads(capsys.readouterr().out)["summary"]
    data["sweep"] = {"grid": {"controller.sample_period": [1e-3, 2e-3]}}
    path = write_scenario(tmp_path, data, "sweep.toml")
    assert main(["sweep", str(path), "--out", str(tmp_path / "sweep"), "--serial"]) == 0
    manifest = json.loads((tmp_path / "sweep" / "manifest.json").read_text())
    assert manifest["model_mismatch"] == [line]
