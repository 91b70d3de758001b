"""The exported controller FMU is the same controller: closed on the plant FMU in place of
the Python controller, it gives the same loop, for every kind, on both paper scenarios,
with and without perturbations; and bad input is one line and exit status 2.

Both loops run through :func:`gpi_cosim.sim.loop.simulate`, one with the Python
controller and one with :class:`~gpi_cosim.export.fmu_controller.FMUController` (the
plant FMU and the controller FMU, stepped by the master as a host steps them). The C is
the Python law traced (gpi_cosim/export/law_c.py): the same operations in the same order,
so the traces agree to the last bit: every difference is exactly 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gpi_cosim.cli import main
from gpi_cosim.config.load import load_scenario
from gpi_cosim.errors import GpiCosimError
from gpi_cosim.export import export_controller, plant_signals
from gpi_cosim.export.fmu_controller import FMUController, compare_loops
from gpi_cosim.fmi.build import load_plant
from gpi_cosim.sim.loop import build_controller, simulate

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
TOLERANCE = 0.0  # rad: the same doubles, not round-off

#: The controllers of the acceptance: gpi (m = 1, 2), the observer, backward differences,
#: saturation and delay; and the measured-velocity baseline and the GPI observer.
VARIANTS = {
    "gpi m=1": {"integrals": 1},
    "gpi m=2": {"integrals": 2},
    "observer": {"kind": "observer"},
    "backward_difference": {"kind": "backward_difference"},
    "measured_velocity": {"kind": "measured_velocity"},
    "gpi_observer": {"kind": "gpi_observer"},
    "saturation": {"torque_limit": "SATURATES"},
    "delay": {"delay": 1},
}
#: A limit that binds during each paper maneuver (peak |u|: 7.6 N·m and 0.097 N·m).
LIMITS = {"paper_single_link": 4.0, "paper_inertia_wheel": 0.06}
#: Perturbations each plant can take: a parameter jump mid-maneuver, a step disturbance
#: after it, and a quantized, noisy sensor.
PERTURBATIONS = {
    "paper_single_link": {"events": [{"time": 0.8, "parameter": "m", "factor": 1.4}],
                          "disturbance": {"kind": "step", "amplitude": 0.2, "start": 1.6},
                          "sensor": {"counts_per_revolution": 4096, "noise_std": 1e-4,
                                     "seed": 3}},
    "paper_inertia_wheel": {"events": [{"time": 1.5, "parameter": "m2", "factor": 1.2}],
                            "sensor": {"counts_per_revolution": 8192, "noise_std": 5e-5,
                                       "seed": 4}},
}


def scenario(name: str, controller: dict | None = None, perturbed: bool = False, **tables):
    """A scenario file, with ``controller`` keys and whole tables replaced."""
    base = load_scenario(SCENARIOS / f"{name}.toml")
    data = base.data
    for key, value in (controller or {}).items():
        data["controller"][key] = LIMITS[name] if value == "SATURATES" else value
    if perturbed:
        data.update(PERTURBATIONS[name])
    data.update(tables)
    return load_scenario(data, name=base.name, folder=base.folder, label=f"{name}.toml")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """``exported(name, variant)``: the FMU of that controller, built once."""
    folder, cache = tmp_path_factory.mktemp("exported"), {}

    def get(name: str, variant: str, fmi_version: int = 2) -> Path:
        key = (name, variant, fmi_version)
        if key not in cache:
            out = folder / f"{name}_{variant.replace(' ', '_').replace('=', '')}_{fmi_version}.fmu"
            cache[key] = export_controller(scenario(name, VARIANTS[variant]), out, fmi_version)
        return cache[key]
    return get


@pytest.mark.parametrize("perturbed", [False, True], ids=["nominal", "perturbed"])
@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("name", ["paper_single_link", "paper_inertia_wheel"])
def test_the_exported_controller_closes_the_same_loop(name, variant, perturbed, exported):
    fmu = exported(name, variant)
    case = scenario(name, VARIANTS[variant], perturbed)
    difference = compare_loops(case, fmu)
    python = simulate(case)
    assert difference["rows"] == len(python.trace)
    assert difference["output"] <= TOLERANCE
    peak = float(np.max(np.abs(python.trace["control"])))
    assert difference["control"] == 0.0 and difference["velocity_estimate"] == 0.0
    if variant == "saturation":  # the limit did bind, in both
        assert peak == pytest.approx(LIMITS[name])
    # it reached its stop time; lost where GPI m = 1 keeps an offset after the perturbation
    # or the saturated pendulum falls
    assert python.metrics["status"] in ("ok", "lost")


def test_fmi3_is_the_same_controller(exported):
    fmu = exported("paper_inertia_wheel", "gpi_observer", fmi_version=3)
    difference = compare_loops(scenario("paper_inertia_wheel", VARIANTS["gpi_observer"], True), fmu)
    assert difference["output"] <= TOLERANCE


@pytest.mark.parametrize(("plant_scenario", "changes"), [
    ("dc_motor_link", {}),                                   # order 3, voltage
    ("dc_motor_link", {"kind": "observer"}),
    ("flexible_joint", {}),                                  # order 4
    ("flexible_joint", {"kind": "gpi_observer"}),
    ("paper_single_link", {"model": {"kind": "rigid_inertia", "J": 0.08, "c": 0.01}}),
], ids=["dc_motor", "dc_motor observer", "flexible_joint", "flexible_joint gpi_observer",
        "rigid_inertia"])
def test_every_built_in_model_exports_the_same_loop(plant_scenario, changes, tmp_path):
    case = scenario(plant_scenario, changes)
    fmu = export_controller(case, tmp_path / "c.fmu", 3)
    difference = compare_loops(case, fmu)
    assert difference["output"] <= TOLERANCE


def test_an_external_reference_gives_the_same_loop(tmp_path):
    case = scenario("paper_single_link", {"kind": "observer"}, perturbed=True)
    fmu = export_controller(case, tmp_path / "c.fmu", 2, external_reference=True)
    assert compare_loops(case, fmu, external_reference=True)["output"] <= TOLERANCE


def test_a_users_model_with_its_c_hook_exports(tmp_path, monkeypatch):
    """tests/user_models.py's VoltageDrive gives c_terms(): its FMU is its Python loop."""
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    motor = {"J": 0.01, "R": 1.0, "L": 0.04, "k": 0.5, "bandwidth": 25.0}
    case = scenario("dc_motor_link", {"model": {"kind": "user_models:VoltageDrive", **motor}},
                    plant={"model": "DCMotorLink", "parameters": {"m": 0.0}})
    fmu = export_controller(case, tmp_path / "user.fmu")
    assert compare_loops(case, fmu)["output"] <= TOLERANCE


def test_tunable_limits_set_in_the_fmu_saturate_as_the_scenario_does(exported):
    """The limits are parameters: the unlimited FMU with u_max, u_min set is the
    saturating controller."""
    fmu = exported("paper_single_link", "gpi m=1")
    limited = scenario("paper_single_link", {"torque_limit": 4.0})
    twin = build_controller(limited)
    controller = FMUController(fmu, twin, plant_signals(limited, twin), 0.0,
                               parameters={"u_min": -4.0, "u_max": 4.0})
    try:
        mine = simulate(limited, controller=controller).trace
    finally:
        controller.close()
    python = simulate(limited).trace
    assert float(np.max(np.abs(mine["output"] - python["output"]))) <= TOLERANCE
    assert float(np.max(np.abs(python["control"]))) == pytest.approx(4.0)


def test_a_sampled_model_is_co_simulation_only(tmp_path):
    (tmp_path / "model.toml").write_text(
        '[model]\nname = "x"\nstates = []\nfixed_step = "h"\ninterfaces = ["cs", "me"]\n'
        '[[variables]]\nname = "h"\ncausality = "parameter"\nvariability = "fixed"\n'
        'start = 0.01\n')
    with pytest.raises(GpiCosimError, match=r"model\.interfaces: a sampled model"):
        load_plant(tmp_path)


def test_a_model_without_states_must_be_sampled(tmp_path):
    (tmp_path / "model.toml").write_text(
        '[model]\nname = "x"\nstates = []\n[[variables]]\nname = "h"\n'
        'causality = "parameter"\nstart = 0.01\n')
    with pytest.raises(GpiCosimError, match=r"model\.states: .*model\.fixed_step"):
        load_plant(tmp_path)


def _one_line_exit_2(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("gpi-cosim: error: ")
    return err


def test_a_users_model_without_c_is_one_line(tmp_path, capsys):
    case = tmp_path / "user.toml"
    case.write_text((SCENARIOS / "paper_single_link.toml").read_text() +
                    '\n[controller.model]\nkind = "user_models:DampedInertia"\ninertia = 0.08\n')
    (tmp_path / "user_models.py").write_text((Path(__file__).parent / "user_models.py")
                                             .read_text())
    err = _one_line_exit_2(["export", str(case), "--out", str(tmp_path / "c.fmu")], capsys)
    assert "controller.model.kind" in err and "c_terms()" in err
    assert not (tmp_path / "c.fmu").exists()


def test_an_output_folder_that_is_a_file_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "results"
    blocker.write_text("not a folder")
    out = blocker / "controller.fmu"
    err = _one_line_exit_2(["export", str(SCENARIOS / "paper_single_link.toml"), "--out",
                            str(out)], capsys)
    assert str(blocker) in err and "file" in err
    assert blocker.read_text() == "not a folder"


def test_out_naming_a_folder_is_one_line(tmp_path, capsys):
    err = _one_line_exit_2(["export", str(SCENARIOS / "paper_single_link.toml"), "--out",
                            str(tmp_path)], capsys)
    assert "is a folder" in err


def test_the_command_verifies_its_fmu(tmp_path, capsys):
    out = tmp_path / "arm.fmu"
    assert main(["export", str(SCENARIOS / "paper_single_link.toml"), "--out", str(out),
                 "--fmi-version", "3", "--set", "controller.kind=backward_difference"]) == 0
    printed = capsys.readouterr().out
    assert "same loop" in printed and out.is_file()


@pytest.mark.parametrize("scenario", ["paper_single_link.toml", "motor_arm.toml"])
def test_the_verification_of_a_model_exchange_plant_is_the_same_loop(scenario, tmp_path,
                                                                     capsys):
    """On a Model Exchange plant the loop in C integrates with its own CVODE, not fmpy's
    that the FMU's loop steps: the verification runs both loops the same way, so a
    correct FMU is the same loop to the bit (it was 'DIFFERENT' by 1e-9 rad, exit 1)."""
    out = tmp_path / "me.fmu"
    assert main(["export", str(SCENARIOS / scenario), "--out", str(out),
                 "--set", "plant.interface=me"]) == 0
    printed = capsys.readouterr().out
    assert "max |Δy| = 0 rad" in printed and "(same loop)" in printed, printed


@pytest.mark.parametrize("delay", [0, 1])
def test_the_model_structure_states_a_delays_missing_feedthrough(delay, tmp_path):
    """With a sample of delay, u at t_k was computed at t_(k−1): it does not depend on
    the y given at t_k (checked on the FMU: two y give one u), and the ModelStructure
    says so, so a host sees no algebraic loop; without, u depends on y."""
    import re
    import shutil
    import zipfile

    import fmpy
    from fmpy.fmi2 import FMU2Slave

    out = tmp_path / "c.fmu"
    assert main(["export", str(SCENARIOS / "paper_single_link.toml"), "--out", str(out),
                 "--set", f"controller.delay={delay}"]) == 0
    xml = zipfile.ZipFile(out).read("modelDescription.xml").decode()
    md = fmpy.read_model_description(str(out))
    index = {v.name: i + 1 for i, v in enumerate(md.modelVariables)}
    refs = {v.name: v.valueReference for v in md.modelVariables}
    (u_deps,) = re.findall(rf'<Unknown index="{index["u"]}" dependencies="([^"]*)"', xml)
    assert u_deps == ("" if delay else str(index["y"]))
    unzipped = fmpy.extract(str(out))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(0.0, 1e-3)
    values = []
    for y in (2.0, 3.0):  # two y given at t = 1 ms, before u is read there
        slave.setReal([refs["y"]], [y])
        values.append(slave.getReal([refs["u"]])[0])
    slave.terminate()
    slave.freeInstance()
    shutil.rmtree(unzipped, ignore_errors=True)
    assert (values[0] == values[1]) == bool(delay), values
