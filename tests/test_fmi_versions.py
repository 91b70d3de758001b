"""One FMI version table: what every path accepts and refuses.

The table (:mod:`gpi_cosim.fmi.versions`) follows the standards' own rule for
``fmiVersion``: FMI 2.0's schema fixes it to ``"2.0"``; FMI 3.0's allows ``3[.](.*)``
(``"3.0"``, ``"3.0.1"``, ``"3.0-rc.2"``). An FMU of any other version is refused by every
path that opens one (``inspect``, ``check``, ``run`` with ``plant.fmu``, ``run`` of an SSP
system holding it, and the exported controller's runner) in one line naming the file,
``fmiVersion`` and the fix, with exit status 2. The FMUs are written here: an FMI 1.0 one
in FMI 1.0's own layout (``modelIdentifier``, ``guid``, ``numberOfContinuousStates`` and
``numberOfEventIndicators`` on the root, ``Implementation/CoSimulation_StandAlone``) and
variants of the 2.0 and 3.0 layouts that state another version, or none.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from types import SimpleNamespace

import pytest
from paper import write_scenario

from gpi_cosim.cli import main
from gpi_cosim.cli.app import build_parser
from gpi_cosim.errors import FmuError, ScenarioError
from gpi_cosim.fmi.description import read_description
from gpi_cosim.fmi.versions import FIX, FMI_VERSIONS, NUMBERS, fmi_version_named

IDENTIFIER = "Legacy"

#: Versions no supported standard states, and the layout of the file that states them.
UNSUPPORTED = [("1.0", 1), ("1", 1), ("0.9", 1), ("4.0", 3), ("30.0", 3), ("3", 3),
               ("2.1", 2), ("2", 2), ("two", 2), ("", 2), ("  ", 2), (None, 2),
               (None, 1), (None, 3)]
#: What each supported standard allows ``fmiVersion`` to be.
ALLOWED = {2: ["2.0"], 3: ["3.0", "3.0.1", "3.0-rc.2", "3.1"]}


def _attribute(version: str | None) -> str:
    return "" if version is None else f' fmiVersion="{version}"'


def _fmi1(version: str | None) -> str:
    """FMI 1.0 for Co-Simulation (stand-alone): the identifier and sizes on the root."""
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription{_attribute(version)} '
            f'modelName="{IDENTIFIER}" modelIdentifier="{IDENTIFIER}" '
            'guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}" numberOfContinuousStates="2" '
            'numberOfEventIndicators="0">\n<ModelVariables>\n'
            '<ScalarVariable name="T" valueReference="0" causality="input" '
            'variability="continuous"><Real start="0"/></ScalarVariable>\n'
            '<ScalarVariable name="theta" valueReference="1" causality="output" '
            'variability="continuous"><Real/></ScalarVariable>\n'
            '<ScalarVariable name="omega" valueReference="2" causality="output" '
            'variability="continuous"><Real/></ScalarVariable>\n'
            '</ModelVariables>\n<Implementation><CoSimulation_StandAlone>'
            '<Capabilities canHandleVariableCommunicationStepSize="true"/>'
            '</CoSimulation_StandAlone></Implementation>\n</fmiModelDescription>\n')


def _fmi2(version: str | None) -> str:
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription{_attribute(version)} '
            f'modelName="{IDENTIFIER}" guid="{{0}}">'
            f'<CoSimulation modelIdentifier="{IDENTIFIER}"/><ModelVariables>'
            '<ScalarVariable name="T" valueReference="0" causality="input" '
            'variability="continuous"><Real start="0"/></ScalarVariable>'
            '<ScalarVariable name="theta" valueReference="1" causality="output" '
            'variability="continuous"><Real/></ScalarVariable>'
            '<ScalarVariable name="omega" valueReference="2" causality="output" '
            'variability="continuous"><Real/></ScalarVariable>'
            '</ModelVariables><ModelStructure><Outputs><Unknown index="2"/>'
            '<Unknown index="3"/></Outputs></ModelStructure></fmiModelDescription>')


def _fmi3(version: str | None) -> str:
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription{_attribute(version)} '
            f'modelName="{IDENTIFIER}" instantiationToken="{{0}}">'
            f'<CoSimulation modelIdentifier="{IDENTIFIER}"/><ModelVariables>'
            '<Float64 name="T" valueReference="1" causality="input" start="0"/>'
            '<Float64 name="theta" valueReference="2" causality="output"/>'
            '<Float64 name="omega" valueReference="3" causality="output"/>'
            '</ModelVariables><ModelStructure><Output valueReference="2"/>'
            '<Output valueReference="3"/></ModelStructure></fmiModelDescription>')


def write_fmu(path: Path, version: str | None, layout: int) -> Path:
    """An FMU stating ``fmiVersion = version`` (none for None) in the model description
    layout of FMI ``layout``, with a binary folder for this platform (never loaded)."""
    platform = "x86_64-linux" if layout == 3 else "linux64"
    text = {1: _fmi1, 2: _fmi2, 3: _fmi3}[layout](version)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml", text)
        archive.writestr(f"binaries/{platform}/{IDENTIFIER}.so", b"\x7fELF not loaded")
    return path


def expected_line(fmu: Path, version: str | None) -> str:
    """The one line every path prints, built from the error's parts as the table says."""
    problem = ("modelDescription.xml states no FMI version" if version is None
               or not version.strip() else f"{version!r} is not a supported FMI version")
    return f"gpi-cosim: error: {fmu}: fmiVersion: {problem}; {FIX}"


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def scenario_with_fmu(folder: Path, fmu: str) -> Path:
    data = {"name": "legacy", "plant": {"fmu": fmu, "input": "T", "output": "theta",
                                        "velocity": "omega"},
            "reference": {"initial": 0.0, "final": 0.5, "t_start": 0.05, "t_end": 0.2},
            "controller": {"model": {"kind": "single_link"}},
            "simulation": {"stop_time": 0.3}}
    return write_scenario(folder, data, "legacy.toml")


def ssp_scenario(folder: Path, fmu: str) -> Path:
    """A scenario whose plant is an SSP 2.0 system of one component: the FMU."""
    (folder / "legacy.ssd").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssd:SystemStructureDescription version="2.0" name="legacy" '
        'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">'
        '<ssd:System name="legacy"><ssd:Elements>'
        f'<ssd:Component name="arm" source="{fmu}" implementation="CoSimulation">'
        '<ssd:Connectors><ssd:Connector name="T" kind="input"><ssc:Real/></ssd:Connector>'
        '<ssd:Connector name="theta" kind="output"><ssc:Real/></ssd:Connector>'
        '<ssd:Connector name="omega" kind="output"><ssc:Real/></ssd:Connector>'
        '</ssd:Connectors></ssd:Component></ssd:Elements></ssd:System>'
        '</ssd:SystemStructureDescription>\n')
    data = {"name": "legacy_ssp", "plant": {"system": "legacy.ssd", "input": "arm.T",
                                            "output": "arm.theta"},
            "reference": {"initial": 0.0, "final": 0.5, "t_start": 0.05, "t_end": 0.2},
            "controller": {"model": {"kind": "single_link", "m": 1.0, "l": 0.5}},
            "simulation": {"stop_time": 0.3}}
    return write_scenario(folder, data, "legacy_ssp.toml")


# --- the table -------------------------------------------------------------------------

def test_the_table_pairs_each_version_with_its_adapters():
    from fmpy import fmi2, fmi3

    fmpy_classes = {2: {"cs": fmi2.FMU2Slave, "me": fmi2.FMU2Model},
                    3: {"cs": fmi3.FMU3Slave, "me": fmi3.FMU3Model}}
    assert NUMBERS == tuple(FMI_VERSIONS) == (2, 3)
    for number, version in FMI_VERSIONS.items():
        assert version.number == number and version.name == f"{number}.0"
        for interface in ("cs", "me"):
            adapter = version.adapter(interface)
            assert adapter.interface == interface
            assert adapter.fmu_class is fmpy_classes[number][interface]
    assert FMI_VERSIONS[2].platform() == "linux64"
    assert FMI_VERSIONS[3].platform() == "x86_64-linux"


@pytest.mark.parametrize("number, text", [(n, t) for n, texts in ALLOWED.items()
                                          for t in texts])
def test_each_standard_accepts_what_its_schema_allows(number, text):
    assert fmi_version_named(text).number == number


@pytest.mark.parametrize("text", sorted({v for v, _ in UNSUPPORTED}, key=str))
def test_any_other_version_is_refused_with_its_parts(text):
    with pytest.raises(FmuError) as raised:
        fmi_version_named(text, "a.fmu")
    error = raised.value
    assert (error.source, error.key, error.fix) == ("a.fmu", "fmiVersion", FIX)
    assert "FMI 2.0 and 3.0" in error.fix and "re-export" in error.fix


def test_every_version_number_comes_from_the_table(tmp_path):
    """The CLI's --fmi-version choices and the scenario's plant.fmi_version are the
    table's numbers: each is accepted, and one beyond them is refused at its key."""
    export = next(action for action in build_parser()._subparsers._group_actions[0]
                  .choices["export"]._actions if action.dest == "fmi_version")
    assert tuple(export.choices) == NUMBERS
    from gpi_cosim import load_scenario
    from gpi_cosim.config.keys import KEYS

    base = {"plant": {"model": "SingleLinkManipulator"},
            "reference": {"initial": 0.0, "final": 0.5, "t_start": 0.05, "t_end": 0.2},
            "controller": {"model": {"kind": "single_link"}},
            "simulation": {"stop_time": 0.3}}
    for number in NUMBERS:
        base["plant"]["fmi_version"] = number
        assert load_scenario(base).plant.fmi_version == number
    base["plant"]["fmi_version"] = max(NUMBERS) + 1
    with pytest.raises(ScenarioError) as raised:
        load_scenario(base)
    assert raised.value.key == "plant.fmi_version"
    assert KEYS["plant.fmi_version"].type == " | ".join(map(str, NUMBERS))


# --- every path refuses an unsupported FMU -------------------------------------------

@pytest.mark.parametrize("version, layout", UNSUPPORTED)
def test_reading_the_description_refuses_it(version, layout, tmp_path):
    fmu = write_fmu(tmp_path / "legacy.fmu", version, layout)
    with pytest.raises(FmuError) as raised:
        read_description(fmu)
    error = raised.value
    assert (error.source, error.key, error.fix) == (str(fmu), "fmiVersion", FIX)
    assert f"gpi-cosim: error: {error}" == expected_line(fmu, version)


@pytest.mark.parametrize("command", ["inspect", "check"])
@pytest.mark.parametrize("version, layout", UNSUPPORTED[::3] + [("1.0", 1), (None, 2)])
def test_inspect_and_check_refuse_it(command, version, layout, tmp_path, capsys):
    fmu = write_fmu(tmp_path / "legacy.fmu", version, layout)
    assert main([command, str(fmu)]) == 2
    assert one_error_line(capsys) == expected_line(fmu, version)


@pytest.mark.parametrize("plant", ["fmu", "ssp"])
@pytest.mark.parametrize("version, layout", [("1.0", 1), ("4.0", 3), (None, 2), ("2.1", 2)])
def test_run_refuses_it_as_the_plant_or_inside_a_system(plant, version, layout, tmp_path,
                                                        capsys):
    fmu = write_fmu(tmp_path / "fmus" / "legacy.fmu", version, layout)
    write = scenario_with_fmu if plant == "fmu" else ssp_scenario
    scenario = write(tmp_path, "fmus/legacy.fmu")
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert line.endswith(expected_line(fmu.resolve(), version).split(f"{fmu.resolve()}: ")[1])
    assert "legacy.fmu" in line and "fmiVersion" in line
    assert not out.exists()


@pytest.mark.parametrize("version, layout", [("1.0", 1), ("4.0", 3), (None, 2)])
def test_the_controller_fmu_runner_refuses_it(version, layout, tmp_path):
    from gpi_cosim.export.fmu_controller import FMUController

    fmu = write_fmu(tmp_path / "controller.fmu", version, layout)
    twin = SimpleNamespace(model=None, needs_velocity=False, reference_order=2,
                           sample_period=1e-3, order=2)
    with pytest.raises(FmuError) as raised:
        FMUController(fmu, twin, signals=None, start_time=0.0)
    assert (raised.value.source, raised.value.key) == (str(fmu), "fmiVersion")


def test_only_the_table_reads_fmi_version():
    """No module but the table interprets ``fmiVersion`` (the description reader only
    hands the raw attribute to it)."""
    package = Path(__file__).resolve().parents[1] / "gpi_cosim"
    readers = sorted(str(path.relative_to(package)) for path in package.rglob("*.py")
                     if "fmu_sources" not in path.parts and ".fmiVersion" in path.read_text())
    assert readers == ["fmi/versions.py"] or readers == []
