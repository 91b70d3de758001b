"""Systems of FMUs: a system is a plant like any other.

A system of one component must give the same trace as its FMU used directly, bit for
bit; connections must carry values with their unit conversion; bad systems give one line.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from system_drive import drive as _drive
from third_party_fmus import test_fmus  # noqa: F401 - the fixture

from gpi_cosim import load_scenario, simulate
from gpi_cosim.errors import FmuError, ScenarioError

BASE = {"reference": {"initial": "pi", "final": "-pi/2", "t_start": 0.4, "t_end": 1.2},
        "controller": {"sample_period": 1e-3, "model": {"kind": "single_link"}},
        "simulation": {"stop_time": 2.0},
        "events": [{"time": 0.8, "parameter": "m", "factor": 1.5}],
        "disturbance": {"kind": "step", "amplitude": 0.1, "start": 1.5}}


def arm_system(**plant):
    events = [{"time": 0.8, "parameter": "arm.m", "factor": 1.5}]
    return {**BASE, "events": events, "plant": {
        "components": [{"name": "arm", "model": "SingleLinkManipulator"}],
        "input": "arm.T", "output": "arm.theta", "disturbance": "arm.T_dist",
        "record": ["arm.omega"], "parameters": {"arm.theta0": "pi"}, **plant}}


@pytest.mark.parametrize("engine", ["python", "native"])
@pytest.mark.parametrize("interface", ["cs", "me"])
def test_a_system_of_one_component_is_bit_identical_to_its_fmu(interface, engine):
    """A system of one FMU runs as the FMU alone, by either engine."""
    simulation = {**BASE["simulation"], "engine": engine}
    direct = simulate(load_scenario({**BASE, "simulation": simulation,
                                     "plant": {"model": "SingleLinkManipulator",
                                               "interface": interface,
                                               "parameters": {"theta0": "pi"}}})).trace
    system = simulate(load_scenario({**arm_system(interface=interface),
                                     "simulation": simulation})).trace
    assert np.array_equal(direct["output"], system["output"])
    assert np.array_equal(direct["control"], system["control"])
    assert np.array_equal(direct["omega"], system["arm.omega"])


BAD = [
    ({"connections": [{"from": "motor.tau", "to": "arm.T"}]},
     ScenarioError, r"plant\.connections\[0\]\.from: must be \"component\.variable\""),
    ({"components": [{"name": "arm", "model": "SingleLinkManipulator"},
                     {"name": "arm", "model": "SingleLinkManipulator"}]},
     ScenarioError, r"plant\.components: two components are named 'arm'"),
    ({"components": [{"name": "arm"}]}, ScenarioError,
     r"plant\.components\[0\]: give either model"),
    ({"components": [{"name": "arm", "fmu": "missing.fmu"}]}, FmuError,
     r"component 'arm': .*missing\.fmu: no such FMU file"),
    ({"output": "arm.nothing"}, FmuError, r"plant\.output: the system 'plant' has no variable"),
    ({"connections": [{"from": "arm.theta", "to": "arm.omega"}]}, ScenarioError,
     r"connection to 'arm\.omega': it is an output, not an input"),
    ({"connections": [{"from": "arm.theta_upright", "to": "arm.T_dist"}]}, ScenarioError,
     r"connection from 'arm\.theta_upright': it is a local, not an output"),
    ({"connections": [{"from": "arm.omega", "to": "arm.T_dist"}]}, ScenarioError,
     r"'arm\.omega' \(rad/s\) cannot drive 'arm\.T_dist' \(N\.m\)"),
    ({"connections": [{"from": "arm.T", "to": "arm.T_dist"},
                      {"from": "arm.T", "to": "arm.T_dist"}]}, ScenarioError,
     r"'arm\.T_dist' is driven twice"),
    ({"components": [{"name": "arm", "model": "SingleLinkManipulator",
                      "implementation": "me"}], "interface": "auto",
      "fmi_version": 3}, None, None),
]


@pytest.mark.parametrize(("plant", "error", "message"), BAD)
def test_a_bad_system_is_one_line_naming_the_key(plant, error, message):
    def run():
        return simulate(load_scenario(arm_system(**plant)))
    if error is None:  # it runs; GPI m = 1 keeps an offset after the 50 % mass jump
        assert run().metrics["status"] == "lost"
        return
    with pytest.raises(error, match=message) as raised:
        run()
    assert "\n" not in str(raised.value)


def test_a_connection_carries_its_factor_and_offset():
    """arm.omega [rad/s] into the motor's speed input as −0.2·ω + 0.05 rad/s, set at the
    start and again before each step."""
    from gpi_cosim.sim.loop import open_plant

    data = arm_system(connections=[{"from": "arm.omega", "to": "motor.w", "factor": -0.2,
                                    "offset": 0.05}])
    data["plant"]["components"].append({"name": "motor", "model": "DCMotorElectrics"})
    plant = open_plant(load_scenario(data))
    try:
        plant.start({"arm.theta0": 0.5, "arm.omega0": 2.0})
        assert plant.get(["motor.w"]) == pytest.approx([-0.2 * 2.0 + 0.05])
        step = plant.stepper()
        assert plant.order == ["arm", "motor"]  # the arm feeds the motor: it steps first
        assert step(0.0, 1e-3) == 0            # Gauss-Seidel: the motor reads ω(t + h)
        omega, speed = plant.get(["arm.omega", "motor.w"])
        assert omega != 2.0 and speed == pytest.approx(-0.2 * omega + 0.05)
    finally:
        plant.close()


# --- the motor + arm system against its monolithic twin ------------------------------------

MOTOR_ARM = {"components": [{"name": "motor", "model": "DCMotorElectrics"},
                            {"name": "arm", "model": "SingleLinkManipulator"}],
             "connections": [{"from": "arm.omega", "to": "motor.w"},
                             {"from": "motor.tau", "to": "arm.T"}],
             "input": "motor.U", "output": "arm.theta"}


def _open(plant):
    from gpi_cosim.sim.loop import open_plant

    return open_plant(load_scenario({
        "plant": plant, "reference": {"initial": 1.0, "final": 1.0, "t_end": 1.0},
        "controller": {"model": {"kind": "dc_motor", "J": 0.08, "R": 1.0, "k": 0.5,
                                 "L": 0.04}},
        "simulation": {"stop_time": 1.0}}))


@pytest.fixture(scope="module")
def monolithic():
    """DCMotorLink with no rotor inertia: the same equations in one FMU, every 0.1 ms."""
    from gpi_cosim.fmi.build import fmu_path
    from gpi_cosim.fmi.plant import Plant

    return _drive(Plant(fmu_path("DCMotorLink", 2), interface="me"), 1e-4, ["U", "theta"],
                  {"J": 0.0, "theta0": 1.0})


def test_model_exchange_components_integrate_as_one_ode(monolithic):
    system = _drive(_open({**MOTOR_ARM, "interface": "me"}), 1e-4, ["motor.U", "arm.theta"],
                    {"arm.theta0": 1.0})
    assert np.ptp(system) > 0.1  # it moved
    assert np.max(np.abs(system - monolithic)) < 1e-6


def test_gauss_seidel_and_jacobi_converge_at_order_one_and_gauss_seidel_is_closer(monolithic):
    errors = {}
    for coupling in ("gauss-seidel", "jacobi"):
        for h in (4e-4, 2e-4, 1e-4):
            got = _drive(_open({**MOTOR_ARM, "interface": "cs", "coupling": coupling}), h,
                         ["motor.U", "arm.theta"], {"arm.theta0": 1.0})
            stride = round(h / 1e-4)
            errors[coupling, h] = np.max(np.abs(got - monolithic[stride - 1::stride]))
        for coarse, fine in ((4e-4, 2e-4), (2e-4, 1e-4)):
            order = np.log2(errors[coupling, coarse] / errors[coupling, fine])
            assert order == pytest.approx(1.0, abs=0.1), (coupling, order)
    for h in (4e-4, 2e-4, 1e-4):
        assert errors["gauss-seidel", h] < errors["jacobi", h]


def test_an_algebraic_loop_is_refused_before_the_run_naming_the_cycle(test_fmus):  # noqa: F811
    gain = str(test_fmus["FeedthroughGain"][2])
    plant = {"components": [{"name": "a", "fmu": gain}, {"name": "b", "fmu": gain},
                            {"name": "arm", "model": "SingleLinkManipulator"}],
             "connections": [{"from": "a.y", "to": "b.u"}, {"from": "b.y", "to": "a.u"}],
             "input": "arm.T", "output": "arm.theta"}
    with pytest.raises(ScenarioError, match=r"algebraic loop (a\.y → b\.u → b\.y → a\.u → a\.y|"
                       r"a\.u → a\.y → b\.u → b\.y → a\.u|b\.u → b\.y → a\.u → a\.y → b\.u|"
                       r"b\.y → a\.u → a\.y → b\.u → b\.y)"):
        _open(plant)
    plant["connections"] = plant["connections"][:1]  # a chain, not a ring: fine
    _open(plant).close()


def test_the_loop_replaces_a_connection_that_drives_its_input_and_says_so_once():
    """The motor drives the arm's torque input; the loop's torque replaces it, so the arm
    runs as it does alone (the motor, still fed the arm's speed, acts on nothing)."""
    from gpi_cosim.system.master import ReplacedConnection

    data = arm_system(connections=[{"from": "motor.tau", "to": "arm.T"},
                                   {"from": "arm.omega", "to": "motor.w"}])
    data["plant"]["components"].append({"name": "motor", "model": "DCMotorElectrics"})
    with pytest.warns(ReplacedConnection, match=r"'arm\.T' is driven by the loop") as said:
        replaced = simulate(load_scenario(data)).trace
    assert len(said) == 1
    plain = simulate(load_scenario(arm_system())).trace
    assert np.array_equal(replaced["output"], plain["output"])


def test_a_connection_converts_between_its_ends_units(test_fmus):  # noqa: F811
    """deg/s into rad/s is converted; rad/s into V is refused, naming both."""
    pendulum = str(test_fmus["DegreePendulum"][2])
    plant = {"components": [{"name": "p", "fmu": pendulum},
                            {"name": "motor", "model": "DCMotorElectrics"}],
             "connections": [{"from": "p.phi_dot_deg", "to": "motor.w"}],
             "input": "motor.U", "output": "p.phi_deg"}
    system = _open(plant)
    try:
        system.start({"p.phi_dot_start": 90.0}, 0.0, 1.0)
        assert system.get(["p.phi_dot_deg", "motor.w"]) == pytest.approx([90.0, np.pi / 2],
                                                                          rel=1e-15)
    finally:
        system.close()
    plant["connections"] = [{"from": "p.phi_dot_deg", "to": "motor.U"}]
    with pytest.raises(ScenarioError, match=r"'p\.phi_dot_deg' \(deg/s\) cannot drive "
                       r"'motor\.U' \(V\)"):
        _open(plant)


# --- the same system from an SSD and an SSP archive ---------------------------------------

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="{version}" name="motor_arm"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssd:System name="SuT">
    <ssd:Connectors>
      <ssd:Connector name="U" kind="input"><ssc:Real unit="V"/></ssd:Connector>
      <ssd:Connector name="theta" kind="output"><ssc:Real unit="rad"/></ssd:Connector>
    </ssd:Connectors>
    <ssd:ParameterBindings>
      <ssd:ParameterBinding prefix="motor.">
        <ssd:ParameterValues>
          <ssv:ParameterSet version="{version}" name="electrics">
            <ssv:Parameters>
              <ssv:Parameter name="R"><ssv:Real value="1500" unit="mOhm"/></ssv:Parameter>
              <ssv:Parameter name="k"><ssv:Real value="0.5"/></ssv:Parameter>
            </ssv:Parameters>
            <ssv:Units>
              <ssc:Unit name="mOhm"><ssc:BaseUnit kg="1" m="2" s="-3" A="-2" factor="0.001"/>
              </ssc:Unit>
            </ssv:Units>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="motor" source="resources/motor.fmu" implementation="CoSimulation">
        <ssd:Connectors>
          <ssd:Connector name="U" kind="input"><ssc:Real unit="V"/></ssd:Connector>
          <ssd:Connector name="w" kind="input"><ssc:Real unit="rad/s"/></ssd:Connector>
          <ssd:Connector name="tau" kind="output"><ssc:Real unit="N.m"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="arm" source="resources/arm.fmu" implementation="CoSimulation">
        <ssd:Connectors>
          <ssd:Connector name="T" kind="input"><ssc:Real unit="N.m"/></ssd:Connector>
          <ssd:Connector name="omega" kind="output"><ssc:Real unit="{omega}"/></ssd:Connector>
          <ssd:Connector name="theta" kind="output"><ssc:Real unit="rad"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startConnector="U" endElement="motor" endConnector="U"/>
      <ssd:Connection startElement="arm" startConnector="omega" endElement="motor"
                      endConnector="w"/>
      <ssd:Connection startElement="motor" startConnector="tau" endElement="arm"
                      endConnector="T"/>
      <ssd:Connection startElement="arm" startConnector="theta" endConnector="theta"/>
    </ssd:Connections>
  </ssd:System>
</ssd:SystemStructureDescription>
"""


@pytest.fixture
def motor_arm_ssd(tmp_path):
    """``motor_arm.ssd`` with the built-in FMUs as its resources, and the .ssp of both."""
    import shutil
    import zipfile

    from gpi_cosim.fmi.build import fmu_path

    (tmp_path / "resources").mkdir()
    shutil.copy(fmu_path("DCMotorElectrics", 2), tmp_path / "resources" / "motor.fmu")
    shutil.copy(fmu_path("SingleLinkManipulator", 2), tmp_path / "resources" / "arm.fmu")

    def write(version, omega="rad/s"):
        ssd = tmp_path / f"motor_arm_{version}.ssd"
        ssd.write_text(SSD.format(version=version, omega=omega))
        archive = tmp_path / f"motor_arm_{version}.ssp"
        with zipfile.ZipFile(archive, "w") as zf:
            zf.writestr("SystemStructure.ssd", ssd.read_text())
            for name in ("motor.fmu", "arm.fmu"):
                zf.write(tmp_path / "resources" / name, f"resources/{name}")
        return ssd, archive
    return write


def _voltage_loop(system, **plant):
    return {"plant": {"system": str(system), "input": "U", "output": "theta",
                      "parameters": {"arm.theta0": "pi"}, **plant},
            "reference": {"initial": "pi", "final": "-pi/2", "t_start": 0.2, "t_end": 1.0},
            "controller": {"sample_period": 2e-3, "model": {
                "kind": "dc_motor", "J": 0.0, "R": 1.5, "k": 0.5, "L": 0.04, "m": 0.5,
                "l": 0.4, "g": 9.8}},
            "simulation": {"stop_time": 1.5}}


@pytest.mark.parametrize("version", ["1.0", "2.0"])
def test_an_ssd_an_ssp_and_inline_toml_give_the_same_loop(motor_arm_ssd, version):
    ssd, archive = motor_arm_ssd(version)
    traces = [simulate(load_scenario(_voltage_loop(path))).trace for path in (ssd, archive)]
    inline = {**MOTOR_ARM, "parameters": {"arm.theta0": "pi", "motor.R": 1.5},
              "connections": [{"from": "arm.omega", "to": "motor.w"},
                              {"from": "motor.tau", "to": "arm.T"}]}
    data = _voltage_loop("x")
    data["plant"] = inline
    traces.append(simulate(load_scenario(data)).trace)
    assert traces[0]["error"].abs().max() < 0.1 and traces[0]["error"].abs().iloc[-1] < 1e-2
    for other in traces[1:]:
        assert np.array_equal(traces[0]["output"], other["output"])


def test_scenario_parameters_beat_ssd_bindings_which_beat_fmu_starts(motor_arm_ssd):
    from gpi_cosim.sim.loop import open_plant

    ssd, _ = motor_arm_ssd("2.0")
    for parameters, expected in (({}, 1.5), ({"motor.R": 3.0}, 3.0)):
        plant = open_plant(load_scenario(_voltage_loop(ssd)))
        try:
            plant.start(parameters, 0.0, 1.0)
            resistance, constant, inductance = plant.get(["motor.R", "motor.k", "motor.L"])
        finally:
            plant.close()
        assert resistance == pytest.approx(expected)  # 1500 mΩ from the SSD, or the scenario's
        assert (constant, inductance) == (0.5, 0.04)   # bound to its start value; the FMU's


def test_an_rpm_connector_feeds_rad_per_second(motor_arm_ssd):
    """The SSD declares the arm's omega connector in rpm: its connection converts rpm into
    the motor's rad/s (the SSD's units rule; the master adds no second conversion), and
    says in one warning that the arm's FMU declares rad/s."""
    from gpi_cosim.errors import ConformanceWarning
    from gpi_cosim.sim.loop import open_plant

    ssd, _ = motor_arm_ssd("2.0", omega="rpm")
    with pytest.warns(ConformanceWarning, match="connector 'arm.omega' declares unit 'rpm', "
                      "but the FMU of component 'arm'"):
        scenario = load_scenario(_voltage_loop(ssd))
    plant = open_plant(scenario)
    try:
        plant.start({"arm.omega0": 2.0}, 0.0, 1.0)
        speed, fed = plant.get(["theta", "arm.omega", "motor.w"])[1:]
    finally:
        plant.close()
    assert speed == 2.0 and fed == pytest.approx(2.0 * 2 * np.pi / 60)


def test_inspect_prints_the_tree_the_wiring_and_the_free_inputs(motor_arm_ssd, capsys):
    from gpi_cosim.cli import main

    ssd, _ = motor_arm_ssd("2.0")
    assert main(["inspect", str(ssd)]) == 0
    out = capsys.readouterr().out
    assert "motor  motor.fmu  FMI 2.0, offers CS, ME, implementation cs" in out
    assert "binding R = 1.5" in out
    assert "U -> motor.U" in out and "arm.omega -> motor.w" in out
    assert "motor.U  [V]  free" in out and "arm.T  [N.m]  driven by motor.tau" in out


def test_check_runs_every_components_checks_then_the_systems(tmp_path):
    from gpi_cosim.preflight.target import check_target

    path = tmp_path / "motor_arm.toml"
    path.write_text((Path(__file__).resolve().parents[1] / "scenarios" / "motor_arm.toml")
                    .read_text())
    report = check_target(path, timeout=60)
    names = [c.name for c in report.checks]
    assert "motor: step" in names and "arm: reset" in names and names[-1] == "system"
    assert report.usable and report.result("system").status == "pass"
    # a component alone has no loop: its variables row says where they are matched
    assert report.result("arm: variables").reason == \
        "the loop's variables are the system's: matched in the system row"


@pytest.mark.parametrize(("change", "message"), [
    (lambda ssd: ssd.replace("resources/arm.fmu", "resources/nothing.fmu"),
     r"resources/nothing\.fmu"),
    (lambda ssd: ssd.replace('endConnector="w"', 'endConnector="speed"'), r"speed"),
    (lambda ssd: ssd.replace('startElement="arm" startConnector="omega"',
                             'startElement="nobody" startConnector="omega"'), r"nobody"),
    (lambda ssd: ssd.replace('<ssd:Connector name="w" kind="input"><ssc:Real unit="rad/s"/>',
                             '<ssd:Connector name="w" kind="input"><ssc:Real unit="V"/>'),
     r"V"),
    (lambda ssd: ssd.replace('source="resources/arm.fmu" implementation="CoSimulation"',
                             'source="resources/gain.fmu" implementation="ModelExchange"'),
     r"component 'arm': .*offers no ME interface"),
])
def test_a_bad_ssd_is_one_line_with_exit_2_and_no_output(motor_arm_ssd, change, message,
                                                         tmp_path, capsys, test_fmus):  # noqa: F811
    import shutil

    from gpi_cosim.cli import main

    shutil.copy(test_fmus["FeedthroughGain"][2], tmp_path / "resources" / "gain.fmu")
    ssd, _ = motor_arm_ssd("2.0")
    ssd.write_text(change(ssd.read_text()))
    scenario = tmp_path / "loop.toml"
    scenario.write_text(f'[plant]\nsystem = "{ssd.name}"\ninput = "U"\noutput = "theta"\n'
                        '[reference]\ninitial = 0.0\nfinal = 0.5\nt_end = 0.5\n'
                        '[controller.model]\nkind = "dc_motor"\nJ = 0.0\nR = 1.5\nk = 0.5\n'
                        'L = 0.04\nm = 0.5\nl = 0.4\n[simulation]\nstop_time = 0.6\n')
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len([line for line in error if "error" in line]) == 1
    assert re.search(message, error[-1]), error[-1]
    assert not (tmp_path / "out").exists()


def test_a_mixed_system_steps_its_model_exchange_part_as_one_element(monolithic):
    """The motor by Model Exchange, the arm by Co-Simulation ("auto" honours each
    implementation): coupled by Gauss-Seidel, within the CS systems' error."""
    components = [{"name": "motor", "model": "DCMotorElectrics", "implementation": "me"},
                  {"name": "arm", "model": "SingleLinkManipulator", "implementation": "cs"}]
    plant = _open({**MOTOR_ARM, "components": components, "interface": "auto"})
    assert [plant.plants[p].interface for p in ("motor", "arm")] == ["me", "cs"]
    mixed = _drive(plant, 1e-4, ["motor.U", "arm.theta"], {"arm.theta0": 1.0})
    assert np.max(np.abs(mixed - monolithic)) < 2e-4


def test_the_motor_arm_scenarios_inline_and_from_ssd_give_one_loop():
    scenarios = Path(__file__).resolve().parents[1] / "scenarios"
    inline = simulate(load_scenario(scenarios / "motor_arm.toml"))
    ssd = simulate(load_scenario(scenarios / "motor_arm_ssp.toml"))
    assert inline.metrics["status"] == "ok" and inline.metrics["max_abs_error"] < 0.02
    assert np.array_equal(inline.trace["output"], ssd.trace["output"])
    assert np.array_equal(inline.trace["motor.i"], ssd.trace["motor.i"])


def test_strict_turns_a_schema_warning_into_one_line(motor_arm_ssd, tmp_path, capsys):
    from gpi_cosim.cli import main

    ssd, _ = motor_arm_ssd("2.0")
    ssd.write_text(ssd.read_text().replace('<ssd:System name="SuT">',
                                           '<ssd:System name="SuT" colour="red">'))
    scenario = tmp_path / "loop.toml"
    scenario.write_text(f'[plant]\nsystem = "{ssd.name}"\ninput = "U"\noutput = "theta"\n'
                        '[reference]\ninitial = 0.0\nfinal = 0.5\nt_end = 0.5\n'
                        '[controller.model]\nkind = "dc_motor"\nJ = 0.0\nR = 1.5\nk = 0.5\n'
                        'L = 0.04\nm = 0.5\nl = 0.4\n[simulation]\nstop_time = 0.6\n')
    # it runs (exit 1: the loop is lost, 0.31 rad off its 0.5 rad maneuver); 2 would refuse
    assert main(["run", str(scenario), "--out", str(tmp_path / "lax")]) == 1
    warned = capsys.readouterr().err
    assert "gpi-cosim: warning:" in warned and f"{ssd.name}:" in warned and "colour" in warned
    assert main(["run", str(scenario), "--out", str(tmp_path / "strict"), "--strict"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "colour" in error[0] and not (tmp_path / "strict").exists()


@pytest.mark.parametrize("engine", ["python", "native"])
def test_a_failure_mid_run_names_an_ssp_component_as_the_archives_member(motor_arm_ssd,
                                                                         engine):
    """Not the cache folder it was unpacked into: the user's .ssp and the member."""
    _, archive = motor_arm_ssd("2.0")
    data = _voltage_loop(archive, parameters={"arm.theta0": "pi", "arm.l": 0.0},
                         interface="cs")
    data["simulation"] = {**data["simulation"], "engine": engine}
    with pytest.raises(FmuError, match=r"non-finite") as failed:
        simulate(load_scenario(data))
    assert str(failed.value.source) == f"{archive}/resources/arm.fmu"
