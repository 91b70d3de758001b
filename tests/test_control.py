"""The controllers' pure arithmetic and their loops on an exact sampled plant, no FMU.

The plant here is the double integrator y'' = u discretized exactly under the
zero-order hold, so every deviation from the predicted error comes from the
controller alone.
"""

import math

import numpy as np
import pytest

from gpi_cosim.control import (
    BackwardDifferenceController,
    ControllerOptions,
    GPIController,
    MeasuredVelocityController,
)
from gpi_cosim.control.design import (
    damped_design,
    hurwitz_roots,
    poles_design,
    require_hurwitz,
    to_physical_time,
)
from gpi_cosim.control.linearizing import integrate_errors, linearizing_input
from gpi_cosim.control.structural import Chain
from gpi_cosim.errors import ScenarioError


class DoubleIntegrator:
    """Nominal model y'' = u: a = 0, b = 1, c = 0, ω0 = 1."""

    b, c, natural_frequency = 1.0, 0.0, 1.0

    def a(self, y):
        return 0.0


def run_exact(controller, y0, v0, n, reference=lambda t: (0.0, 0.0, 0.0)):
    """Close the loop on y'' = u, integrated exactly over each held sample."""
    h = controller.sample_period
    y, v = y0, v0
    errors = []
    controller.reset()
    for k in range(n):
        r = reference(k * h)
        u = controller.step(y, (v,) if controller.needs_velocity else None, r)
        errors.append(y - r[0])
        y, v = y + h * v + 0.5 * h * h * u, v + h * u
    return np.array(errors)


def test_paper_design_coefficients_and_scaling():
    k = damped_design(0.85, 2.0, 2.0)
    assert k == pytest.approx((2 * 0.85 * 2 + 2, 4 + 2 * 0.85 * 2 * 2, 8.0))
    w0 = math.sqrt(9.8 / 0.4)
    assert to_physical_time(k, w0) == pytest.approx((k[0] * w0, k[1] * w0**2, k[2] * w0**3))
    assert damped_design(0.85, 2.0, 2.0, integrals=0) == pytest.approx((3.4, 4.0))
    assert len(damped_design(0.85, 2.0, 2.0, integrals=2)) == 4


def test_poles_design_gives_the_polynomial_with_those_roots():
    k = poles_design([-1, -2, -3])
    assert k == pytest.approx((6, 11, 6))
    assert hurwitz_roots(k) is None
    with pytest.raises(ValueError):
        poles_design([-1 + 1j, -2])


def test_non_hurwitz_gains_raise_with_their_roots():
    with pytest.raises(ScenarioError, match=r"not Hurwitz \(roots .*1.*\)"):
        require_hurwitz(poles_design([1.0, -2.0, -3.0]))
    with pytest.raises(ScenarioError, match="not Hurwitz"):
        require_hurwitz((1.0, 1.0, 0.0))  # a root at 0 is not strictly stable


# --- marginal stability: roots within a relative tolerance of the imaginary axis -------

MARGINAL = {"reference": {"initial": 0.0, "final": 1.0, "t_start": 0.1, "t_end": 0.5},
            "simulation": {"stop_time": 1.0}}


@pytest.mark.parametrize("time", ["normalized", "physical"])
@pytest.mark.parametrize("l", [0.1, 0.3, 0.4, 0.7, 1.3, 2.9])
def test_s_plus_3_times_s2_plus_1_is_refused_in_either_time(time, l):
    """(s+3)(s²+1): roots ±j exactly; rounding in ω0^j decides the sign of their real
    parts, so the test must have a margin."""
    from gpi_cosim import load_scenario

    data = {**MARGINAL, "controller": {"design": {"gains": [3, 1, 3], "time": time},
                                       "model": {"kind": "single_link", "l": l}}}
    with pytest.raises(ScenarioError, match=r"controller\.design: .*imaginary axis"):
        load_scenario(data)


def test_gains_that_overflow_in_the_other_time_are_refused_naming_them():
    """1e308 in normalized time is ω0^j times more in physical time: inf, not a gain."""
    from gpi_cosim import load_scenario

    data = {**MARGINAL, "controller": {"design": {"gains": [1e308] * 3,
                                                  "time": "normalized"},
                                       "model": {"kind": "single_link", "l": 0.3}}}
    with pytest.raises(ScenarioError, match=r"controller\.design: the gains \(inf, inf, inf\) "
                       r"in physical time are not finite; choose smaller values"):
        load_scenario(data)


@pytest.mark.parametrize("gains", [
    (3.0, 1.0, 3.0),                                  # (s+3)(s²+1)
    tuple(np.poly([1j, -1j, 1j, -1j, -2]).real[1:]),  # (s²+1)²(s+2): a double pair
    tuple(np.poly([-1e-12 + 5j, -1e-12 - 5j, -1]).real[1:]),  # left of the axis, barely
    (1.0, 0.0),                                       # s² + s: a root at 0
])
def test_roots_on_or_near_the_imaginary_axis_are_refused(gains):
    with pytest.raises(ScenarioError, match="imaginary axis"):
        require_hurwitz(gains)


@pytest.mark.parametrize("poles", [
    [-1e-4 + 1j, -1e-4 - 1j, -3],  # lightly damped (ζ = 1e-4), but damped
    [-1e-3, -10, -10],             # slow real pole beside fast ones
    [-2, -2, -2, -2, -2, -2, -2],  # a 7-fold pole (integrals = 5)
])
def test_lightly_damped_but_stable_designs_pass(poles):
    require_hurwitz(poles_design(poles))


def test_the_tolerance_is_documented_and_in_the_message():
    from gpi_cosim.control.design import HURWITZ_TOLERANCE

    assert 1e-9 <= HURWITZ_TOLERANCE <= 1e-6
    with pytest.raises(ScenarioError, match=f"{HURWITZ_TOLERANCE:g}"):
        require_hurwitz((3.0, 1.0, 3.0))


def test_reconstructor_is_exact_for_held_torque_and_linear_drift():
    # a(y(t)) = 2 t over [0, h] with u held: trapezoid is exact, Euler misses h² (slope)/2.
    h, b_u = 0.01, 3.0
    exact = b_u * h + h**2
    for rule, expected in (("trapezoid", exact), ("quadratic", exact), ("euler", exact - h**2),
                           ("hold", exact - h**2)):
        chain = Chain(2, h, rule)
        before, after = ((0.0,), (0.0, 0.0)), ((2 * h,), (0.0, 0.0))  # terms(y): a, −c y
        assert chain.advance([0.0, 0.0], before, after, b_u)[1] == \
            pytest.approx(expected, rel=1e-14), rule


def test_iterated_integrals_of_a_ramp():
    h, n = 1e-3, 1000
    integrals = (0.0, 0.0)
    for k in range(n):
        integrals = integrate_errors(integrals, k * h, (k + 1) * h, h, True)
    assert integrals[0] == pytest.approx(0.5, rel=1e-12)  # ∫t = t²/2, exact
    assert integrals[1] == pytest.approx(1 / 6, rel=1e-5)  # ∫∫t = t³/6, O(h²)


def test_the_torque_linearizes_the_model():
    # y'' = a - c y' + b u with the GPI torque gives y'' = v.
    a_y, b, c, velocity, y = 2.0, -4.0, 0.5, 1.5, 0.3
    jets = ((a_y,), (-c * y, -c))
    u = linearizing_input(y, (velocity,), (y - 0.1, velocity - 0.2, 3.0), 0.7, jets,
                          (10.0, 20.0), b)
    v = 3.0 - 10.0 * 0.2 - 20.0 * 0.1 + 0.7
    assert a_y - c * velocity + b * u == pytest.approx(v)


GAINS = to_physical_time(damped_design(0.85, 2.0, 2.0), 5.0)


def test_gpi_without_integral_settles_at_the_predicted_offset():
    """Law (2.9): e → k2 ω(0)/k1 from an unknown initial velocity."""
    gains = GAINS[:2]
    controller = GPIController(DoubleIntegrator(), gains, ControllerOptions(1e-4))
    errors = run_exact(controller, 0.0, 1.0, 40000)
    assert errors[-1] == pytest.approx(gains[0] * 1.0 / gains[1], rel=1e-3)


@pytest.mark.parametrize("reconstructor", ["auto", "trapezoid", "quadratic", "hold", "euler"])
def test_gpi_with_integral_removes_the_offset(reconstructor):
    controller = GPIController(DoubleIntegrator(), GAINS, ControllerOptions(1e-3),
                               reconstructor=reconstructor)
    errors = run_exact(controller, 0.2, 1.0, 8000)
    assert abs(errors[-1]) < 1e-7
    assert controller.velocity_estimate == pytest.approx(-1.0 + 0.0, abs=1e-5)  # ŷ' = y' − y'(0)


def test_saturation_clips_and_counts_and_freezes_the_integral():
    options = ControllerOptions(1e-3, torque_limits=(-1.0, 1.0))
    controller = GPIController(DoubleIntegrator(), GAINS, options)
    controller.reset()
    u = controller.step(1.0, None, (0.0, 0.0, 0.0))
    assert u == -1.0 and controller.saturated and controller.saturated_steps == 1
    controller.step(1.0, None, (0.0, 0.0, 0.0))
    assert controller.memory().integral == 0.0  # frozen while saturated


def test_one_sample_delay_applies_the_previous_command():
    plain = GPIController(DoubleIntegrator(), GAINS, ControllerOptions(1e-3))
    late = GPIController(DoubleIntegrator(), GAINS, ControllerOptions(1e-3, delay=1))
    plain.reset()
    late.reset()
    first = plain.step(0.1, None, (0.0, 0.0, 0.0))
    assert late.step(0.1, None, (0.0, 0.0, 0.0)) == 0.0
    assert late.step(0.1, None, (0.0, 0.0, 0.0)) == pytest.approx(first)


def test_measured_velocity_baseline_tracks_exactly_from_any_initial_velocity():
    controller = MeasuredVelocityController(DoubleIntegrator(), GAINS, ControllerOptions(1e-3))
    errors = run_exact(controller, 0.0, 1.0, 8000)
    assert abs(errors[-1]) < 1e-8


def test_backward_difference_baseline_converges():
    controller = BackwardDifferenceController(DoubleIntegrator(), GAINS, ControllerOptions(1e-3))
    errors = run_exact(controller, 0.1, 0.0, 8000)
    assert abs(errors[-1]) < 1e-8


@pytest.mark.parametrize("continuous", [[-20 + 5j, -20 - 5j], [-20, -30, -40 + 9j, -40 - 9j]])
def test_observer_gain_places_the_discrete_poles(continuous):
    from scipy.linalg import expm

    from gpi_cosim.control.observer import chain_matrix, observer_gain

    h, n = 1e-2, len(continuous)
    A = chain_matrix(n, h)
    assert A == pytest.approx(expm(np.eye(n, k=1) * h), abs=1e-15)  # exp(N h), N the shift
    poles = np.exp(np.array(continuous) * h)
    L = np.array(observer_gain(A, continuous, h))
    eig = np.linalg.eigvals(A - np.outer(L, np.eye(n)[0]))
    key = lambda z: (round(z.real, 9), z.imag)  # noqa: E731
    assert sorted(eig, key=key) == pytest.approx(sorted(poles, key=key), abs=1e-9)


def test_observer_with_exact_initial_state_equals_the_measured_velocity_law():
    from gpi_cosim.control import ObserverController

    options = ControllerOptions(1e-3)
    observer = ObserverController(DoubleIntegrator(), GAINS, options, initial_velocity=1.0)
    ideal = MeasuredVelocityController(DoubleIntegrator(), GAINS, options)
    ramp = lambda t: (0.3 * t, 0.3, 0.0)  # noqa: E731
    a = run_exact(observer, 0.2, 1.0, 3000, ramp)
    b = run_exact(ideal, 0.2, 1.0, 3000, ramp)
    assert np.max(np.abs(a - b)) < 1e-12


def test_observer_forgets_an_unknown_initial_velocity():
    from gpi_cosim.control import ObserverController

    observer = ObserverController(DoubleIntegrator(), GAINS, ControllerOptions(1e-3))
    errors = run_exact(observer, 0.0, 1.0, 8000)
    assert abs(errors[-1]) < 1e-8


class DampedInertia:
    """Nominal model y'' = -c y' + u: a = 0, b = 1, c = 0.8."""

    b, c, natural_frequency = 1.0, 0.8, 1.0

    def a(self, y):
        return 0.0


def test_gpi_with_friction_uses_the_measured_angle_in_the_reconstructor():
    """ŷ' = ∫ b u dt − c (y − y(0)) is exact for y'' = −c y' + b u, so e → 0."""
    from scipy.linalg import expm

    h, c = 1e-3, DampedInertia.c
    phi = expm(np.array([[0.0, 1.0, 0.0], [0.0, -c, 1.0], [0.0, 0.0, 0.0]]) * h)
    controller = GPIController(DampedInertia(), GAINS, ControllerOptions(h))
    controller.reset()
    state = np.array([0.3, 1.5])  # unknown initial velocity
    for _ in range(8000):
        u = controller.step(state[0], None, (0.0, 0.0, 0.0))
        state = phi[:2, :2] @ state + phi[:2, 2] * u
    assert abs(state[0]) < 1e-8
    # the estimate is the true velocity less the unknown initial one
    assert controller.velocity_estimate == pytest.approx(state[1] - 1.5, abs=1e-6)


# --- the registry: a kind is its class plus one line of CONTROLLERS ----------------------

SCENARIO = {"reference": {"initial": 0.0, "final": 1.0, "t_end": 1.0},
            "simulation": {"stop_time": 2.0}}


def scenario_with(controller: dict):
    from gpi_cosim.config.load import load_scenario

    return load_scenario({**SCENARIO, "controller": controller})


@pytest.mark.parametrize("kind", ["gpi", "backward_difference", "observer"])
def test_from_spec_builds_each_registered_kind_with_its_options(kind):
    from gpi_cosim.control import CONTROLLERS, Controller

    spec = scenario_with({"kind": kind, "reconstructor": "euler", "observer_speed": 7.0,
                          "observer_initial_velocity": 0.25, "delay": 1,
                          "torque_limit": 3.0}).controller
    controller = Controller.from_spec(spec)
    assert type(controller) is CONTROLLERS[kind]
    assert set(spec.options) == set(CONTROLLERS[kind].scenario_options)
    assert controller.options == ControllerOptions(1e-3, (-3.0, 3.0), 1)
    assert controller.gains == spec.gains
    if kind == "gpi":
        assert spec.options == {"reconstructor": "euler"} and not controller.trapezoid
    elif kind == "observer":  # another kind's key is read but only this one's are kept
        assert spec.options == {"observer_speed": 7.0, "observer_initial_velocity": 0.25}
        assert controller.initial_velocity == 0.25 and controller.trapezoid
        assert spec.observer_speed == 7.0 and spec.reconstructor == "auto"
    else:
        assert spec.options == {}


def test_a_new_kind_needs_only_its_class_and_a_registry_line(monkeypatch):
    """Its options are allowed keys, validated, defaulted and passed to the constructor."""
    from gpi_cosim.control import CONTROLLERS, Controller, ScenarioOption
    from gpi_cosim.control.linearizing import LinearizingController

    class Toy(LinearizingController):
        scenario_options = {"toy_gain": ScenarioOption(2.0, "a gain", "-", positive=True,
                                                       argument="gain")}

        def __init__(self, model, gains, options, gain=2.0):
            self.gain = gain
            super().__init__(model, gains, options)

        def derivative_estimates(self, memory, inputs, phase):
            return [self.gain * 1.0]

    monkeypatch.setitem(CONTROLLERS, "toy", Toy)
    assert Controller.from_spec(scenario_with({"kind": "toy"}).controller).gain == 2.0
    spec = scenario_with({"kind": "toy", "toy_gain": 3}).controller
    assert spec.options == {"toy_gain": 3.0} and Controller.from_spec(spec).gain == 3.0
    with pytest.raises(ScenarioError, match=r"controller\.toy_gain: must be > 0"):
        scenario_with({"kind": "gpi", "toy_gain": -1})
    monkeypatch.delitem(CONTROLLERS, "toy")
    with pytest.raises(ScenarioError, match=r"controller\.toy_gain: unknown key"):
        scenario_with({"kind": "gpi", "toy_gain": 3})


def test_a_kind_that_needs_the_velocity_asks_for_plant_velocity():
    from gpi_cosim.config.load import load_scenario

    data = {**SCENARIO, "controller": {"kind": "measured_velocity"},
            "plant": {"fmu": "x.fmu", "input": "T", "output": "theta"}}
    with pytest.raises(ScenarioError, match=r"controller\.kind: measured_velocity reads the "
                       r"plant's velocity: set plant\.velocity"):
        load_scenario(data)
