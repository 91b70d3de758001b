"""Long work shows progress on stderr, results stay on stdout, and builds leave no logs
unless they fail (or warn)."""

import shutil

import pytest

from gpi_cosim.cli import main
from gpi_cosim.errors import BuildError
from gpi_cosim.fmi.build import build_plant, fmu_path, load_plant, plant_names, source_root


@pytest.mark.parametrize("plant", ["SingleLinkManipulator", "DCMotorElectrics"])
def test_fmus_build_says_what_and_where_and_leaves_only_fmus(plant, tmp_path, capsys):
    out = tmp_path / "built"
    assert main(["fmus", "build", plant, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    versions = load_plant(source_root() / plant).fmi_versions
    expected = sorted(f"{plant}_fmi{v}.fmu" for v in versions)
    assert sorted(p.name for p in out.iterdir()) == expected  # no .log beside them
    assert sorted(line.rsplit("/", 1)[1] for line in captured.out.splitlines()) == expected
    (line,) = captured.err.splitlines()
    assert plant in line and str(out.resolve()) in line
    assert all(f"FMI {v}" in line for v in versions)


def test_a_failed_build_keeps_its_log(tmp_path):
    plant_dir = tmp_path / "SingleLinkManipulator"
    shutil.copytree(source_root() / "SingleLinkManipulator", plant_dir)
    model_c = plant_dir / "model.c"
    model_c.write_text(model_c.read_text() + "\nint broken(void) { return undeclared_name; }\n")
    out = tmp_path / "out"
    with pytest.raises(BuildError, match="undeclared_name.*full log: ") as error:
        build_plant(plant_dir, out)
    logs = list(out.glob("*.log"))
    assert len(logs) == 1 and str(logs[0]) in str(error.value)
    assert "undeclared_name" in logs[0].read_text()
    assert not list(out.glob("*.fmu"))


def test_first_use_says_it_builds_into_the_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GPI_COSIM_CACHE", str(tmp_path / "cache"))
    plant = "SingleLinkManipulator"
    path = fmu_path(plant, 2)
    (line,) = capsys.readouterr().err.splitlines()  # stderr is not a terminal here
    assert plant in line and str(tmp_path / "cache") in line and "GPI_COSIM_CACHE" in line
    assert not list(path.parent.glob("*.log"))
    assert fmu_path(plant, 3).is_file()
    assert capsys.readouterr().err == ""  # built once: nothing more to say
    assert main(["fmus", "build", plant]) == 0
    err = capsys.readouterr().err
    assert str(tmp_path / "cache") in err and "up to date" in err
    assert plant in plant_names()


def test_building_a_report_shows_its_steps(tmp_path, capsys):
    from paper import paper_data, write_scenario

    data = paper_data("single_link", simulation__stop_time=0.5)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"],
                              "plant.parameters.m": [0.5, 0.6]}}
    out = tmp_path / "out"
    assert main(["sweep", str(write_scenario(tmp_path, data)), "--out", str(out),
                 "--serial"]) == 0
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip().splitlines() == [f"{out}/report.html: 4 runs: 4 ok"]
    steps = captured.err.strip().splitlines()
    assert len(steps) >= 4 and all(s.startswith("gpi-cosim: report: ") for s in steps)
    written = sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".csv", ".html"))
    assert f"4 runs of {out}, {len(written)} files to write" in steps[0]
    assert any("SingleLinkManipulator" in s and "(4 runs)" in s for s in steps)
    assert steps[-1].endswith(f"{len(written)} files written into {out}")


def test_off_a_terminal_a_sweep_writes_whole_progress_lines(tmp_path, capsys, monkeypatch):
    """A log file gets lines, not a bar's carriage returns: one every EVERY seconds (0
    here: one per run) and one at the end unless the last said it, counting the runs."""
    from paper import paper_data

    import gpi_cosim.batch.progress as progress
    from gpi_cosim import load_scenario
    from gpi_cosim.batch.plan import plan_sweep
    from gpi_cosim.batch.sweep import SweepOptions, run_sweep

    data = paper_data("single_link", simulation__stop_time=0.5, reference__t_end=0.5)
    data["sweep"] = {"grid": {"controller.design.wn": [1.5, 2.0, 2.5]}}
    monkeypatch.setattr(progress, "EVERY", 0.0)
    run_sweep(plan_sweep(load_scenario(data, name="lines")), tmp_path / "out",
              SweepOptions(executor="serial", progress=True))
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = [line for line in err.splitlines() if line.startswith("lines: ")]
    assert [line.split(",")[0] for line in lines] == [
        "lines: 1/3 runs (33%)", "lines: 2/3 runs (67%)", "lines: 3/3 runs (100%)"]
    assert all(" run/s, " in line for line in lines)
