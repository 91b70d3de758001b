"""``gpi-cosim analyze`` from the command line, its files, its bad input, and the
robustness report's analysis table (the same numbers as the library's)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from paper import paper_data, paper_scenario, write_scenario
from third_party_fmus import built

from gpi_cosim.analysis.analyze import analyze_scenario
from gpi_cosim.analysis.table import analysis_rows
from gpi_cosim.batch.sweep import SweepOptions, run_sweep
from gpi_cosim.cli import main
from gpi_cosim.report import build_report, load_store

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "scenarios" / "paper_single_link.toml")


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gpi-cosim: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


def test_analyze_prints_the_table_and_writes_its_files(tmp_path, capsys):
    assert main(["analyze", PAPER]) == 0
    text = capsys.readouterr().out
    assert "largest stable h [ms]" in text and "initial" in text and "final" in text
    assert "delay 0 sample(s), saturation none" in text
    assert main(["analyze", PAPER, "--json", "--out", str(tmp_path / "a")]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert json.loads((tmp_path / "a" / "analysis.json").read_text()) == printed
    for name in ("bode.png", "poles.png"):
        assert (tmp_path / "a" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    library = analyze_scenario(paper_scenario("single_link")).to_dict()
    assert [p["y"] for p in printed["points"]] == [p["y"] for p in library["points"]]
    for ours, theirs in zip(printed["points"], library["points"], strict=True):
        assert ours["spectral_radius"] == theirs["spectral_radius"]
        assert ours["largest_stable_period"] == theirs["largest_stable_period"]
        assert ours["stable"] is True


def test_an_unstable_loop_exits_1(capsys):
    assert main(["analyze", PAPER, "--set", "controller.sample_period=0.2"]) == 1
    assert "UNSTABLE" in capsys.readouterr().out


def test_a_missing_scenario_is_one_line(tmp_path, capsys):
    assert main(["analyze", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in one_error_line(capsys)


def test_a_co_simulation_only_fmu_is_one_line(tmp_path, capsys):
    fmu = built("NoResetLink")[2]  # Co-Simulation only
    data = paper_data("single_link")
    data["plant"] = {"fmu": str(fmu), "input": "torque_cmd", "output": "theta_link",
                     "parameters": {"theta_link_start": "pi"}}
    data["controller"]["model"] = {"kind": "single_link"}
    path = write_scenario(tmp_path, data)
    assert main(["analyze", str(path)]) == 2
    line = one_error_line(capsys)
    assert fmu.name in line and "Model Exchange" in line and "inspect" in line


@pytest.mark.parametrize("bad", ["controller.kind=nothing", "controller.sample_period=-1"])
def test_a_bad_override_is_one_line(bad, capsys):
    assert main(["analyze", PAPER, "--set", bad]) == 2
    assert bad.split("=")[0] in one_error_line(capsys)


def test_the_report_has_the_analysis_of_every_controller(tmp_path):
    data = paper_data("single_link", simulation__stop_time=0.3)
    data["sweep"] = {"zip": {"controller": {"controller.kind": ["gpi", "observer"],
                                            "controller.integrals": [1, 1]}},
                     "grid": {"controller.sample_period": [0.002, 0.001],
                              "plant.parameters.m": [0.6, 0.5]}}
    path = write_scenario(tmp_path, data, "sweep.toml")
    run_sweep(path, tmp_path / "out", SweepOptions(executor="serial", progress=False))
    page = build_report(load_store(tmp_path / "out")).read_text()
    table = page[page.index("The sampled loop, linearized"):page.index("<h3>Worst runs")]
    for kind in ("gpi", "observer"):
        # the nominal plant (m = 0.5, not the first run's 0.6) at the scenario's h = 1 ms
        # (not the first run's 2 ms)
        rows = analysis_rows(analyze_scenario(paper_scenario("single_link", controller__kind=kind)))
        assert f">{kind} m=1<" in table
        for quantity in ("spectral radius", "largest stable h [ms]", "phase margin [deg]"):
            _, values = next(row for row in rows if row[0] == quantity)
            for value in values:
                assert f">{value}<" in table, (quantity, value)


def test_derivatives_that_fail_at_an_operating_point_are_one_line(tmp_path, capsys):
    """BoundedLink's derivatives fail outside |θ| <= theta_max: the final point is outside."""
    fmu = built("BoundedLink")[2]
    data = paper_data("single_link")
    data["plant"] = {"fmu": str(fmu), "input": "T", "output": "theta",
                     "parameters": {"theta_max": 2.0, "theta0": 0.5}}
    data["reference"].update(initial=0.5, final=2.5)
    data["controller"]["model"] = {"kind": "single_link"}
    path = write_scenario(tmp_path, data)
    assert main(["analyze", str(path)]) == 2
    line = one_error_line(capsys)
    assert fmu.name in line and "reference.final" in line and "--at" not in line


def test_an_input_at_its_limit_at_rest_is_stated(capsys):
    """1 N·m cannot hold the link at −π/2 (it needs m g l = 1.96 N·m): the linearized law is
    saturated there, the loop open, its plant's double integrator at z = 1."""
    assert main(["analyze", PAPER, "--set", "controller.torque_limit=1.0"]) == 1
    captured = capsys.readouterr()
    assert "(at its limit)" in captured.out and "UNSTABLE" in captured.out
    assert "saturation [-1, 1] N.m, assumed inactive" in captured.out
    assert captured.err == ""


@pytest.mark.parametrize(("period", "stable"), [(0.05, True), (0.076, False)])
def test_an_unstable_loop_shows_no_margins(period, stable):
    """Beyond the largest stable period (74.8 ms) the loop is unstable: margins counted
    from crossings alone looked healthy there (phase margin 59°); they are not shown."""
    analysis = analyze_scenario(paper_scenario("single_link",
                                               controller__sample_period=period))
    assert all(p.stable == stable for p in analysis.points)
    rows = dict(analysis_rows(analysis))
    for quantity in ("gain margin (increase)", "phase margin [deg]",
                     "delay margin [samples]"):
        shown = rows[quantity]
        assert all((value == "— (unstable)") != stable for value in shown), (quantity, shown)


def test_the_plant_poles_are_complex_in_the_json_at_every_point(tmp_path):
    """[re, im] pairs at both points: the real poles at −π/2 too (a real array of eigvals
    was written as bare numbers, one pole indistinguishable from a pair)."""
    assert main(["analyze", PAPER, "--out", str(tmp_path / "a")]) == 0
    data = json.loads((tmp_path / "a" / "analysis.json").read_text())
    for point in data["points"]:
        assert all(isinstance(pole, list) and len(pole) == 2 for pole in point["plant_poles"])
