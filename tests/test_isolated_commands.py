"""The commands beyond sweep and run (identify, analyze, export, report) open a user's FMU
in a process of their own: a segfault there is one line naming the FMU and the fix, and
what they compute is what they compute in this process.

The FMU is FaultyLink (tests/fmus/): a single link whose equations raise SIGSEGV when
m > crash_above, in doStep and in the derivatives of Model Exchange alike.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from paper import paper_data, write_scenario
from third_party_fmus import built

from gpi_cosim import load_scenario
from gpi_cosim.cli import main


@pytest.fixture(scope="module")
def faulty_fmu(fmu_cache) -> Path:
    return built("FaultyLink")[2]


def faulty_data(fmu: Path, m: float) -> dict:
    """The paper's single link on FaultyLink, which crashes for m > 0.55 kg."""
    data = paper_data("single_link", simulation__stop_time=1.5)
    data["plant"] = {"fmu": str(fmu), "input": "T", "output": "theta", "velocity": "omega",
                     "parameters": {"m": m, "l": 0.4, "g": 9.8, "theta0": "pi",
                                    "crash_above": 0.55}}
    data["controller"]["model"] = {"kind": "single_link"}  # an FMU file names no model
    return data


def error_line(capsys) -> str:
    """The only line on stderr."""
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("gpi-cosim: error: ")
    return lines[0]


@pytest.mark.parametrize("command", ["identify-fmu", "identify", "analyze", "export"])
def test_a_crash_in_the_plant_is_one_line_naming_the_fmu(tmp_path, capsys, faulty_fmu,
                                                         command):
    scenario = write_scenario(tmp_path, faulty_data(faulty_fmu, m=0.6), "crash.toml")
    out = tmp_path / "out"
    args = {"identify-fmu": ["identify", str(faulty_fmu), "--input", "T", "--output", "theta",
                             "--set", "crash_above=0.1"],
            "identify": ["identify", str(scenario)],
            "analyze": ["analyze", str(scenario), "--out", str(out)],
            "export": ["export", str(scenario), "--out", str(tmp_path / "controller.fmu")]}
    assert main(args[command]) == 2  # this process is alive to say so
    line = error_line(capsys)
    assert line.startswith(f"gpi-cosim: error: {faulty_fmu}: "), line
    assert "died of SIGSEGV" in line and "run `gpi-cosim check` on" in line
    if command != "identify-fmu":
        assert ": plant.fmu: " in line
    assert not (out / "analysis.json").exists()


def watch_plants(monkeypatch, fmu: Path) -> None:
    """From now on, opening ``fmu`` in this process fails the test."""
    import gpi_cosim.fmi.plant as plant_module

    real = plant_module.Plant.__init__

    def watched(self, path, *args, **kwargs):
        assert Path(path) != fmu, "the FMU file was opened in the command's process"
        real(self, path, *args, **kwargs)

    monkeypatch.setattr(plant_module.Plant, "__init__", watched)


def test_they_never_open_the_fmu_here_and_compute_what_they_compute_here(
        tmp_path, capsys, monkeypatch, faulty_fmu):
    """identify, analyze and export's verification give the results of the same functions
    called in this process, without opening the FMU file here (a watch on ``Plant``
    refuses it)."""
    from gpi_cosim.analysis.analyze import analyze_scenario
    from gpi_cosim.analysis.identify import identify_scenario
    from gpi_cosim.analysis.report_identify import identify_json

    data = faulty_data(faulty_fmu, m=0.5)
    scenario = write_scenario(tmp_path, data, "fine.toml")
    found, analysis = (identify_scenario(load_scenario(scenario)),
                       analyze_scenario(load_scenario(scenario)))
    watch_plants(monkeypatch, faulty_fmu)
    capsys.readouterr()
    assert main(["identify", str(scenario), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(identify_json(found)))
    assert found.order == 2 and found.b == pytest.approx(1.0 / (0.5 * 0.4 ** 2), rel=1e-6)
    assert main(["analyze", str(scenario), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(analysis.to_dict()))
    assert main(["export", str(scenario), "--out", str(tmp_path / "c.fmu")]) == 0
    assert "max |Δy| = 0 rad" in capsys.readouterr().out  # the same loop, to the bit
    # the watch is live: the same identification in this process opens the file
    with pytest.raises(AssertionError, match="opened in the command's process"):
        identify_scenario(load_scenario(scenario))


def test_identify_of_an_fmu_file_there_equals_identify_here(faulty_fmu, capsys):
    """The FMU named on the command line is identified in a process of its own: the same
    JSON as in this process, and the gain the physics predicts, b = 1/(m l²)."""
    from gpi_cosim.analysis.identify import identify
    from gpi_cosim.analysis.report_identify import identify_json

    here = identify(faulty_fmu, "T", "theta", at=1.0, parameters={"m": 0.5, "l": 0.4})
    assert main(["identify", str(faulty_fmu), "--input", "T", "--output", "theta",
                 "--at", "1.0", "--set", "m=0.5", "--set", "l=0.4", "--json"]) == 0
    there = json.loads(capsys.readouterr().out)
    assert there == json.loads(json.dumps(identify_json(here)))
    assert there["order"] == 2
    assert there["b"] == pytest.approx(1.0 / (0.5 * 0.4 ** 2), rel=1e-6)


def test_the_report_simulates_and_analyzes_there_what_it_would_here(tmp_path, monkeypatch,
                                                                    faulty_fmu):
    """A sweep without traces: the report's responses are simulated again, and its loop
    analysis linearizes the plant, in a process of their own, with this process's
    results."""
    from gpi_cosim.report import load_store, response_figure
    from gpi_cosim.report.figures import _shown_group
    from gpi_cosim.report.loop_analysis import analysis_frame
    from gpi_cosim.sim.loop import simulate

    data = faulty_data(faulty_fmu, m=0.5)
    data["sweep"] = {"grid": {"plant.parameters.m": [0.45, 0.5],
                              "controller.design.wn": [1.5, 2.0]}}
    out = tmp_path / "sweep"
    assert main(["sweep", str(write_scenario(tmp_path, data, "swept.toml")), "--out",
                 str(out)]) == 0
    assert not (out / "traces").exists()  # the report simulates them again
    store = load_store(out)
    expected = [simulate(store.scenario_for(row)).trace["output"].to_numpy()
                for _, row in _shown_group(store).iterrows()]
    frame = analysis_frame(store)
    watch_plants(monkeypatch, faulty_fmu)
    figure, shown = response_figure(store)
    drawn = [line.get_ydata() for line in figure.axes[0].lines[1:]]  # after the reference
    assert len(drawn) == len(expected) >= 1
    for line, trace in zip(drawn, expected, strict=True):
        assert (line == trace).all()
    assert analysis_frame(store).equals(frame)
