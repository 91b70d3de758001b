"""Messages that misled: each says what is true, names the file, and suggests the right
names (issue 20.6)."""

import json
import re
from pathlib import Path

import pytest
from paper import paper_data, write_scenario

from gpi_cosim.cli import main
from gpi_cosim.fmi.build import fmu_path, load_plant, plant_names, source_root

ROOT = Path(__file__).resolve().parents[1]
LOOP_PLANTS = [p for p in plant_names() if load_plant(source_root() / p).loop is not None]


@pytest.mark.parametrize("scenario", ["paper_single_link.toml", "dc_motor_link.toml",
                                      "flexible_joint.toml"])
def test_inspect_of_a_one_fmu_scenario_describes_that_fmu_and_names_it(scenario, capsys):
    path = ROOT / "scenarios" / scenario
    assert main(["inspect", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    from gpi_cosim.config.load import load_scenario

    spec = load_scenario(path).plant
    fmu = fmu_path(spec.model, spec.fmi_version)
    assert str(fmu) in captured.err and str(path) in captured.err
    assert main(["inspect", str(fmu), "--json"]) == 0
    assert json.loads(captured.out) == json.loads(capsys.readouterr().out)


def test_inspect_names_a_scenarios_own_fmu_file(tmp_path, capsys):
    fmu = fmu_path("SingleLinkManipulator", 3)
    data = paper_data("single_link")
    del data["plant"]["model"]
    data["plant"].update(fmu=str(fmu), input="T", output="theta")
    data["controller"]["model"] = {"kind": "single_link"}  # an FMU file names no model
    path = write_scenario(tmp_path, data)
    assert main(["inspect", str(path)]) == 0
    captured = capsys.readouterr()
    assert captured.err.strip() == f"gpi-cosim: {path}: its plant is one FMU, {fmu}"
    assert "theta" in captured.out


def test_check_accepts_an_ssd_as_inspect_does(capsys):
    path = ROOT / "scenarios" / "motor_arm.ssd"
    assert main(["inspect", str(path)]) == 0
    components = re.findall(r"^    (\w+)  \S+\.fmu ", capsys.readouterr().out, re.M)
    assert main(["check", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    assert "TOML" not in captured.err + captured.out
    report = json.loads(captured.out)
    assert report["usable"]
    names = {check["name"].split(":")[0] for check in report["checks"]}
    from gpi_cosim.system.ssp import read_system

    system = read_system(path)
    assert names == {c.path for c in system.components} | {"system"}
    assert set(components) == {c.path for c in system.components}  # as inspect lists them
    (whole,) = [c for c in report["checks"] if c["name"] == "system"]
    assert whole["status"] == "pass"
    assert f"{len(system.connections)} connections" in whole["reason"]


def _misspelt(name: str) -> str:
    """A name no FMU declares, closest to ``name``: its letters doubled, lowered."""
    return "".join(c * 2 for c in name.lower()) + "_x"


@pytest.mark.parametrize("plant", LOOP_PLANTS)
@pytest.mark.parametrize("role, causality", [("input", "input"), ("output", "output")])
def test_a_missing_loop_variable_suggests_names_of_its_causality(plant, role, causality,
                                                                 plant_fmus, tmp_path, capsys):
    """(``plant_fmus``: built before the test, so that its stderr is the error alone.)"""
    declaration = load_plant(source_root() / plant)
    fitting = {v.name for v in declaration.variables if v.causality == causality}
    data = paper_data("single_link")
    data["plant"] = {"model": plant, role: _misspelt(getattr(declaration.loop, role))}
    data.pop("controller")["model"] = None
    data["controller"] = {"kind": "gpi", "sample_period": 1e-3}
    path = write_scenario(tmp_path, {k: v for k, v in data.items() if v is not None})
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    match = re.search(rf"closest {causality}s: ([^;(]+)", line)
    assert match, line
    suggested = [n.strip() for n in match.group(1).split(",")]
    assert set(suggested) <= fitting and len(suggested) == min(3, len(fitting))
    assert getattr(declaration.loop, role) in suggested


def test_the_issues_tau_suggests_the_inputs_not_theta(plant_fmus, tmp_path, capsys):
    path = write_scenario(tmp_path, paper_data("single_link", plant__input="tau"))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    line = capsys.readouterr().err
    inputs = re.search(r"closest inputs: ([^;(]+)", line).group(1)
    assert sorted(n.strip() for n in inputs.split(",")) == ["T", "T_dist"]  # its inputs
    assert "theta0" not in inputs and line.index(inputs) < line.find("theta")


def test_run_says_a_sweep_is_not_run(tmp_path, capsys):
    data = paper_data("single_link", simulation__stop_time=1.5, reference__t_end=1.2)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]}}
    path = write_scenario(tmp_path, data)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines()
                if line.startswith("gpi-cosim: warning: ")]
    assert warnings == [f"gpi-cosim: warning: {path}: this scenario has a sweep; "
                        f"`gpi-cosim sweep {path}` runs it (`run` uses the scenario without "
                        "it)"]
    # with --set, the warning says so, and the command it suggests names the file alone
    assert main(["run", str(path), "--out", str(tmp_path / "o2"), "--no-plot",
                 "--set", "simulation.stop_time=1.4"]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines()
                if line.startswith("gpi-cosim: warning: ")]
    assert warnings == [f"gpi-cosim: warning: {path} (with --set simulation.stop_time=1.4): "
                        f"this scenario has a sweep; `gpi-cosim sweep {path}` runs it (`run` "
                        "uses the scenario without it)"]
    # every swept key set (a report's command that repeats one run): that run, no warning
    assert main(["run", str(path), "--out", str(tmp_path / "o3"), "--no-plot",
                 "--set", "controller.kind=observer"]) == 0
    assert not [line for line in capsys.readouterr().err.splitlines()
                if line.startswith("gpi-cosim: warning: ")]
    observer = json.loads((tmp_path / "o3" / "metrics.json").read_text())
    data["controller"]["kind"] = "observer"
    del data["sweep"]
    alone = write_scenario(tmp_path, data, "alone.toml")
    assert main(["run", str(alone), "--out", str(tmp_path / "o4"), "--no-plot"]) == 0
    assert json.loads((tmp_path / "o4" / "metrics.json").read_text()) == observer


def test_a_missing_variable_of_an_inline_system_suggests_a_command_that_runs(tmp_path,
                                                                            capsys):
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "motor_arm.toml"
    assert main(["run", str(scenario), "--out", str(tmp_path / "o"), "--no-plot",
                 "--set", "plant.output=arm.thetax"]) == 2
    err = capsys.readouterr().err
    assert f"`gpi-cosim inspect {scenario}` lists all" in err, err


@pytest.mark.parametrize("stop, t_end", [(1.0, 1.2), (0.9, 1.6), (1.2, 1.2), (2.0, 1.2),
                                         (1.5, 1.4)])
def test_a_run_that_stops_before_the_maneuver_ends_is_warned_of(stop, t_end, tmp_path, capsys):
    data = paper_data("single_link", simulation__stop_time=stop, reference__t_end=t_end)
    path = write_scenario(tmp_path, data)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) in (0, 1)
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    if stop < t_end:
        (line,) = warnings
        assert f"{path}: simulation.stop_time ({stop:g} s) is before reference.t_end " \
               f"({t_end:g} s)" in line and f"stop_time >= {t_end:g}" in line
    else:
        assert warnings == []


SHAPES = {
    "grid 3 × 4": {"grid": {"controller.kind": ["gpi", "observer", "backward_difference"],
                            "controller.sample_period": [0.001, 0.002, 0.003, 0.004]}},
    "grid 2 × zip 3": {"grid": {"controller.kind": ["gpi", "observer"]},
                       "zip": {"m": {"plant.parameters.m": [0.4, 0.5, 0.6],
                                     "controller.model.m": [0.4, 0.5, 0.6]}}},
    "grid 2 × random 5": {"grid": {"controller.kind": ["gpi", "observer"]},
                          "random": {"n": 5, "seed": 7, "draws": {
                              "plant.parameters.m": {"uniform": [0.4, 0.6]}}}},
}


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("kept", [0.3, 0.7])
def test_an_incomplete_report_counts_the_plans_runs(shape, kept, tmp_path, capsys):
    import pyarrow.parquet as pq

    from gpi_cosim.batch.plan import plan_sweep
    from gpi_cosim.batch.sweep import SweepOptions, run_sweep

    data = paper_data("single_link", simulation__stop_time=0.3, reference__t_end=0.3,
                      reference__t_start=0.1)
    data["sweep"] = SHAPES[shape]
    path = write_scenario(tmp_path, data)
    plan = plan_sweep(path)
    out = tmp_path / "store"
    run_sweep(plan, out, SweepOptions(executor="serial", progress=False))
    table = pq.read_table(out / "runs.parquet")
    stored = max(1, round(kept * plan.count))
    pq.write_table(table.slice(0, stored), out / "runs.parquet")  # as if stopped there
    (out / "journal.jsonl").unlink()
    manifest = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**manifest, "complete": False}))
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    line = capsys.readouterr().out
    assert (f"INCOMPLETE sweep: {stored} of {plan.count} planned runs finished, "
            f"{plan.count - stored} missing") in line
    page = (out / "report.html").read_text()
    assert f"{plan.count - stored} of the {plan.count} planned runs are missing" in page


def test_sweep_warns_once_of_a_short_run_after_it_ran(tmp_path, capsys):
    data = paper_data("single_link", simulation__stop_time=0.6, reference__t_end=0.8)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]}}
    path = write_scenario(tmp_path, data)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--serial"]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "simulation.stop_time (0.6 s) is before" in warnings[0]


PAPER_SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "paper_single_link.toml")


@pytest.mark.parametrize("where, says", [
    ("", "--write: the path is empty; name a file"),
    ("folder", "is a folder; name a file in it"),
    ("file/m.toml", "which is a file; name a file in a folder"),
])
def test_identify_write_to_a_path_it_cannot_write_is_one_line_before_any_work(
        tmp_path, capsys, monkeypatch, where, says):
    import gpi_cosim.analysis.identify as identify_module

    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("a file")
    target = "" if not where else str(tmp_path / where)
    monkeypatch.setattr(identify_module, "identify_scenario", None)  # no work may start
    assert main(["identify", PAPER_SCENARIO, "--write", target]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("gpi-cosim: error: --write") and says in err


def test_identify_write_makes_its_folder_and_writes_the_whole_file(tmp_path, capsys):
    path = tmp_path / "new" / "deeper" / "model.toml"
    assert main(["identify", PAPER_SCENARIO, "--model", "chain", "--write", str(path)]) == 0
    text = path.read_text()
    assert "[controller.model]" in text and 'kind = "chain"' in text
    assert "b = 12.5" in text  # 1/(m l²) of the paper's link, m = 0.5 kg, l = 0.4 m
    assert [p.name for p in path.parent.iterdir()] == ["model.toml"]  # no partial left


def test_analyze_out_empty_is_one_line(capsys):
    assert main(["analyze", PAPER_SCENARIO, "--out", ""]) == 2
    assert "--out: the path is empty" in capsys.readouterr().err


def test_an_unknown_built_in_plant_of_a_system_names_its_key(tmp_path, capsys):
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "motor_arm.toml"
    assert main(["run", str(scenario), "--out", str(tmp_path / "o"), "--no-plot",
                 "--set", "plant.components[1].model=Nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "plant.components[1].model: unknown plant 'Nope'" in err
    assert "SingleLinkManipulator" in err and "plant.components[1].fmu" in err


def test_a_run_into_a_used_folder_leaves_one_runs_files(tmp_path, capsys):
    """A second run with --no-plot removes the first run's figure, which would no longer
    match the trace beside it."""
    data = paper_data("single_link", simulation__stop_time=1.3, reference__t_end=1.2)
    path = write_scenario(tmp_path, data)
    out = tmp_path / "o"
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert (out / "response.png").is_file()
    assert main(["run", str(path), "--out", str(out), "--no-plot",
                 "--set", "simulation.stop_time=1.25"]) == 0
    assert not (out / "response.png").exists()
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trace.csv", "units.json"]
    assert (out / "trace.csv").read_text().splitlines()[-1].startswith("1.25")


@pytest.mark.parametrize("kind, says", [("folder", "the folder holds no model.toml"),
                                        ("missing/plant", "no such plant folder")])
def test_fmus_build_of_a_path_that_is_no_plant_folder_says_why(tmp_path, capsys, kind, says):
    (tmp_path / "folder").mkdir()
    assert main(["fmus", "build", str(tmp_path / kind), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"gpi-cosim: error: {tmp_path / kind}: {says}; " + (
        "name a plant folder (model.toml and model.c), or a built-in plant (`gpi-cosim list "
        "plants`)" if kind == "folder" else
        "check the path, or name a built-in plant (`gpi-cosim list plants`)")


def test_a_parameter_that_is_the_loops_input_is_refused(tmp_path, capsys):
    """The controller writes plant.input at every sample: a start value for it would be
    silently overwritten."""
    assert main(["run", PAPER_SCENARIO, "--out", str(tmp_path / "o"), "--no-plot",
                 "--set", "plant.parameters.T=0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "plant.parameters.T: 'T' is the loop's input" in err
    assert not (tmp_path / "o").exists()


def test_identify_set_of_an_output_is_one_line_naming_it(tmp_path, capsys):
    assert main(["identify", PAPER_SCENARIO, "--set", "theta=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--set theta: 'theta' is a continuous output" in err
    assert "--set gives parameters and start values" in err


def test_a_value_the_fmu_refuses_mid_run_names_the_scenario_and_its_plant(tmp_path, capsys):
    assert main(["run", PAPER_SCENARIO, "--out", str(tmp_path / "o"), "--no-plot",
                 "--set", "plant.parameters.solver_max_substep=0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert err.startswith(f"gpi-cosim: error: {PAPER_SCENARIO} (with --set plant.parameters."
                          "solver_max_substep=0): plant.model: ")
    assert "solver_max_substep must be positive" in err and err.endswith(
        "check plant.parameters, or run `gpi-cosim check` on the scenario")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flags", [["--serial"], ["--threads", "2"]])
def test_a_timeout_an_in_process_executor_cannot_hold_is_warned_of(tmp_path, capsys, flags):
    """Given with --serial or --threads, --timeout still bounds the checks (a model's
    loading, each FMU's opening), not the runs: one line says so."""
    sweep = str(Path(PAPER_SCENARIO).parent / "sweep_gains.toml")
    assert main(["sweep", sweep, "--out", str(tmp_path / "o"), "--dry-run", "--timeout", "5",
                 *flags]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert warned == [f"gpi-cosim: warning: --timeout bounds the checks, but a run only in "
                      f"a worker process: with {flags[0]} the runs are in this process, where "
                      "a run that hangs is stopped by Ctrl-C alone"]


@pytest.mark.parametrize("flag, value", [("--at", "1e300"), ("--range", "-1e9:1")])
def test_identify_refuses_an_output_value_no_plant_has(flag, value, capsys):
    assert main(["identify", PAPER_SCENARIO, f"{flag}={value}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{flag}: " in err and "is beyond ±1e+06 (rad or m)" in err
