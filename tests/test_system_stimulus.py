"""A stimulus FMU drives the motor's voltage, and the loop's input replaces it.

The DC motor + link system (DCMotorElectrics, SingleLinkManipulator) with a third
component, a constant 12 V source (tests/fmus/ConstantSource) wired to ``motor.U``, as a
test bench exports it. The loop drives ``motor.U``, so the stimulus must act on nothing:
whatever couples the components (Co-Simulation, Model Exchange integrated as one ODE,
or both mixed), wherever the stimulus stands in the component and step order, FMI 2 or 3,
inline TOML or an SSD, the system must move as the single FMU of the same equations
(DCMotorLink with no rotor inertia, J = 0) driven by the loop's voltage.
"""

from __future__ import annotations

import functools
import itertools
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from system_drive import drive
from third_party_fmus import built

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from gpi_cosim import load_scenario, simulate
from gpi_cosim.fmi.build import fmu_path
from gpi_cosim.fmi.plant import Plant
from gpi_cosim.sim.loop import open_plant
from gpi_cosim.system.master import ReplacedConnection

FOLDER = Path(__file__).resolve().parent / "fmus" / "ConstantSource"
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
#: The stimulus' voltage [V]; the loop's is another, of the other sign (as in the issue).
LEVEL, LOOP_VOLTAGE = 12.0, -3.0
#: (stimulus, motor, arm) implementations: all ME (one ODE of three), all CS, and mixed.
MIXES = [("me", "me", "me"), ("cs", "cs", "cs"), ("me", "me", "cs"), ("cs", "me", "me"),
         ("me", "cs", "me"), ("cs", "cs", "me")]


@pytest.fixture(scope="module")
def stimulus(fmu_cache) -> dict[int, Path]:
    """``{fmi_version: ConstantSource FMU}``, built once for the module."""
    return built("ConstantSource")


def _components(mix, position, stimulus_fmu):
    """The three components, the stimulus at ``position`` (None: left out)."""
    components = [{"name": "motor", "model": "DCMotorElectrics", "implementation": mix[1]},
                  {"name": "arm", "model": "SingleLinkManipulator", "implementation": mix[2]}]
    if position is not None:
        components.insert(position, {"name": "stim", "fmu": str(stimulus_fmu),
                                     "implementation": mix[0]})
    return components


CONNECTIONS = [{"from": "arm.omega", "to": "motor.w"}, {"from": "motor.tau", "to": "arm.T"}]


def _plant(mix, position, version, stimulus_fmu, interface="auto"):
    connections = CONNECTIONS + ([{"from": "stim.y", "to": "motor.U"}]
                                 if position is not None else [])
    return {"components": _components(mix, position, stimulus_fmu),
            "connections": connections, "interface": interface, "fmi_version": version,
            "input": "motor.U", "output": "arm.theta"}


def _drive(plant, start, h=1e-3, stop=0.2, names=("motor.U", "arm.theta")):
    """The angle every h [s] with the loop's input held at LOOP_VOLTAGE [V]."""
    return drive(plant, h, names, start, LOOP_VOLTAGE, stop)


def _open(plant):
    return open_plant(load_scenario({
        "plant": plant, "reference": {"initial": 1.0, "final": 1.0, "t_end": 1.0},
        "controller": {"model": {"kind": "dc_motor", "J": 0.08, "R": 1.0, "k": 0.5,
                                 "L": 0.04}},
        "simulation": {"stop_time": 1.0}}))


@functools.cache
def _monolithic_drive(version: int) -> np.ndarray:
    return _drive(Plant(fmu_path("DCMotorLink", version), interface="me"),
                  {"J": 0.0, "theta0": 1.0}, names=("U", "theta"))


def _case_id(value):
    return "-".join(value) if isinstance(value, tuple) else None


@pytest.mark.parametrize(("mix", "position", "version"),
                         list(itertools.product(MIXES, range(3), (2, 3))), ids=_case_id)
def test_the_loops_voltage_replaces_the_stimulus_whatever_the_coupling(stimulus, mix,
                                                                       position, version):
    """Open loop, the loop holding −3 V against the stimulus' 12 V: the angle is the
    single FMU's under −3 V, to CVODE's tolerance when every ODE is integrated as one,
    else to the Gauss–Seidel coupling error at h = 1 ms (first order: 2.7e-3 rad here,
    whichever of motor and arm steps first); and, when no CS step lags a connection, the
    system without the stimulus gives the same angle."""
    with pytest.warns(ReplacedConnection, match=r"'motor\.U' is driven by the loop"):
        got = _drive(_open(_plant(mix, position, version, stimulus[version])),
                     {"arm.theta0": 1.0})
    expected = _monolithic_drive(version)
    assert np.ptp(expected) > 0.01  # it moved
    coupled = "cs" not in mix[1:]  # motor and arm in one ODE
    assert np.max(np.abs(got - expected)) < (1e-8 if coupled else 4e-3)
    if coupled:
        alone = _drive(_open(_plant(mix, None, version, None)), {"arm.theta0": 1.0})
        assert np.max(np.abs(got - alone)) < 1e-8


@pytest.mark.parametrize("mix", [MIXES[0], MIXES[1], MIXES[2]], ids=_case_id)
@pytest.mark.parametrize("order", ["stepper first", "writer twice"])
def test_a_replaced_connection_stays_replaced_whatever_the_call_order(stimulus, mix, order):
    """The loop's input is replaced however the plant's writers and stepper are made: a
    stepper made before the writer, or a second writer of other names (a preflight's),
    still moves the system as the single FMU under the loop's voltage."""
    plant = _open(_plant(mix, 0, 2, stimulus[2]))
    h, angles = 1e-3, []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReplacedConnection)
        try:
            plant.start({"arm.theta0": 1.0}, 0.0, 0.2)
            step = plant.stepper() if order == "stepper first" else None
            write, values = plant.writer(["motor.U"])
            if order == "writer twice":
                plant.writer(["arm.T_dist"])  # another input, which no connection drives
                step = plant.stepper()
            values[0] = LOOP_VOLTAGE
            assert write() == 0
            read, out = plant.reader(["arm.theta"])
            for k in range(200):
                assert step(k * h, h) == 0 and read() == 0
                angles.append(out[0])
        finally:
            plant.close()
    coupled = "cs" not in mix[1:]
    error = np.max(np.abs(np.array(angles) - _monolithic_drive(2)))
    assert error < (1e-8 if coupled else 4e-3)


# --- the closed loop of scenarios/motor_arm.toml, with the stimulus -------------------------

def _loop(plant: dict, substeps: int = 1) -> str:
    """motor_arm.toml's closed loop (to 1.8 s) on ``plant``, as JSON (a cache key)."""
    scenario = tomllib.loads((SCENARIOS / "motor_arm.toml").read_text())
    kept = {k: v for k, v in scenario["plant"].items()
            if k not in ("components", "connections", "interface", "record")}
    if "model" in plant:  # one FMU: its own names for the parameters
        kept["parameters"] = {"J": 0.0, **{name.split(".", 1)[1]: value
                                           for name, value in kept.get("parameters", {}).items()}}
    scenario["plant"] = {**kept, **plant}
    scenario["simulation"] = {**scenario["simulation"], "stop_time": 1.8,
                              "substeps": substeps}
    return json.dumps(scenario, sort_keys=True)


@functools.cache
def _closed(scenario: str) -> np.ndarray:
    """The angle at each sample of one closed-loop run (cached: cases share references)."""
    data = json.loads(scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReplacedConnection)
        result = simulate(load_scenario(data))
    assert result.metrics["status"] == "ok", result.metrics
    return result.trace["output"].to_numpy()[::data["simulation"]["substeps"]]


def _run(plant: dict, substeps: int = 1) -> np.ndarray:
    return _closed(_loop(plant, substeps))


def _monolithic(version: int) -> np.ndarray:
    """The same loop on DCMotorLink with J = 0, by Model Exchange."""
    return _run({"model": "DCMotorLink", "interface": "me", "input": "U", "output": "theta",
                 "fmi_version": version})


@pytest.mark.parametrize(("position", "version"), [(0, 2), (1, 3), (2, 2), (0, 3)])
def test_model_exchange_and_co_simulation_agree_in_closed_loop(stimulus, position, version):
    """scenarios/motor_arm.toml with the stimulus on motor.U: the whole system as one ODE
    is the single FMU to 1e-6 rad; by Co-Simulation at 0.1 ms (ten plant steps per
    sample) it agrees with both to 1e-3 rad (its coupling error, 6.9e-4 rad)."""
    mix = ("any", "any", "any")
    me = _run(_plant(mix, position, version, stimulus[version], interface="me"))
    cs = _run(_plant(mix, position, version, stimulus[version], interface="cs"), substeps=10)
    monolithic = _monolithic(version)
    assert np.max(np.abs(me - monolithic)) < 1e-6
    assert np.max(np.abs(cs - me)) < 1e-3
    assert np.max(np.abs(cs - monolithic)) < 1e-3


@pytest.mark.parametrize(("mix", "position"), [(("me", "me", "cs"), 0), (("me", "cs", "me"), 2)],
                         ids=_case_id)
def test_a_mixed_system_with_the_stimulus_in_the_joint_ode_tracks_as_the_single_fmu(
        stimulus, mix, position):
    """The stimulus integrated with an ME component, the rest by CS at 1 ms: the closed
    loop is the single FMU's within the Gauss–Seidel coupling error (first order, 6.8e-3
    rad at 1 ms)."""
    got = _run(_plant(mix, position, 2, stimulus[2]))
    assert np.max(np.abs(got - _monolithic(2))) < 1e-2


# --- the same from an SSD ------------------------------------------------------------------

_SSD_COMPONENT = """      <ssd:Component name="{name}" source="resources/{name}.fmu"
          implementation="{implementation}">
        <ssd:Connectors>
{connectors}
        </ssd:Connectors>
      </ssd:Component>"""
_CONNECTORS = {
    "stim": [("y", "output", "V")],
    "motor": [("U", "input", "V"), ("w", "input", "rad/s"), ("tau", "output", "N.m"),
              ("i", "output", "A")],
    "arm": [("T", "input", "N.m"), ("omega", "output", "rad/s"), ("theta", "output", "rad")],
}
_SSD_IMPLEMENTATION = {"any": "any", "cs": "CoSimulation", "me": "ModelExchange"}


def _ssd(folder: Path, mix, position, version, stimulus_fmu) -> Path:
    """An SSD of the three components (declared in the order of :func:`_components`),
    its FMUs copied into ``resources/``."""
    resources = folder / "resources"
    resources.mkdir(exist_ok=True)
    shutil.copy(stimulus_fmu, resources / "stim.fmu")
    shutil.copy(fmu_path("DCMotorElectrics", version), resources / "motor.fmu")
    shutil.copy(fmu_path("SingleLinkManipulator", version), resources / "arm.fmu")
    elements = []
    for component in _components(mix, position, stimulus_fmu):
        name = component["name"]
        connectors = "\n".join(
            f'          <ssd:Connector name="{c}" kind="{kind}"><ssc:Real unit="{unit}"/>'
            "</ssd:Connector>" for c, kind, unit in _CONNECTORS[name])
        elements.append(_SSD_COMPONENT.format(
            name=name, implementation=_SSD_IMPLEMENTATION[component["implementation"]],
            connectors=connectors))
    wires = [("arm", "omega", "motor", "w"), ("motor", "tau", "arm", "T"),
             ("stim", "y", "motor", "U")]
    connections = "\n".join(
        f'      <ssd:Connection startElement="{a}" startConnector="{b}" endElement="{c}" '
        f'endConnector="{d}"/>' for a, b, c, d in wires)
    path = folder / "stimulated.ssd"
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="stimulated"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">
  <ssd:System name="bench">
    <ssd:Elements>
{chr(10).join(elements)}
    </ssd:Elements>
    <ssd:Connections>
{connections}
    </ssd:Connections>
  </ssd:System>
</ssd:SystemStructureDescription>
""")
    return path


@pytest.mark.parametrize(("mix", "position", "version", "interface"), [
    (("any", "any", "any"), 0, 2, "me"), (("me", "me", "cs"), 2, 3, "auto")], ids=_case_id)
def test_an_ssd_with_the_stimulus_gives_the_inline_systems_loop(stimulus, tmp_path, mix,
                                                               position, version, interface):
    """The SSD's implementation attributes and wiring are the inline system's: the same
    closed loop, bit for bit."""
    inline = _plant(mix, position, version, stimulus[version], interface=interface)
    ssd = _ssd(tmp_path, mix, position, version, stimulus[version])
    from_ssd = {"system": str(ssd), "interface": interface, "fmi_version": version,
                "input": "motor.U", "output": "arm.theta"}
    assert np.array_equal(_run(from_ssd), _run(inline))
