"""The SSP 1.0/2.0 reader (gpi_cosim.system.ssp): hand-written SSDs and SSVs in tmp_path.

The FMUs are stand-ins (tests/ssp_fmus.py): a model description and no binary, which is
all the reader opens (for the units of bindings).
"""

from __future__ import annotations

import math
import warnings
import zipfile
from dataclasses import replace
from pathlib import Path

import pytest
import ssp_fmus
from ssp_fmus import stub_fmu
from third_party_fmus import mark_compressed

from gpi_cosim.errors import ConformanceWarning, ScenarioError
from gpi_cosim.system.ssp import SchemaWarning, read_system

HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssd:SystemStructureDescription '
        'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
        'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
        'version="{version}" name="{name}">\n')
SSV = ('<?xml version="1.0" encoding="UTF-8"?>\n'
       '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
       'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="2.0" name="arm">\n'
       '<ssv:Parameters>\n'
       '<ssv:Parameter name="m"><ssv:Real value="1200" unit="g"/></ssv:Parameter>\n'
       '<ssv:Parameter name="phi0"><ssv:Real value="90" unit="deg"/></ssv:Parameter>\n'
       '<ssv:Parameter name="n"><ssv:Integer value="3"/></ssv:Parameter>\n'
       '<ssv:Parameter name="on"><ssv:Boolean value="true"/></ssv:Parameter>\n'
       '</ssv:Parameters>\n'
       '<ssv:Units><ssc:Unit name="g"><ssc:BaseUnit kg="1" factor="0.001"/></ssc:Unit>'
       '</ssv:Units>\n'
       '</ssv:ParameterSet>\n')


def connector(name, kind, unit=None):
    typed = f'<ssc:Real unit="{unit}"/>' if unit else "<ssc:Real/>"
    return f'<ssd:Connector name="{name}" kind="{kind}">{typed}</ssd:Connector>\n'


def connection(start, end, inner=""):
    def ends(side, value):
        element, _, name = value.rpartition(".")
        at = f' {side}Element="{element}"' if element else ""
        return f'{at} {side}Connector="{name}"'
    return f"<ssd:Connection{ends('start', start)}{ends('end', end)}>{inner}</ssd:Connection>\n"


def inline_set(*parameters):
    body = "".join(f'<ssv:Parameter name="{n}"><ssv:Real value="{v}"'
                   + (f' unit="{u}"' if u else "") + "/></ssv:Parameter>"
                   for n, v, u in parameters)
    return ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
            '<ssv:ParameterSet version="2.0" name="p"><ssv:Parameters>'
            f"{body}</ssv:Parameters></ssv:ParameterSet>"
            "</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>\n")


MOTOR = ('<ssd:Component name="motor" source="resources/motor.fmu" '
         'implementation="ModelExchange">\n<ssd:Connectors>\n'
         + connector("U", "input", "V") + connector("w", "input", "rad/s")
         + connector("tau", "output", "N.m") + connector("L", "parameter", "H")
         + "</ssd:Connectors>\n"
         + inline_set(("R", 2.0, "Ohm"), ("L", 1.5, "mH"), ("k", 0.1, ""))
         + "</ssd:Component>\n")
ARM = ('<ssd:Component name="arm" source="resources/arm.fmu" implementation="CoSimulation">\n'
       "<ssd:Connectors>\n" + connector("tau", "input", "N.m")
       + connector("omega", "output", "rpm") + connector("phi", "output", "rad")
       + "</ssd:Connectors>\n</ssd:Component>\n")
SUT = ('<ssd:System name="SuT">\n<ssd:Connectors>\n' + connector("U", "input", "V")
       + connector("phi", "output", "rad") + "</ssd:Connectors>\n"
       '<ssd:ParameterBindings><ssd:ParameterBinding source="resources/arm.ssv" prefix="arm."/>'
       "</ssd:ParameterBindings>\n"
       "<ssd:Elements>\n" + MOTOR + ARM + "</ssd:Elements>\n<ssd:Connections>\n"
       + connection("U", "motor.U") + connection("arm.omega", "motor.w")
       + connection("motor.tau", "arm.tau",
                    '<ssc:LinearTransformation factor="0.5" offset="0.1"/>')
       + connection("arm.phi", "phi") + "</ssd:Connections>\n</ssd:System>\n")
TOP = ('<ssd:System name="Top">\n<ssd:Connectors>\n' + connector("U", "input", "V")
       + connector("phi_deg", "output", "deg") + "</ssd:Connectors>\n"
       + inline_set(("SuT.motor.R", 3.0, "Ohm"), ("SuT.arm.lever", 250, "mm"))
       + "<ssd:Elements>\n" + SUT + "</ssd:Elements>\n<ssd:Connections>\n"
       + connection("U", "SuT.U")
       + connection("phi_deg", "SuT.phi")  # declared end -> start, and outward
       + "</ssd:Connections>\n</ssd:System>\n")
TAIL = ('<ssd:Units><ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>'
        "</ssd:Units>\n"
        '<ssd:DefaultExperiment startTime="0.5" stopTime="3">'
        '<ssd:Annotations><ssc:Annotation type="x.y"/></ssd:Annotations>'
        "</ssd:DefaultExperiment>\n</ssd:SystemStructureDescription>\n")


def write(folder: Path, system: str = TOP, version: str = "2.0", tail: str = TAIL,
          name: str = "SystemStructure.ssd") -> Path:
    """An SSD with dummy FMUs and arm.ssv in ``folder/resources``."""
    (folder / "resources").mkdir(parents=True, exist_ok=True)
    # the motor takes the arm's parameters too: SSD10 binds arm.ssv to it
    stub_fmu(folder / "resources" / "motor.fmu", ssp_fmus.MOTOR + ssp_fmus.ARM[3:])
    stub_fmu(folder / "resources" / "arm.fmu", ssp_fmus.ARM)
    (folder / "resources" / "arm.ssv").write_text(SSV)
    path = folder / name
    path.write_text(HEAD.format(version=version, name="demo") + system + tail)
    return path


def with_units(variables, **units) -> tuple:
    """The stand-in's ``variables`` with some declared in other units, as a connector
    that the test declares so says (a contradiction would be a warning)."""
    return tuple((name, causality, kind, units.get(name, unit))
                 for name, causality, kind, unit in variables)


def read_quiet(path: Path, **options):
    """read_system, failing on any warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return read_system(path, **options)


@pytest.fixture
def system(tmp_path):
    return read_quiet(write(tmp_path))


def by_target(system):
    return {c.target: c for c in system.connections}


def test_nested_components_and_implementation(system, tmp_path):
    assert system.name == "Top"
    assert [(c.path, c.implementation) for c in system.components] == [
        ("SuT.motor", "me"), ("SuT.arm", "cs")]
    assert system.component("SuT.motor").fmu == tmp_path / "resources" / "motor.fmu"
    assert system.source == str(tmp_path / "SystemStructure.ssd")


def test_connections_flattened_with_units_and_transformation(system):
    connections = by_target(system)
    assert set(connections) == {"SuT.motor.w", "SuT.arm.tau"}
    speed = connections["SuT.motor.w"]
    assert speed.source == "SuT.arm.omega"
    assert speed.factor == pytest.approx(2 * math.pi / 60, rel=1e-15)  # rpm -> rad/s
    assert speed.offset == 0.0
    torque = connections["SuT.arm.tau"]
    assert (torque.source, torque.factor, torque.offset) == ("SuT.motor.tau", 0.5, 0.1)
    assert torque.origin.endswith("SystemStructure.ssd:37")


def test_connectors_resolve_through_chains_in_any_direction(system):
    assert system.connectors == {"U": "SuT.motor.U", "phi_deg": "SuT.arm.phi",
                                 "SuT.U": "SuT.motor.U", "SuT.phi": "SuT.arm.phi"}
    factor, offset = system.connector_scales["phi_deg"]  # rad -> deg, outward
    assert factor == pytest.approx(180 / math.pi, rel=1e-15) and offset == 0.0
    assert system.connector_scales["U"] == (1.0, 0.0)
    assert system.resolve("phi_deg", "output") == (system.component("SuT.arm"), "phi")


def test_bindings_units_prefix_and_precedence(system):
    motor = system.component("SuT.motor").parameters
    # R: the top system's 3 Ohm beats the component's 2 Ohm; L: mH into the connector's H
    assert motor == {"R": 3.0, "L": pytest.approx(1.5e-3, rel=1e-15), "k": 0.1}
    arm = system.component("SuT.arm").parameters
    assert arm == {"m": pytest.approx(1.2, rel=1e-15),  # g (the SSV's unit) -> kg
                   "phi0": pytest.approx(math.pi / 2, rel=1e-15),  # deg -> rad
                   "n": 3.0, "on": 1.0,
                   "lever": pytest.approx(0.25, rel=1e-15)}  # mm of ssd:Units -> m


def test_default_experiment(system):
    assert (system.start_time, system.stop_time, system.step_size) == (0.5, 3.0, None)


def test_ssp_archive_equals_the_ssd(tmp_path, system):
    folder = tmp_path / "src"
    ssd = write(folder)
    archive = tmp_path / "demo.ssp"
    with zipfile.ZipFile(archive, "w") as zipped:
        for file in sorted(folder.rglob("*")):
            zipped.write(file, file.relative_to(folder).as_posix())
    packed = read_quiet(archive, unpack_dir=tmp_path / "unpacked")
    from_ssd = read_quiet(ssd)
    assert (tmp_path / "unpacked" / "resources" / "motor.fmu").read_bytes() == \
        (folder / "resources" / "motor.fmu").read_bytes()

    def plain(s, root):
        return replace(s, source="", components=tuple(
            replace(c, fmu=c.fmu.relative_to(root), named=None) for c in s.components),
            connections=tuple(replace(c, origin=c.origin.rsplit(":", 1)[1])
                              for c in s.connections))
    assert plain(packed, tmp_path / "unpacked") == plain(from_ssd, folder)
    assert packed.connections[0].origin.startswith(f"{archive}/SystemStructure.ssd:")
    # messages name a component's FMU as the archive's member, not the unpacked copy
    assert [c.shown for c in packed.components] == [
        f"{archive}/resources/{c.fmu.name}" for c in packed.components]
    assert [c.shown for c in from_ssd.components] == [str(c.fmu) for c in from_ssd.components]


def test_an_unreadable_member_of_an_ssp_is_named_as_the_archives(tmp_path):
    folder = tmp_path / "src"
    write(folder)
    (folder / "resources" / "arm.fmu").write_text("not an FMU")  # its bindings need its units
    archive = tmp_path / "demo.ssp"
    with zipfile.ZipFile(archive, "w") as zipped:
        for file in sorted(folder.rglob("*")):
            zipped.write(file, file.relative_to(folder).as_posix())
    with pytest.raises(ScenarioError) as refused:
        read_quiet(archive, unpack_dir=tmp_path / "unpacked")
    assert f"{archive}/resources/arm.fmu: not an FMU" in str(refused.value)
    assert str(tmp_path / "unpacked") not in str(refused.value)


@pytest.mark.parametrize("member", ["SystemStructure.ssd", "resources/arm.fmu"])
def test_an_ssp_member_zipfile_cannot_unpack_is_one_line_naming_it(tmp_path, member):
    """Windows' own zipping writes large files with Deflate64 (method 9), which zipfile
    cannot unpack: the SSP's member is named, not a NotImplementedError traceback."""
    folder = tmp_path / "src"
    write(folder)
    archive = tmp_path / "windows.ssp"
    with zipfile.ZipFile(archive, "w") as zipped:
        for file in sorted(folder.rglob("*")):
            zipped.write(file, file.relative_to(folder).as_posix())
    mark_compressed(archive, member)
    one_line_error(archive, rf"windows\.ssp: the archive's member '{member}' is compressed "
                   r"with method 9 \(Deflate64\).*zip the SSP's files again with Deflate")


SSD10 = ('<ssd:System name="S">\n<ssd:Elements>\n'
         '<ssd:Component name="motor" source="resources/motor.fmu">\n<ssd:Connectors>\n'
         + connector("w", "input", "rad/s") + "</ssd:Connectors>\n"
         '<ssd:ParameterBindings><ssd:ParameterBinding source="resources/arm.ssv"/>'
         "</ssd:ParameterBindings>\n</ssd:Component>\n"
         '<ssd:Component name="arm" source="resources/arm.fmu">\n<ssd:Connectors>\n'
         + connector("phi", "output", "deg") + connector("omega", "output", "rpm")
         + "</ssd:Connectors>\n</ssd:Component>\n</ssd:Elements>\n<ssd:Connections>\n"
         + connection("motor.w", "arm.omega")  # declared input -> output
         + "</ssd:Connections>\n</ssd:System>\n")


def test_ssp_1_0(tmp_path):
    path = write(tmp_path, SSD10, version="1.0", tail="</ssd:SystemStructureDescription>\n")
    (tmp_path / "resources" / "arm.ssv").write_text(SSV.replace('version="2.0"',
                                                                'version="1.0"'))
    system = read_quiet(path)
    (speed,) = system.connections
    assert (speed.source, speed.target) == ("arm.omega", "motor.w")
    assert speed.factor == pytest.approx(2 * math.pi / 60, rel=1e-15)
    assert system.component("motor").implementation == "any"
    assert system.component("motor").parameters["phi0"] == pytest.approx(math.pi / 2)
    assert system.start_time is None


def test_deg_to_rad_connection(tmp_path):
    body = SSD10.replace(connector("w", "input", "rad/s"), connector("w", "input", "rad"))
    body = body.replace(connection("motor.w", "arm.omega"), connection("arm.phi", "motor.w"))
    path = write(tmp_path, body)
    stub_fmu(tmp_path / "resources" / "arm.fmu", with_units(ssp_fmus.ARM, phi="deg"))
    stub_fmu(tmp_path / "resources" / "motor.fmu",
             with_units(ssp_fmus.MOTOR, w="rad") + ssp_fmus.ARM[3:])
    (angle,) = read_quiet(path).connections
    assert angle.factor == pytest.approx(math.pi / 180, rel=1e-15) and angle.offset == 0.0


def test_free_input_fanning_out(tmp_path):
    body = TOP.replace(connection("U", "SuT.U"), connection("U", "SuT.U")
                       + connection("U", "SuT.phi"))
    body = body.replace(connector("phi", "output", "rad"), connector("phi", "output", "rad")
                        + connector("V2", "input", "mV"), 1)  # SuT's, not the arm's
    body = body.replace(connection("U", "SuT.phi"), connection("U", "SuT.V2"))
    body = body.replace(connection("U", "motor.U"), connection("U", "motor.U")
                        + connection("V2", "arm.tau", '<ssc:LinearTransformation factor="2"/>'))
    body = body.replace(connector("tau", "input", "N.m"), connector("tau", "input", "N.m"), 1)
    with pytest.raises(ScenarioError, match="cannot be converted"):  # mV into N.m
        read_quiet(write(tmp_path, body))
    body = body.replace('<ssd:Connection startElement="motor" startConnector="tau" '
                        'endElement="arm" endConnector="tau">'
                        '<ssc:LinearTransformation factor="0.5" offset="0.1"/>'
                        "</ssd:Connection>\n", "")
    body = body.replace(connector("tau", "input", "N.m"), connector("tau", "input", "V"))
    path = write(tmp_path, body)
    stub_fmu(tmp_path / "resources" / "arm.fmu", with_units(ssp_fmus.ARM, tau="V"))
    system = read_quiet(path)
    fan = by_target(system)["SuT.arm.tau"]  # tau = 2 · V2 [V], V2 [mV] = 1000 · U [V]
    assert fan.source == "SuT.motor.U"
    assert fan.factor == pytest.approx(2.0, rel=1e-15)
    assert system.connectors["U"] == "SuT.motor.U"


def test_schema_violation_warns_with_line_or_raises_if_strict(tmp_path):
    body = TOP.replace('<ssd:Connector name="U" kind="input">',
                       '<ssd:Connector name="U" kind="sideways">', 1)
    path = write(tmp_path, body)
    line = path.read_text().splitlines().index(
        '<ssd:Connector name="U" kind="sideways"><ssc:Real unit="V"/></ssd:Connector>') + 1
    with pytest.warns(SchemaWarning, match=rf"SystemStructure\.ssd:{line}: .*sideways"):
        system = read_system(path)
    assert system.connectors["SuT.U"] == "SuT.motor.U"
    with pytest.raises(ScenarioError, match=rf"SystemStructure\.ssd:{line}: breaks the SSP 2\.0"):
        read_system(path, strict=True)


def test_schema_violation_in_an_ssv(tmp_path):
    path = write(tmp_path)
    (tmp_path / "resources" / "arm.ssv").write_text(SSV.replace("<ssv:Integer", "<ssv:Whole"))
    with pytest.warns(SchemaWarning, match=r"arm\.ssv:6: "):
        with pytest.warns(UserWarning, match="is an ssv:Whole, which gpi-cosim does not bind"):
            read_system(path)


def one_line_error(path, match):
    with pytest.raises(ScenarioError, match=match) as error:
        read_system(path)
    assert "\n" not in str(error.value)
    return str(error.value)


@pytest.mark.parametrize("change, match", [
    (('source="resources/arm.fmu"', 'source="resources/gone.fmu"'),
     r"SystemStructure\.ssd:\d+: the FMU of component 'SuT\.arm' 'resources/gone\.fmu' is "
     r"not in the folder"),
    (('source="resources/arm.ssv"', 'source="resources/gone.ssv"'),
     r"SystemStructure\.ssd:\d+: the parameter file 'resources/gone\.ssv'"),
    (('startElement="arm" startConnector="omega"', 'startElement="leg" startConnector="omega"'),
     r"SystemStructure\.ssd:36: startElement 'leg' is no element of system 'SuT'; one of "
     r"motor, arm"),
    (('startElement="arm" startConnector="omega"', 'startElement="arm" startConnector="rpm"'),
     r"SystemStructure\.ssd:36: startConnector 'rpm' is no connector of element 'arm'"),
    (('startConnector="phi_deg"', 'startConnector="nope"'), r"no connector of top system 'Top'"),
    ((connector("w", "input", "rad/s"), connector("w", "input", "N.m")),
     r"SystemStructure\.ssd:36: unit 'rpm' \(rad\^1\.s\^-1\) cannot be converted to 'N\.m'"),
    ((connection("arm.phi", "phi"), connection("arm.phi", "phi") + connection("arm.tau", "phi")),
     None),
    ((connection("arm.omega", "motor.w"),
      connection("arm.omega", "motor.w") + connection("arm.omega", "motor.w")),
     r":37: 'SuT\.motor\.w' has two drivers, 'SuT\.arm\.omega' \(\S+:36\) and "
     r"'SuT\.arm\.omega'; remove one of the connections"),
    (('unit="rpm"', 'unit="furlong"'), r"unit 'furlong' is neither defined"),
])
def test_bad_input(tmp_path, change, match):
    path = write(tmp_path, TOP.replace(*change))
    if match is None:  # an input receiving from an input: both receive
        match = r"which both receive"
    one_line_error(path, match)


def test_two_drivers_through_a_system_connector(tmp_path):
    body = TOP.replace(connection("U", "SuT.U"), connection("U", "SuT.U")
                       + connection("U2", "SuT.U"))
    body = body.replace(connector("U", "input", "V"), connector("U", "input", "V")
                        + connector("U2", "input", "V"), 1)
    one_line_error(write(tmp_path, body), r"ssd:45: 'SuT\.U' has two drivers, 'U' \(\S+:44\) "
                                          r"and 'U2'")


def test_units_mismatch_volts_into_newton_metres(tmp_path):
    body = TOP.replace(connector("U", "input", "V"), connector("U", "input", "N.m"), 1)
    message = one_line_error(write(tmp_path, body), r"unit 'N\.m' .* cannot be converted to 'V'")
    assert "connect connectors of one quantity" in message


@pytest.mark.parametrize("text, match", [
    ("this is not xml", r"demo\.ssd:1: not an XML file \(syntax error\)"),
    ("", r"demo\.ssd:1: not an XML file"),
    ('<?xml version="1.0"?>\n<fmiModelDescription/>', r"demo\.ssd:2: the root element is "
                                                         r"<fmiModelDescription>"),
    (HEAD.format(version="3.0", name="x") + TOP + TAIL, r"demo\.ssd:2: SSP version '3\.0'"),
])
def test_not_an_ssd(tmp_path, text, match):
    path = tmp_path / "demo.ssd"
    path.write_text(text)
    one_line_error(path, match)


def test_not_an_ssp_archive_or_no_ssd_inside(tmp_path):
    (tmp_path / "a.ssp").write_text("plain text")
    one_line_error(tmp_path / "a.ssp", r"a\.ssp: not an SSP archive")
    with zipfile.ZipFile(tmp_path / "b.ssp", "w") as zipped:
        zipped.writestr("other.ssd", "<x/>")
    one_line_error(tmp_path / "b.ssp", r"the SSD 'SystemStructure\.ssd' is not in the archive")
    one_line_error(tmp_path / "c.fmu", r"c\.fmu: not an \.ssp archive or \.ssd file")
    one_line_error(tmp_path / "d.ssd", r"d\.ssd: no such file")


def test_suppress_unit_conversion_keeps_the_transformation_alone(tmp_path):
    body = TOP.replace('endElement="motor" endConnector="w">',
                       'endElement="motor" endConnector="w" suppressUnitConversion="true">'
                       '<ssc:LinearTransformation factor="3"/>')
    assert by_target(read_quiet(write(tmp_path, body)))["SuT.motor.w"].factor == 3.0


def test_binding_a_system_connector_and_an_unknown_name(tmp_path):
    body = TOP.replace('("SuT.arm.lever", 250, "mm")', "")
    body = body.replace(inline_set(("SuT.motor.R", 3.0, "Ohm"), ("SuT.arm.lever", 250, "mm")),
                        inline_set(("SuT.U", 1500, "mV"), ("SuT.nothing", 1.0, "")))
    with pytest.warns(UserWarning, match=r"ssd:8: parameter 'SuT\.nothing' names no component"):
        system = read_system(write(tmp_path, body))
    assert system.component("SuT.motor").parameters["U"] == pytest.approx(1.5, rel=1e-15)
    assert system.component("SuT.motor").parameters["R"] == 2.0


def wiring(system):
    """The connections, not where they are declared."""
    return [(c.source, c.target, c.factor, c.offset) for c in system.connections]


def test_a_connector_its_fmu_lacks_is_a_warning_or_refused_if_strict(tmp_path):
    """An unconnected connector naming no variable of its component's FMU (a stale one,
    a typo) is one warning line; strict refuses it."""
    body = TOP.replace(connector("tau", "output", "N.m"), connector("tau", "output", "N.m")
                       + connector("ghost", "output", "A"), 1)
    path = write(tmp_path, body)
    with pytest.warns(ConformanceWarning, match=r"connector 'SuT.motor.ghost' names no "
                      r"variable of the FMU of component 'SuT.motor' \(resources/motor.fmu\); "
                      r"it is ignored"):
        system = read_system(path)
    assert wiring(system) == wiring(read_quiet(write(tmp_path / "plain")))
    with pytest.raises(ScenarioError, match="remove the connector or name one of the FMU"):
        read_system(path, strict=True)


def test_a_unit_its_fmu_does_not_define_leaves_the_connectors_unit_alone(tmp_path):
    """The FMU declares omega in a unit no file defines: nothing to compare the
    connector's rpm with, so the connection is the one its connectors give, no warning."""
    path = write(tmp_path)
    stub_fmu(tmp_path / "resources" / "arm.fmu", with_units(ssp_fmus.ARM,
                                                            omega="furlong/fortnight"))
    system = read_quiet(path)
    speed = next(c for c in system.connections if c.source == "SuT.arm.omega")
    assert speed.factor == pytest.approx(2 * math.pi / 60, rel=1e-15)  # rpm -> rad/s


def test_an_inout_connector_of_an_fmu_is_read_as_its_causality_or_refused_if_strict(tmp_path):
    """SSP: an FMU's connectors are of its variables' causalities, and "inout" is none of
    them (it is a signal dictionary's). The intent is clear from the FMU: one warning line
    naming the file, the component, the connector and the fix; strict refuses it."""
    body = TOP.replace(connector("omega", "output", "rpm"), connector("omega", "inout", "rpm"))
    body = body.replace(connection("arm.omega", "motor.w"), connection("motor.w", "arm.omega"))
    path = write(tmp_path, body)
    at = path.read_text().splitlines().index(connector("omega", "inout", "rpm").strip()) + 1
    with pytest.warns(ConformanceWarning) as warned:
        system = read_system(path)
    (line,) = [str(w.message) for w in warned]
    assert line.startswith(f"{path}:{at}: connector 'SuT.arm.omega' of component 'SuT.arm' "
                           "(resources/arm.fmu) is of kind \"inout\"")
    assert line.endswith('read as kind="output", its FMU variable\'s causality: write that')
    speed = by_target(system)["SuT.motor.w"]  # declared input -> inout: from the output
    assert speed.source == "SuT.arm.omega"
    assert speed.factor == pytest.approx(2 * math.pi / 60, rel=1e-15)
    with pytest.raises(ScenarioError) as refused:
        read_system(path, strict=True)
    assert str(refused.value).startswith(f"{path}:{at}: connector 'SuT.arm.omega' ")
    assert str(refused.value).endswith('; write kind="output", its FMU variable\'s causality')
    assert "\n" not in str(refused.value)


def test_an_inout_connector_naming_no_variable_of_its_fmu_says_to_name_one(tmp_path):
    """An inout connector of a name its FMU lacks has no causality to be read as: the fix
    is the name (a second warning says the FMU lacks it)."""
    body = TOP.replace(ARM, ARM.replace(connector("phi", "output", "rad"),
                                        connector("phi", "output", "rad")
                                        + connector("ghost", "inout")))
    path = write(tmp_path, body)
    with pytest.raises(ScenarioError) as refused:
        read_system(path, strict=True)
    message = str(refused.value)
    assert "connector 'SuT.arm.ghost' of component 'SuT.arm'" in message
    assert message.endswith("; name a variable of its FMU, and write that variable's "
                            "causality as its kind") and "\n" not in message


@pytest.mark.parametrize("causality", ["local", "independent"])
def test_an_inout_connector_of_a_variable_no_kind_names_says_to_connect_another(
        tmp_path, causality):
    """An inout connector of a local (or the independent) variable has no kind to be
    read as: the fix names the variable's causality, with its article."""
    body = TOP.replace(ARM, ARM.replace(connector("phi", "output", "rad"),
                                        connector("phi", "output", "rad")
                                        + connector("spare", "inout")))
    path = write(tmp_path, body)
    stub_fmu(tmp_path / "resources" / "arm.fmu",
             ssp_fmus.ARM + (("spare", causality, "Real", None),))
    with pytest.raises(ScenarioError) as refused:
        read_system(path, strict=True)
    message = str(refused.value)
    article = "an" if causality == "independent" else "a"
    assert message.endswith(f"; its FMU variable is {article} {causality}, which no SSP "
                            "kind names: connect an input, output or parameter of the FMU "
                            "instead") and "\n" not in message


def test_an_inout_connector_driven_where_its_fmu_has_an_output_is_refused(tmp_path):
    """Read as the FMU's output, the inout connector cannot receive another output: the
    connection is refused (it drove the FMU's output, silently)."""
    body = TOP.replace(connector("omega", "output", "rpm"), connector("omega", "inout", "rpm"))
    body = body.replace(connection("arm.omega", "motor.w"), connection("motor.tau", "arm.omega"))
    with pytest.warns(ConformanceWarning, match="inout"):
        message = one_line_error(write(tmp_path, body), r"ssd:36: the connection joins "
                                 r"'SuT\.motor\.tau' \(output\) and 'SuT\.arm\.omega' "
                                 r"\(inout, read as output\), which both send; connect a "
                                 r"sender to a receiver")
    assert "\n" not in message


def _without_version(text: str) -> str:
    return text.replace(' version="2.0"', "", 1)


@pytest.mark.parametrize("connectors, version", [("Real", "1.0"), ("Float64", "2.0")])
def test_an_ssd_without_version_is_read_as_the_version_whose_schema_it_meets(
        tmp_path, connectors, version):
    """SSP 1.0 and 2.0 share their namespaces, so the file is SSP's; which one it is, its
    schema says: ssc:Float64 connectors are 2.0's. One warning line; strict refuses it."""
    path = write(tmp_path, TOP.replace("<ssc:Real", f"<ssc:{connectors}"))
    path.write_text(_without_version(path.read_text()))
    with pytest.warns(SchemaWarning) as warned:
        system = read_system(path)
    assert [str(w.message) for w in warned] == [
        f"{path}:2: <ssd:SystemStructureDescription> has no version attribute, which SSP "
        f"requires (1.0 and 2.0 share their namespaces); read as SSP {version}, the first "
        "version whose schema it meets"]
    versioned = read_quiet(write(tmp_path / "versioned", TOP.replace("<ssc:Real",
                                                                     f"<ssc:{connectors}")))
    assert wiring(system) == wiring(versioned) and system.connectors == versioned.connectors
    assert [c.parameters for c in system.components] == \
        [c.parameters for c in versioned.components]
    with pytest.raises(ScenarioError) as refused:
        read_system(path, strict=True)
    assert str(refused.value) == (
        f"{path}:2: <ssd:SystemStructureDescription> has no version attribute, which SSP "
        "requires (1.0 and 2.0 share their namespaces); add version=\"2.0\" (or \"1.0\", "
        "as the file was written)")


def test_an_ssv_without_version_is_one_warning_inline_or_in_its_file(tmp_path):
    path = write(tmp_path)
    (tmp_path / "resources" / "arm.ssv").write_text(_without_version(SSV))
    path.write_text(path.read_text().replace('<ssv:ParameterSet version="2.0"',
                                             "<ssv:ParameterSet", 1))
    with pytest.warns(SchemaWarning) as warned:
        system = read_system(path)
    lines = [str(w.message) for w in warned]
    assert len(lines) == 2  # the inline set's (not a violation of the SSD too) and the file's
    assert lines[0].startswith(f"{path}:")
    assert lines[1].startswith(f"{tmp_path / 'resources' / 'arm.ssv'}:2: <ssv:ParameterSet> "
                               "has no version attribute")
    assert all(line.endswith("read as SSP 1.0, the first version whose schema it meets")
               for line in lines)
    assert system.component("SuT.arm").parameters["m"] == pytest.approx(1.2, rel=1e-15)
    assert system.component("SuT.motor").parameters["R"] == 3.0
    with pytest.raises(ScenarioError, match=r"<ssv:ParameterSet> has no version attribute"):
        read_system(path, strict=True)


@pytest.mark.parametrize("typed", ['<ssv:String value="table.txt"/>',
                                   '<ssv:Binary value="00ff"/>'], ids=["String", "Binary"])
def test_a_string_or_binary_binding_is_skipped_with_a_warning_or_refused_if_strict(
        tmp_path, typed):
    """A string (a table's file name) or binary parameter is not bound: one warning line,
    and strict refuses it, as an enumeration."""
    path = write(tmp_path)
    ssv = tmp_path / "resources" / "arm.ssv"
    ssv.write_text(SSV.replace('<ssv:Integer value="3"/>', typed))
    kind = typed.split()[0][1:]
    with pytest.warns(UserWarning) as warned:
        system = read_system(path)
    assert [str(w.message) for w in warned] == [
        f"{ssv}:6: parameter 'n' is an {kind}, which gpi-cosim does not bind (it binds "
        "numbers and booleans); it is ignored"]
    assert "n" not in system.component("SuT.arm").parameters
    with pytest.raises(ScenarioError) as refused:
        read_system(path, strict=True)
    assert str(refused.value).endswith(f"is an {kind}, which gpi-cosim does not bind (it "
                                       "binds numbers and booleans); set it in the FMU, or "
                                       "leave the parameter out")


def test_an_enumeration_binding_is_skipped_with_a_warning_or_refused_if_strict(tmp_path):
    """gpi-cosim binds numbers and booleans; an ssv:Enumeration (an item's name) is left
    out with one warning line, and strict refuses it in one line naming the SSV file, the
    parameter and the fix."""
    path = write(tmp_path)
    ssv = tmp_path / "resources" / "arm.ssv"
    ssv.write_text(SSV.replace('<ssv:Integer value="3"/>', '<ssv:Enumeration value="fast"/>'))
    with pytest.warns(UserWarning) as warned:
        system = read_system(path)
    (line,) = [str(w.message) for w in warned]
    assert line == (f"{ssv}:6: parameter 'n' is an ssv:Enumeration, which gpi-cosim does not "
                    "bind (it binds numbers and booleans); it is ignored")
    assert "n" not in system.component("SuT.arm").parameters
    with pytest.raises(ScenarioError) as refused:
        read_system(path, strict=True)
    assert str(refused.value) == (
        f"{ssv}:6: parameter 'n' is an ssv:Enumeration, which gpi-cosim does not bind (it "
        "binds numbers and booleans); give the item's value as an ssv:Integer, or leave the "
        "parameter out")
