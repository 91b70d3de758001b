"""Variables that are not scalar Real/Float64: set by their own type's call, or refused.

FMI 2.0 numbers each type's value references apart, so an Integer parameter and a Real
output may share valueReference 1 (Dymola's exports do): a Float64 call on the Integer's
reference reads or sets the Real. The FMUs here are DegreePendulum (tests/fmus/) with
such variables added to its model description: its binary has Real (Float64) variables
only and says so when another type's call reaches it.
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest
from third_party_fmus import rewrite_zip, test_fmus  # noqa: F401 (fixture)

from gpi_cosim import load_scenario, simulate
from gpi_cosim.cli import main
from gpi_cosim.errors import FmuError, ScenarioError
from gpi_cosim.fmi.plant import Plant

#: FMI 2.0: an Integer and a Boolean parameter and a Boolean output, sharing the value
#: references of the Reals mass (4), length (5) and phi_deg (1).
FMI2_EXTRA = ('<ScalarVariable name="segments" valueReference="4" causality="parameter" '
              'variability="fixed" initial="exact"><Integer start="2"/></ScalarVariable>'
              '<ScalarVariable name="damped" valueReference="5" causality="parameter" '
              'variability="fixed" initial="exact"><Boolean start="false"/></ScalarVariable>'
              '<ScalarVariable name="at_rest" valueReference="1" causality="output" '
              'variability="discrete"><Boolean/></ScalarVariable>')
#: FMI 3.0: a Float32 output and a Float64 array parameter.
FMI3_EXTRA = ('<Float32 name="phi32" valueReference="41" causality="output" '
              'variability="continuous" initial="calculated"/>'
              '<Float64 name="gains" valueReference="42" causality="parameter" '
              'variability="tunable" start="1 2 3"><Dimension start="3"/></Float64>')


def _typed(test_fmus, folder, version: int):  # noqa: F811
    source = test_fmus["DegreePendulum"][version]
    with zipfile.ZipFile(source) as archive:
        xml = archive.read("modelDescription.xml").decode()
    xml = xml.replace("</ModelVariables>", (FMI2_EXTRA if version == 2 else FMI3_EXTRA)
                      + "</ModelVariables>")
    folder.mkdir(parents=True, exist_ok=True)
    return rewrite_zip(source, folder / f"typed{version}.fmu",
                       replace={"modelDescription.xml": xml.encode()})


def _scenario(fmu, **plant) -> dict:
    return {"plant": {"fmu": str(fmu), "input": "M_in", "output": "phi_deg", **plant},
            "reference": {"kind": "smooth_step", "initial": "pi", "final": "-pi/2",
                          "t_start": 0.1, "t_end": 0.3},
            "controller": {"kind": "gpi", "sample_period": 1e-3,
                           "model": {"kind": "single_link", "m": 0.5, "l": 0.4}},
            "simulation": {"stop_time": 0.4}}


def test_an_integer_or_boolean_start_value_goes_through_its_own_call(test_fmus, tmp_path,  # noqa: F811
                                                                     monkeypatch):
    calls = []
    with Plant(_typed(test_fmus, tmp_path, 2)) as plant:
        monkeypatch.setattr(plant.adapter.fmu, "setInteger",
                            lambda vr, values: calls.append(("Integer", vr, values)))
        monkeypatch.setattr(plant.adapter.fmu, "setBoolean",
                            lambda vr, values: calls.append(("Boolean", vr, values)))
        plant.start({"segments": 3, "damped": 1.0, "gravity": 9.81})
        # the Reals of the same value references keep their start values
        assert plant.get(["mass", "length", "gravity"]) == [0.5, 0.4, 9.81]
    assert sorted(calls) == [("Boolean", [5], [True]), ("Integer", [4], [3])]


def test_the_fmus_refusal_of_an_integer_is_one_line_naming_its_call(test_fmus, tmp_path):  # noqa: F811
    scenario = load_scenario(_scenario(_typed(test_fmus, tmp_path, 2),
                                       parameters={"segments": 3}))
    with pytest.raises(FmuError, match=r"fmi2SetInteger: unknown value reference 4") as said:
        simulate(scenario)
    assert "\n" not in str(said.value)


@pytest.mark.parametrize(("name", "value", "message"), [
    ("segments", 2.5, r"'segments' .* is an Integer variable, and 2\.5 is not a whole number"),
    ("damped", 2.0, r"'damped' .* is a Boolean, and 2\.0 is neither 0 nor 1"),
    # a C int: 2^31 would wrap to -2^31 in the FMU's call, silently
    ("segments", 2.0**31, r"'segments' .* is an Integer variable, and 2147483648\.0 is "
                          r"outside what it holds \[-2147483648, 2147483647\]"),
])
def test_a_value_its_type_cannot_hold_is_refused_at_its_key(test_fmus, tmp_path, name, value,  # noqa: F811
                                                           message):
    scenario = load_scenario(_scenario(_typed(test_fmus, tmp_path, 2),
                                       parameters={name: value}))
    with pytest.raises(FmuError, match=message) as said:
        simulate(scenario)
    assert said.value.key == f"plant.parameters.{name}"


def test_a_boolean_parameter_may_be_written_true(test_fmus, tmp_path, monkeypatch):  # noqa: F811
    """``damped = true`` in plant.parameters, as a Modelica user writes a Boolean, sets it
    (it was refused as not a number)."""
    scenario = load_scenario(_scenario(_typed(test_fmus, tmp_path, 2),
                                       parameters={"damped": True, "segments": 2}))
    assert scenario.plant.parameters == {"damped": 1.0, "segments": 2.0}
    calls = []
    with Plant(scenario.plant.fmu) as plant:
        monkeypatch.setattr(plant.adapter.fmu, "setBoolean",
                            lambda vr, values: calls.append((vr, values)))
        monkeypatch.setattr(plant.adapter.fmu, "setInteger", lambda vr, values: None)
        plant.start(scenario.plant.parameters)
    assert calls == [([5], [True])]


def test_a_reused_plant_checks_each_runs_value_of_an_integer(test_fmus, tmp_path,  # noqa: F811
                                                            monkeypatch):
    """A plant kept open across a sweep's runs looks each start value's type up once, and
    still checks every run's value of a non-Float64 one."""
    calls = []
    with Plant(_typed(test_fmus, tmp_path, 2)) as plant:
        monkeypatch.setattr(plant.adapter.fmu, "setInteger",
                            lambda vr, values: calls.append((vr, values)))
        plant.start({"segments": 3, "mass": 0.6})
        plant.start({"segments": 4, "mass": 0.7})
        assert plant.get(["mass"]) == [0.7]
        with pytest.raises(FmuError, match="not a whole number"):
            plant.start({"segments": 2.5, "mass": 0.5})
    assert calls == [([4], [3]), ([4], [4])]


@pytest.mark.parametrize(("version", "plant", "key", "kind"), [
    (2, {"record": ["at_rest"]}, "plant.record", "a Boolean variable"),
    (2, {"output": "at_rest"}, "plant.output", "a Boolean variable"),
    (3, {"velocity": "phi32"}, "plant.velocity", "a Float32 variable"),
])
def test_a_loop_signal_of_another_type_is_one_line_exit_2(test_fmus, tmp_path, capfd,  # noqa: F811
                                                          version, plant, key, kind):
    fmu = _typed(test_fmus, tmp_path, version)
    scenario = tmp_path / "scenario.toml"
    from paper import write_scenario

    write_scenario(tmp_path, _scenario(fmu, **plant), scenario.name)
    assert main(["run", str(scenario), "--out", str(tmp_path / "out"), "--no-plot"]) == 2
    lines = [line for line in capfd.readouterr().err.splitlines() if "error:" in line]
    assert len(lines) == 1 and key in lines[0] and kind in lines[0]
    assert "scalar Real (FMI 2.0) or Float64 (FMI 3.0)" in lines[0]
    assert not (tmp_path / "out").exists()


def test_an_array_parameter_is_refused_at_its_key(test_fmus, tmp_path):  # noqa: F811
    scenario = load_scenario(_scenario(_typed(test_fmus, tmp_path, 3), parameters={"gains": 2}))
    with pytest.raises(FmuError, match=r"'gains' is a Float64 array \(3 values\)") as said:
        simulate(scenario)
    assert said.value.key == "plant.parameters.gains"


def test_a_parameter_event_on_an_integer_is_refused(test_fmus, tmp_path):  # noqa: F811
    path = _typed(test_fmus, tmp_path, 2)
    with zipfile.ZipFile(path) as archive:
        xml = archive.read("modelDescription.xml").decode()
    xml = re.sub(r'(name="segments" valueReference="4" causality="parameter" )'
                 r'variability="fixed"', r'\1variability="tunable"', xml)
    path = rewrite_zip(path, tmp_path / "tunable.fmu", replace={"modelDescription.xml":
                                                                xml.encode()})
    data = {**_scenario(path), "events": [{"time": 0.2, "parameter": "segments", "value": 3}]}
    with pytest.raises(FmuError, match=r"'segments' is an Integer variable") as said:
        simulate(load_scenario(data))
    assert said.value.key == "events[0].parameter"


def test_a_system_connection_of_a_boolean_is_refused(test_fmus, tmp_path):  # noqa: F811
    fmu = _typed(test_fmus, tmp_path, 2)
    data = _scenario(fmu)
    data["plant"] = {"components": [{"name": "a", "fmu": str(fmu)},
                                    {"name": "b", "fmu": str(fmu)}],
                     "connections": [{"from": "a.at_rest", "to": "b.M_in"}],
                     "input": "a.M_in", "output": "a.phi_deg"}
    with pytest.raises(ScenarioError, match=r"connection of 'a\.at_rest': it is a Boolean "
                       r"variable; gpi-cosim passes scalar Real"):
        simulate(load_scenario(data))


def test_check_steps_an_fmu_with_a_float32_output_on_its_float64_ones(test_fmus, tmp_path,  # noqa: F811
                                                                       capfd):
    assert main(["check", str(_typed(test_fmus, tmp_path, 3))]) in (0, 1)
    rows = {line.split()[1]: line.split()[0] for line in capfd.readouterr().out.splitlines()
            if line.split()[:1] in (["pass"], ["fail"], ["skip"])}
    assert rows["step"] == "pass" and rows["reset"] == "pass"


SSD_BINDING = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="2.0" name="one"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssd:System name="SuT">
    <ssd:ParameterBindings><ssd:ParameterBinding prefix="p."><ssd:ParameterValues>
      <ssv:ParameterSet version="2.0" name="ps"><ssv:Parameters>
        <ssv:Parameter name="segments"><ssv:Real value="2.5"/></ssv:Parameter>
      </ssv:Parameters></ssv:ParameterSet>
    </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="p" source="resources/p.fmu" implementation="CoSimulation">
        <ssd:Connectors>
          <ssd:Connector name="M_in" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="phi_deg" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
</ssd:SystemStructureDescription>
"""


def test_an_ssd_binding_its_type_cannot_hold_is_refused_before_the_run_naming_it(
        test_fmus, tmp_path):  # noqa: F811
    """An SSV binding of 2.5 to an Integer is refused by the checks before any run, naming
    the SSD and the binding (it was refused at the run's start, as plant.start)."""
    _typed(test_fmus, tmp_path / "resources", 2).rename(tmp_path / "resources" / "p.fmu")
    said = _binding_refused(tmp_path, SSD_BINDING)
    assert (said.source, said.key) == (str(tmp_path / "one.ssd"),
                                       "the parameter binding of p.segments")
    assert "is an Integer variable, and 2.5 is not a whole number" in str(said)


def _binding_refused(folder, ssd: str) -> FmuError:
    """What the checks before any run raise for the system ``ssd`` of the FMU
    ``folder/resources/p.fmu``, written as ``folder/one.ssd``."""
    from gpi_cosim.sim.loop import check_perturbations, open_plant

    (folder / "one.ssd").write_text(ssd)
    data = _scenario(None)
    data["plant"] = {"system": str(folder / "one.ssd"), "input": "p.M_in",
                     "output": "p.phi_deg"}
    scenario = load_scenario(data)
    with open_plant(scenario) as plant, pytest.raises(FmuError) as said:
        check_perturbations(plant, scenario)
    return said.value


#: An Enumeration type of three items (values 1, 2, 5: 3 and 4 are none) and a parameter
#: of it, for FMI 2.0 (valueReference 7: Integer's numbering) and FMI 3.0.
MODE_TYPES = {2: '<TypeDefinitions><SimpleType name="Mode"><Enumeration>'
                 '<Item name="run" value="1"/><Item name="hold" value="2"/>'
                 '<Item name="off" value="5"/></Enumeration></SimpleType></TypeDefinitions>',
              3: '<TypeDefinitions><EnumerationType name="Mode"><Item name="run" value="1"/>'
                 '<Item name="hold" value="2"/><Item name="off" value="5"/>'
                 "</EnumerationType></TypeDefinitions>"}
MODE = {2: '<ScalarVariable name="mode" valueReference="7" causality="parameter" '
           'variability="fixed" initial="exact"><Enumeration declaredType="Mode" start="1"/>'
           "</ScalarVariable>",
        3: '<Enumeration name="mode" valueReference="43" causality="parameter" '
           'variability="fixed" declaredType="Mode" start="1"/>'}
MODE_ITEMS = "1 (run), 2 (hold), 5 (off)"


def _enumerated(test_fmus, folder, version: int):  # noqa: F811
    """DegreePendulum with the Enumeration parameter ``mode`` of :data:`MODE_TYPES`."""
    source = test_fmus["DegreePendulum"][version]
    with zipfile.ZipFile(source) as archive:
        xml = archive.read("modelDescription.xml").decode()
    xml = xml.replace("</UnitDefinitions>", "</UnitDefinitions>" + MODE_TYPES[version])
    xml = xml.replace("</ModelVariables>", MODE[version] + "</ModelVariables>")
    folder.mkdir(parents=True, exist_ok=True)
    return rewrite_zip(source, folder / f"modes{version}.fmu",
                       replace={"modelDescription.xml": xml.encode()})


@pytest.mark.parametrize("version", [2, 3])
def test_an_enumeration_value_none_of_its_items_is_refused_before_the_run(test_fmus, tmp_path,  # noqa: F811
                                                                         version):
    """3 lies inside the items' range (1 to 5) and is no item: refused by the checks
    before any run, in one line naming the key, the value and the items; 5 is set."""
    from gpi_cosim.sim.loop import check_perturbations, open_plant

    fmu = _enumerated(test_fmus, tmp_path, version)
    scenario = load_scenario(_scenario(fmu, parameters={"mode": 3}))
    with open_plant(scenario) as plant:
        with pytest.raises(FmuError) as said:
            check_perturbations(plant, scenario)
        with pytest.raises(FmuError, match="is none of its items"):
            plant.start({"mode": 3})  # the run's own start refuses it too
    assert said.value.key == "plant.parameters.mode"
    assert str(said.value) == (
        f"{scenario.source}: plant.parameters.mode: 'mode' of {fmu.name} is an Enumeration "
        f"variable of type 'Mode', and 3 is none of its items: {MODE_ITEMS}; give the value "
        "of one of them")
    scenario = load_scenario(_scenario(fmu, parameters={"mode": 5}))
    with open_plant(scenario) as plant:
        check_perturbations(plant, scenario)


def test_an_ssv_integer_none_of_an_enumerations_items_is_refused_naming_the_binding(
        test_fmus, tmp_path):  # noqa: F811
    _enumerated(test_fmus, tmp_path / "resources", 2).rename(tmp_path / "resources" / "p.fmu")
    said = _binding_refused(tmp_path, SSD_BINDING.replace(
        '<ssv:Parameter name="segments"><ssv:Real value="2.5"/>',
        '<ssv:Parameter name="mode"><ssv:Integer value="4"/>'))
    assert (said.source, said.key) == (str(tmp_path / "one.ssd"),
                                       "the parameter binding of p.mode")
    assert f"and 4 is none of its items: {MODE_ITEMS}" in str(said)
    assert "\n" not in str(said)


def test_an_enumeration_value_of_seven_digits_is_named_exactly():
    """The value is a whole number (checked before): the message writes all its digits,
    not ``1.23457e+06``, which would also be the name of the item 1234567."""
    from types import SimpleNamespace

    from gpi_cosim.fmi.roles import start_type

    items = [SimpleNamespace(name="fast", value="1234567")]
    variable = SimpleNamespace(type="Enumeration", dimensions=None,
                               declaredType=SimpleNamespace(name="Mode", items=items))
    plant = SimpleNamespace(path=Path("modes.fmu"))
    assert start_type(plant, variable, "mode", 1234567, "plant.parameters.mode") == \
        "Enumeration"
    with pytest.raises(FmuError, match=r"and 1234568 is none of its items: 1234567 \(fast\)"):
        start_type(plant, variable, "mode", 1234568.0, "plant.parameters.mode")
