"""Bad input to the commands beyond run and sweep (analyze, identify, export, inspect) is
the one line a run gives: it names the scenario file and the scenario key at fault (not a
flag the user did not give, nor an internal name), says the fix, and exits 2.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from paper import paper_data, write_scenario

from gpi_cosim import load_scenario, simulate
from gpi_cosim.cli import main
from gpi_cosim.errors import FmuError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]

#: A bad value of each plant variable key: (dotted key, the value, the key the line names).
BAD_VARIABLES = {
    "input": ({"plant.input": "TT"}, "plant.input"),
    "output": ({"plant.output": "thetaa"}, "plant.output"),
    "parameter": ({"plant.parameters.mm": 1.0}, "plant.parameters.mm"),
    "disturbance": ({"plant.disturbance": "nope", "disturbance": {"amplitude": 0.1}},
                    "plant.disturbance"),
    "event": ({"events": [{"time": 0.8, "parameter": "mm", "factor": 1.2}]},
              "events[0].parameter"),
    "record": ({"plant.record": ["nope"]}, "plant.record"),
}


def bad_scenario(folder: Path, changes: dict) -> Path:
    data = paper_data("single_link", simulation__stop_time=1.5)
    for key, value in changes.items():
        table, _, name = key.rpartition(".")
        node = data
        for part in table.split(".") if table else []:
            node = node.setdefault(part, {})
        node[name] = value
    return write_scenario(folder, data)


def error_line(argv, capsys) -> str:
    """The command's one stderr line; it exits 2."""
    status = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    assert status == 2, err
    assert lines[0].startswith("gpi-cosim: error: "), lines[0]
    return lines[0]


@pytest.mark.parametrize("command", ["analyze", "identify"])
@pytest.mark.parametrize("case", sorted(BAD_VARIABLES))
def test_a_variable_the_fmu_lacks_names_the_scenario_and_its_key(command, case, plant_fmus,
                                                                 tmp_path, capsys):
    changes, key = BAD_VARIABLES[case]
    path = bad_scenario(tmp_path, changes)
    line = error_line([command, str(path)], capsys)
    assert line.startswith(f"gpi-cosim: error: {path}: {key}: "), line
    assert "has no variable" in line and "lists all" in line  # the fix: the closest names
    assert "--input" not in line and "--set" not in line and "plant.start" not in line


@pytest.mark.parametrize("changes, key", [
    ({"plant.parameters.mm": 1.0}, "plant.parameters.mm"),
    ({"events": [{"time": 0.8, "parameter": "mm", "factor": 1.2}]}, "events[0].parameter"),
    ({"events": [{"time": 0.8, "parameter": "m", "factor": -1.0}]}, "events[0].factor"),
])
def test_export_verifying_on_a_plant_the_scenario_gets_wrong_is_one_line(
        changes, key, plant_fmus, tmp_path, capsys):
    """The verification stops before the controller FMU's first sample: closing that FMU
    must not replace the scenario's error by fmi2Terminate's refusal."""
    path = bad_scenario(tmp_path, changes)
    line = error_line(["export", str(path), "--out", str(tmp_path / "c.fmu")], capsys)
    assert line.startswith(f"gpi-cosim: error: {path}: {key}: "), line
    assert "fmi2Terminate" not in line


@pytest.mark.parametrize("command", ["inspect", "identify"])
def test_a_scenario_whose_fmu_is_missing_is_one_line_naming_plant_fmu(command, tmp_path,
                                                                      capsys):
    data = paper_data("single_link")
    data["plant"] = {"fmu": "missing.fmu", "input": "T", "output": "theta"}
    data["controller"]["model"] = {"kind": "single_link"}
    path = write_scenario(tmp_path, data)
    line = error_line([command, str(path)], capsys)
    assert line.startswith(f"gpi-cosim: error: {path}: plant.fmu: "), line
    assert "no such FMU file; check the path" in line
    assert "its plant is one FMU" not in line


SSP = ROOT / "scenarios" / "motor_arm_ssp.toml"


def ssp_scenario(**plant):
    data = tomllib.loads(SSP.read_text())
    data["plant"].update(plant)
    return load_scenario(data, folder=SSP.parent, label="motor_arm_ssp.toml")


@pytest.mark.parametrize("plant, key", [({"input": "UU"}, "plant.input"),
                                        ({"output": "thetaa"}, "plant.output"),
                                        ({"parameters": {"motor.RR": 1.0}},
                                         "plant.parameters.motor.RR")])
def test_a_system_lacking_a_variable_carries_the_key_as_an_attribute(plant, key):
    with pytest.raises(FmuError) as raised:
        simulate(ssp_scenario(**plant))
    error = raised.value
    assert (error.source, error.key) == ("motor_arm_ssp.toml", key), vars(error)
    assert error.problem.startswith("the system 'motor_arm' has no variable")
    assert "lists all" in error.fix
    assert str(error).startswith(f"motor_arm_ssp.toml: {key}: the system")


def test_analyze_of_a_system_lacking_the_input_names_plant_input(capsys):
    line = error_line(["analyze", str(SSP), "--set", "plant.input=UU"], capsys)
    assert line.startswith(f"gpi-cosim: error: {SSP} (with --set plant.input=UU): plant.input: "
                           "the system 'motor_arm' has no variable 'UU'"), line
    assert "reference.initial" not in line and line.count(str(SSP)) == 1


MOTOR_ARM = ROOT / "scenarios" / "motor_arm.toml"


def inline_system(folder: Path, motor: str = 'model = "DCMotorElectrics"',
                  extra: str = "") -> Path:
    """scenarios/motor_arm.toml (a system declared inline, made short) with its motor
    component's table ``motor`` and the TOML ``extra`` at the end."""
    text = MOTOR_ARM.read_text().replace("stop_time = 3.0", "stop_time = 1.0") \
        .replace("t_end = 1.6", "t_end = 0.9")
    assert 'name = "motor"\nmodel = "DCMotorElectrics"' in text
    text = text.replace('name = "motor"\nmodel = "DCMotorElectrics"', f'name = "motor"\n{motor}')
    path = folder / "motor_arm.toml"
    path.write_text(f"{text}\n{extra}")
    return path


@pytest.mark.parametrize("command", ["run", "analyze", "identify", "export"])
def test_an_inline_components_binding_its_fmu_lacks_names_its_key(command, tmp_path, capsys):
    path = inline_system(tmp_path, 'model = "DCMotorElectrics"\nparameters = { RR = 1.0 }')
    argv = {"run": ["run", str(path), "--out", str(tmp_path / "out"), "--no-plot"],
            "export": ["export", str(path), "--out", str(tmp_path / "c.fmu")]}
    line = error_line(argv.get(command, [command, str(path)]), capsys)
    assert line.startswith(f"gpi-cosim: error: {path}: plant.components[0].parameters.RR: "
                           "the system 'plant' has no variable 'motor.RR'; closest "
                           "parameters: motor.R"), line
    assert line.endswith(f"(`gpi-cosim inspect {path}` lists all)"), line  # a command that runs
    assert "plant.start" not in line


def test_a_sweep_of_an_inline_binding_is_refused_before_any_run(tmp_path, capsys):
    path = inline_system(tmp_path, extra='[sweep.grid]\n'
                         '"plant.components[0].parameters.RR" = [1.0, 2.0]\n')
    line = error_line(["sweep", str(path), "--dry-run"], capsys)
    assert line.startswith(f"gpi-cosim: error: {path}: sweep.grid."
                           "\"plant.components[0].parameters.RR\" = 1.0: "
                           "plant.components[0].parameters.RR: the system 'plant' has no "
                           "variable 'motor.RR'"), line


@pytest.mark.parametrize("command", ["run", "analyze"])
def test_an_inline_component_whose_fmu_is_missing_names_it(command, tmp_path, capsys):
    path = inline_system(tmp_path, 'fmu = "nope.fmu"')
    argv = ["run", str(path), "--out", str(tmp_path / "out")] if command == "run" else \
        ["analyze", str(path)]
    line = error_line(argv, capsys)
    assert line == (f"gpi-cosim: error: {path}: plant.components: component 'motor': "
                    f"{tmp_path / 'nope.fmu'}: no such FMU file; check the path (a scenario's "
                    "plant.fmu is relative to the scenario file)"), line


def test_a_sweep_run_of_an_inline_system_names_the_sweeps_file_not_the_runs_label(
        tmp_path, capsys):
    """A run's scenario is read from its data (labelled ``<dict>``); what an inline
    system writes of its source into its errors is the sweep's file."""
    path = inline_system(tmp_path, extra='[sweep.grid]\n'
                         '"plant.connections[0].from" = ["arm.omega", "arm.omegaa"]\n')
    line = error_line(["sweep", str(path), "--dry-run"], capsys)
    assert line.startswith(f"gpi-cosim: error: {path}: sweep.grid."
                           "\"plant.connections[0].from\" = \"arm.omegaa\": "
                           "plant.connections[0]: connection from: the system 'plant' has "
                           "no variable 'arm.omegaa'"), line
    assert line.endswith(f"(`gpi-cosim inspect {path}` lists all)"), line
    assert "<dict>" not in line


def test_identify_takes_a_scenario_whose_model_does_not_fit_the_plant(tmp_path, capsys):
    """identify checks the scenario's variables, not its nominal model's quantities: a
    voltage model on a torque plant is what identify exists to replace."""
    path = bad_scenario(tmp_path, {"controller.model": {"kind": "dc_motor"}})
    assert main(["identify", str(path)]) == 0, capsys.readouterr().err
    assert "models (best first)" in capsys.readouterr().out
