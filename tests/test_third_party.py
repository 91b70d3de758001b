"""Third-party FMUs in the loop: scenarios written only in the FMU's own names and units.

The FMUs are built from tests/fmus/ (see ``third_party_fmus``). Each scenario is a TOML
file beside a copy of its FMU, so ``plant.fmu`` is relative to the scenario, as a user
writes it. The loops must meet the bounds of the paper loops on our own plants
(test_master.py): final |e| < 1e-4 rad and max |e| < 5e-3 rad at h = 1 ms.
"""

from __future__ import annotations

import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from paper import paper_data, paper_scenario
from paper import write_scenario as write_toml
from third_party_fmus import rewrite_zip, test_fmus  # noqa: F401 (fixture)

from gpi_cosim import load_scenario, simulate
from gpi_cosim.cli import main
from gpi_cosim.errors import FmuError
from gpi_cosim.sim.loop import open_plant

FINAL_BOUND = 1e-4  # rad
MAX_BOUND = 5e-3  # rad

SINGLE_LINK = {"kind": "single_link", "m": 0.5, "l": 0.4, "g": 9.8}
SWING = {"initial": "pi", "final": "-pi/2", "t_start": 0.4, "t_end": 1.2}
DRIVE_STEP = {"initial": 0.0, "final": 1.0, "t_start": 0.2, "t_end": 1.0}


def write_scenario(folder, fmu, plant: dict, model: dict, reference: dict, *,
                   design: dict | None = None, controller: dict | None = None,
                   stop_time: float = 2.0, name: str = "scenario"):
    """``folder/name.toml`` with a copy of ``fmu`` beside it; returns the scenario path."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(fmu, folder / fmu.name)
    data = {
        "name": name,
        "plant": {"fmu": fmu.name, **plant},
        "reference": {"kind": "smooth_step", **reference},
        "controller": {"kind": "gpi", "sample_period": 1e-3, **(controller or {}),
                       "model": model},
        "simulation": {"stop_time": stop_time},
    }
    if design:
        data["controller"]["design"] = design
    return write_toml(folder, data, f"{name}.toml")


# Each case: FMU (name, FMI version), [plant] in the FMU's names, [controller.model],
# reference, [controller.design].
PHYSICAL = {"time": "physical", "chi": 0.85, "wn": 10.0, "beta": 10.0}
CASES = {
    "degrees-fmi2-cs": (("DegreePendulum", 2),
                        {"input": "M_in", "output": "phi_deg", "interface": "cs"},
                        SINGLE_LINK, SWING, None),
    "degrees-fmi2-me": (("DegreePendulum", 2),
                        {"input": "M_in", "output": "phi_deg", "interface": "me"},
                        SINGLE_LINK, SWING, None),
    "degrees-fmi3-auto": (("DegreePendulum", 3),
                          {"input": "M_in", "output": "phi_deg", "interface": "auto"},
                          SINGLE_LINK, SWING, None),
    "fmi3-only-rpm": (("Fmi3OnlyArm", 3),
                      {"input": "u_motor", "output": "angle", "velocity": "speed"},
                      {**SINGLE_LINK, "c": 0.01}, SWING, None),
    "me-only-auto": (("MeOnlyLink", 2), {"input": "tau_motor", "output": "q"},
                     SINGLE_LINK, SWING, None),
    "no-reset-fmi2": (("NoResetLink", 2), {"input": "torque_cmd", "output": "theta_link"},
                      SINGLE_LINK, SWING, None),
    "no-reset-fmi3": (("NoResetLink", 3), {"input": "torque_cmd", "output": "theta_link"},
                      SINGLE_LINK, SWING, None),
    "linear-drive-rigid-inertia": (
        ("LinearDrive", 2), {"input": "drive_torque", "output": "shaft_angle"},
        {"kind": "rigid_inertia", "J": 0.01, "c": 0.05, "k": 1.0}, DRIVE_STEP, PHYSICAL),
    "linear-drive-user-model": (
        ("LinearDrive", 2), {"input": "drive_torque", "output": "shaft_angle"},
        {"kind": "user_models:DampedInertia", "inertia": 0.01, "damping": 0.05, "gear": 1.0,
         "bandwidth": 10.0},
        DRIVE_STEP, {"time": "normalized", "chi": 0.85, "wn": 1.0, "beta": 1.0}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_gpi_closes_the_loop_in_the_fmus_own_names(case, test_fmus, tmp_path):  # noqa: F811
    (name, version), plant, model, reference, design = CASES[case]
    path = write_scenario(tmp_path, test_fmus[name][version], plant, model, reference,
                          design=design)
    result = simulate(load_scenario(path))
    m = result.metrics
    assert m["status"] == "ok", m
    assert m["final_abs_error"] < FINAL_BOUND, m
    assert m["max_abs_error"] < MAX_BOUND, m
    trace = result.trace
    assert trace["output"].iloc[0] == pytest.approx(
        reference["initial"] if isinstance(reference["initial"], float) else math.pi, abs=1e-12)


def test_the_degree_pendulum_gives_the_trace_of_our_plant_in_radians(test_fmus, tmp_path):  # noqa: F811
    """Same physics in other units: the loop must not notice the FMU works in degrees."""
    path = write_scenario(tmp_path, test_fmus["DegreePendulum"][2],
                          {"input": "M_in", "output": "phi_deg", "record": ["phi_dot_deg"]},
                          SINGLE_LINK, SWING,
                          design={"time": "normalized", "chi": 0.85, "wn": 2.0, "beta": 2.0})
    ours = simulate(paper_scenario("single_link", simulation__stop_time=2.0)).trace
    theirs = simulate(load_scenario(path)).trace
    assert np.array_equal(ours["time"], theirs["time"])
    assert np.max(np.abs(theirs["output"] - ours["output"])) < 1e-9
    assert np.max(np.abs(theirs["control"] - ours["control"])) < 1e-6
    # A recorded variable keeps the FMU's unit: deg/s here, rad/s on our plant.
    assert np.max(np.abs(np.radians(theirs["phi_dot_deg"]) - ours["omega"])) < 1e-7
    assert theirs["output"].iloc[-1] == pytest.approx(-math.pi / 2, abs=FINAL_BOUND)


@pytest.mark.parametrize("name, velocity", [("DegreePendulum", "phi_dot_deg"),
                                            ("Fmi3OnlyArm", "speed")])
def test_a_measured_velocity_in_deg_s_or_rpm_is_converted(name, velocity, test_fmus,  # noqa: F811
                                                          tmp_path):
    """The measured-velocity baseline diverges unless deg/s and rpm become rad/s."""
    inputs = {"DegreePendulum": ("M_in", "phi_deg"), "Fmi3OnlyArm": ("u_motor", "angle")}
    version = 3 if name == "Fmi3OnlyArm" else 2
    model = {**SINGLE_LINK, "c": 0.01} if name == "Fmi3OnlyArm" else SINGLE_LINK
    u, y = inputs[name]
    path = write_scenario(tmp_path, test_fmus[name][version],
                          {"input": u, "output": y, "velocity": velocity}, model, SWING,
                          controller={"kind": "measured_velocity"})
    m = simulate(load_scenario(path)).metrics
    assert m["status"] == "ok" and m["max_abs_error"] < MAX_BOUND, m


def test_an_fmu_without_reset_is_reinstantiated_and_repeats_its_run(test_fmus, tmp_path):  # noqa: F811
    path = write_scenario(tmp_path, test_fmus["NoResetLink"][2],
                          {"input": "torque_cmd", "output": "theta_link"}, SINGLE_LINK, SWING,
                          stop_time=1.5)
    scenario = load_scenario(path)
    plant = open_plant(scenario)
    try:
        first = simulate(scenario, plant).trace
        second = simulate(scenario, plant).trace
        assert plant.can_reset is False
    finally:
        plant.close()
    assert np.array_equal(first["output"], second["output"])


def test_an_me_only_fmu_refuses_co_simulation(test_fmus, tmp_path):  # noqa: F811
    path = write_scenario(tmp_path, test_fmus["MeOnlyLink"][2],
                          {"input": "tau_motor", "output": "q", "interface": "cs"},
                          SINGLE_LINK, SWING)
    with pytest.raises(FmuError, match=r"offers no CS interface .*me"):
        simulate(load_scenario(path))


# --- bad input: one line naming the file and the fix, exit 2, no output folder ------------


def run_cli(scenario, tmp_path, capfd):
    out = tmp_path / "out"
    code = main(["run", str(scenario), "--out", str(out)])
    captured = capfd.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, captured
    assert len(lines) == 1, captured.err
    assert not out.exists()
    assert not list(tmp_path.glob(".gpi-cosim-*"))
    return lines[0]


def pendulum_scenario(tmp_path, fmu, **plant):
    return write_scenario(tmp_path, fmu, {"input": "M_in", "output": "phi_deg", **plant},
                          SINGLE_LINK, SWING)


def test_a_variable_the_fmu_lacks_lists_the_three_closest_names(test_fmus, tmp_path, capfd):  # noqa: F811
    path = pendulum_scenario(tmp_path, test_fmus["DegreePendulum"][2], output="phi")
    line = run_cli(path, tmp_path, capfd)
    assert str(path) in line and "plant.output" in line and "'phi'" in line
    outputs, _, others = line.split("closest outputs: ")[1].split(" (")[0].partition(
        "; other names: ")
    closest = outputs.split(", ") + (others.split(", ") if others else [])
    assert len(closest) == 3 and closest[0] == "phi_deg"  # the outputs first
    assert "gpi-cosim inspect" in line


def test_an_output_that_is_not_an_output(test_fmus, tmp_path, capfd):  # noqa: F811
    path = pendulum_scenario(tmp_path, test_fmus["DegreePendulum"][2], output="mass")
    line = run_cli(path, tmp_path, capfd)
    assert str(path) in line and "plant.output" in line and "not an output" in line
    assert "phi_deg" in line and "phi_dot_deg" in line  # the outputs that would fit


def test_an_input_that_is_not_an_input(test_fmus, tmp_path, capfd):  # noqa: F811
    path = pendulum_scenario(tmp_path, test_fmus["DegreePendulum"][2], input="phi_deg")
    line = run_cli(path, tmp_path, capfd)
    assert "plant.input" in line and "not an input" in line and "M_in" in line


def test_an_incompatible_unit(test_fmus, tmp_path, capfd):  # noqa: F811
    path = write_scenario(tmp_path, test_fmus["LinearDrive"][2],
                          {"input": "drive_torque", "output": "carriage_position"},
                          {"kind": "rigid_inertia", "J": 0.01, "c": 0.05}, DRIVE_STEP)
    line = run_cli(path, tmp_path, capfd)
    assert str(path) in line and "plant.output" in line and "carriage_position" in line
    assert "'m'" in line and "angle" in line and "rad" in line


def test_a_velocity_in_an_angle_unit_is_refused(test_fmus, tmp_path, capfd):  # noqa: F811
    path = pendulum_scenario(tmp_path, test_fmus["DegreePendulum"][2], velocity="phi_deg")
    line = run_cli(path, tmp_path, capfd)
    assert "plant.velocity" in line and "'deg'" in line and "rad/s" in line


def test_an_fmu_with_no_binary_for_this_platform_lists_its_platforms(test_fmus, tmp_path,  # noqa: F811
                                                                     capfd):
    built = test_fmus["DegreePendulum"][2]
    (tmp_path / "mac").mkdir()
    foreign = rewrite_zip(built, tmp_path / "mac" / built.name,
                          rename=lambda n: n.replace("binaries/linux64", "binaries/darwin64")
                          .replace(".so", ".dylib"),
                          drop=("sources/",))
    path = pendulum_scenario(tmp_path / "run", foreign)
    line = run_cli(path, tmp_path / "run", capfd)
    assert built.name in line and "no binary for this platform" in line
    assert "darwin64" in line


def test_a_source_fmu_is_built_and_its_compile_error_is_one_line(test_fmus, tmp_path,  # noqa: F811
                                                                  capfd):
    """An FMU with sources and no binary is built on opening (the same run as with its
    binary); sources that do not compile are one line with the compiler's first error
    and the full log, which holds the compiler's output."""

    built = test_fmus["DegreePendulum"][2]
    (tmp_path / "src").mkdir()
    sources = rewrite_zip(built, tmp_path / "src" / built.name, drop=("binaries/",))
    here = simulate(load_scenario(pendulum_scenario(tmp_path / "a", built))).metrics
    from gpi_cosim.fmi.plant import SourceBuilt

    with pytest.warns(SourceBuilt, match=r"compiled from its sources for linux64 \(its "
                                         r"binaries are for no platform\)"):
        there = simulate(load_scenario(pendulum_scenario(tmp_path / "b", sources))).metrics
    assert here == there
    with zipfile.ZipFile(built) as archive:
        model = archive.read("sources/model.c")
    (tmp_path / "broken").mkdir()
    broken = rewrite_zip(built, tmp_path / "broken" / built.name, drop=("binaries/",),
                         replace={"sources/model.c": b"#error broken on purpose\n" + model})
    line = run_cli(pendulum_scenario(tmp_path / "run", broken), tmp_path / "run", capfd)
    assert "building its sources failed (sources/model.c:1:2: error: #error broken on " \
           "purpose)" in line, line
    log = Path(line.rpartition("full log: ")[2])
    assert "#error broken on purpose" in log.read_text()


def test_a_binary_not_named_after_the_model_identifier_is_one_line(test_fmus, tmp_path,  # noqa: F811
                                                                    capfd):
    built = test_fmus["DegreePendulum"][2]
    (tmp_path / "src").mkdir()
    renamed = rewrite_zip(built, tmp_path / "src" / built.name, drop=("sources/",),
                          rename=lambda n: n.replace("DegreePendulum.so", "DP.so"))
    line = run_cli(pendulum_scenario(tmp_path / "run", renamed), tmp_path / "run", capfd)
    assert "its binary should be binaries/linux64/DegreePendulum.so (the modelIdentifier " \
           "'DegreePendulum'), but binaries/ holds linux64/DP.so" in line


@pytest.mark.parametrize("version, folder", [(2, "x86_64-linux"), (3, "linux64")])
def test_a_binary_in_the_other_standards_folder_is_used_with_a_warning(
        test_fmus, tmp_path, capfd, version, folder):  # noqa: F811
    """FMI 2.0 names the folder linux64, FMI 3.0 x86_64-linux: an FMU with the other's
    name runs as the conformant one, with one warning; --strict refuses it."""
    built = test_fmus["DegreePendulum"][version]
    own = "linux64" if version == 2 else "x86_64-linux"
    (tmp_path / "src").mkdir()
    moved = rewrite_zip(built, tmp_path / "src" / built.name, drop=("sources/",),
                        rename=lambda n: n.replace(f"binaries/{own}/", f"binaries/{folder}/"))
    path = pendulum_scenario(tmp_path / "run", moved)
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--no-plot"]) in (0, 1)
    warned = [line for line in capfd.readouterr().err.splitlines() if "warning" in line]
    copied = tmp_path / "run" / built.name  # the scenario's copy of the FMU
    assert warned == [f"gpi-cosim: warning: {copied}: its binary is in binaries/{folder}/, "
                      f"which FMI {version}.0 names binaries/{own}/; loaded from there"]
    here = simulate(load_scenario(pendulum_scenario(tmp_path / "a", built))).metrics
    assert simulate(load_scenario(path)).metrics == here
    assert main(["run", str(path), "--out", str(tmp_path / "s"), "--no-plot",
                 "--strict"]) == 2
    assert f"move the binary to binaries/{own}/" in capfd.readouterr().err


def test_a_zip_that_is_not_an_fmu(tmp_path, capfd):
    import zipfile

    fake = tmp_path / "src" / "plant.fmu"
    fake.parent.mkdir()
    with zipfile.ZipFile(fake, "w") as archive:
        archive.writestr("README.txt", "not a model")
    path = pendulum_scenario(tmp_path / "run", fake)
    line = run_cli(path, tmp_path / "run", capfd)
    assert "plant.fmu" in line and "not an FMU" in line and "export" in line


def test_a_file_that_is_not_a_zip(tmp_path, capfd):
    fake = tmp_path / "src" / "plant.fmu"
    fake.parent.mkdir()
    fake.write_text("hello")
    line = run_cli(pendulum_scenario(tmp_path / "run", fake), tmp_path / "run", capfd)
    assert "plant.fmu" in line and "not a zip archive" in line and "export the FMU again" \
        in line and "FMI 2.0 or 3.0" not in line  # a damaged file, not a version's matter
    fake.write_bytes(b"")
    line = run_cli(pendulum_scenario(tmp_path / "run", fake), tmp_path / "run", capfd)
    assert "not an FMU (an empty file)" in line


def test_an_fmu_zipped_as_its_folder_says_to_zip_the_contents(test_fmus, tmp_path,  # noqa: F811
                                                              capfd):
    built = test_fmus["DegreePendulum"][2]
    (tmp_path / "src").mkdir()
    nested = rewrite_zip(built, tmp_path / "src" / built.name,
                         rename=lambda name: f"DegreePendulum/{name}")
    line = run_cli(pendulum_scenario(tmp_path / "run", nested), tmp_path / "run", capfd)
    assert "the archive holds DegreePendulum/modelDescription.xml, not modelDescription.xml " \
           "at its root; zip the folder's contents, not the folder" in line


@pytest.mark.parametrize("damage", ["broken XML", "missing valueReference"])
def test_an_invalid_model_description(damage, test_fmus, tmp_path, capfd):  # noqa: F811
    import zipfile

    built = test_fmus["DegreePendulum"][2]
    with zipfile.ZipFile(built) as archive:
        xml = archive.read("modelDescription.xml").decode()
    if damage == "broken XML":
        xml = xml[: len(xml) // 2]
    else:
        xml = xml.replace('valueReference="1"', "", 1)
    (tmp_path / "src").mkdir()
    bad = rewrite_zip(built, tmp_path / "src" / built.name,
                      replace={"modelDescription.xml": xml.encode()})
    line = run_cli(pendulum_scenario(tmp_path / "run", bad), tmp_path / "run", capfd)
    assert built.name in line and "invalid modelDescription.xml" in line
    assert "gpi-cosim check" in line


def test_an_unknown_user_model_is_a_scenario_error(test_fmus, tmp_path, capfd):  # noqa: F811
    path = write_scenario(tmp_path, test_fmus["LinearDrive"][2],
                          {"input": "drive_torque", "output": "shaft_angle"},
                          {"kind": "user_models:NoSuchModel", "inertia": 0.01}, DRIVE_STEP)
    line = run_cli(path, tmp_path, capfd)
    assert str(path) in line and "controller.model.kind" in line


@pytest.mark.parametrize("engine", ["python", "native"])
def test_a_derivative_the_fmu_refuses_mid_run_is_one_line_with_its_message(
        test_fmus, tmp_path, capfd, engine):  # noqa: F811
    """BoundedLink's derivatives fail once |θ| > theta_max: both loops say so in one line
    quoting the FMU, without the solver library's build paths."""
    fmu = test_fmus["BoundedLink"][2]
    data = paper_data("single_link", simulation__stop_time=0.3, simulation__engine=engine,
                      reference__initial=0.0, reference__final=1.0, reference__t_start=0.1,
                      reference__t_end=0.2)
    data["plant"] = {"fmu": str(fmu), "input": "T", "output": "theta", "interface": "me",
                     "parameters": {"theta_max": 0.5}}
    data["controller"]["model"] = {"kind": "single_link", "m": 0.5, "l": 0.4}
    line = run_cli(write_toml(tmp_path, data, "bounded.toml"), tmp_path, capfd)
    assert "fmi2GetDerivatives: theta is outside [-theta_max, theta_max]" in line, line
    assert "/home/" not in line and "sundials" not in line


def test_inspect_keeps_a_multi_line_description_on_its_row(test_fmus, tmp_path, capsys):  # noqa: F811
    """Simulink writes descriptions with line breaks and tabs: each row stays one line."""
    built = test_fmus["DegreePendulum"][2]
    with zipfile.ZipFile(built) as archive:
        xml = archive.read("modelDescription.xml").decode()
    xml = xml.replace('description="torque at the pivot"',
                      'description="torque&#10;at the&#9;pivot&#13;&#10;(N.m)"')
    xml = xml.replace('description="Pendulum with', 'description="Pendulum&#10;with', 1)
    path = rewrite_zip(built, tmp_path / "simulink.fmu",
                       replace={"modelDescription.xml": xml.encode()})
    assert main(["inspect", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert all(line.startswith("  ") for line in lines[1:])  # no row broken off
    assert any(line.split()[:1] == ["M_in"] and line.endswith("torque at the pivot (N.m)")
               for line in lines)
    assert "DegreePendulum: Pendulum with its angle" in lines[1]
