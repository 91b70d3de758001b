"""GPI of order n: the chain of integrators, the gain design, and the two new plants.

The chain's rules are checked for their convergence orders on a linear plant solved
exactly; the closed loops on the DC-motor link (n = 3) and the flexible joint (n = 4)
against what the theory predicts: first-order convergence in h from rest, the flatness
input, the offset a too-small m leaves, and the limits the README states.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from paper import write_scenario
from third_party_fmus import test_fmus  # noqa: F401 - the fixture

from gpi_cosim import load_scenario, simulate
from gpi_cosim.cli import main
from gpi_cosim.control.design import damped_design
from gpi_cosim.control.structural import (
    Chain,
    derivatives,
    rest_state,
    state_from,
    time_derivative,
)
from gpi_cosim.trajectory import SmoothStep

# --- the chain and its pieces ---------------------------------------------------------------


def test_faa_di_bruno_matches_finite_differences():
    """D^l sin(y(t)) for y = t² + sin t, l = 1 … 3, against central differences."""
    def y(t):
        return t * t + math.sin(t)

    t0, h = 0.7, 1e-3
    rates = (2 * t0 + math.cos(t0), 2 - math.sin(t0), -math.cos(t0))
    s, c = math.sin(y(t0)), math.cos(y(t0))
    jet = (s, c, -s, -c)
    values = [math.sin(y(t0 + k * h)) for k in range(-2, 3)]
    numeric = ((values[3] - values[1]) / (2 * h),
               (values[3] - 2 * values[2] + values[1]) / h**2,
               (values[4] - 2 * values[3] + 2 * values[1] - values[0]) / (2 * h**3))
    for order, expected in enumerate(numeric, start=1):
        assert time_derivative(jet, rates, order) == pytest.approx(expected, rel=1e-5)


def _linear_plant_errors(rule: str, h: float) -> float:
    """Max error of the chain's derivatives on ``y'''' = −α y'' + b u``, u = sin 3t held,
    the plant solved exactly over each sample."""
    from scipy.linalg import expm

    alpha, b = 50.0, 3.0
    A = np.eye(4, k=1)
    A[3, 2] = -alpha
    augmented = np.zeros((5, 5))
    augmented[:4, :4], augmented[3, 4] = A, b
    step = expm(augmented * h)

    def jets(y):
        return ((0.0,), (0.0, 0.0), (-alpha * y, -alpha, 0.0), (0.0, 0.0, 0.0, 0.0))

    chain, x = Chain(4, h, rule), np.zeros(4)
    zeta, before, older, worst = rest_state(0.0, jets(0.0)), jets(0.0), None, 0.0
    for k in range(int(round(1 / h))):
        u = math.sin(3 * k * h)
        x = step[:4, :4] @ x + step[:4, 4] * u
        after = jets(x[0])
        zeta = chain.advance(zeta, before, after, b * u, older)
        older, before = before, after
        rates = derivatives(zeta, after)
        assert chain.rates(zeta, after) == rates  # the unrolled update, term for term
        worst = max(worst, float(np.max(np.abs(np.array(rates) - x[1:]))))
    return worst


@pytest.mark.parametrize(("rule", "order"), [("trapezoid", 2), ("quadratic", 3), ("hold", 1),
                                             ("euler", 1)])
def test_each_rule_converges_at_its_order(rule, order):
    errors = [_linear_plant_errors(rule, h) for h in (1e-2, 5e-3)]
    assert math.log2(errors[0] / errors[1]) == pytest.approx(order, abs=0.1)


def test_the_chain_state_of_zero_derivatives_is_the_rest_state():
    jets = ((0.3,), (0.1, 2.0), (0.5, -1.0, 0.2))
    assert state_from(0.4, (0.0, 0.0), jets) == rest_state(0.4, jets)
    assert derivatives(state_from(0.4, (1.5, -2.0), jets), jets) == pytest.approx([1.5, -2.0])


def test_the_unrolled_rates_are_the_reference_formula_with_nonlinear_terms():
    jets = ((0.3,), (0.1, 2.0), (0.5, -1.0, 0.2), (0.7, 0.4, -0.3, 0.9))
    zeta = [0.2, -1.1, 0.6, 2.5]
    assert Chain(4, 1e-3).rates(zeta, jets) == derivatives(zeta, jets)


@pytest.mark.parametrize(("order", "integrals"), [(2, 1), (3, 2), (4, 3), (4, 0)])
def test_the_damped_design_is_the_quadratic_times_a_power_of_s_plus_beta(order, integrals):
    gains = damped_design(0.85, 2.0, 1.5, integrals, order)
    expected = np.polymul([1.0, 3.4, 4.0], np.poly([-1.5] * (order + integrals - 2)))
    assert len(gains) == order + integrals
    assert gains == pytest.approx(tuple(expected[1:]))


def test_the_smooth_step_has_four_continuous_derivatives_and_a_fifth_that_jumps():
    step = SmoothStep(0.0, 1.0, 0.0, 1.0)
    t = np.linspace(-0.2, 1.2, 14001)
    values = step.evaluate(t, 5)
    for j in range(1, 5):  # each derivative is the slope of the one below
        slope = np.gradient(values[j - 1], t)
        assert np.max(np.abs(slope - values[j])[5:-5]) < 2e-3 * np.max(np.abs(values[j]))
    ends = step.evaluate(np.array([0.0, 1.0]), 5)
    assert np.allclose(np.array(ends[1:5]), 0.0)
    assert abs(step.evaluate(np.array([1e-9]), 5)[5][0]) > 1e4  # φ⁽⁵⁾(0⁺) = 30240


# --- the two new plants in the loop ----------------------------------------------------------

SWING = {"DCMotorLink": "-pi/2", "FlexibleJointManipulator": 0.0}


def scenario(plant: str, h: float, stop: float = 3.0, parameters=None, **controller):
    return load_scenario({
        "plant": {"model": plant, "parameters": parameters or {}},
        "reference": {"initial": "pi", "final": SWING[plant], "t_start": 0.2, "t_end": 1.2},
        "controller": {"kind": "gpi", "sample_period": h, **controller},
        "simulation": {"stop_time": stop}})


@pytest.mark.parametrize("plant", list(SWING))
def test_from_rest_the_error_is_first_order_in_h(plant):
    """Exact in continuous time from a known rest state: only the hold's O(h) is left."""
    metrics = [simulate(scenario(plant, h)).metrics for h in (5e-4, 2.5e-4, 1.25e-4)]
    assert all(m["status"] == "ok" for m in metrics)
    errors = [m["max_abs_error"] for m in metrics]
    for coarse, fine in zip(errors, errors[1:], strict=False):
        assert math.log2(coarse / fine) == pytest.approx(1.0, abs=0.2)
    assert metrics[-1]["final_abs_error"] < 1e-5


def _starts(plant_fmus, plant: str) -> dict[str, float]:
    description = read_model_description(str(plant_fmus[plant, 2]))
    return {v.name: float(v.start) for v in description.modelVariables if v.start is not None}


@pytest.mark.parametrize("plant", list(SWING))
def test_the_input_is_the_flatness_input(plant, plant_fmus):
    """Peak |u| within 2 % of the peak of u*(t), from y*(t) by the plant's own equations."""
    p = _starts(plant_fmus, plant)
    result = simulate(scenario(plant, 1.25e-4))
    t = result.trace["time"].to_numpy()
    q, dq, ddq, d3q, d4q = result.scenario.reference.evaluate(t, 4)
    weight = p["m"] * p["g"] * p["l"]
    if plant == "FlexibleJointManipulator":
        # I q1'' = mgl sin q1 − K (q1 − q2); J q2'' = K (q1 − q2) + u
        q2_acceleration = ddq + (p["I"] * d4q - weight * (np.cos(q) * ddq - np.sin(q) * dq**2)) \
            / p["K"]
        nominal = p["J"] * q2_acceleration + p["I"] * ddq - weight * np.sin(q)
    else:  # Jt θ'' = mgl sin θ − d θ' + k i; L i' = U − R i − k θ'
        inertia = p["J"] + p["m"] * p["l"] ** 2
        current = (inertia * ddq - weight * np.sin(q) + p["damping"] * dq) / p["k"]
        current_rate = (inertia * d3q - weight * np.cos(q) * dq + p["damping"] * ddq) / p["k"]
        nominal = p["L"] * current_rate + p["R"] * current + p["k"] * dq
    peak = np.max(np.abs(nominal))
    assert result.metrics["peak_abs_control"] == pytest.approx(peak, rel=0.02)
    assert np.max(np.abs(result.trace["control_nominal"] - nominal)) < 1e-9 * peak


def test_forward_euler_loses_the_stiff_joint_where_the_exact_hold_does_not():
    """The spring terms (K/J, K/I) multiply every integration error of the chain."""
    errors = {}
    for rule in ("euler", "trapezoid", "quadratic"):
        m = simulate(scenario("FlexibleJointManipulator", 1e-3, stop=2.0,
                              reconstructor=rule)).metrics
        errors[rule] = m["max_abs_error"] if m["status"] == "ok" else math.inf
    assert errors["euler"] > 0.3
    assert errors["trapezoid"] < 1e-2 and errors["quadratic"] < 1e-2
    assert errors["euler"] > 100 * max(errors["trapezoid"], errors["quadratic"])


def _dc_offset(s) -> float:
    """The steady error GPI with m = n − 2 = 1 leaves on the DC-motor link from ω(0) = w0.

    From rest assumed, the chain misses ζ_1 by −w0 and ζ_2 by φ_2'·w0 = α2 w0, so ŷ' is
    off by the ramp −w0 + α2 w0 t and ŷ'' by its slope α2·(α2 w0) plus α2 times it. The
    law feeds y''' = v − k3 Δŷ'' − k2 Δŷ' − α2 Δŷ'' − (α1 + G cos y) Δŷ': a ramp of slope
    d1, which one integral of e turns into the offset e = d1 / k0 (y = y* + e sets cos y).
    """
    model, (k3, k2, _, k0) = s.controller.model, s.controller.gains
    w0 = s.plant.parameters["omega0"]
    jt = model.inertia
    alpha2 = -(model.damping / jt + model.R / model.L)
    alpha1 = -(model.R * model.damping + model.k**2) / (model.L * jt)
    slope = alpha2 * w0
    offset = 0.0
    for _ in range(60):  # fixed point: the offset moves cos y
        coupling = alpha1 + model.gravity / jt * math.cos(s.reference.final + offset)
        offset = (-(k3 + alpha2) * alpha2 * slope - (k2 + coupling) * slope) / k0
    return offset


def test_an_unknown_initial_velocity_is_absorbed_by_n_minus_1_integrals():
    """Over this run: the estimate error ramps, and cos θ times it (θ = −π/2 + e) grows,
    so after some 30 s the loop is lost all the same (README, "Beyond the paper")."""
    full = simulate(scenario("DCMotorLink", 1e-3, stop=6.0, parameters={"omega0": 0.5}))
    assert full.scenario.controller.integrals == 2
    assert full.metrics["final_abs_error"] < 1e-4
    short = scenario("DCMotorLink", 1e-3, stop=6.0, parameters={"omega0": 0.5}, integrals=1)
    error = simulate(short).trace["error"].iloc[-1]
    assert abs(error) > 0.1
    assert error == pytest.approx(_dc_offset(short), rel=0.01)


def test_the_flexible_joint_does_not_absorb_an_unknown_link_velocity():
    """The law multiplies the estimate error by cos q1: not a polynomial in t."""
    rest = simulate(scenario("FlexibleJointManipulator", 1e-3)).metrics
    small = simulate(scenario("FlexibleJointManipulator", 1e-3,
                              parameters={"w1_0": 1e-3})).metrics
    large = simulate(scenario("FlexibleJointManipulator", 1e-3,
                              parameters={"w1_0": 0.03})).metrics
    assert small["status"] == "ok" and small["final_abs_error"] < 1e-4
    assert small["max_abs_error"] > 10 * rest["max_abs_error"]  # 1 mrad/s costs this much
    assert large["status"] == "diverged" or large["final_abs_error"] > 0.1


@pytest.mark.parametrize("kind", ["measured_velocity", "observer", "backward_difference"])
@pytest.mark.parametrize("plant", list(SWING))
def test_the_baselines_of_order_n_track(plant, kind):
    metrics = simulate(scenario(plant, 5e-4, kind=kind)).metrics
    assert metrics["status"] == "ok"
    assert metrics["max_abs_error"] < 0.05 and metrics["final_abs_error"] < 1e-4


def _motor(L: float, order: int, reconstructor: str = "auto"):
    model = {"kind": "dc_motor", "J": 0.01, "R": 1.0, "k": 0.5, "L": L, "m": 0.5, "l": 0.4,
             "g": 9.8, "order": order}
    s = scenario("DCMotorLink", 1e-3, parameters={"L": L}, model=model,
                 reconstructor=reconstructor)
    m = simulate(s).metrics
    return m["max_abs_error"] if m["status"] == "ok" else math.inf


def test_the_full_and_the_reduced_motor_model_each_hold_where_theory_says():
    """R/L multiplies every integration error of the full model; the reduced one neglects
    the electrical lag L/R, which costs in proportion to it."""
    assert _motor(0.002, 3, "euler") == math.inf   # L/R = 2 ms at h = 1 ms
    assert _motor(0.002, 2) < 0.05                  # the reduced model holds there
    assert _motor(0.04, 3) < 5e-3                   # L/R = 40 ms: the full model at O(h)
    assert _motor(0.04, 2) > 0.2                    # and the reduced one is 40 ms wrong


# --- what the order brings to the scenario ----------------------------------------------------


def test_the_default_model_is_the_plant_as_the_scenario_sets_it():
    """plant.parameters move the plant's own nominal model; a [controller.model] table
    without kind, or with the plant's own kind, changes single keys of it (a stated
    mismatch where they differ from the plant's)."""
    s = scenario("FlexibleJointManipulator", 1e-3, parameters={"K": 96.0})
    assert s.controller.model.K == 96.0 and s.controller.model.I == 0.08
    s = scenario("FlexibleJointManipulator", 1e-3, model={"K": 90.0})
    assert s.controller.model.K == 90.0 and s.controller.model.J == 0.02
    mismatch = scenario("FlexibleJointManipulator", 1e-3, parameters={"K": 96.0},
                        model={"K": 100.0})
    assert mismatch.controller.model.K == 100.0
    assert mismatch.controller.model_mismatch == (
        "controller.model.K = 100.0 differs from the plant's K = 96.0 (a nominal-model "
        "mismatch)",)
    s = scenario("DCMotorLink", 1e-3, parameters={"m": 0.25},
                 model={"kind": "dc_motor", "order": 2})
    assert (s.controller.model.m, s.controller.model.order) == (0.25, 2)
    assert s.controller.model_mismatch == ()


def test_the_defaults_follow_the_order():
    s = scenario("FlexibleJointManipulator", 1e-3)
    model = s.controller.model
    assert (type(model).__name__, model.K, model.I) == ("FlexibleJoint", 100.0, 0.08)
    assert s.controller.integrals == 3 and len(s.controller.gains) == 7
    assert scenario("DCMotorLink", 1e-3).controller.integrals == 2


def test_a_users_order_3_model_runs_as_the_built_in_one(monkeypatch):
    """tests/user_models.py's VoltageDrive is the built-in dc_motor without a link."""
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    motor = {"J": 0.01, "R": 1.0, "L": 0.04, "k": 0.5}
    built_in = simulate(scenario("DCMotorLink", 1e-3, parameters={"m": 0.0},
                                 model={"kind": "dc_motor", **motor}))
    bandwidth = built_in.scenario.controller.model.natural_frequency  # (k²/R)/J without m
    user = {"kind": "user_models:VoltageDrive", "bandwidth": bandwidth, **motor}
    mine = simulate(scenario("DCMotorLink", 1e-3, parameters={"m": 0.0}, model=user))
    assert mine.scenario.controller.gains == pytest.approx(built_in.scenario.controller.gains)
    assert mine.metrics["status"] == built_in.metrics["status"] == "ok"
    assert mine.metrics["max_abs_error"] == pytest.approx(built_in.metrics["max_abs_error"],
                                                          rel=1e-9)


BAD = [
    ("voltage wired as torque", {"plant": {"model": "DCMotorLink"},
                                 "controller": {"model": {"kind": "single_link"}}},
     r"plant\.input: 'U' .* is not a torque unit"),
    ("order 5 with the C4 step", {"controller": {"model": {"kind": "user_models:"
                                                           "ChainOfIntegrators", "n": 5}}},
     r"controller\.model\.kind: an order-5 model needs a reference 5 times differentiable"),
    ("dc_motor order 5", {"plant": {"model": "DCMotorLink"}, "controller": {
        "model": {"kind": "dc_motor", "J": 0.01, "R": 1, "k": 0.5, "L": 0.04, "order": 5}}},
     r"controller\.model\.order: must be one of \[2, 3\]"),
    ("no rotor and no link", {"plant": {"model": "DCMotorLink"}, "controller": {
        "model": {"J": 0.0, "m": 0.0}}},
     r"controller\.model\.J: J \+ m l² must be > 0"),
    ("measured derivatives missing", {"plant": {"fmu": "x.fmu", "input": "U", "output": "th",
                                                "velocity": "w"},
                                      "controller": {"kind": "measured_velocity", "model": {
                                          "kind": "dc_motor", "J": 0.01, "R": 1, "k": 0.5,
                                          "L": 0.04}}},
     r"plant\.derivatives: measured_velocity reads the plant's derivatives y', …, y\^\(2\)"),
]


@pytest.mark.parametrize(("case", "data", "message"), BAD, ids=[c[0] for c in BAD])
def test_bad_order_n_input_is_one_line_naming_the_key(case, data, message, tmp_path, capsys,
                                                      monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).parent))  # user_models
    path = write_scenario(tmp_path, {
        "reference": {"initial": "pi", "final": 0.0, "t_start": 0.1, "t_end": 0.5},
        "simulation": {"stop_time": 0.6}, **data})
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and str(path) in error
    assert re.search(message, error), error
    assert not (tmp_path / "out").exists()


def test_an_input_in_millivolts_is_converted_within_its_quantity(tmp_path, test_fmus):  # noqa: F811
    """The same motor with its voltage in mV tracks as ours does, and ``control`` is in V."""
    model = {"kind": "dc_motor", "J": 0.01, "R": 1.0, "k": 0.5, "L": 0.04, "m": 0.5,
             "l": 0.4, "g": 9.8}
    ours = simulate(scenario("DCMotorLink", 1e-3, model=model))
    data = {"plant": {"fmu": str(test_fmus["MillivoltMotor"][2]), "input": "U_mV",
                      "output": "theta", "parameters": {"theta0": "pi"}},
            "reference": {"initial": "pi", "final": "-pi/2", "t_start": 0.2, "t_end": 1.2},
            "controller": {"sample_period": 1e-3, "model": model},
            "simulation": {"stop_time": 3.0}}
    theirs = simulate(load_scenario(data))
    assert theirs.metrics["peak_abs_control"] == pytest.approx(
        ours.metrics["peak_abs_control"], rel=1e-9)  # V, not mV
    assert theirs.metrics["max_abs_error"] == pytest.approx(ours.metrics["max_abs_error"],
                                                            rel=1e-6)


@pytest.mark.parametrize(("plant", "middle", "bottom"), [
    ("DCMotorLink", "current i [A]", "voltage U [V]"),
    ("FlexibleJointManipulator", "joint deflection q2 − q1 [rad]", "motor torque u [N·m]")])
def test_response_figure_names_the_motor_side_and_the_input_with_units(plant, middle, bottom):
    figure = simulate(scenario(plant, 1e-3, stop=1.5)).plot()
    axes = figure.get_axes()
    assert [ax.get_ylabel() for ax in axes[1:]] == [middle, bottom]
    plant_line, nominal_line = axes[1].get_lines()[:2]  # the plant against its nominal
    assert np.max(np.abs(plant_line.get_ydata() - nominal_line.get_ydata())) < 0.05 * \
        np.max(np.abs(nominal_line.get_ydata()))


SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.mark.parametrize(("name", "max_error", "limit"), [("flexible_joint", 5e-3, None),
                                                          ("dc_motor_link", 2e-2, 12.0)])
def test_the_order_n_scenarios_track_from_the_angle_alone(name, max_error, limit):
    result = simulate(load_scenario(SCENARIOS / f"{name}.toml"))
    assert result.metrics["status"] == "ok"
    assert result.metrics["max_abs_error"] < max_error
    assert result.metrics["final_abs_error"] < 1e-5
    if limit is not None:  # the 12 V supply binds: u* asks for more
        assert result.metrics["peak_abs_control"] == pytest.approx(limit)
        assert np.max(np.abs(result.trace["control_nominal"])) > limit


@pytest.mark.parametrize(("name", "runs", "parameter"), [("sweep_flexible_joint", 56, "K"),
                                                         ("sweep_dc_motor", 60, "L")])
def test_the_order_n_sweeps_plan_exact_models(name, runs, parameter):
    from gpi_cosim.batch.plan import plan_sweep, scenario_for

    base = load_scenario(SCENARIOS / f"{name}.toml")
    plan = plan_sweep(base)
    assert len(plan.runs) == runs
    for run in list(plan.runs)[::7]:
        s = scenario_for(base, run.values)
        assert getattr(s.controller.model, parameter) == s.plant.parameters[parameter]
