"""Units of SSV bindings, against the unit the FMU declares for the variable: converted
within a quantity, refused across quantities, as connections are.

Generated over the parameters of a built-in plant (its model.toml's units, no build) and
of a stand-in FMU whose own UnitDefinitions have factors and offsets, each bound in every
unit of its quantity and refused in a unit of each other quantity.
"""

from __future__ import annotations

import math
import random
import warnings
from pathlib import Path

import pytest
from ssp_fmus import stub_fmu

from gpi_cosim.errors import ScenarioError
from gpi_cosim.system.ssp import read_system

NAMESPACES = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
              'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
              'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')
OHM = {"kg": 1, "m": 2, "s": -3, "A": -2}
HENRY = {"kg": 1, "m": 2, "s": -2, "A": -2}
TESLA_METRE = {"kg": 1, "m": 2, "s": -2, "A": -1}  # N.m/A, V.s/rad without the rad
#: Units the SSV defines: name -> (SI exponents, factor, offset), SI = factor · v + offset.
SSV_UNITS = {"mOhm": (OHM, 1e-3, 0.0), "kOhm": (OHM, 1e3, 0.0), "uH": (HENRY, 1e-6, 0.0),
             "mN.m/A": (TESLA_METRE, 1e-3, 0.0), "degC": ({"K": 1}, 1.0, 273.15),
             "degF": ({"K": 1}, 5 / 9, 273.15 - 32 * 5 / 9), "g": ({"kg": 1}, 1e-3, 0.0)}
#: Units known by name (gpi_cosim.fmi.units.UNITS) used here, with their factor to SI.
KNOWN = {"Ohm": (OHM, 1.0), "H": (HENRY, 1.0), "mH": (HENRY, 1e-3), "N.m/A": (TESLA_METRE, 1.0),
         "A": ({"A": 1}, 1.0), "mA": ({"A": 1}, 1e-3), "kg": ({"kg": 1}, 1.0),
         "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0), "rad": ({"rad": 1}, 1.0),
         "deg": ({"rad": 1}, math.pi / 180), "m": ({"m": 1}, 1.0), "s": ({"s": 1}, 1.0)}


def scale(unit: str) -> tuple[dict, float, float]:
    if unit in SSV_UNITS:
        return SSV_UNITS[unit]
    return KNOWN[unit][0], KNOWN[unit][1], 0.0


def same_quantity(exponents: dict) -> list[str]:
    return [u for u in [*SSV_UNITS, *KNOWN] if scale(u)[0] == exponents]


def other_quantities(exponents: dict) -> list[str]:
    """One unit of each other quantity."""
    seen, out = [], []
    for unit in [*KNOWN, *SSV_UNITS]:
        if scale(unit)[0] != exponents and scale(unit)[0] not in seen:
            seen.append(scale(unit)[0])
            out.append(unit)
    return out


def ssd(tmp_path, source: str, values) -> object:
    """An SSD binding ``values`` [(name, value, unit)] to one component of ``source``."""
    units = "".join(
        f'<ssc:Unit name="{n}"><ssc:BaseUnit '
        + "".join(f'{k}="{v}" ' for k, v in e.items()) + f'factor="{f!r}" offset="{o!r}"/>'
        "</ssc:Unit>" for n, (e, f, o) in SSV_UNITS.items())
    body = "".join(f'<ssv:Parameter name="{n}"><ssv:Real value="{v!r}" unit="{u}"/>'
                   "</ssv:Parameter>" for n, v, u in values)
    (tmp_path / "p.ssv").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<ssv:ParameterSet {NAMESPACES} version="2.0" name="p"><ssv:Parameters>{body}'
        f"</ssv:Parameters><ssv:Units>{units}</ssv:Units></ssv:ParameterSet>\n")
    path = tmp_path / "s.ssd"
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<ssd:SystemStructureDescription {NAMESPACES} version="2.0" name="s">'
        f'<ssd:System name="top"><ssd:Elements><ssd:Component name="c" source="{source}">'
        '<ssd:ParameterBindings><ssd:ParameterBinding source="p.ssv"/></ssd:ParameterBindings>'
        "</ssd:Component></ssd:Elements></ssd:System></ssd:SystemStructureDescription>\n")
    return path


def bind(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return read_system(path).component("c").parameters


#: DCMotorElectrics' parameters and the unit its model.toml declares.
BUILT_IN = {"R": "Ohm", "L": "H", "k": "N.m/A", "i0": "A"}


@pytest.mark.parametrize("variable", sorted(BUILT_IN))
def test_built_in_plant_bindings_convert_within_a_quantity(tmp_path, variable):
    declared = scale(BUILT_IN[variable])
    rng = random.Random(variable)
    for unit in same_quantity(declared[0]):
        value = rng.uniform(-10, 10)
        (bound,) = bind(ssd(tmp_path, "gpi-cosim:DCMotorElectrics",
                            [(variable, value, unit)])).values()
        _, f, o = scale(unit)
        assert bound == pytest.approx((f * value + o - declared[2]) / declared[1], rel=1e-14)


@pytest.mark.parametrize("variable", sorted(BUILT_IN))
def test_built_in_plant_bindings_across_quantities_are_refused(tmp_path, variable):
    declared = BUILT_IN[variable]
    for unit in other_quantities(scale(declared)[0]):
        path = ssd(tmp_path, "gpi-cosim:DCMotorElectrics", [(variable, 1.0, unit)])
        with pytest.raises(ScenarioError) as error:
            read_system(path)
        message = str(error.value)
        assert "\n" not in message
        assert f"p.ssv:2: parameter '{variable}' of c.{variable} (built-in plant " \
               f"DCMotorElectrics): unit '{unit}'" in message
        assert f"cannot be converted to '{declared}'" in message


#: A stand-in FMU's own units: name -> (exponents, factor, offset).
FMU_UNITS = {"mOhm": (OHM, 1e-3, 0.0), "degC": ({"K": 1}, 1.0, 273.15),
             "mH": (HENRY, 1e-3, 0.0)}
FMU = (("R", "parameter", "Real", "mOhm"), ("T", "parameter", "Real", "degC"),
       ("L", "parameter", "Real", "mH"), ("x", "parameter", "Real", None))


@pytest.mark.parametrize("variable", ["R", "T", "L"])
def test_fmu_unit_definitions_with_factors_and_offsets(tmp_path, variable):
    stub_fmu(tmp_path / "c.fmu", FMU, FMU_UNITS)
    target = dict((n, u) for n, _, _, u in FMU)[variable]
    _, ft, ot = FMU_UNITS[target]
    rng = random.Random(variable)
    for unit in same_quantity(FMU_UNITS[target][0]):
        value = rng.uniform(-300, 300)
        (bound,) = bind(ssd(tmp_path, "c.fmu", [(variable, value, unit)])).values()
        _, f, o = scale(unit)
        assert bound == pytest.approx((f * value + o - ot) / ft, rel=1e-13), unit
    for unit in other_quantities(FMU_UNITS[target][0]):
        with pytest.raises(ScenarioError, match=rf"unit '{unit}' .* cannot be converted to "
                                                rf"'{target}'"):
            read_system(ssd(tmp_path, "c.fmu", [(variable, 1.0, unit)]))


def test_the_issue_example_kg_on_an_ohm_parameter(tmp_path):
    stub_fmu(tmp_path / "c.fmu", (("R", "parameter", "Real", "Ohm"),))
    with pytest.raises(ScenarioError, match=r"p\.ssv:2: parameter 'R' of c\.R \(\S+c\.fmu\): "
                                            r"unit 'kg' \(kg\^1\) cannot be converted to "
                                            r"'Ohm' \(kg\^1\.m\^2\.s\^-3\.A\^-2\)"):
        read_system(ssd(tmp_path, "c.fmu", [("R", 1.0, "kg")]))


def test_a_variable_without_a_unit_takes_the_value_in_si(tmp_path):
    stub_fmu(tmp_path / "c.fmu", FMU, FMU_UNITS)
    assert bind(ssd(tmp_path, "c.fmu", [("x", 250.0, "g")])) == {"x": pytest.approx(0.25)}


MOTOR_ARM = Path(__file__).resolve().parents[1] / "scenarios" / "motor_arm.ssd"
OMEGA = '<ssd:Connector name="omega" kind="output"><ssc:Real unit="rad/s"/>'


def motor_arm_variant(tmp_path, unit: str, definition: str = "") -> Path:
    """scenarios/motor_arm.ssd with the arm's ``omega`` connector declared in ``unit``
    (``definition``: an ``ssc:Unit`` added to the file's ``ssd:Units``); its FMU, the
    built-in SingleLinkManipulator, declares omega in rad/s."""
    text = MOTOR_ARM.read_text()
    assert OMEGA in text
    text = text.replace(OMEGA, OMEGA.replace('"rad/s"', f'"{unit}"'))
    if definition:  # after the top system, as the schema orders it
        assert "<ssd:Units>" not in text
        head, _, tail = text.rpartition("</ssd:System>")
        text = f"{head}</ssd:System>\n  <ssd:Units>{definition}</ssd:Units>{tail}"
    path = tmp_path / f"variant_{len(list(tmp_path.iterdir()))}.ssd"
    path.write_text(text)
    return path


def connections(system) -> dict:
    return {(c.source, c.target): (c.factor, c.offset) for c in system.connections}


#: rad/s per unit of each connector unit tried below
RAD_PER_S = {"rpm": 2 * math.pi / 60, "deg/s": math.pi / 180}


@pytest.mark.parametrize("unit, definition", [
    ("rpm", '<ssc:Unit name="rpm"><ssc:BaseUnit rad="1" s="-1" '
            'factor="0.10471975511965977"/></ssc:Unit>'),
    ("rpm", ""),           # not defined in the file: the common rpm
    ("deg/s", ""),
])
def test_a_connector_unit_that_contradicts_its_fmu_is_a_one_line_warning(tmp_path, unit,
                                                                         definition):
    """A component's connector declaring another unit than its FMU declares for the
    variable is a one-line warning (an error with strict); the connection converts from
    the connector's unit, as SSP reads it (the unit of the entity)."""
    expected = connections(read_system(MOTOR_ARM, strict=True))
    path = motor_arm_variant(tmp_path, unit, definition)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        system = read_system(path, strict=False)
    lines = [str(w.message) for w in caught if "arm.omega" in str(w.message)]
    assert len(lines) == 1 and "\n" not in lines[0], [str(w.message) for w in caught]
    assert f"declares unit {unit!r}, but the FMU of component 'arm'" in lines[0]
    assert "declares 'rad/s'" in lines[0]
    factor, offset = expected.pop(("arm.omega", "motor.w"))
    assert connections(system).pop(("arm.omega", "motor.w")) == pytest.approx(
        (factor * RAD_PER_S[unit], offset), rel=1e-15)
    assert {k: v for k, v in connections(system).items() if k != ("arm.omega", "motor.w")} \
        == expected
    with pytest.raises(ScenarioError, match="declare the FMU's unit on the connector"):
        read_system(path, strict=True)


def test_another_name_of_the_fmus_unit_is_no_contradiction(tmp_path):
    path = motor_arm_variant(tmp_path, "radps", '<ssc:Unit name="radps"><ssc:BaseUnit '
                                                'rad="1" s="-1"/></ssc:Unit>')
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        system = read_system(path, strict=True)
    assert connections(system) == connections(read_system(MOTOR_ARM, strict=True))


@pytest.mark.parametrize(("connection", "transformation", "key"), [
    ('<ssd:Connection startElement="arm" startConnector="theta" endConnector="theta"/>',
     '<ssd:Connection startElement="arm" startConnector="theta" endConnector="theta">'
     '<ssc:LinearTransformation factor="1" offset="0.1"/></ssd:Connection>', "plant.output"),
    ('<ssd:Connection startConnector="U" endElement="motor" endConnector="U"/>',
     '<ssd:Connection startConnector="U" endElement="motor" endConnector="U">'
     '<ssc:LinearTransformation factor="0.5"/></ssd:Connection>', "plant.input"),
])
def test_a_transformation_between_a_loop_connector_and_its_variable_is_refused(
        tmp_path, connection, transformation, key):
    """The loop reads and writes the component variable a system connector resolves to;
    a LinearTransformation on that connection would be silently lost (a sensor's 0.1 rad
    bias, a gear of 0.5): one line naming the key, the connector and the fix."""
    from gpi_cosim import load_scenario, simulate
    from gpi_cosim.errors import ScenarioError

    scenarios = Path(__file__).resolve().parents[1] / "scenarios"
    ssd = (scenarios / "motor_arm.ssd").read_text()
    assert connection in ssd
    (tmp_path / "motor_arm.ssd").write_text(ssd.replace(connection, transformation))
    toml = (scenarios / "motor_arm_ssp.toml").read_text()
    (tmp_path / "s.toml").write_text(toml)
    with pytest.raises(ScenarioError) as raised:
        simulate(load_scenario(tmp_path / "s.toml"))
    assert raised.value.key == key, str(raised.value)
    assert "has a LinearTransformation, which gpi-cosim does not apply" in str(raised.value)
