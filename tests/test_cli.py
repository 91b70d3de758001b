"""The command line: outputs of `run`, and one clear line with exit status 2 on bad input."""

import json
import re

import pandas as pd
import pytest
from paper import paper_data, write_scenario

from gpi_cosim.cli import main


def test_run_writes_trace_metrics_and_figure(tmp_path, capsys):
    path = write_scenario(tmp_path, paper_data("single_link", simulation__stop_time=1.5))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 0
    trace = pd.read_csv(out / "trace.csv")
    assert list(trace.columns[:5]) == ["time", "reference", "output", "error", "control"]
    assert trace["error"].to_numpy() == pytest.approx(trace["output"] - trace["reference"])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["max_abs_error"] < 5e-3
    assert (out / "response.png").read_bytes()[:4] == b"\x89PNG"
    printed = capsys.readouterr().out
    assert "max_abs_error" in printed and "rad" in printed


def test_set_overrides_a_dotted_key(tmp_path):
    path = write_scenario(tmp_path, paper_data("single_link", simulation__stop_time=1.0))
    out = tmp_path / "out"
    main(["run", str(path), "--out", str(out), "--set", "controller.sample_period=0.002"])
    trace = pd.read_csv(out / "trace.csv")
    assert trace["time"].iloc[1] == pytest.approx(0.002)


BAD = {
    "non-Hurwitz design": (dict(controller__design={"gains": [1.0, -2.0, 3.0],
                                                   "time": "physical"}),
                           r"controller.design: p\(s\) = .* is not Hurwitz \(roots"),
    "h <= 0": (dict(controller__sample_period=0.0), r"controller.sample_period: must be > 0"),
    "stop before start": (dict(simulation__start_time=2.0, simulation__stop_time=1.0),
                          r"simulation.stop_time: must be after start_time"),
    "output the FMU lacks": (dict(plant__output="thetta"),
                             r"plant.output: SingleLinkManipulator_fmi2.fmu has no variable "
                             r"'thetta'; closest outputs: theta"),
    "unknown key": (dict(controller__sample_perod=1e-3),
                    r"controller.sample_perod: unknown key; did you mean 'sample_period'"),
    "table for a scalar": (dict(plant__parameters=5), r"plant.parameters: must be a table"),
    "model table a scalar": (dict(controller__model=True), r"controller.model: must be a table"),
    "huge integer": (dict(simulation__stop_time=10**400),
                     r"stop_time: must be in \[-1e\+09, 1e\+09\] s"),
    "nan gain": (dict(controller__design={"gains": [float("nan"), 1.0, 1.0]}),
                 r"controller.design.gains: nan is not finite"),
    "overflowing design": (dict(controller__design__wn=1e200), r"controller.design.wn: must be in"),
    "complex poles unpaired": (dict(controller__design={"poles": ["-1+2j", -2, -3]}),
                               r"conjugate pairs"),
    "negative seed": (dict(sensor={"seed": -1}), r"sensor.seed: must be >= 0"),
    "too many steps": (dict(controller__sample_period=1e-9), r"the run would take 2e\+09 steps"),
    "period longer than the run": (dict(controller__sample_period=10.0),
                                   r"longer than the run"),
    "disturbance stop before start": (dict(disturbance={"amplitude": 1.0, "start": 0.5,
                                                        "stop": 0.1}),
                                      r"disturbance.stop: must be after"),
    "disturbance after the run": (dict(disturbance={"amplitude": 1.0, "start": 5.0}),
                                  r"disturbance.start: must be before simulation.stop_time "
                                  r"\(2.0 s\), got 5.0 s: it would never act"),
    "bad name": (dict(name="a/b"), r"name: must be a plain name"),
    "bad user model": (dict(controller__model={"kind": ":Foo"}), r"package.module:Class"),
    "unknown parameter": (dict(plant__parameters__nosuch=1.0),
                          r"plant.parameters.nosuch: .* has no variable 'nosuch'"),
    "output as parameter": (dict(plant__parameters__theta=1.0),
                            r"plant.parameters.theta: 'theta' is a continuous output"),
}


def test_missing_scenario_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def test_a_diverged_run_exits_1_with_its_time(tmp_path, capsys):
    path = write_scenario(tmp_path, paper_data("single_link", controller__sample_period=0.15))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 1
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["status"] == "diverged" and metrics["iae"] > 0  # of the part it ran
    trace = pd.read_csv(tmp_path / "o" / "trace.csv")
    assert metrics["diverged_at"] == trace["time"].iloc[-1]


def test_fmus_build_writes_every_plant_as_valid_fmus(tmp_path, capsys):
    from fmpy.validation import validate_fmu

    assert main(["fmus", "build", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split()
    names = sorted(p.rsplit("/", 1)[-1] for p in printed)
    assert names == [f"{plant}_fmi{v}.fmu" for plant in ("DCMotorElectrics", "DCMotorLink",
                                                          "FlexibleJointManipulator",
                                                          "InertiaWheelPendulum",
                                                          "SingleLinkManipulator")
                     for v in (2, 3)]
    for path in printed:
        assert validate_fmu(path) == []


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_gives_one_line_and_exit_2(tmp_path, capsys, case):
    overrides, message = BAD[case]
    path = write_scenario(tmp_path, paper_data("single_link", **overrides))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(path) in err
    assert re.search(message, err), err
    assert not out.exists()


@pytest.mark.parametrize("content, message", [
    (b"\x89PNG\r\n\x1a\n\x00\xff", "not a UTF-8 text file"),
    (None, "is a folder"),
])
def test_unreadable_scenario_files(tmp_path, capsys, content, message):
    path = tmp_path / "s.toml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err


def test_set_errors_name_the_file_and_the_override(tmp_path, capsys):
    path = write_scenario(tmp_path, paper_data("single_link"))
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--set",
                 "controller.sample_period=-1"]) == 2
    err = capsys.readouterr().err
    assert f"{path} (with --set controller.sample_period=-1): controller.sample_period" in err


def test_out_that_is_a_file_is_refused_before_any_work(tmp_path, capsys):
    path = write_scenario(tmp_path, paper_data("single_link"))
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    for out in (blocker, blocker / "sub"):
        assert main(["run", str(path), "--out", str(out)]) == 2
        assert "is a file, not a folder" in capsys.readouterr().err
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("argv, message", [
    (["run", "{scenario}", "--out", "/proc/gpi-x"], r"--out /proc/gpi-x: cannot write in /proc"),
    (["run", "{scenario}", "--out", "/sys/gpi-x"], r"--out /sys/gpi-x: cannot write in /sys"),
    (["run", "{scenario}", "--out", ""], r"--out: the path is empty"),
    (["run", "{scenario}", "--out", "{file}/x"], r"is under .*, which is a file"),
    (["fmus", "build", "--out", "/proc/gpi-x"], r"--out /proc/gpi-x: cannot write in /proc"),
    (["fmus", "build", "--out", ""], r"--out: the path is empty"),
    (["sweep", "{sweep}", "--out", "/proc/gpi-x"], r"--out /proc/gpi-x: cannot write in /proc"),
    (["sweep", "{sweep}", "--out", ""], r"--out: the path is empty"),
])
def test_an_output_folder_that_cannot_be_is_refused_before_any_work(
        tmp_path, capsys, monkeypatch, argv, message):
    """One line, exit 2, and neither the loop nor the build ever starts."""
    import gpi_cosim.fmi.build
    import gpi_cosim.sim.loop

    def never(*args, **kwargs):
        raise AssertionError("work started before --out was checked")

    monkeypatch.setattr(gpi_cosim.sim.loop, "simulate", never)
    monkeypatch.setattr(gpi_cosim.fmi.build, "build_fmus", never)
    scenario = write_scenario(tmp_path, paper_data("single_link", simulation__stop_time=0.5))
    file = tmp_path / "a_file"
    file.write_text("x")
    sweep = write_scenario(tmp_path, paper_data(
        "single_link", simulation__stop_time=0.5,
        sweep={"grid": {"controller.sample_period": [0.001, 0.002]}}), name="sweep.toml")
    # where the sweep handler imports them from, when it runs (not at the CLI's import)
    monkeypatch.setattr("gpi_cosim.batch.sweep.run_sweep", never)
    monkeypatch.setattr("gpi_cosim.batch.plan.plan_sweep", never)
    argv = [a.format(scenario=scenario, file=file, sweep=sweep) for a in argv]
    before = sorted(tmp_path.iterdir())
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(message, err[0]), err
    assert sorted(tmp_path.iterdir()) == before
