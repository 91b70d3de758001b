"""Parameter mappings (SSM) of SSP 1.0 and 2.0, inline and in .ssm files, at component and
system level: names mapped, values converted to the target's unit and transformed, with
the values the standard defines (SSP 2.0 §7 and the SSC transformations):

- only the parameters a MappingEntry names are applied, under its target; one source
  may have several targets;
- the unit conversion comes first, then ``target = factor · source + offset``;
  ``suppressUnitConversion="true"``: the transformation alone;
- Boolean and Integer mapping tables replace the values they list and keep the others.
"""

from __future__ import annotations

import math
import random
import warnings
import zipfile

import pytest
from ssp_fmus import stub_fmu

from gpi_cosim.errors import ScenarioError
from gpi_cosim.system.ssp import SchemaWarning, read_system

_SSP = "http://ssp-standard.org/SSP1/SystemStructure"
NAMESPACES = " ".join(f'xmlns:{p}="{_SSP}{n}"' for p, n in (
    ("ssd", "Description"), ("ssc", "Common"), ("ssv", "ParameterValues"),
    ("ssm", "ParameterMapping")))
#: The stand-in FMU: (name, causality, type, unit).
MOTOR = (("R", "parameter", "Real", "Ohm"), ("L", "parameter", "Real", "H"),
         ("k", "parameter", "Real", None), ("w0", "parameter", "Real", "rad/s"),
         ("i0", "parameter", "Real", "A"), ("n", "parameter", "Integer", None),
         ("on", "parameter", "Boolean", None))
MILLI_OHM = '<ssc:Unit name="mOhm"><ssc:BaseUnit kg="1" m="2" s="-3" A="-2" factor="0.001"/>' \
    "</ssc:Unit>"


def draw(seed: int) -> dict:
    """The case's values: parameters, transformation coefficients, table entries."""
    rng = random.Random(seed)
    count = rng.randint(-50, 50)
    return {"Resistance": rng.uniform(1, 5000), "Inductance": rng.uniform(0.1, 100),
            "Speed": rng.uniform(-3000, 3000), "Gain": rng.uniform(-5, 5), "Count": count,
            "Enabled": rng.choice([True, False]), "Unused": rng.uniform(0, 1),
            "R": rng.uniform(1, 2), "a": rng.uniform(0.5, 3), "b": rng.uniform(-1e-3, 1e-3),
            "c": rng.uniform(0.1, 2), "n_map": count + rng.randint(1, 9)}


def expected(v: dict, table_hit: bool) -> dict:
    """What SSP defines for the mapping of :func:`mapping` on the values ``v``."""
    return {"R": v["Resistance"] * 1e-3,                    # mOhm -> Ohm
            "L": v["a"] * (v["Inductance"] * 1e-3) + v["b"],  # mH -> H, then linear
            "w0": v["c"] * v["Speed"],                      # suppressed: linear alone
            "k": v["Speed"] * 2 * math.pi / 60,             # rpm -> SI (k has no unit)
            "i0": v["Gain"],                                # no unit: kept
            "n": float(v["n_map"] if table_hit else v["Count"]),
            "on": 0.0 if v["Enabled"] else 1.0}             # true <-> false


def parameter_set(v: dict, version: str) -> str:
    reals = [("Resistance", "mOhm"), ("Inductance", "mH"), ("Speed", "rpm"), ("Gain", None),
             ("Unused", None), ("R", "Ohm")]
    body = "".join(f'<ssv:Parameter name="{name}"><ssv:Real value="{v[name]!r}"'
                   + (f' unit="{unit}"' if unit else "") + "/></ssv:Parameter>"
                   for name, unit in reals)
    body += (f'<ssv:Parameter name="Count"><ssv:Integer value="{v["Count"]}"/></ssv:Parameter>'
             f'<ssv:Parameter name="Enabled"><ssv:Boolean value="{str(v["Enabled"]).lower()}"/>'
             "</ssv:Parameter>")
    return (f'<ssv:ParameterSet version="{version}" name="motor"><ssv:Parameters>{body}'
            f"</ssv:Parameters><ssv:Units>{MILLI_OHM}</ssv:Units></ssv:ParameterSet>")


def mapping(v: dict, version: str, source: str, target: str, table_hit: bool) -> str:
    """The entries, sources and targets named after the prefixes ``source``, ``target``."""
    def entry(name, to, inner="", suppress=False):
        flag = ' suppressUnitConversion="true"' if suppress else ""
        return (f'<ssm:MappingEntry source="{source}{name}" target="{target}{to}"{flag}>'
                f"{inner}</ssm:MappingEntry>")
    count = v["Count"] if table_hit else v["Count"] + 100
    return (f'<ssm:ParameterMapping version="{version}">'
            + entry("Resistance", "R")
            + entry("Inductance", "L", f'<ssc:LinearTransformation factor="{v["a"]!r}" '
                                       f'offset="{v["b"]!r}"/>')
            + entry("Speed", "w0", f'<ssc:LinearTransformation factor="{v["c"]!r}"/>', True)
            + entry("Speed", "k") + entry("Gain", "i0")
            + entry("Count", "n", '<ssc:IntegerMappingTransformation>'
                                  f'<ssc:MapEntry source="{count}" target="{v["n_map"]}"/>'
                                  f'<ssc:MapEntry source="{count + 1}" target="0"/>'
                                  "</ssc:IntegerMappingTransformation>")
            + entry("Enabled", "on", '<ssc:BooleanMappingTransformation>'
                                     '<ssc:MapEntry source="true" target="false"/>'
                                     '<ssc:MapEntry source="false" target="true"/>'
                                     "</ssc:BooleanMappingTransformation>")
            + "</ssm:ParameterMapping>")


HEAD = '<?xml version="1.0" encoding="UTF-8"?>\n'


def write(tmp_path, v, version="2.0", placement="inline", level="component", table_hit=True,
          entries: str | None = None):
    """An SSD of one component bound (at ``level``) through a mapping placed ``placement``."""
    stub_fmu(tmp_path / "resources" / "motor.fmu", MOTOR)
    prefix = {"component": "", "system": "", "prefix": "motor."}[level]
    target = "" if level == "component" else "motor."
    entries = entries or mapping(v, version, prefix, target, table_hit)
    (tmp_path / "resources" / "motor.ssv").write_text(
        HEAD + parameter_set(v, version).replace(
            "<ssv:ParameterSet ", f"<ssv:ParameterSet {NAMESPACES} ", 1))
    if placement == "ssm":
        (tmp_path / "resources" / "motor.ssm").write_text(
            HEAD + entries.replace("<ssm:ParameterMapping ",
                                                f"<ssm:ParameterMapping {NAMESPACES} ", 1))
        inner = '<ssd:ParameterMapping source="resources/motor.ssm"/>'
    else:
        inner = f"<ssd:ParameterMapping>{entries}</ssd:ParameterMapping>"
    attributes = ' source="resources/motor.ssv"' + (f' prefix="{prefix}"' if prefix else "")
    binding = (f"<ssd:ParameterBindings><ssd:ParameterBinding{attributes}>{inner}"
               "</ssd:ParameterBinding></ssd:ParameterBindings>")
    component = ('<ssd:Component name="motor" source="resources/motor.fmu">'
                 + (binding if level == "component" else "") + "</ssd:Component>")
    system = ('<ssd:System name="top">' + ("" if level == "component" else binding)
              + "<ssd:Elements>" + component + "</ssd:Elements></ssd:System>")
    path = tmp_path / "s.ssd"
    path.write_text(HEAD + f'<ssd:SystemStructureDescription {NAMESPACES} '
                    f'version="{version}" name="s">{system}</ssd:SystemStructureDescription>')
    return path


def read_quiet(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return read_system(path, **options)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("level", ["component", "system", "prefix"])
@pytest.mark.parametrize("placement", ["inline", "ssm"])
@pytest.mark.parametrize("version", ["1.0", "2.0"])
def test_mapping_names_units_and_transformations(tmp_path, version, placement, level, seed):
    v = draw(seed)
    table_hit = seed != 1  # a Count the integer table does not list is kept
    system = read_quiet(write(tmp_path, v, version, placement, level, table_hit))
    bound = system.component("motor").parameters
    want = expected(v, table_hit)
    assert set(bound) == set(want)  # Unused, and R under its own name: not applied
    for name, value in want.items():
        assert bound[name] == pytest.approx(value, rel=1e-14, abs=1e-15), name


def test_without_a_mapping_the_names_are_bound_as_they_are(tmp_path):
    v = draw(0)
    path = write(tmp_path, v)
    text = path.read_text()
    path.write_text(text[:text.index("<ssd:ParameterMapping>")]
                    + text[text.index("</ssd:ParameterMapping>") + 23:])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        bound = read_system(path).component("motor").parameters
    assert bound == {"R": pytest.approx(v["R"], rel=1e-15)}
    ignored = {str(w.message).split("has no variable ")[1].split(";")[0] for w in caught}
    assert ignored == {"'Resistance'", "'Inductance'", "'Speed'", "'Gain'", "'Unused'",
                       "'Count'", "'Enabled'"}  # SSP: names matching nothing are ignored


@pytest.mark.parametrize("strict", [False, True])
def test_two_entries_with_one_target_break_the_standard(tmp_path, strict):
    v = draw(0)
    entries = ('<ssm:ParameterMapping version="2.0">'
               '<ssm:MappingEntry source="Gain" target="i0"/>'
               '<ssm:MappingEntry source="Unused" target="i0"/></ssm:ParameterMapping>')
    path = write(tmp_path, v, entries=entries)
    match = r"s\.ssd:2: a second mapping entry targets 'i0' \(the first: \S+s\.ssd:2\)"
    if strict:
        with pytest.raises(ScenarioError, match=match):
            read_system(path, strict=True)
        return
    with pytest.warns(SchemaWarning, match=match):
        bound = read_system(path).component("motor").parameters
    assert bound == {"i0": v["Unused"]}  # the later wins


@pytest.mark.parametrize("inner, kind, applied", [
    ('<ssc:IntegerMappingTransformation><ssc:MapEntry source="1" target="2"/>'
     "</ssc:IntegerMappingTransformation>", "Real", False),
    ('<ssc:BooleanMappingTransformation><ssc:MapEntry source="true" target="false"/>'
     "</ssc:BooleanMappingTransformation>", "Real", False),
    ('<ssc:EnumerationMappingTransformation><ssc:MapEntry source="a" target="b"/>'
     "</ssc:EnumerationMappingTransformation>", "Real", False),
    ('<ssc:LinearTransformation factor="2" offset="1"/>', "Integer", True),
])
def test_a_transformation_on_another_type_warns(tmp_path, inner, kind, applied):
    v = draw(2)
    source, target = ("Gain", "i0") if kind == "Real" else ("Count", "n")
    entries = (f'<ssm:ParameterMapping version="2.0"><ssm:MappingEntry source="{source}" '
               f'target="{target}">{inner}</ssm:MappingEntry></ssm:ParameterMapping>')
    path = write(tmp_path, v, entries=entries)
    with pytest.warns(SchemaWarning, match=rf"applies to \w+ parameters, and '{source}'"):
        bound = read_system(path).component("motor").parameters
    value = v[source]
    assert bound == {target: 2 * value + 1 if applied else value}
    with pytest.raises(ScenarioError, match="applies to"):
        read_system(path, strict=True)


@pytest.mark.parametrize("attribute, match", [
    ('type="text/csv"', r"parameter mapping of type 'text/csv' is not supported"),
    ('sourceBase="component"', r"the parameter mapping "
     r"'resources/motor\.ssm' is not in the archive \S+motor\.fmu"),
])
def test_mapping_errors_are_one_line(tmp_path, attribute, match):
    path = write(tmp_path, draw(0), placement="ssm")
    path.write_text(path.read_text().replace('<ssd:ParameterMapping source=',
                                             f"<ssd:ParameterMapping {attribute} source="))
    with pytest.raises(ScenarioError, match=rf"s\.ssd:2: {match}") as error:
        read_system(path)
    assert "\n" not in str(error.value)


def test_a_mapping_that_is_not_one(tmp_path):
    path = write(tmp_path, draw(0), placement="ssm")
    (tmp_path / "resources" / "motor.ssm").write_text(
        (tmp_path / "resources" / "motor.ssv").read_text())
    with pytest.raises(ScenarioError, match=r"motor\.ssm:2: the root element is "
                                            r"<ssv:ParameterSet>, not <ssm:ParameterMapping>"):
        read_system(path)


def into_the_fmu(tmp_path, *names):
    """Move ``resources/<name>`` into the FMU archive, at the same path."""
    with zipfile.ZipFile(tmp_path / "resources" / "motor.fmu", "a") as archive:
        for name in names:
            archive.write(tmp_path / "resources" / name, f"resources/{name}")
            (tmp_path / "resources" / name).unlink()


@pytest.mark.parametrize("packed", [False, True])
def test_parameter_files_inside_the_component(tmp_path, packed):
    """``sourceBase="component"``: the SSV and SSM are resolved inside the FMU."""
    v = draw(4)
    path = write(tmp_path, v, placement="ssm")
    path.write_text(path.read_text().replace('source="resources/motor.ss',
                                             'sourceBase="component" source="resources/motor.ss'))
    into_the_fmu(tmp_path, "motor.ssv", "motor.ssm")
    if packed:
        archive = tmp_path / "s.ssp"
        with zipfile.ZipFile(archive, "w") as zipped:
            zipped.write(path, "SystemStructure.ssd")
            zipped.write(tmp_path / "resources" / "motor.fmu", "resources/motor.fmu")
        path = archive
    bound = read_quiet(path, unpack_dir=tmp_path / "out").component("motor").parameters
    want = expected(v, True)
    assert bound == {k: pytest.approx(x, rel=1e-14, abs=1e-15) for k, x in want.items()}


@pytest.mark.parametrize("change, match", [
    (('<ssd:ParameterBinding sourceBase="component" source="resources/motor.ssv"',
      '<ssd:ParameterBinding sourceBase="component" source="../motor.ssv"'),
     r"source '\.\./motor\.ssv' points outside the archive \S+motor\.fmu"),
    (('name="motor" source="resources/motor.fmu"', 'name="motor" source="gpi-cosim:'
      'DCMotorElectrics"'), r"names a file inside the built-in plant of 'motor', which has "
                            r"none"),
])
def test_parameter_files_inside_the_component_refused(tmp_path, change, match):
    path = write(tmp_path, draw(0), placement="ssm")
    path.write_text(path.read_text().replace('source="resources/motor.ss',
                                             'sourceBase="component" source="resources/motor.ss'
                                             ).replace(*change))
    into_the_fmu(tmp_path, "motor.ssv", "motor.ssm")
    with pytest.raises(ScenarioError, match=match) as error:
        read_system(path)
    assert "\n" not in str(error.value)


def test_a_system_binding_has_no_component_to_look_in(tmp_path):
    path = write(tmp_path, draw(0), level="system")
    path.write_text(path.read_text().replace('<ssd:ParameterBinding source=',
                                             '<ssd:ParameterBinding sourceBase="component" '
                                             "source="))
    with pytest.raises(ScenarioError, match=r"s\.ssd:2: sourceBase=\"component\" names a file "
                                            r"inside a system, which has none"):
        read_system(path)
