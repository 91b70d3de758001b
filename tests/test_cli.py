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
                             r"'thetta'; closest: theta"),
    "unknown key": (dict(controller__sample_perod=1e-3),
                    r"controller.sample_perod: unknown key; did you mean 'sample_period'"),
}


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


def test_missing_scenario_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def test_a_diverged_run_exits_1_with_its_time(tmp_path, capsys):
    path = write_scenario(tmp_path, paper_data("single_link", controller__sample_period=0.15))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 1
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["status"] == "diverged" and metrics["iae"] is None


def test_fmus_build_writes_all_four_valid_fmus(tmp_path, capsys):
    from fmpy.validation import validate_fmu

    assert main(["fmus", "build", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split()
    names = sorted(p.rsplit("/", 1)[-1] for p in printed)
    assert names == [f"{plant}_fmi{v}.fmu" for plant in ("InertiaWheelPendulum",
                                                          "SingleLinkManipulator")
                     for v in (2, 3)]
    for path in printed:
        assert validate_fmu(path) == []
