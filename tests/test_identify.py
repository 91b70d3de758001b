"""identify: relative degree, b, zeros and the proposed models, from maths and from FMUs.

The pure parts (relative degree, invariant zeros, the linear normal form, the Chebyshev
sampling) are checked on generated systems whose answers are known in closed form; the
FMU parts on plants whose equations are written out here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from third_party_fmus import test_fmus  # noqa: F401 (fixture)

from gpi_cosim.analysis.identify import (
    identify,
    invariant_zeros,
    linear_model,
    minimal_realization,
    propose,
    relative_degree,
)
from gpi_cosim.analysis.linearize import Linearization
from gpi_cosim.analysis.tabulate import TOLERANCE, chebyshev_points, sample_a
from gpi_cosim.cli import main
from gpi_cosim.errors import FmuError


def companion(den: np.ndarray, num: np.ndarray) -> Linearization:
    """num(s)/den(s) (den monic, highest power first) in controllable canonical form,
    then a random change of state coordinates (which n, b, zeros, a_k must not see)."""
    n = len(den) - 1
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = -den[1:][::-1]
    b = np.zeros((n, 1))
    b[-1, 0] = 1.0
    c = np.zeros((1, n))
    c[0, :len(num)] = num[::-1]
    t = np.random.default_rng(n).normal(size=(n, n)) + 3 * np.eye(n)
    ti = np.linalg.inv(t)
    return Linearization(A=t @ a @ ti, B=t @ b, C=c @ ti, D=np.zeros((1, 1)),
                         states=tuple(f"x{i}" for i in range(n)), input="u", output="y",
                         input_unit="N.m", output_unit="rad", operating_point={},
                         method="test")


CASES = [  # (poles, zeros, gain)
    ([-1.0, -2.0], [], 3.0),
    ([-1.0, -2.0, -30.0], [], -0.5),
    ([-0.5 + 2j, -0.5 - 2j, 4.0], [-3.0], 2.0),
    ([-1.0, -2.0, -3.0, -4.0], [-5.0, 0.5], 7.0),
    ([0.0, 0.0, -10.0], [], 156.25),
]


@pytest.mark.parametrize("poles,zeros,gain", CASES)
def test_relative_degree_gain_zeros_and_normal_form(poles, zeros, gain):
    den = np.real(np.poly(poles))
    num = gain * np.real(np.poly(zeros)) if zeros else np.array([gain])
    lin = companion(den, num)
    order = relative_degree(lin)
    assert order == len(poles) - len(zeros)
    assert lin.markov(order - 1) == pytest.approx(gain, rel=1e-9)
    np.testing.assert_allclose(np.sort_complex(invariant_zeros(lin)),
                               np.sort_complex(np.array(zeros, dtype=complex)), atol=1e-8)
    if not zeros:  # y^(n) = Σ a_k y^(k) + b u: a_k = −(den's coefficient of s^k)
        model = linear_model(lin, order, gain)
        np.testing.assert_allclose(model["a"], -den[1:][::-1], rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("poles,gain", [([-1.0, -2.0], 3.0), ([0.0, -5.0], 2.0),
                                        ([-0.5 + 2j, -0.5 - 2j, -7.0], -1.5)])
@pytest.mark.parametrize("hidden", ["unseen", "unmoved"])
def test_a_mode_the_loop_cannot_see_or_move_does_not_hide_the_linear_model(poles, gain,
                                                                          hidden):
    """A plant with an extra mode (at 0: a drifting angle nobody measures) has a zero on
    that pole; its minimal realization is the plant, so ``linear`` is still proposed, with
    the plant's own a_k (and a_0 exactly 0 for a free integrator, not rounding)."""
    den = np.real(np.poly(poles))
    lin = companion(den, np.array([gain]))
    n = len(poles)
    extra = np.zeros((n + 1, n + 1))
    extra[:n, :n] = lin.A
    if hidden == "unseen":   # driven by the plant, invisible to the output
        extra[n, :n] = 0.3 * lin.C[0]
        B, C = np.vstack([lin.B, [[0.0]]]), np.hstack([lin.C, [[0.0]]])
    else:                    # seen by nobody's input: a free mode of its own
        B, C = np.vstack([lin.B, [[0.0]]]), np.hstack([lin.C, [[0.0]]])
    t = np.random.default_rng(7).normal(size=(n + 1, n + 1)) + 3 * np.eye(n + 1)
    ti = np.linalg.inv(t)
    bigger = Linearization(A=t @ extra @ ti, B=t @ B, C=C @ ti, D=np.zeros((1, 1)),
                           states=tuple(f"x{i}" for i in range(n + 1)), input="u",
                           output="y", input_unit="N.m", output_unit="rad",
                           operating_point={}, method="test")
    assert len(invariant_zeros(bigger)) == 1  # the zero on the extra pole at 0
    assert len(minimal_realization(bigger).states) == n
    order = relative_degree(bigger)
    models, notes = propose(bigger, order, bigger.markov(order - 1),
                            invariant_zeros(bigger), None)
    assert [m["kind"] for m in models] == ["linear", "chain"]
    np.testing.assert_allclose(models[0]["a"], -den[1:][::-1], rtol=1e-8, atol=1e-9)
    if poles[0] == 0.0:
        assert models[0]["a"][0] == 0.0 and models[0]["natural_frequency"] == 1.0
    assert any("minimal realization" in note for note in notes)
    assert minimal_realization(lin) is lin  # a minimal plant is left as it is


def test_the_drives_carriage_gets_its_linear_model(test_fmus):  # noqa: F811
    """LinearDrive seen from its carriage x = r y: the shaft angle is a third state the
    output does not see; the carriage obeys x'' = −(c/J) x' + (r k/J) u."""
    from third_party_fmus import FOLDER

    from gpi_cosim.fmi.build import load_plant

    drive = {v.name: float(v.start) for v in load_plant(FOLDER / "LinearDrive").variables
             if v.causality == "parameter" and v.start is not None}
    found = identify(test_fmus["LinearDrive"][2], "drive_torque", "carriage_position")
    model = found.model("linear")
    J, c, k, r = drive["J"], drive["c"], drive["k"], drive["pulley_radius"]
    assert found.order == 2 and found.b == pytest.approx(r * k / J, rel=1e-6)
    assert model["a"][0] == 0.0 and model["a"][1] == pytest.approx(-c / J, rel=1e-6)
    assert model["output_quantity"] == "position"


def test_an_output_the_input_cannot_reach_has_no_relative_degree():
    lin = companion(np.real(np.poly([-1.0, -2.0])), np.array([1.0]))
    unreachable = Linearization(
        A=np.block([[lin.A, np.zeros((2, 1))], [np.zeros((1, 2)), -np.ones((1, 1))]]),
        B=np.vstack([lin.B, [[0.0]]]), C=np.array([[0.0, 0.0, 1.0]]), D=np.zeros((1, 1)),
        states=("x0", "x1", "z"), input="u", output="z", input_unit="N.m",
        output_unit="rad", operating_point={}, method="test")
    with pytest.raises(FmuError, match="infinite relative degree"):
        relative_degree(unreachable)


@pytest.mark.parametrize("function,low,high", [
    (lambda y: 24.5 * np.sin(y), -math.pi, math.pi),
    (lambda y: -400.0 * y, -0.1, 0.2),
    (lambda y: np.exp(y) - 2.0 * y ** 3, -2.0, 1.0),
])
def test_a_is_sampled_until_its_interpolant_is_accurate(function, low, high):
    table = sample_a(function, low, high)
    assert table.converged and table.accuracy <= TOLERANCE
    assert table.y[0] == low and table.y[-1] == high and np.all(np.diff(table.y) > 0)
    np.testing.assert_array_equal(table.a, [function(y) for y in table.y])
    check = np.linspace(low, high, 1001)
    fit = np.polynomial.Chebyshev.fit(table.y, table.a, len(table.y) - 1, domain=[low, high])
    scale = np.max(np.abs(function(check)))
    assert np.max(np.abs(fit(check) - function(check))) <= 1e-10 * scale
    coarser = chebyshev_points(low, high, (len(table.y) + 1) // 2)
    np.testing.assert_array_equal(coarser, table.y[0::2])  # nested: no sample taken twice


SPRINGS = [(0.5, 200.0, 1.0), (0.3, 120.0, 0.7), (2.0, 5.0, 0.0), (0.05, 3e3, 4.0)]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("m,k,d", SPRINGS)
def test_the_spring_mass_gives_its_linear_model(test_fmus, version, m, k, d):  # noqa: F811
    found = identify(test_fmus["SpringMass"][version], "F", "mass.s",
                     parameters={"m": m, "k": k, "d": d}, span=(-0.05, 0.05))
    assert found.order == 2
    assert found.b == pytest.approx(1 / m, rel=1e-8)
    assert [model["kind"] for model in found.models] == ["linear", "tabulated", "chain"]
    linear = found.model("linear")
    np.testing.assert_allclose(linear["a"], [-k / m, -d / m], rtol=1e-8, atol=1e-12)
    tabulated = found.model("tabulated")
    np.testing.assert_allclose(tabulated["a"], -k / m * np.array(tabulated["y"]),
                               rtol=1e-8, atol=1e-12 * k / m)
    assert tabulated["c"] == pytest.approx(d / m, rel=1e-8, abs=1e-12)
    assert linear["output_quantity"] == "position" and linear["input_quantity"] == "force"


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("m,l", [(0.5, 0.4), (1.3, 0.25)])
def test_the_single_link_tabulated_a_is_the_built_in_model(plant_fmus, version, m, l):
    from gpi_cosim.models.single_link import SingleLink

    found = identify(plant_fmus["SingleLinkManipulator", version], "T", "theta",
                     parameters={"m": m, "l": l}, span=(-math.pi, math.pi))
    assert found.order == 2 and found.b == pytest.approx(1 / (m * l * l), rel=1e-8)
    assert found.models[0]["kind"] == "tabulated"  # a(y) is not a line: the best model
    model = SingleLink(m=m, l=l)
    table = found.model("tabulated")
    fit = np.polynomial.Chebyshev.fit(table["y"], table["a"], len(table["y"]) - 1,
                                      domain=[-math.pi, math.pi])
    check = np.linspace(-math.pi, math.pi, 2001)
    expected = np.array([model.terms(y)[0][0] for y in check])
    scale = model.g / model.l
    assert np.max(np.abs(fit(check) - expected)) <= 1e-6 * scale
    assert np.max(np.abs(fit.deriv()(check) - scale * np.cos(check))) <= 1e-6 * scale


def test_a_co_simulation_fmu_gets_an_estimate_from_steps(test_fmus):  # noqa: F811
    found = identify(test_fmus["MillivoltMotor"][2], "U_mV", "theta")
    assert found.linearization is None and found.estimate is not None
    assert found.order == 3
    exact = 0.5 / (0.04 * (0.01 + 0.5 * 0.4 ** 2))  # k / (L (J + m l²)), in rad/s³ per V
    assert found.b == pytest.approx(exact, rel=1e-2)
    low, high = found.estimate.spread
    assert low <= exact * 1.001 and high >= low
    assert [model["kind"] for model in found.models] == ["chain"]
    with pytest.raises(FmuError, match="Co-Simulation-only"):
        found.model("tabulated")


def cli(capfd, *argv) -> tuple[int, str, str]:
    status = main([str(a) for a in argv])
    out, err = capfd.readouterr()
    return status, out, err


@pytest.mark.parametrize("version", [2, 3])
def test_write_gives_a_model_table_and_json_the_numbers(test_fmus, tmp_path, capfd, version):  # noqa: F811
    import tomllib

    target = tmp_path / "model.toml"
    status, out, _ = cli(capfd, "identify", test_fmus["SpringMass"][version], "--input", "F",
                         "--output", "mass.s", "--set", "m=0.25", "--json", "--write", target)
    assert status == 0
    data = json.loads(out)
    assert data["order"] == 2 and data["b"] == pytest.approx(4.0, rel=1e-12)
    assert data["linearization"]["states"] == ["mass.s", "mass.v"]
    assert data["zeros"] == [] and len(data["poles"]) == 2
    written = tomllib.loads(target.read_text())["controller"]["model"]
    assert written == data["models"][0] and written["kind"] == "linear"
    assert target.read_text().startswith("# gpi-cosim identify")


def bad(capfd, *argv) -> str:
    status, out, err = cli(capfd, *argv)
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and lines[0].startswith("gpi-cosim: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_bad_input_is_one_line_and_exit_2(test_fmus, plant_fmus, capfd):  # noqa: F811
    link = plant_fmus["SingleLinkManipulator", 2]
    line = bad(capfd, "identify", link, "--input", "Tq", "--output", "theta")
    assert "'Tq'" in line and "closest inputs: T" in line
    line = bad(capfd, "identify", link, "--input", "T", "--output", "thetaa")
    assert "closest outputs: theta" in line
    bounded = test_fmus["BoundedLink"][2]
    line = bad(capfd, "identify", bounded, "--input", "T_aux", "--output", "theta")
    assert "infinite relative degree" in line and "--output" in line
    line = bad(capfd, "identify", bounded, "--input", "T", "--output", "theta", "--at", "2.5")
    assert str(bounded) in line and "theta = 2.5" in line and "--at" in line
    line = bad(capfd, "identify", test_fmus["NoResetLink"][2], "--input", "torque_cmd",
               "--output", "theta_link", "--model", "tabulated", "--write", "x.toml")
    assert "tabulated" in line and "Co-Simulation-only" in line
    line = bad(capfd, "identify", link, "--input", "T", "--output", "theta", "--range", "1:0")
    assert "--range" in line


@pytest.mark.parametrize("friction", [0.0, 0.01, 0.3])
def test_an_fmi3_arm_with_its_speed_in_rpm(test_fmus, friction):  # noqa: F811
    """Fmi3OnlyArm (FMI 3 ME): its speed state in rpm changes none of n, b, c or a(y)."""
    found = identify(test_fmus["Fmi3OnlyArm"][3], "u_motor", "angle",
                     parameters={"friction": friction, "arm_mass": 0.7}, at=0.4,
                     span=(-2.0, 2.5))
    inertia = 0.7 * 0.4 ** 2
    assert found.order == 2 and found.b == pytest.approx(1 / inertia, rel=1e-8)
    tabulated = found.model("tabulated")
    assert tabulated["c"] == pytest.approx(friction / inertia, rel=1e-7, abs=1e-9)
    np.testing.assert_allclose(tabulated["a"], 9.8 / 0.4 * np.sin(tabulated["y"]),
                               rtol=1e-8, atol=1e-9)
    assert found.linearization.operating_point["angle"] == 0.4


def test_a_system_with_a_co_simulation_only_component_is_refused(test_fmus, tmp_path, capfd):  # noqa: F811
    from pathlib import Path

    import tomllib
    from paper import write_scenario

    root = Path(__file__).resolve().parents[1]
    data = tomllib.loads((root / "scenarios" / "motor_arm.toml").read_text())
    data["plant"]["components"][1] = {"name": "arm", "fmu": str(test_fmus["NoResetLink"][2])}
    data["plant"]["connections"] = [{"from": "arm.omega_link", "to": "motor.w"},
                                    {"from": "motor.tau", "to": "arm.torque_cmd"}]
    data["plant"]["output"] = "arm.theta_link"
    line = bad(capfd, "identify", write_scenario(tmp_path, data))
    assert "Model Exchange in every component" in line and "'arm' offer" in line


@pytest.mark.parametrize("stiffness", [100.0, 1e4, 1e6])
def test_a_stiff_flexible_joint_has_relative_degree_four(stiffness):
    """q1 from the motor torque through a spring of stiffness K: n = 4 and
    b = K/(I J), the built-in model's b, however stiff the joint (unbalanced, ‖A‖³ made
    the real C A³ B look like rounding at the default K already)."""
    from gpi_cosim.analysis.identify import identify_scenario
    from gpi_cosim.config.load import load_scenario
    from gpi_cosim.config.overrides import with_overrides

    path = Path(__file__).resolve().parents[1] / "scenarios" / "flexible_joint.toml"
    data = with_overrides(tomllib.loads(path.read_text()),
                          [("plant.parameters.K", stiffness)], "<test>")
    scenario = load_scenario(data, folder=path.parent)
    found = identify_scenario(scenario)
    assert found.order == 4
    assert found.b == pytest.approx(scenario.controller.model.b, rel=1e-6)


@pytest.mark.parametrize("scenario_file", ["paper_single_link.toml", "dc_motor_link.toml"])
def test_the_identified_linear_model_holds_its_operating_point(scenario_file, tmp_path):
    """Linearized at the start angle π (the link hanging, an equilibrium with u0 = 0): the
    linear model is about y0 = π, so its φ_0 = a_0 (y − π) is the built-in model's
    (g/l) sin y to third order in y − π, and a loop held at π with it stays at rest
    (no control, no error). Its ω0 is the scenario's model's, so the design's physical
    gains are the scenario's own."""
    from gpi_cosim import load_scenario, simulate
    from gpi_cosim.analysis.identify import identify_scenario

    path = Path(__file__).resolve().parents[1] / "scenarios" / scenario_file
    scenario = load_scenario(path)
    table = identify_scenario(scenario).model("linear")
    assert table["y0"] == pytest.approx(math.pi, abs=1e-12) and "u0" not in table
    data = tomllib.loads(path.read_text())
    data["controller"]["model"] = table
    data["reference"].update(final="pi")
    data["simulation"].update(stop_time=1.0)
    identified = load_scenario(data, folder=path.parent)
    own, linear = scenario.controller.model, identified.controller.model
    assert linear.natural_frequency == own.natural_frequency
    assert identified.controller.gains == scenario.controller.gains
    for delta in (1e-3, 1e-2, -0.05):
        y = math.pi + delta
        truth = own.terms(y)[0][0]
        slope = abs(linear.a[0])  # (g/l)-like: the sine's remainder is slope·|δ|³/6
        assert linear.terms(y)[0][0] == pytest.approx(
            truth, abs=slope * (abs(delta) ** 3 / 5 + 1e-8 * abs(delta)))
    result = simulate(identified)
    assert result.metrics["status"] == "ok"
    assert result.metrics["peak_abs_control"] < 1e-9 and result.metrics["max_abs_error"] < 1e-9


@pytest.mark.parametrize("at", [1.0, -0.4, 2.5])
def test_the_linear_model_away_from_an_equilibrium_is_the_plants_there(at):
    """Linearized at a link angle no torque holds (gravity pulls it): the model's y'' at
    y0 is the plant's (g/l) sin y0 with no input, through u0 = −(g/l) sin y0 / b, the
    torque that holds it there; and its slope is the plant's, (g/l) cos y0."""
    from gpi_cosim import load_scenario
    from gpi_cosim.analysis.identify import identify_scenario
    from gpi_cosim.models import Linear

    path = Path(__file__).resolve().parents[1] / "scenarios" / "paper_single_link.toml"
    scenario = load_scenario(path)
    table = identify_scenario(scenario, at=at).model("linear")
    model = Linear(**{k: v for k, v in table.items() if k != "kind"})
    own = scenario.controller.model
    weight = own.g / own.l
    assert model.y0 == at
    assert model.u0 == pytest.approx(-weight * math.sin(at) / own.b, rel=1e-6)
    assert model.terms(at)[0][0] == pytest.approx(weight * math.sin(at), rel=1e-6)
    assert model.a[0] == pytest.approx(weight * math.cos(at), rel=1e-6)
