"""Perturbations: their pure evaluation, and their predicted effect on the FMU loop."""

import copy
import math

import numpy as np
import pytest
from paper import PAPER

from gpi_cosim import FmuError, ScenarioError, load_scenario, simulate
from gpi_cosim.perturbations import Disturbance, ParameterJump, Sensor, quantize


def paper(**tables):
    data = copy.deepcopy(PAPER["single_link"])
    for name, table in tables.items():
        if isinstance(table, dict) and name in data:
            data[name].update(table)
        else:
            data[name] = table
    return load_scenario(data)


def test_disturbance_profiles():
    t = np.array([0.0, 0.5, 1.0, 1.5, 3.0])
    assert Disturbance("step", 2.0, start=1.0).evaluate(t).tolist() == [0, 0, 2, 2, 2]
    assert Disturbance("ramp", 2.0, start=1.0, stop=2.0).evaluate(t).tolist() == [0, 0, 0, 1, 0]
    sine = Disturbance("sine", 1.0, start=0.5, frequency=0.5).evaluate(t)
    assert sine == pytest.approx([0, 0, math.sin(math.pi / 2), math.sin(math.pi), 1.0], abs=1e-12)


def test_jump_by_value_or_factor():
    assert ParameterJump(1.0, "m", factor=1.5).new_value(0.5) == 0.75
    assert ParameterJump(1.0, "m", value=0.2).new_value(0.5) == 0.2


def test_sensor_noise_is_seeded_and_quantization_rounds_to_counts():
    sensor = Sensor(noise_std=1e-3, seed=7, counts_per_revolution=4096)
    assert np.array_equal(sensor.noise(1000), Sensor(1e-3, 7).noise(1000))
    assert np.std(sensor.noise(100000)) == pytest.approx(1e-3, rel=0.02)
    q = sensor.resolution
    assert q == pytest.approx(2 * math.pi / 4096)
    assert quantize(0.49 * q, q) == 0.0 and quantize(0.51 * q, q) == q
    assert quantize(-1.2 * q, q) == -q


def test_constant_disturbance_offset_is_predicted_and_removed_by_a_second_integral():
    """A step d on T_dist: ŷ' drifts by b d t, so e∞ = k2 b d / k0 under m = 1."""
    d = 0.2
    common = dict(disturbance={"kind": "step", "amplitude": d, "start": 1.5},
                  simulation={"stop_time": 5.0})
    one = paper(**common)
    k2, _, k0 = one.controller.gains
    predicted = k2 * one.controller.model.b * d / k0
    assert simulate(one).trace["error"].iloc[-1] == pytest.approx(predicted, rel=1e-6)
    two = paper(controller={"integrals": 2}, **common)
    assert abs(simulate(two).trace["error"].iloc[-1]) < 1e-4


def test_mass_jump_changes_the_plant_at_its_time():
    """After m → 2 m the FMU's acceleration under the same torque halves (θ'' = T/(m l²)...)."""
    s = paper(events=[{"time": 0.8, "parameter": "m", "factor": 2.0}],
              controller={"kind": "measured_velocity"}, simulation={"stop_time": 1.0})
    trace = simulate(s).trace
    t, omega, torque, theta = (trace[c].to_numpy() for c in ("time", "omega", "control",
                                                             "output"))
    j = int(np.searchsorted(t, 0.9))
    h = t[1] - t[0]
    # Over one held sample, Δω ≈ h (g/l sin θ + T/(m' l²)); check m' = 2 m = 1.0 kg.
    accel = (omega[j + 1] - omega[j]) / h
    m_after, l, g = 1.0, 0.4, 9.8
    expected = g / l * math.sin(theta[j]) + torque[j] / (m_after * l * l)
    assert accel == pytest.approx(expected, rel=1e-2)


def test_quantized_measurement_is_a_multiple_of_the_resolution():
    s = paper(sensor={"counts_per_revolution": 4096})
    trace = simulate(s).trace
    steps = trace["measured"].to_numpy() / (2 * math.pi / 4096)
    assert np.allclose(steps, np.round(steps), atol=1e-9)
    assert np.max(np.abs(trace["measured"] - trace["output"])) <= math.pi / 4096 + 1e-12


def test_perturbation_keys_are_validated():
    with pytest.raises(ScenarioError, match=r"events\[0\]: give exactly one of value"):
        paper(events=[{"time": 0.8, "parameter": "m"}])
    with pytest.raises(ScenarioError, match=r"disturbance.kind: must be one of"):
        paper(disturbance={"kind": "square", "amplitude": 1.0})
    with pytest.raises(ScenarioError, match=r"sensor.counts_per_revolution"):
        paper(sensor={"counts_per_revolution": 0})


def test_a_jump_of_a_non_tunable_variable_is_refused():
    with pytest.raises(FmuError, match=r"events\[0\].parameter: 'theta0' is not a tunable"):
        simulate(paper(events=[{"time": 0.8, "parameter": "theta0", "value": 1.0}]))


class FakePlant:
    """A started plant as the perturbation kinds see it: units, start values, parameters."""

    def __init__(self, starts, conversion=(1.0, 0.0)):
        self.starts, self.conversion, self.set = starts, conversion, []

    def get(self, names):
        return [self.starts[name] for name in names]

    def si_conversion(self, name, quantity, key):
        return self.conversion

    def set_parameters(self, values, time):
        self.set.append((time, values))

    def check_in_range(self, name, value, key):
        """No range declared: every value is in it."""


def test_the_registry_is_the_one_list_of_kinds():
    from gpi_cosim.config.load import TOP_LEVEL_KEYS
    from gpi_cosim.perturbations import KEY_UNITS, PERTURBATION_KEYS, PERTURBATIONS

    assert PERTURBATION_KEYS == ("events", "disturbance", "sensor")
    assert set(PERTURBATION_KEYS) <= set(TOP_LEVEL_KEYS)
    assert KEY_UNITS["disturbance.amplitude"] == "N·m" and KEY_UNITS["events[].time"] == "s"
    assert all(key.split(".")[0].removesuffix("[]") in PERTURBATION_KEYS for key in KEY_UNITS)
    s = paper(events=[{"time": 0.8, "parameter": "m", "factor": 2.0}])
    assert set(s.perturbations) == {kind.key for kind in PERTURBATIONS}


def test_schedule_puts_each_perturbation_on_the_grid():
    """Jumps at the first point at or after their time, with the value from the start;
    the disturbance in the FMU's unit (here mN·m: value = (d − 0) / 1e-3); the sensor's
    seeded noise per sample, then quantized."""
    from gpi_cosim.config.schema import PlantRoles
    from gpi_cosim.sim.loop import LoopOptions
    from gpi_cosim.sim.schedule import PerturbationSchedule

    grid = LoopOptions(0.0, 1.0, 0.1, substeps=2).grid()  # points every 0.05 s
    plant = FakePlant({"m": 0.5}, conversion=(1e-3, 0.0))
    roles = PlantRoles(input="T", output="theta", disturbance="T_dist")
    sensor = Sensor(noise_std=1e-3, seed=3, counts_per_revolution=4096)
    schedule = PerturbationSchedule.build(
        {"events": (ParameterJump(0.26, "m", factor=2.0),
                    ParameterJump(0.36, "m", value=0.1, index=1)),
         "disturbance": Disturbance("step", 0.2, start=0.5), "sensor": sensor},
        plant, roles, grid)
    assert schedule.action_rows == [6, 8, -1]  # 0.26 s -> 0.30 s, 0.36 s -> 0.40 s; sentinel
    for row, action in zip(schedule.action_rows, schedule.actions, strict=False):
        action(round(row * 0.05, 12))
    assert plant.set == [(0.3, {"m": 1.0}), (0.4, {"m": 0.1})]  # the factor of the start's
    with pytest.raises(ScenarioError, match=r"events\[1\].time: lands on the communication "
                                            r"point of events\[0\] \(t = 0.3 s\)"):
        PerturbationSchedule.build({"events": (ParameterJump(0.26, "m", factor=2.0),
                                               ParameterJump(0.3, "m", value=0.1, index=1))},
                                   plant, roles, grid)
    assert schedule.inputs == ("T_dist",)
    (position, values), = schedule.input_values
    assert position == 1 and values[9] == 0.0 and values[10] == pytest.approx(200.0)
    assert schedule.columns["disturbance"][10] == 0.2  # the trace keeps N·m
    noise = sensor.noise(grid.sample_count)
    assert len(noise) == 11
    q = sensor.resolution
    assert schedule.measure(1.0, 4) == quantize(1.0 + noise[4], q)


def test_no_perturbation_is_an_empty_schedule():
    from gpi_cosim.config.schema import PlantRoles
    from gpi_cosim.sim.loop import LoopOptions
    from gpi_cosim.sim.schedule import PerturbationSchedule

    grid = LoopOptions(0.0, 1.0, 0.1).grid()
    schedule = PerturbationSchedule.build(paper().perturbations, FakePlant({}),
                                          PlantRoles(input="T", output="theta"), grid)
    assert schedule.action_rows == [-1] and not schedule.inputs and schedule.measure is None
