"""FMUs that break the FMI standard, yet can be read: one warning line, or refused with
``--strict``, wherever gpi-cosim reads them (alone, as a system's component from an SSD,
an SSP or inline TOML, in a run, in ``check``).

Each case takes a built FMU (DCMotorElectrics, FMI 2 and 3) and rewrites its
modelDescription.xml with one violation that fmpy's strict reader (``validate=True``)
rejects and its lenient one reads: a rule of fmpy's validation or of the FMI XSD.
Violations that stop the reading (malformed XML, an undefined declared type) and two
variables of one name stay errors.
"""

from __future__ import annotations

import itertools
import re
import shutil
import warnings
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from third_party_fmus import rewrite_zip

from gpi_cosim.cli import main
from gpi_cosim.errors import FmuError
from gpi_cosim.fmi.build import fmu_path
from gpi_cosim.fmi.description import ModelDescriptionWarning, read_description


def _edit_variable(name: str, edit):
    """A rewrite of the XML element of variable ``name`` (FMI 2 or 3) by ``edit``."""
    pattern = re.compile(rf'<ScalarVariable name="{re.escape(name)}".*?</ScalarVariable>'
                         rf'|<Float64 name="{re.escape(name)}"[^>]*/>', re.S)

    def rewrite(xml: str, version: int) -> str:
        found = pattern.search(xml)
        assert found, name
        return xml[:found.start()] + edit(found.group(0)) + xml[found.end():]
    return rewrite


def _continuous_enumeration(xml: str, version: int) -> str:
    """The issue's case: an Enumeration variable of variability "continuous"."""
    if version == 2:
        types = ('<TypeDefinitions><SimpleType name="Mode"><Enumeration>'
                 '<Item name="run" value="1"/></Enumeration></SimpleType></TypeDefinitions>')
        variable = ('<ScalarVariable name="mode" valueReference="99" causality="local" '
                    'variability="continuous"><Enumeration declaredType="Mode"/>'
                    '</ScalarVariable>')
    else:
        types = ('<TypeDefinitions><EnumerationType name="Mode"><Item name="run" value="1"/>'
                 '</EnumerationType></TypeDefinitions>')
        variable = ('<Enumeration name="mode" valueReference="99" declaredType="Mode" '
                    'causality="local" variability="continuous"/>')
    return xml.replace("</UnitDefinitions>", "</UnitDefinitions>" + types) \
              .replace("</ModelVariables>", variable + "</ModelVariables>")


#: name -> (rewrite(xml, fmi_version) -> xml, the rule as the message names it)
READABLE = {
    "continuous enumeration": (_continuous_enumeration,
                               r'"mode".*Enumeration.*variability != "continuous"'),
    "undefined unit": (_edit_variable("i0", lambda e: e.replace('unit="A"', 'unit="ampere"')),
                       r'unit "ampere" of variable "i0".*not defined'),
    "input without start": (_edit_variable("w", lambda e: e.replace(' start="0.0"', "")),
                            r'"w".*has no start value'),
    "unknown attribute (XSD)": (
        lambda xml, v: xml.replace("<fmiModelDescription", '<fmiModelDescription colour="red"',
                                   1), r"attribute 'colour'.*not allowed"),
    "illegal initial": (_edit_variable("i0", lambda e: e.replace('initial="exact"',
                                                                 'initial="approx"')),
                        r'causality="parameter" and variability="fixed" in variable "i0"'),
    "calculated with a start": (_edit_variable("tau", lambda e: e.replace(
        'unit="N.m"', 'unit="N.m" start="0.0"')), r'"tau".*initial="calculated".*start value'),
    "undefined display unit": (_edit_variable("w", lambda e: e.replace(
        'unit="rad/s"', 'unit="rad/s" displayUnit="furlong/fortnight"')),
        r'display unit "furlong/fortnight"'),
    # Dymola-style: the unit given as a displayUnit alone; fmpy's check fails on the unit
    # None, which the message must not quote
    "display unit without a unit": (_edit_variable("w", lambda e: e.replace(
        'unit="rad/s"', 'displayUnit="rpm"')),
        r'variable "w" \(line \d+\) declares displayUnit "rpm" but no unit, so its value is '
        r"read as SI"),
}
#: name -> (rewrite, what the error says): these stop the FMU from being read.
UNREADABLE = {
    "malformed XML": (lambda xml, v: xml[: len(xml) // 2], r"invalid modelDescription\.xml"),
    "undefined declared type": (
        _edit_variable("i0", lambda e: e.replace('unit="A"', 'declaredType="Nothing" unit="A"')),
        r'invalid modelDescription\.xml \(Variable "i0".*declaredType="Nothing"'),
    "two variables of one name": (_edit_variable("i0", lambda e: e.replace('name="i0"',
                                                                           'name="L"')),
                                  r"names two variables 'L'.*ambiguous"),
    # named by what the file gets wrong, not by the exception inside fmpy's reader
    "an output naming no variable": (
        lambda xml, v: xml.replace('<Unknown index="2"', '<Unknown index="99"', 1) if v == 2
        else xml.replace('<Output valueReference="1"', '<Output valueReference="77"', 1),
        r"invalid modelDescription\.xml \((an index \(a ModelStructure index|it refers to "
        r"77, which it does not define)"),
}
VERSIONS = (2, 3)


def _broken(folder: Path, case: str, version: int, name: str = "motor.fmu") -> Path:
    """DCMotorElectrics (FMI ``version``) with the violation ``case``, as ``folder/name``."""
    rewrite = {**READABLE, **UNREADABLE}[case][0]
    source = fmu_path("DCMotorElectrics", version)
    with zipfile.ZipFile(source) as archive:
        xml = archive.read("modelDescription.xml").decode()
    folder.mkdir(parents=True, exist_ok=True)
    return rewrite_zip(source, folder / name,
                       replace={"modelDescription.xml": rewrite(xml, version).encode()})


def _lines(text: str, kind: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith(f"gpi-cosim: {kind}:")]


@pytest.mark.parametrize(("case", "version"), list(itertools.product(READABLE, VERSIONS)))
def test_a_violation_fmpy_rejects_is_read_with_one_warning_or_refused_if_strict(
        tmp_path, case, version):
    path = _broken(tmp_path, case, version)
    rule = READABLE[case][1]
    with pytest.raises(Exception):  # noqa: B017 - the premise: fmpy's strict reader refuses
        fmpy.read_model_description(str(path), validate=True)
    lenient = fmpy.read_model_description(str(path), validate=False)
    with pytest.warns(ModelDescriptionWarning) as said:
        description = read_description(path)
    assert len(said) == 1
    message = str(said[0].message)
    assert "\n" not in message and message.startswith(f"{path}: ")
    assert f"breaks the FMI {version}.0 standard" in message and re.search(rule, message)
    assert [v.name for v in description.modelVariables] == \
        [v.name for v in lenient.modelVariables]
    with pytest.raises(FmuError, match=rule) as refused:
        read_description(path, strict=True)
    assert str(refused.value).startswith(f"{path}: ") and "\n" not in str(refused.value)


@pytest.mark.parametrize(("case", "version"), list(itertools.product(READABLE, VERSIONS)))
def test_inspect_reads_a_nonconformant_fmu_and_strict_refuses_it(tmp_path, capsys, case,
                                                                 version):
    path = _broken(tmp_path, case, version)
    assert main(["inspect", str(path)]) == 0
    out, err = capsys.readouterr()
    assert f"FMI version      {version}.0" in out and "U" in out
    warned = _lines(err, "warning")
    assert len(warned) == 1 and str(path) in warned[0]
    assert re.search(READABLE[case][1], warned[0])
    assert main(["inspect", str(path), "--strict"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1
    assert str(path) in err and re.search(READABLE[case][1], err)


@pytest.mark.parametrize(("case", "version"), list(itertools.product(UNREADABLE, VERSIONS)))
def test_a_violation_that_stops_the_reading_is_an_error_strict_or_not(tmp_path, capsys, case,
                                                                      version):
    path = _broken(tmp_path, case, version)
    for strict in ([], ["--strict"]):
        assert main(["inspect", str(path), *strict]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0] and re.search(UNREADABLE[case][1], err[0])


# --- a system whose component breaks the standard -----------------------------------------

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="bench"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">
  <ssd:System name="bench">
    <ssd:Elements>
      <ssd:Component name="motor" source="resources/motor.fmu">
        <ssd:Connectors>
          <ssd:Connector name="U" kind="input"><ssc:Real unit="V"/></ssd:Connector>
          <ssd:Connector name="w" kind="input"><ssc:Real unit="rad/s"/></ssd:Connector>
          <ssd:Connector name="tau" kind="output"><ssc:Real unit="N.m"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="arm" source="resources/arm.fmu">
        <ssd:Connectors>
          <ssd:Connector name="T" kind="input"><ssc:Real unit="N.m"/></ssd:Connector>
          <ssd:Connector name="omega" kind="output"><ssc:Real unit="rad/s"/></ssd:Connector>
          <ssd:Connector name="theta" kind="output"><ssc:Real unit="rad"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="arm" startConnector="omega" endElement="motor"
                      endConnector="w"/>
      <ssd:Connection startElement="motor" startConnector="tau" endElement="arm"
                      endConnector="T"/>
    </ssd:Connections>
  </ssd:System>
</ssd:SystemStructureDescription>
"""

LOOP = """
input = "motor.U"
output = "arm.theta"
[plant.parameters]
"arm.theta0" = 3.141592653589793
[reference]
initial = 3.141592653589793
final = 2.6
t_start = 0.05
t_end = 0.25
[controller]
sample_period = 1e-3
torque_limit = 12.0
[controller.model]
kind = "dc_motor"
J = 0.0
R = 1.0
L = 0.04
k = 0.5
m = 0.5
l = 0.4
g = 9.8
[simulation]
stop_time = 0.3
settle_tolerance = 1.0  # rad: the trace is compared, not judged (0.3 s ends mid-maneuver)
"""


def _system(folder: Path, motor: Path, version: int, form: str) -> tuple[Path, Path]:
    """``(what inspect reads, a scenario running it)``: the motor + arm system as an
    ``.ssd`` with resources, an ``.ssp`` archive, or inline TOML."""
    arm = fmu_path("SingleLinkManipulator", version)
    resources = folder / "resources"
    resources.mkdir(parents=True, exist_ok=True)
    if motor != resources / "motor.fmu":
        shutil.copy(motor, resources / "motor.fmu")
    shutil.copy(arm, resources / "arm.fmu")
    if form == "toml":
        plant = ('[[plant.components]]\nname = "motor"\nfmu = "resources/motor.fmu"\n'
                 '[[plant.components]]\nname = "arm"\nfmu = "resources/arm.fmu"\n'
                 '[[plant.connections]]\nfrom = "arm.omega"\nto = "motor.w"\n'
                 '[[plant.connections]]\nfrom = "motor.tau"\nto = "arm.T"\n')
        system = folder / "loop.toml"
        system.write_text("[plant]\n" + LOOP.replace("[plant.parameters]",
                                                      plant + "[plant.parameters]"))
        return system, system
    ssd = folder / "bench.ssd"
    ssd.write_text(SSD)
    system = ssd
    if form == "ssp":
        system = folder / "bench.ssp"
        with zipfile.ZipFile(system, "w") as archive:
            archive.writestr("SystemStructure.ssd", SSD)
            for name in ("motor.fmu", "arm.fmu"):
                archive.write(resources / name, f"resources/{name}")
    scenario = folder / "loop.toml"
    scenario.write_text(f'[plant]\nsystem = "{system.name}"\n{LOOP}')
    return system, scenario


FORMS = ("ssd", "ssp", "toml")
#: Every readable violation, in each form, FMI 2 and 3 in turn.
SYSTEM_CASES = [(case, form, VERSIONS[i % 2])
                for i, (case, form) in enumerate(itertools.product(READABLE, FORMS))]


@pytest.mark.parametrize(("case", "form", "version"), SYSTEM_CASES)
def test_inspect_reads_a_system_whose_fmu_breaks_the_standard(tmp_path, capsys, case, form,
                                                              version):
    motor = _broken(tmp_path / "resources", case, version)
    system, _ = _system(tmp_path, motor, version, form)
    assert main(["inspect", str(system)]) == 0
    out, err = capsys.readouterr()
    assert f"motor  motor.fmu  FMI {version}.0" in out and "arm.T" in out
    warned = _lines(err, "warning")
    assert len(warned) == 1 and "motor.fmu: modelDescription.xml breaks" in warned[0]
    assert re.search(READABLE[case][1], warned[0])
    assert main(["inspect", str(system), "--strict"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1
    assert "motor.fmu" in err and re.search(READABLE[case][1], err)


@pytest.mark.parametrize(("case", "form", "version", "interface"), [
    ("continuous enumeration", "ssd", 2, "cs"), ("continuous enumeration", "toml", 3, "me"),
    ("unknown attribute (XSD)", "ssp", 3, "cs"), ("input without start", "toml", 2, "me")])
def test_a_run_on_a_nonconformant_component_is_the_conformant_run_and_strict_refuses_it(
        tmp_path, capsys, case, form, version, interface):
    """The violation changes nothing the loop uses: the trace is the conformant system's,
    bit for bit; the run warns once; with --strict it is refused before anything is
    written."""
    import pandas as pd

    motors = {"conformant": fmu_path("DCMotorElectrics", version),
              "broken": _broken(tmp_path / "broken" / "resources", case, version)}
    traces = {}
    for label, motor in motors.items():
        folder = tmp_path / label
        _, scenario = _system(folder, motor, version, form)
        scenario.write_text(scenario.read_text().replace(
            "[plant]\n", f'[plant]\ninterface = "{interface}"\nfmi_version = {version}\n', 1))
        assert main(["run", str(scenario), "--out", str(folder / "out")]) == 0
        warned = _lines(capsys.readouterr().err, "warning")
        assert len(warned) == (label == "broken"), warned
        traces[label] = pd.read_csv(folder / "out" / "trace.csv")
    assert re.search(READABLE[case][1], warned[0])
    assert np.array_equal(traces["conformant"]["output"], traces["broken"]["output"])
    assert np.ptp(traces["broken"]["output"]) > 0.1  # the loop moved the link
    assert main(["run", str(scenario), "--out", str(tmp_path / "strict"), "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "motor.fmu" in err[0] and re.search(READABLE[case][1], err[0])
    assert not (tmp_path / "strict").exists()


def test_check_reports_the_violation_in_its_validation_row_and_strict_makes_it_unusable(
        tmp_path, capsys):
    path = _broken(tmp_path, "continuous enumeration", 3)
    assert main(["check", str(path)]) == 0
    out, err = capsys.readouterr()
    assert _lines(err, "warning") == []  # the report says it, once
    row = next(line for line in out.splitlines() if "validation" in line)
    assert "fail" in row and "Enumeration" in row and "gpi-cosim can still read it" in row
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModelDescriptionWarning)
        assert main(["check", str(path), "--strict"]) == 1
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if "validation" in line)
    assert "breaks the FMI 3.0 standard" in row and "NOT usable" in out


def test_an_fmi3_guid_is_its_instantiation_token_with_a_warning(tmp_path):
    """FMI 2.0's ``guid`` on an FMI 3.0 description (an exporter's slip) is the token the
    binary is instantiated with: a warning, and strict refuses it."""
    from gpi_cosim.fmi.plant import Plant

    source = fmu_path("DCMotorElectrics", 3)
    with zipfile.ZipFile(source) as archive:
        xml = archive.read("modelDescription.xml").decode()
    token = re.search(r'instantiationToken="([^"]*)"', xml).group(1)
    path = rewrite_zip(source, tmp_path / "guid.fmu", replace={
        "modelDescription.xml": xml.replace("instantiationToken=", "guid=").encode()})
    with pytest.warns(ModelDescriptionWarning) as said:
        description = read_description(path)
    assert description.guid == token
    assert any("its guid is used as the instantiationToken" in str(w.message) for w in said)
    with pytest.raises(FmuError, match="names its instantiationToken 'guid'"):
        read_description(path, strict=True)
    with pytest.warns(ModelDescriptionWarning):
        plant = Plant(path)  # instantiated with the token
    try:
        plant.start({}, 0.0, 1.0)
        assert plant.get(["U"]) == [0.0]
    finally:
        plant.close()


def test_check_survives_a_start_value_it_cannot_read(tmp_path, capsys):
    """A locale's decimal comma in a parameter's start ("1,0") is a validation problem,
    and the other checks run, with no traceback in the report."""
    path = _broken_with(tmp_path, 2, _edit_variable("R", lambda e: e.replace(
        'start="1.0"', 'start="1,0"')))
    main(["check", str(path)])
    out = capsys.readouterr().out
    assert "Traceback" not in out and "exited with status" not in out
    assert re.search(r"fail +validation .*'1,0'", out)
    assert re.search(r"(pass|fail) +parameters", out)


def _broken_with(folder: Path, version: int, rewrite) -> Path:
    source = fmu_path("DCMotorElectrics", version)
    with zipfile.ZipFile(source) as archive:
        xml = archive.read("modelDescription.xml").decode()
    return rewrite_zip(source, folder / "motor.fmu",
                       replace={"modelDescription.xml": rewrite(xml, version).encode()})


@pytest.mark.parametrize("version", VERSIONS)
def test_a_failed_instantiation_quotes_what_the_fmu_logged(tmp_path, version):
    """A description whose guid (instantiationToken) is not its binary's: fmpy says only
    "failed to instantiate"; the error adds the FMU's own message."""
    from gpi_cosim.fmi.plant import Plant

    attribute = "guid" if version == 2 else "instantiationToken"
    path = _broken_with(tmp_path, version, lambda xml, v: re.sub(
        rf'{attribute}="[^"]*"', f'{attribute}="{{00000000-1111-2222-3333-444444444444}}"',
        xml, count=1))
    with pytest.raises(FmuError) as failed:
        Plant(path)
    line = str(failed.value)
    assert "\n" not in line and line.startswith(f"{path}: instantiation failed")
    assert "{00000000-1111-2222-3333-444444444444}' does not match" in line


def test_check_names_the_variable_whose_display_unit_has_no_unit(tmp_path, capsys):
    path = _broken(tmp_path, "display unit without a unit", 2)
    assert main(["check", str(path)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if "validation" in line)
    assert re.search(READABLE["display unit without a unit"][1], row)
    assert "None" not in row


@pytest.mark.parametrize("binaries", [True, False])
@pytest.mark.parametrize(("version", "stated"), [(2, "2.0 "), (3, " 3.0")])
def test_an_fmi_version_with_spaces_is_read_with_a_warning_and_runs(tmp_path, version, stated,
                                                                   binaries):
    """fmpy takes ``"2.0 "`` for an unknown version; the standard's intent is plain. A
    source FMU builds too (fmpy's build reads the unpacked description again)."""
    from gpi_cosim.fmi.plant import Plant

    source = fmu_path("DCMotorElectrics", version)
    with zipfile.ZipFile(source) as archive:
        xml = archive.read("modelDescription.xml").decode()
    xml = xml.replace(f'fmiVersion="{version}.0"', f'fmiVersion="{stated}"', 1)
    path = rewrite_zip(source, tmp_path / "motor.fmu", replace={"modelDescription.xml":
                                                                 xml.encode()},
                       drop=() if binaries else ("binaries/",))
    with pytest.warns(ModelDescriptionWarning) as said:
        with Plant(path) as plant:
            plant.start({"U": 1.0})
            assert plant.description.fmiVersion == f"{version}.0"
    ours = [w for w in said if issubclass(w.category, ModelDescriptionWarning)]  # not the
    # build's (SourceBuilt, fmpy's temporary folder)
    assert len(ours) == 1 and f"fmiVersion {stated!r}" in str(ours[0].message), \
        [str(w.message) for w in said]
    with pytest.raises(FmuError, match=rf'fmiVersion {stated!r}.*write fmiVersion="{version}.0"'):
        read_description(path, strict=True)
