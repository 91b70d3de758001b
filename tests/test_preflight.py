"""``gpi-cosim inspect`` and ``gpi-cosim check`` on our plants and on the test FMUs.

Every check runs the FMU in a child process; the reports are computed once per session,
in parallel, and the tests assert on them.
"""

from __future__ import annotations

import json
import math
import shutil
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from third_party_fmus import FOLDER, rewrite_zip, test_fmus  # noqa: F401 (fixture)

from gpi_cosim.cli import main
from gpi_cosim.fmi.build import fmu_path
from gpi_cosim.preflight.inspect import describe_fmu, format_description
from gpi_cosim.preflight.results import (
    CHECK_NAMES,
    CheckCode,
    CheckReport,
    CheckResult,
    format_report,
)
from gpi_cosim.preflight.summary import sweep_summary
from gpi_cosim.preflight.target import check_target

ROOT = Path(__file__).resolve().parents[1]
# `check` runs every built-in plant through the same FMI layer (fmus/common/); two plants
# stand for all of them, tests/test_fmus.py covers each plant. `inspect` is cheap: all.
CHECKED = [(plant, version) for plant in ("SingleLinkManipulator", "InertiaWheelPendulum")
           for version in (2, 3)]
BUILT_IN = CHECKED + [(plant, version) for plant in ("DCMotorLink", "FlexibleJointManipulator")
                      for version in (2, 3)]
# Per plant: the angle, the control input and the input's unit.
ANGLE = {"SingleLinkManipulator": ("theta", "T", "N.m"),
         "InertiaWheelPendulum": ("theta1", "tau", "N.m"),
         "DCMotorLink": ("theta", "U", "V"),
         "FlexibleJointManipulator": ("q1", "tau", "N.m")}
HANG_TIMEOUT = 10.0  # s: a hang is endless; the margin is for a loaded machine


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def faulty_scenario(folder: Path, fmu: Path, parameters: str, events: str = "") -> Path:
    shutil.copyfile(fmu, folder / fmu.name)
    return write(folder / "faulty.toml", f"""
[plant]
fmu = "{fmu.name}"
input = "T"
output = "theta"
[plant.parameters]
{parameters}
[reference]
initial = "pi"
final = "-pi/2"
t_end = 1.2
[controller.model]
kind = "single_link"
[simulation]
stop_time = 1.0
{events}
""")


@pytest.fixture(scope="session")
def reports(test_fmus, tmp_path_factory):  # noqa: F811
    """Check reports by key, computed in parallel: (plant, version), (test FMU, version),
    and named scenario cases."""
    folder = tmp_path_factory.mktemp("preflight")
    jobs = {key: (fmu_path(*key),) for key in CHECKED}
    jobs |= {(name, version): (path,) for name, versions in test_fmus.items()
             for version, path in versions.items()}
    jobs["paper scenario"] = (ROOT / "scenarios" / "paper_single_link.toml",)
    jobs["sampling sweep"] = (ROOT / "scenarios" / "sweep_sampling_period.toml",)
    faulty = test_fmus["FaultyLink"][2]  # the sweep tests' crashing and hanging FMU
    (folder / "crash").mkdir()
    (folder / "hang").mkdir()
    jobs["faulty crash"] = (faulty_scenario(
        folder / "crash", faulty, "crash_above = 0.55",
        "[[events]]\ntime = 0.5\nparameter = \"m\"\nfactor = 1.2"),)
    jobs["faulty hang"] = (faulty_scenario(folder / "hang", faulty, "hang = 1.0"),
                           HANG_TIMEOUT)
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {key: pool.submit(check_target, *args) for key, args in jobs.items()}
        return {key: future.result() for key, future in futures.items()}


def statuses(report: CheckReport) -> dict[str, str]:
    return {c.name: c.status for c in report.checks}


# --- inspect ---------------------------------------------------------------------------


@pytest.mark.parametrize("plant, version", BUILT_IN)
def test_inspect_describes_our_plants(plant, version):
    d = describe_fmu(fmu_path(plant, version))
    angle, torque, torque_unit = ANGLE[plant]
    assert d.fmi_version == f"{version}.0"
    assert [i.kind for i in d.interfaces] == ["me", "cs"] or \
        sorted(i.kind for i in d.interfaces) == ["cs", "me"]
    assert all(i.model_identifier == plant for i in d.interfaces)
    assert d.generation_tool == "gpi-cosim fmu_build"
    outputs = {v.name: v for v in d.outputs}
    assert outputs[angle].unit == "rad" and outputs[angle].display_unit == "deg"
    inputs = {v.name: v for v in d.inputs}
    assert inputs[torque].unit == torque_unit and inputs[torque].start == 0.0
    tunable = {v.name for v in d.tunable_parameters}
    assert "g" in tunable and all(v.variability == "tunable" for v in d.tunable_parameters)
    assert {v.name for v in d.fixed_parameters} >= {"solver_max_substep"}
    assert d.default_experiment["step_size"] == pytest.approx(1e-3)
    assert d.default_experiment["start_time"] == 0.0
    cs = d.interface("cs").flags
    flag = "canGetAndSetFMUstate" if version == 2 else "canGetAndSetFMUState"
    assert cs[flag] is True and cs["canHandleVariableCommunicationStepSize"] is True
    assert cs["needsExecutionTool"] is False
    assert cs["canBeInstantiatedOnlyOncePerProcess"] is False  # our plants allow many
    assert d.reset == "not declared by FMI; tested by `gpi-cosim check`"
    assert d.units["rad"] == {"base": {"rad": 1}, "factor": 1.0, "offset": 0.0,
                              "display_units": {"deg": pytest.approx(180 / math.pi)}}
    assert d.units["N.m"]["base"] == {"kg": 1, "m": 2, "s": -2}


def test_inspect_prints_text_and_json(capsys):
    """The single link's facts, as declared in fmus/SingleLinkManipulator/model.toml."""
    path = fmu_path("SingleLinkManipulator", 2)
    assert main(["inspect", str(path)]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0] == str(path)
    assert "FMI version      2.0" in text
    assert "modelIdentifier SingleLinkManipulator" in text
    theta = next(line for line in text.splitlines() if line.strip().startswith("theta "))
    assert "rad" in theta and "[display deg]" in theta
    assert "canGetAndSetFMUstate=true" in text and "tested by `gpi-cosim check`" in text
    assert "step size 0.001 s" in text and "stop time 2 s" in text
    assert "2 continuous, 0 event indicators" in text
    assert main(["inspect", "--json", str(path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["fmi_version"] == "2.0" and data["model_name"] == "SingleLinkManipulator"
    assert sorted(i["kind"] for i in data["interfaces"]) == ["cs", "me"]
    assert {v["name"]: (v["unit"], v["display_unit"]) for v in data["outputs"]} == {
        "theta": ("rad", "deg"), "omega": ("rad/s", None)}
    assert {v["name"]: (v["unit"], v["start"]) for v in data["inputs"]} == {
        "T": ("N.m", 0.0), "T_dist": ("N.m", 0.0)}
    assert {v["name"]: v["start"] for v in data["tunable_parameters"]} == {
        "m": 0.5, "l": 0.4, "g": 9.8, "c": 0.0}
    assert {v["name"] for v in data["fixed_parameters"]} == {"theta0", "omega0",
                                                              "solver_max_substep"}
    assert data["default_experiment"] == {"start_time": 0.0, "stop_time": 2.0,
                                          "step_size": 0.001, "tolerance": None}
    assert data["continuous_states"] == 2 and data["event_indicators"] == 0


@pytest.mark.parametrize("name, version, fmi, kinds, signals", [
    ("DegreePendulum", 2, "2.0", {"cs", "me"}, {"phi_deg": "deg", "phi_dot_deg": "deg/s",
                                                "M_in": "N.m"}),
    ("Fmi3OnlyArm", 3, "3.0", {"cs", "me"}, {"angle": "rad", "speed": "rpm"}),
    ("MeOnlyLink", 2, "2.0", {"me"}, {"q": "rad", "tau_motor": "N.m"}),
    ("NoResetLink", 3, "3.0", {"cs"}, {"theta_link": "rad"}),
    ("LinearDrive", 2, "2.0", {"cs", "me"}, {"carriage_position": "m",
                                             "drive_torque": "N.m"}),
])
def test_inspect_describes_the_test_fmus(name, version, fmi, kinds, signals,
                                         test_fmus):  # noqa: F811
    d = describe_fmu(test_fmus[name][version])
    assert d.fmi_version == fmi
    assert {i.kind for i in d.interfaces} == kinds
    units = {v.name: v.unit for v in d.inputs + d.outputs}
    assert {k: units[k] for k in signals} == signals
    for unit in set(signals.values()):
        assert unit in d.units
    if name == "DegreePendulum":
        assert d.units["deg"]["factor"] == pytest.approx(3.141592653589793 / 180)
        assert {v.name: v.start for v in d.fixed_parameters}["phi_start"] == 180.0
    text = format_description(d)
    assert all(k in text for k in signals)


@pytest.mark.parametrize("version", [2, 3])
def test_inspect_lists_the_states_local_ones_too(version, test_fmus):  # noqa: F811
    # SpringMass declares no output: its position and velocity are local states, which
    # the loop and identify may read, so inspect must show them, units and all
    d = describe_fmu(test_fmus["SpringMass"][version])
    assert d.outputs == ()
    assert [(v.name, v.causality, v.unit) for v in d.states] == [
        ("mass.s", "local", "m"), ("mass.v", "local", "m/s")]
    assert "mass.s  m" in format_description(d)
    assert [s["name"] for s in d.to_dict()["states"]] == ["mass.s", "mass.v"]
    single = describe_fmu(fmu_path("SingleLinkManipulator", version))
    assert [v.name for v in single.states] == ["theta", "omega"]  # outputs that are states


def test_inspect_of_a_file_that_is_not_an_fmu_is_one_line(tmp_path, capsys):
    fake = write(tmp_path / "x.fmu", "not a zip")
    assert main(["inspect", str(fake)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(fake) in err[0] and "not a zip" in err[0]


# --- check -----------------------------------------------------------------------------


@pytest.mark.parametrize("plant, version", CHECKED)
def test_check_passes_our_plants(plant, version, reports):
    report = reports[plant, version]
    assert report.usable, format_report(report)
    assert statuses(report) == {"validation": "pass", "variables": "skip", "step": "pass",
                                "reset": "pass", "parameters": "pass", "determinism": "pass",
                                "leaks": "pass"}, format_report(report)
    assert report.interface == "cs" and report.step_size == pytest.approx(1e-3)
    assert {c.code for c in report.checks} == {CheckCode.PASSED, CheckCode.NO_SCENARIO}
    assert any("reset works" in line for line in report.summary)
    assert report.summary[-1] == "usable in the loop and in sweeps"


@pytest.mark.parametrize("name, version", [("DegreePendulum", 2), ("DegreePendulum", 3),
                                           ("Fmi3OnlyArm", 3), ("MeOnlyLink", 2),
                                           ("LinearDrive", 2)])
def test_check_passes_the_well_behaved_test_fmus(name, version, reports):
    report = reports[name, version]
    assert report.usable, format_report(report)
    assert all(c.status == "pass" for c in report.checks if c.name != "variables"), \
        format_report(report)


def test_check_steps_an_me_only_fmu_through_cvode(reports):
    report = reports["MeOnlyLink", 2]
    assert report.interface == "me"
    assert "(ME)" in report.result("step").reason
    assert any("CVODE" in line for line in report.summary)


def test_check_uses_the_default_experiment_step(reports):
    assert reports["Fmi3OnlyArm", 3].step_size == pytest.approx(5e-4)


@pytest.mark.parametrize("version", [2, 3])
def test_check_flags_the_fmu_without_reset(version, reports):
    report = reports["NoResetLink", version]
    reset = report.result("reset")
    assert reset.status == "fail" and not reset.blocking and reset.code == CheckCode.NO_RESET
    assert f"fmi{version}Reset" in reset.reason and "same trace" in reset.reason
    assert "no reset: the sweep re-instantiates each run (slower, same results)" in \
        report.summary
    assert report.usable  # still usable, by re-instantiation
    assert report.result("determinism").status == "pass"


def test_check_survives_a_segfault_and_flags_it(reports):
    report = reports["PreflightSegfault", 2]
    step = report.result("step")
    assert step.status == "fail" and step.blocking and "SIGSEGV" in step.reason
    assert step.code == CheckCode.CRASHED
    assert all(report.result(n).status == "skip" and report.result(n).code == CheckCode.NOT_RUN
               for n in ("reset", "determinism", "leaks"))
    assert not report.usable
    assert any("crashes the process during the step check" in line for line in report.summary)
    assert report.summary[-1].startswith("NOT usable")


def test_check_finds_a_leak(reports):
    leaks = reports["LeakyLink", 2].result("leaks")
    assert leaks.status == "fail" and leaks.data["rss_growth_per_instance"] > 100e3
    assert leaks.code == CheckCode.LEAKS
    assert any("leaks about" in line for line in reports["LeakyLink", 2].summary)


def test_check_flags_the_sweeps_crashing_fmu(reports, test_fmus):  # noqa: F811
    alone = reports["FaultyLink", 2]
    assert alone.usable, format_report(alone)  # harmless with its default parameters
    crash = reports["faulty crash"]
    parameters = crash.result("parameters")  # the scenario's event m x 1.2 > crash_above
    assert parameters.status == "fail" and "SIGSEGV" in parameters.reason
    assert parameters.code == CheckCode.CRASHED
    assert crash.result("step").status == "pass" and not crash.usable
    hang = reports["faulty hang"]
    step = hang.result("step")
    assert step.status == "fail" and "hangs" in step.reason and not hang.usable
    assert step.code == CheckCode.HUNG
    assert f"no answer within {HANG_TIMEOUT:g} s" in step.reason
    assert any("--timeout" in line for line in hang.summary)


def test_check_of_a_scenario_matches_its_variables(reports):
    report = reports["paper scenario"]
    assert report.usable
    assert report.result("variables").status == "pass"
    assert "input T, output theta" in report.result("variables").reason
    assert report.fmu.endswith("SingleLinkManipulator_fmi2.fmu")


def test_check_of_a_sweep_steps_at_its_smallest_period(reports):
    assert reports["sampling sweep"].step_size == pytest.approx(0.0005)


def test_check_of_a_scenario_with_a_wrong_variable_fails(test_fmus, tmp_path, capsys):  # noqa: F811
    fmu = test_fmus["DegreePendulum"][2]
    shutil.copyfile(fmu, tmp_path / fmu.name)
    path = write(tmp_path / "bad.toml", f"""
[plant]
fmu = "{fmu.name}"
input = "M_in"
output = "phi"
[reference]
initial = "pi"
final = 0.0
t_end = 1.0
[controller.model]
kind = "single_link"
[simulation]
stop_time = 0.3
""")
    assert main(["check", str(path), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    variables = next(c for c in data["checks"] if c["name"] == "variables")
    assert variables["status"] == "fail" and variables["blocking"]
    assert variables["code"] == "error"
    assert {c["name"]: c["code"] for c in data["checks"]}["validation"] == "passed"
    assert "closest outputs: phi_deg" in variables["reason"] and not data["usable"]


def test_check_of_a_scenario_checks_its_perturbations(test_fmus, tmp_path, capsys):  # noqa: F811
    """Every perturbation kind checks its targets: a jump of a fixed parameter fails."""
    fmu = test_fmus["DegreePendulum"][2]
    shutil.copyfile(fmu, tmp_path / fmu.name)
    path = write(tmp_path / "jump.toml", f"""
[plant]
fmu = "{fmu.name}"
input = "M_in"
output = "phi_deg"
[reference]
initial = "pi"
final = 0.0
t_end = 1.0
[controller.model]
kind = "single_link"
[simulation]
stop_time = 0.3
[[events]]
time = 0.1
parameter = "phi_start"
factor = 1.1
""")
    assert main(["check", str(path), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    variables = next(c for c in data["checks"] if c["name"] == "variables")
    assert variables["status"] == "fail" and variables["code"] == "error"
    assert "events[0].parameter: 'phi_start' is not a tunable parameter" in \
        variables["reason"]


def test_check_cli_prints_every_check_and_exits_0(test_fmus, capsys):  # noqa: F811
    path = test_fmus["NoResetLink"][2]
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    for name in ("validation",) + CHECK_NAMES:
        assert any(line.split()[1:2] == [name] for line in out.splitlines()
                   if line.startswith("  ")), name
    assert "fail  reset" in out and "what the sweep engine can do with it:" in out


def test_check_of_an_invalid_model_description_fails_validation(test_fmus, tmp_path,  # noqa: F811
                                                                capsys):
    built = test_fmus["DegreePendulum"][2]
    with zipfile.ZipFile(built) as archive:
        xml = archive.read("modelDescription.xml").decode()
    bad = rewrite_zip(built, tmp_path / built.name,
                      replace={"modelDescription.xml": xml.replace('valueReference="1"', "", 1)
                               .encode()})
    assert main(["check", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "fail  validation" in out and "valueReference" in out
    assert "not run: the model description is invalid" in out


def test_check_of_an_fmu_without_a_binary_for_this_platform(test_fmus, tmp_path, capsys):  # noqa: F811
    built = test_fmus["LinearDrive"][2]
    foreign = rewrite_zip(built, tmp_path / built.name,
                          rename=lambda n: n.replace("linux64", "darwin64").replace(".so",
                                                                                    ".dylib"),
                          drop=("sources/",))
    assert main(["check", str(foreign)]) == 1
    out = capsys.readouterr().out
    assert "fail  step" in out and "no binary for this platform" in out and "darwin64" in out


@pytest.mark.parametrize("timeout", ["0", "-1", "inf", "nan", "2e6"])
def test_check_refuses_a_bad_timeout_in_one_line(timeout, capsys):
    path = fmu_path("SingleLinkManipulator", 2)
    assert main(["check", str(path), "--timeout", timeout]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gpi-cosim: error: --timeout must be")


def test_check_of_a_file_that_is_not_an_fmu_is_an_error(tmp_path, capsys):
    fake = tmp_path / "plant.fmu"
    with zipfile.ZipFile(fake, "w") as archive:
        archive.writestr("hello.txt", "hi")
    assert main(["check", str(fake)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an FMU" in err[0]


def test_format_report_is_a_pure_function():
    report = CheckReport(target="x.fmu", fmu="x.fmu", interface="cs", step_size=1e-3,
                         checks=(CheckResult("validation", "pass", "fine",
                                             code=CheckCode.PASSED),
                                 CheckResult("step", "fail", "boom", True,
                                             code=CheckCode.ERROR)),
                         summary=("NOT usable: step failed",))
    text = format_report(report)
    assert text.splitlines() == ["x.fmu", "  interface cs, h = 0.001 s",
                                 "  pass  validation  fine", "  fail  step        boom",
                                 "what the sweep engine can do with it:",
                                 "  - NOT usable: step failed"]
    data = report.to_dict()
    assert not report.usable and data["usable"] is False
    assert [c["code"] for c in data["checks"]] == ["passed", "error"]
    assert json.loads(json.dumps(data))["checks"][1] == {
        "name": "step", "status": "fail", "reason": "boom", "blocking": True, "data": {},
        "code": "error"}


def test_the_summary_decides_on_codes_not_on_reasons():
    """The same reasons under other codes give other lines: only the code counts."""
    def summary(**codes):
        checks = [CheckResult(name, status, "text that names nothing", blocking,
                              {"rss_growth_per_instance": 2e5}, code=code)
                  for name, (status, blocking, code) in codes.items()]
        return sweep_summary(None, "cs", checks)

    hung = summary(step=("fail", True, CheckCode.HUNG))
    assert hung[0].startswith("hangs during the step check: sweep it only with --timeout")
    crashed = summary(step=("fail", True, CheckCode.CRASHED))
    assert crashed[0].startswith("crashes the process during the step check")
    assert summary(step=("fail", True, CheckCode.EXITED))[0].startswith("Co-Simulation")
    assert "no reset: the sweep re-instantiates each run (slower, same results)" in \
        summary(reset=("fail", False, CheckCode.NO_RESET))
    assert any(line.startswith("reset does not restore") for line in
               summary(reset=("fail", True, CheckCode.RESET_DIFFERS)))
    assert not any("reset" in line for line in summary(reset=("fail", True,
                                                              CheckCode.CRASHED))[1:-1])
    assert any(line.startswith("no tunable parameters") for line in
               summary(parameters=("skip", False, CheckCode.NO_TUNABLE_PARAMETER)))
    assert not any("tunable" in line for line in
                   summary(parameters=("skip", False, CheckCode.NOT_RUN)))
    assert summary(leaks=("fail", False, CheckCode.LEAKS))[-2].startswith("leaks about 200 kB")
    assert summary()[-1] == "usable in the loop and in sweeps"


def test_every_test_fmu_folder_is_checked(reports, test_fmus):  # noqa: F811
    names = sorted(p.name for p in FOLDER.iterdir() if (p / "model.toml").is_file())
    assert sorted({key[0] for key in reports if isinstance(key, tuple)} - {
        p for p, _ in CHECKED}) == names


def test_check_of_a_scenario_checks_its_plant_parameters_as_a_run_does(
        test_fmus, tmp_path, capsys):  # noqa: F811
    """check and run refuse the same plant.parameters: a name the FMU lacks fails the
    variables check with the run's own message."""
    fmu = test_fmus["DegreePendulum"][2]
    shutil.copyfile(fmu, tmp_path / fmu.name)
    path = write(tmp_path / "params.toml", f"""
[plant]
fmu = "{fmu.name}"
input = "M_in"
output = "phi_deg"
[plant.parameters]
nosuch = 1.0
[reference]
initial = "pi"
final = 0.0
t_end = 1.0
[controller.model]
kind = "single_link"
[simulation]
stop_time = 0.3
""")
    assert main(["check", str(path), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    variables = next(c for c in data["checks"] if c["name"] == "variables")
    assert variables["status"] == "fail" and variables["blocking"]
    assert "plant.parameters.nosuch" in variables["reason"] and "has no variable 'nosuch'" \
        in variables["reason"]
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "plant.parameters.nosuch" in capsys.readouterr().err
