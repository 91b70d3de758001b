"""Systems of FMUs: a system is a plant like any other.

A system of one component must give the same trace as its FMU used directly, bit for
bit; connections must carry values with their unit conversion; bad systems give one line.
"""

from __future__ import annotations

import numpy as np
import pytest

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
    ({"connections": [{"from": "arm.T", "to": "arm.T_dist"}]}, ScenarioError,
     r"connection from 'arm\.T': it is an input, not an output"),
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
