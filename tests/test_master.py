"""The closed loop from the FMUs: convergence, predicted offsets and the paper's maneuvers.

The continuous-time reference loop is written here, independently of gpi_cosim's
controller code: the plant, the reconstructor and the integral action are states of
one ``solve_ivp`` model.
"""

import math

import numpy as np
import pytest
from paper import paper_scenario as scenario
from scipy.integrate import solve_ivp

from gpi_cosim import simulate


def continuous_loop(s, t_eval):
    """The GPI loop in continuous time, on the nominal model = plant, by DOP853."""
    model, gains = s.controller.model, s.controller.gains
    k2, k1 = gains[0], gains[1]
    k0 = gains[2] if len(gains) > 2 else 0.0
    params = s.plant.parameters
    single_link = s.plant.model == "SingleLinkManipulator"
    # the plants' start: hanging down at rest, unless the scenario says otherwise
    y0 = params.get("theta0" if single_link else "theta1_0", math.pi)
    v0 = params.get("omega0" if single_link else "omega1_0", 0.0)
    ref = s.reference
    # Plant written from the physical equations, not from gpi_cosim.models.
    if single_link:
        m, l, g = 0.5, 0.4, 9.8
        drift = lambda y: g / l * math.sin(y)  # noqa: E731
        gain = 1 / (m * l * l)
    else:
        m1, m2, l1, lc1, I1, I2, g = 0.02, 0.063, 0.125, 0.063, 47e-6, 32e-6, 9.8
        d11 = m1 * lc1**2 + m2 * l1**2 + I1 + I2
        drift = lambda y: (m1 * lc1 + m2 * l1) * g * math.sin(y) / (d11 - I2)  # noqa: E731
        gain = -1 / (d11 - I2)
    b_hat = model.b

    def a_hat(y):
        return model.terms(y)[0][0]  # φ_0, the drift a(y)

    def torque(t, x):
        y, _, w, integral = x
        r, dr, ddr = (float(v) for v in ref.evaluate(t))
        e = y - r
        v = ddr - k2 * (w - dr) - k1 * e - k0 * integral
        return (v - a_hat(y)) / b_hat, e

    def rhs(t, x):
        y, omega, _, _ = x
        u, e = torque(t, x)
        return [omega, drift(y) + gain * u, a_hat(y) + b_hat * u, e]

    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), [y0, v0, 0.0, 0.0], method="DOP853",
                    rtol=1e-11, atol=1e-12, t_eval=t_eval, max_step=0.01)
    assert sol.success
    return sol.y[0]


@pytest.mark.parametrize("plant, stop", [("single_link", 1.6), ("pendulum", 2.5)])
def test_sampled_loop_converges_to_the_continuous_loop_at_first_order(plant, stop):
    periods = [4e-3, 2e-3, 1e-3, 0.5e-3]
    differences = []
    for h in periods:
        s = scenario(plant, controller__sample_period=h, simulation__stop_time=stop)
        trace = simulate(s).trace
        exact = continuous_loop(s, trace["time"].to_numpy())
        differences.append(np.max(np.abs(trace["output"].to_numpy() - exact)))
    order = np.polyfit(np.log(periods), np.log(differences), 1)[0]
    assert 0.8 < order < 1.2, (differences, order)


def initial_velocity_case(plant, integrals):
    velocity_key = "omega0" if plant == "single_link" else "omega1_0"
    return scenario(plant, controller__sample_period=1e-4, controller__integrals=integrals,
                    simulation__stop_time=4.0 if plant == "single_link" else 6.0,
                    **{f"plant__parameters__{velocity_key}": 1.0})


@pytest.mark.parametrize("plant", ["single_link", "pendulum"])
def test_unknown_initial_velocity_without_integral_leaves_the_predicted_offset(plant):
    s = initial_velocity_case(plant, 0)
    k2, k1 = s.controller.gains
    final = simulate(s).trace["error"].iloc[-1]
    assert final == pytest.approx(k2 * 1.0 / k1, rel=0.02)


@pytest.mark.parametrize("plant", ["single_link", "pendulum"])
def test_integral_action_removes_the_offset(plant):
    s = initial_velocity_case(plant, 1)
    assert abs(simulate(s).trace["error"].iloc[-1]) < 1e-5


@pytest.mark.parametrize("plant", ["single_link", "pendulum"])
def test_paper_maneuvers_from_fmi2_fmi3_cs_and_me(plant):
    traces = {}
    for version in (2, 3):
        for interface in ("cs", "me"):
            result = simulate(scenario(plant, plant__fmi_version=version,
                                       plant__interface=interface))
            m = result.metrics
            assert m["status"] == "ok"
            assert m["final_abs_error"] < 1e-4, (version, interface, m)
            assert m["max_abs_error"] < 5e-3, (version, interface, m)
            traces[version, interface] = result.trace["output"].to_numpy()
    reference = traces[2, "cs"]
    for key, output in traces.items():
        assert np.max(np.abs(output - reference)) < 1e-6, key


def test_final_wheel_speed_matches_the_flatness_prediction():
    trace = simulate(scenario("pendulum", plant__parameters__theta2_0=0.5)).trace
    nominal = trace["wheel_speed_nominal"].iloc[-1]
    assert abs(nominal) > 100  # the wheel really spins
    assert trace["omega2"].iloc[-1] == pytest.approx(nominal, rel=0.01)
    # the wheel angle follows its nominal q2* = (F* − q1*)/ε from the plant's start
    angle, expected = trace["theta2"].to_numpy(), trace["wheel_angle_nominal"].to_numpy()
    assert expected[0] == pytest.approx(0.5)
    assert np.max(np.abs(angle - expected)) < 0.01 * np.max(np.abs(expected))


def test_time_comes_from_the_step_index():
    trace = simulate(scenario("single_link", controller__sample_period=0.7e-3,
                              simulation__stop_time=1.0)).trace
    t = trace["time"].to_numpy()
    assert np.array_equal(t, 0.7e-3 * np.arange(len(t)))


def test_substeps_record_between_samples_and_hold_the_torque():
    trace = simulate(scenario("single_link", controller__sample_period=2e-3,
                              simulation__substeps=4, simulation__stop_time=1.0)).trace
    assert np.allclose(np.diff(trace["time"]), 0.5e-3)
    held = trace["control"].to_numpy()[:-1].reshape(-1, 4)
    assert np.all(held == held[:, :1])


def test_saturation_limits_the_applied_torque():
    result = simulate(scenario("single_link", controller__torque_limit=3.0))
    assert result.metrics["peak_abs_control"] <= 3.0
    assert result.metrics["peak_abs_control"] == pytest.approx(3.0)


def test_baselines_track_the_maneuver():
    for kind in ("measured_velocity", "backward_difference"):
        m = simulate(scenario("single_link", controller__kind=kind)).metrics
        assert m["status"] == "ok" and m["max_abs_error"] < 5e-3, (kind, m)


def test_a_diverging_run_stops_early_with_its_time():
    result = simulate(scenario("single_link", controller__sample_period=0.15))
    assert result.metrics["status"] == "diverged"
    assert 0 < result.metrics["diverged_at"] == result.trace["time"].iloc[-1] < 2.0
    assert math.isfinite(result.metrics["iae"])  # of the part it ran


def test_observer_baseline_on_the_fmu():
    """Exact model and initial state: it tracks the maneuver; unknown ω(0): e → 0."""
    m = simulate(scenario("single_link", controller__kind="observer")).metrics
    assert m["max_abs_error"] < 5e-3 and m["final_abs_error"] < 1e-4
    unknown = scenario("single_link", controller__kind="observer", simulation__stop_time=4.0,
                       plant__parameters__omega0=1.0)
    assert abs(simulate(unknown).trace["error"].iloc[-1]) < 1e-5


def test_viscous_friction_known_to_the_controller_is_compensated():
    s = scenario("single_link", plant__parameters__c=0.05, controller__model__c=0.05)
    m = simulate(s).metrics
    assert m["max_abs_error"] < 5e-3 and m["final_abs_error"] < 1e-4


@pytest.mark.parametrize("plant, middle", [("single_link", "error θ − θ* [rad]"),
                                           ("pendulum", "wheel speed ω2 [rad/s]")])
def test_response_figure_draws_the_models_middle_panel_with_units(plant, middle):
    result = simulate(scenario(plant, simulation__stop_time=1.3))
    axes = result.plot().axes
    labels = [ax.get_ylabel() for ax in axes] + [axes[-1].get_xlabel()]
    assert labels[1] == middle
    assert labels[0].endswith("[rad]") and labels[2].endswith("[N·m]")
    assert labels[3] == "time t [s]"
    if plant == "pendulum":
        assert labels[0].startswith("θ1") and "wheel_speed_nominal" in result.trace
