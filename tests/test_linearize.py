"""Linearization from Model Exchange: A, B, C, D against the plants' own equations.

Each plant's equations are written out here (the model.c of its folder), so the Jacobian
at a generated operating point is known in closed form; the FMU's answer must match it
in the loop's units (rad, N·m, V) whatever units the FMU declares.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from third_party_fmus import test_fmus  # noqa: F401 (fixture)

from gpi_cosim.analysis import linearize, linearize_scenario
from gpi_cosim.errors import FmuError

ANGLES = (-math.pi, -1.0, 0.0, 0.3, math.pi / 2, 2.5)


def single_link_jacobian(theta, m=0.5, l=0.4, g=9.8, c=0.0):
    """(A, B) of m l² θ'' = m g l sin θ − c ω + T at rest."""
    inertia = m * l * l
    return (np.array([[0.0, 1.0], [m * g * l * math.cos(theta) / inertia, -c / inertia]]),
            np.array([[0.0], [1.0 / inertia]]))


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("theta", ANGLES)
def test_single_link_matches_its_equations(plant_fmus, version, theta):
    params = {"m": 0.7 + 0.1 * version, "l": 0.35, "c": 0.02 * (1 + theta ** 2)}
    lin = linearize(plant_fmus["SingleLinkManipulator", version], "T", "theta", at=theta,
                    parameters=params)
    a, b = single_link_jacobian(theta, params["m"], params["l"], 9.8, params["c"])
    assert lin.states == ("theta", "omega")
    np.testing.assert_allclose(lin.A, a, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(lin.B, b, rtol=1e-8)
    np.testing.assert_array_equal(lin.C, [[1.0, 0.0]])
    np.testing.assert_array_equal(lin.D, [[0.0]])
    assert lin.operating_point == {"theta": theta, "omega": 0.0, "T": 0.0}
    assert (lin.input_unit, lin.output_unit) == ("N.m", "rad")
    assert lin.markov(0) == 0.0
    assert lin.markov(1) == pytest.approx(1 / (params["m"] * params["l"] ** 2), rel=1e-8)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("theta", (0.0, 1.0, math.pi))
def test_an_output_in_degrees_is_linearized_in_radians(test_fmus, version, theta):  # noqa: F811
    lin = linearize(test_fmus["DegreePendulum"][version], "M_in", "phi_deg", at=theta,
                    parameters={"mass": 0.6})
    assert lin.operating_point["phi_deg"] == pytest.approx(math.degrees(theta))
    # the state is in deg, the output in rad: only C A^k B is unit-free
    assert lin.markov(0) == 0.0
    assert lin.markov(1) == pytest.approx(1 / (0.6 * 0.4 ** 2), rel=1e-8)
    poles = np.sort_complex(np.linalg.eigvals(lin.A))
    expected = np.sort_complex(np.roots([1.0, 0.0, -9.8 / 0.4 * math.cos(theta)]) + 0j)
    np.testing.assert_allclose(poles, expected, atol=1e-6)


@pytest.mark.parametrize("L,k", [(0.04, 0.5), (0.01, 0.8)])
def test_the_motor_arm_system_has_order_three(L, k):
    from gpi_cosim import load_scenario

    scenario = load_scenario({**_scenario_dict(), "plant": {
        **_scenario_dict()["plant"], "parameters": {"motor.L": L, "motor.k": k}}})
    lin = linearize_scenario(scenario, at=1.0)
    j_total = 0.5 * 0.4 ** 2
    assert [lin.markov(i) for i in (0, 1)] == [0.0, 0.0]
    assert lin.markov(2) == pytest.approx(k / (L * j_total), rel=1e-6)
    assert lin.input_unit == "V" and lin.states[0] == "motor.i"


def _scenario_dict():
    from pathlib import Path

    import tomllib

    path = Path(__file__).resolve().parents[1] / "scenarios" / "motor_arm.toml"
    data = tomllib.loads(path.read_text())
    data["plant"]["interface"] = "me"
    return data


def test_an_unknown_output_names_the_closest(plant_fmus):
    with pytest.raises(FmuError, match="theta"):
        linearize(plant_fmus["SingleLinkManipulator", 2], "T", "thetta")


SPRINGS = [(0.5, 200.0, 1.0), (0.3, 120.0, 0.7), (2.0, 5.0, 0.0), (1e-2, 1e3, 3.0)]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("m,k,d", SPRINGS)
def test_a_local_state_output_and_both_methods_agree(test_fmus, version, m, k, d):  # noqa: F811
    """SpringMass: the output is the local mass.s; its directional derivatives (model.c)
    and central differences both give the companion matrix of m s'' + d s' + k s = F."""
    path = test_fmus["SpringMass"][version]
    expected_a = np.array([[0.0, 1.0], [-k / m, -d / m]])
    for at in (0.0, 0.05, -1.5):
        both = [linearize(path, "F", "mass.s", at=at, parameters={"m": m, "k": k, "d": d},
                          method=method) for method in ("auto", "central")]
        assert [lin.method for lin in both] == ["directional derivatives",
                                                "central differences, relative step 1e-05"]
        # central differences lose about 1e-16 |f| / step to rounding: |f| = k |s| / m
        rounding = 1e-16 * k * abs(at) / m / 1e-5
        for lin in both:
            assert lin.states == ("mass.s", "mass.v")
            assert (lin.output_quantity, lin.input_quantity) == ("position", "force")
            np.testing.assert_allclose(lin.A, expected_a, rtol=1e-8, atol=1e-9 * k / m)
            np.testing.assert_allclose(lin.B, [[0.0], [1.0 / m]], rtol=1e-9, atol=10 * rounding)
            assert lin.operating_point["mass.s"] == at
        np.testing.assert_array_equal(both[0].A, expected_a)  # exact: no step at all


def test_derivatives_that_fail_at_the_operating_point_name_the_fmu_and_the_state(test_fmus):  # noqa: F811
    path = test_fmus["BoundedLink"][2]
    linearize(path, "T", "theta", at=1.9)  # inside its domain
    with pytest.raises(FmuError) as caught:
        linearize(path, "T", "theta", at=2.1)
    line = str(caught.value)
    assert str(path) in line and "theta = 2.1" in line and "theta_max" in line
    assert caught.value.fix and "--at" in caught.value.fix
