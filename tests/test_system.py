"""Systems of FMUs: a system is a plant like any other.

A system of one component must give the same trace as its FMU used directly, bit for
bit; connections must carry values with their unit conversion; bad systems give one line.
"""

from __future__ import annotations

import numpy as np
import pytest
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


@pytest.mark.parametrize("interface", ["cs", "me"])
def test_a_system_of_one_component_is_bit_identical_to_its_fmu(interface):
    direct = simulate(load_scenario({**BASE, "plant": {
        "model": "SingleLinkManipulator", "interface": interface,
        "parameters": {"theta0": "pi"}}})).trace
    system = simulate(load_scenario(arm_system(interface=interface))).trace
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
    ({"connections": [{"from": "arm.omega", "to": "arm.T_dist"},
                      {"from": "arm.theta", "to": "arm.T_dist"}]}, ScenarioError,
     r"'arm\.T_dist' is driven twice"),
    ({"components": [{"name": "arm", "model": "SingleLinkManipulator",
                      "implementation": "me"}], "interface": "auto",
      "fmi_version": 3}, None, None),
]


@pytest.mark.parametrize(("plant", "error", "message"), BAD)
def test_a_bad_system_is_one_line_naming_the_key(plant, error, message):
    def run():
        return simulate(load_scenario(arm_system(**plant)))
    if error is None:
        assert run().metrics["status"] == "ok"
        return
    with pytest.raises(error, match=message) as raised:
        run()
    assert "\n" not in str(raised.value)


def test_a_connection_carries_its_factor_and_offset():
    """arm.omega [rad/s] into the disturbance input as −0.2·ω + 0.05 N·m (viscous friction
    and a constant torque), set at the start and again before each step."""
    from gpi_cosim.sim.loop import open_plant

    data = arm_system(connections=[{"from": "arm.omega", "to": "arm.T_dist", "factor": -0.2,
                                    "offset": 0.05}])
    del data["disturbance"], data["plant"]["disturbance"]
    plant = open_plant(load_scenario(data))
    try:
        plant.start({"arm.theta0": 0.5, "arm.omega0": 2.0})
        assert plant.get(["arm.T_dist"]) == pytest.approx([-0.2 * 2.0 + 0.05])
        step = plant.stepper()
        assert step(0.0, 1e-3) == 0
        omega = plant.get(["arm.omega"])[0]
        assert step(1e-3, 1e-3) == 0
        assert plant.get(["arm.T_dist"])[0] == pytest.approx(-0.2 * omega + 0.05)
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


def _drive(plant, h, names, start, voltage=2.0, stop=0.5):
    """The angle every h [s] under a constant voltage, from ``start``."""
    plant.start(start, 0.0, stop)
    write, values = plant.writer([names[0]])
    values[0] = voltage
    assert write() == 0
    read, out = plant.reader([names[1]])
    step, angles = plant.stepper(), []
    for k in range(round(stop / h)):
        assert step(k * h, h) == 0 and read() == 0
        angles.append(out[0])
    plant.close()
    return np.array(angles)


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
             "connections": [{"from": "a.y", "to": "b.u"}, {"from": "b.y", "to": "a.u"},
                             {"from": "arm.omega", "to": "arm.T_dist", "factor": 0.0}],
             "input": "arm.T", "output": "arm.theta"}
    with pytest.raises(ScenarioError, match=r"algebraic loop (a\.y → b\.u → b\.y → a\.u → a\.y|"
                       r"a\.u → a\.y → b\.u → b\.y → a\.u|b\.u → b\.y → a\.u → a\.y → b\.u|"
                       r"b\.y → a\.u → a\.y → b\.u → b\.y)"):
        _open(plant)
    plant["connections"] = plant["connections"][:1]  # a chain, not a ring: fine
    _open(plant).close()


def test_the_loop_replaces_a_connection_that_drives_its_input_and_says_so_once():
    """A stimulus: the arm's speed drives its own torque input (a damper); the loop's
    torque replaces it, so the run is the arm's alone."""
    from gpi_cosim.system.master import ReplacedConnection

    data = arm_system(connections=[{"from": "arm.omega", "to": "arm.T", "factor": -5.0}])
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
