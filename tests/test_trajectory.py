"""The smooth step (2.14) and the flatness-based wheel nominal, without any FMU."""

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from gpi_cosim.models import InertiaWheelPendulum
from gpi_cosim.models.inertia_wheel import wheel_nominal
from gpi_cosim.trajectory import SMOOTH_STEP_COEFFICIENTS, SmoothStep, smooth_step


def test_smooth_step_end_values():
    phi, dphi, ddphi = smooth_step(np.array([0.0, 1.0]), 0.0, 1.0)
    assert phi.tolist() == [0.0, 1.0]
    assert dphi.tolist() == [0.0, 0.0] and ddphi.tolist() == [0.0, 0.0]


def test_smooth_step_first_four_derivatives_vanish_at_both_ends():
    p = Polynomial(SMOOTH_STEP_COEFFICIENTS)
    for order in range(1, 5):
        d = p.deriv(order)
        assert abs(d(0.0)) < 1e-9 and abs(d(1.0)) < 1e-9


def test_smooth_step_is_the_bernstein_polynomial():
    from math import comb

    s = np.linspace(0, 1, 41)
    bernstein = sum(comb(10, i) * s**i * (1 - s) ** (10 - i) for i in range(5, 11))
    assert np.allclose(smooth_step(s, 0.0, 1.0)[0], bernstein, atol=1e-13)


@pytest.mark.parametrize("t_start, t_end", [(0.4, 1.2), (1.0, 2.0)])
def test_smooth_step_derivatives_match_finite_differences(t_start, t_end):
    t = np.linspace(t_start - 0.1, t_end + 0.1, 301)
    d = 1e-6
    phi, dphi, ddphi = smooth_step(t, t_start, t_end)
    plus, minus = smooth_step(t + d, t_start, t_end), smooth_step(t - d, t_start, t_end)
    scale = 1 / (t_end - t_start)
    assert np.allclose((plus[0] - minus[0]) / (2 * d), dphi, atol=1e-6 * scale)
    assert np.allclose((plus[1] - minus[1]) / (2 * d), ddphi, atol=1e-5 * scale**2)


def test_maneuver_spans_initial_to_final():
    ref = SmoothStep(np.pi, -np.pi / 2, 0.4, 1.2)
    y, dy, ddy = ref.evaluate(np.array([0.0, 0.4, 1.2, 2.0]))
    assert np.allclose(y, [np.pi, np.pi, -np.pi / 2, -np.pi / 2])
    assert np.allclose(dy, 0) and np.allclose(ddy, 0)


def test_wheel_nominal_obeys_the_flat_output_equation():
    """F'' = ω0² sin q1*, q2* = (F − q1*)/ε, and the final wheel speed F'(∞)/ε."""
    model = InertiaWheelPendulum()
    ref = SmoothStep(np.pi, 0.0, 1.0, 2.0)
    t = np.linspace(0.0, 3.0, 3001)
    nominal = wheel_nominal(ref, model, t, wheel_angle_start=0.3)
    q1 = ref.evaluate(t)[0]
    flat = nominal["flat_output"]
    assert nominal["wheel_angle_nominal"][0] == pytest.approx(0.3)  # where the wheel starts
    assert flat[0] == pytest.approx(np.pi + model.epsilon * 0.3)     # F = q1 + ε q2
    assert np.allclose(np.diff(nominal["wheel_angle_nominal"][t <= 1.0]), 0)  # at rest
    ddf = np.gradient(np.gradient(flat, t), t)
    inner = (t > 1.05) & (t < 1.95)
    expected = model.natural_frequency**2 * np.sin(q1[inner])
    assert np.allclose(ddf[inner], expected, rtol=1e-3, atol=1e-3)
    # independent quadrature of the final wheel speed
    fine = np.linspace(1.0, 2.0, 200001)
    expected = model.natural_frequency**2 * np.trapezoid(np.sin(ref.evaluate(fine)[0]), fine)
    assert nominal["wheel_speed_nominal"][-1] == pytest.approx(expected / model.epsilon, rel=1e-8)


def test_model_hooks_default_for_models_without_them():
    from user_models import DampedInertia

    from gpi_cosim.models import SingleLink
    from gpi_cosim.models.base import ResponseStyle, derived_signals, response_style

    ref = SmoothStep(0.0, 1.0, 0.0, 1.0)
    trace = {"time": np.linspace(0, 1, 11), "theta2": np.zeros(11), "omega2": np.zeros(11)}
    for model in (SingleLink(), DampedInertia(inertia=0.01)):
        assert derived_signals(model, ref, trace) == {}
        assert response_style(model, trace) == ResponseStyle()
    pendulum = InertiaWheelPendulum()
    assert response_style(pendulum, {"time": trace["time"]}) == ResponseStyle()
    assert response_style(pendulum, trace).angle == "θ1"
    got = derived_signals(pendulum, ref, trace)
    expected = wheel_nominal(ref, pendulum, trace["time"], wheel_angle_start=0.0)
    assert got.keys() == expected.keys()
    assert all(np.array_equal(got[k], expected[k]) for k in got)
