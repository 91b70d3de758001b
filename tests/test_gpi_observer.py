"""The GPI observer (extended-state observer, ADRC) and the bandwidth design.

Each bound is derived here from the gains and the observer's poles, not copied from a run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpi_cosim import load_scenario, simulate
from gpi_cosim.control import Controller


def single_link(h=1e-3, stop=4.0, disturbance=None, parameters=None, **controller):
    data = {"plant": {"model": "SingleLinkManipulator",
                      "parameters": {"theta0": "pi", **(parameters or {})}},
            "reference": {"initial": "pi", "final": "-pi/2", "t_start": 0.4, "t_end": 1.2},
            "controller": {"kind": "gpi_observer", "sample_period": h, **controller},
            "simulation": {"stop_time": stop}}
    if disturbance:
        data["disturbance"] = disturbance
    return load_scenario(data)


def test_with_an_exact_model_it_tracks_at_order_one_in_h():
    errors = [simulate(single_link(h)).metrics["max_abs_error"] for h in (1e-3, 5e-4, 2.5e-4)]
    for coarse, fine in zip(errors, errors[1:], strict=False):
        assert math.log2(coarse / fine) == pytest.approx(1.0, abs=0.1)


def test_a_constant_disturbance_is_rejected_with_p_1():
    result = simulate(single_link(disturbance={"kind": "step", "amplitude": 0.2,
                                               "start": 2.0}))
    assert result.metrics["final_abs_error"] < 1e-5
    assert result.metrics["max_abs_error"] > 1e-3  # it was felt, then rejected


def test_a_ramp_needs_p_2_and_p_1_leaves_the_predicted_offset():
    """With p = 1 the observer's errors settle where ε' = 0 for ξ' = r: ε1 = r/l3,
    ε2 = l1 r/l3, ε3 = l2 r/l3 (L from (s + ω)³), and y'' = −k1 y' + k1 ε2 − k0 e + ε3
    settles at e = (k1 ε2 + ε3)/k0."""
    ramp = {"kind": "ramp", "amplitude": 0.2, "start": 2.0}  # N·m/s
    scenario = single_link(disturbance=ramp, stop=5.0)
    result = simulate(scenario)
    controller = Controller.from_spec(scenario.controller)
    omega = controller.observer_bandwidth
    k1, k0 = scenario.controller.gains
    r = 0.2 * scenario.controller.model.b  # the ramp in y'' [rad/s³]
    l1, l2, l3 = 3 * omega, 3 * omega**2, omega**3
    offset = (k1 * l1 * r / l3 + l2 * r / l3) / k0
    assert abs(result.trace["error"].iloc[-1]) == pytest.approx(offset, rel=0.05)
    second = simulate(single_link(disturbance=ramp, stop=5.0, disturbance_order=2)).metrics
    assert second["final_abs_error"] < offset / 20


def test_it_recovers_from_saturation_at_80_percent_of_the_peak():
    peak = simulate(single_link()).metrics["peak_abs_control"]
    limited = simulate(single_link(torque_limit=0.8 * peak)).metrics
    assert limited["status"] == "ok"
    assert limited["max_abs_error"] > 1e-2  # the limit bit
    assert limited["final_abs_error"] < 1e-4


@pytest.mark.parametrize("kind", ["gpi", "backward_difference", "observer", "gpi_observer"])
def test_bandwidth_puts_every_tracking_pole_and_every_observer_pole_where_it_says(kind):
    bandwidth, speed = 12.0, 4.0
    scenario = load_scenario({
        "reference": {"initial": 0.0, "final": 1.0, "t_end": 1.0},
        "controller": {"kind": kind, "observer_speed": speed,
                       "design": {"bandwidth": bandwidth}},
        "simulation": {"stop_time": 1.5}})
    roots = np.roots([1.0, *scenario.controller.gains])
    degree = 2 + (0 if kind == "gpi_observer" else 1)
    assert len(roots) == degree
    assert np.allclose(roots, -bandwidth, atol=1e-3 * bandwidth)  # a repeated root
    controller = Controller.from_spec(scenario.controller)
    h = scenario.controller.sample_period
    if kind == "observer":
        eig = np.linalg.eigvals(controller.A - np.outer(controller.L, np.eye(2)[0]))
        assert np.allclose(eig, math.exp(-speed * bandwidth * h), atol=1e-6)
    if kind == "gpi_observer":
        assert controller.observer_bandwidth == speed * bandwidth
        size = 3
        eig = np.linalg.eigvals(np.array(controller.A)
                                - np.outer(controller.L, np.eye(size)[0]))
        assert np.allclose(eig, math.exp(-speed * bandwidth * h), atol=1e-4)


def test_on_the_flexible_joint_it_absorbs_the_initial_velocity_gpi_cannot():
    def run(kind):
        return simulate(load_scenario({
            "plant": {"model": "FlexibleJointManipulator", "parameters": {"w1_0": 1e-3}},
            "reference": {"initial": "pi", "final": 0.0, "t_start": 0.2, "t_end": 1.2},
            "controller": {"kind": kind, "sample_period": 5e-4},
            "simulation": {"stop_time": 3.0}})).metrics
    observer, gpi = run("gpi_observer"), run("gpi")
    assert observer["status"] == "ok" and observer["final_abs_error"] < 1e-5
    assert observer["max_abs_error"] < gpi["max_abs_error"] / 10


def test_observer_poles_in_full_are_placed_and_bad_ones_are_one_line():
    poles = ["-40+10j", "-40-10j", -60]
    scenario = single_link(observer_poles=poles)
    controller = Controller.from_spec(scenario.controller)
    h = scenario.controller.sample_period
    eig = np.linalg.eigvals(np.array(controller.A) - np.outer(controller.L, np.eye(3)[0]))
    expected = np.exp(np.array([complex(p) for p in poles]) * h)
    key = lambda z: (round(z.real, 8), z.imag)  # noqa: E731
    assert sorted(eig, key=key) == pytest.approx(sorted(expected, key=key), abs=1e-8)
    assert simulate(scenario).metrics["status"] == "ok"
    from gpi_cosim.errors import ScenarioError

    for bad, message in (([-40, -50], r"give 3 poles"),
                         ([-40, -50, 3], r"every pole must have a negative real"),
                         (["-40+10j", -50, -60], r"complex poles must come in conjugate")):
        with pytest.raises(ScenarioError, match=r"controller: observer_poles: " + message):
            single_link(observer_poles=bad)
    with pytest.raises(ScenarioError, match=r"controller.disturbance_order: must be an "
                                            r"integer, got 1.5"):
        single_link(disturbance_order=1.5)
    assert single_link(disturbance_order=2.0).controller.options["disturbance_order"] == 2
