"""The nominal models stated as expressions: derivatives, C and physics.

- every model's y-derivatives (by ``sympy.diff``) against central finite differences of
  the jet below, with a tolerance from the differences' truncation and rounding errors;
- every model's ``c_terms()``, compiled with the FMUs' flags, against its Python
  ``terms`` to the last bit over thousands of generated angles;
- every built-in model's ``y^(n) = Σ d^k/dt^k φ_k(y) + b u`` against its plant's
  equations (the model.toml headers), written here from the physics, at generated states;
- the same for generated models of orders 1 to 5, stated as a user would.

Parameters are generated around the plants' values, so that the literals of the C and
the arithmetic of the Python are exercised beyond the shipped numbers.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import random
import struct

import pytest
from c_library import compile_library

from gpi_cosim.models import (
    MODELS,
    DCMotor,
    ExpressionModel,
    FlexibleJoint,
    InertiaWheelPendulum,
    RigidInertia,
    SingleLink,
)
from gpi_cosim.models.base import ParameterError

EPS = 2.0**-52
MAX_ORDER = 6  # the C array's side in this test


def generated_models(seed: int, count: int = 3) -> list:
    """Each built-in model stated as expressions (the DC motor at both orders) with its
    own values and ``count`` generated ones: each parameter scaled by 0.5-2, a zero one
    set in (0, 0.1). (The identified kinds, written on the codegen, are
    test_identified_models.py's.)"""
    rng = random.Random(seed)
    models = []
    for kind, cls in MODELS.items():
        if not issubclass(cls, ExpressionModel):
            continue
        base = cls(J=0.01, c=0.05) if kind == "rigid_inertia" else cls()
        for order in getattr(cls, "orders", (None,)):
            extra = {} if order is None else {"order": order}
            models.append(dataclasses.replace(base, **extra))
            for _ in range(count):
                values = {f.name: (v * rng.uniform(0.5, 2.0) if v else rng.uniform(0, 0.1))
                          for f in dataclasses.fields(base) if f.type not in ("int", int)
                          for v in [getattr(base, f.name)]}
                models.append(cls(**values, **extra))
    return models


MODELS_UNDER_TEST = generated_models(seed=21)
IDS = [f"{type(m).__name__}-{i}" for i, m in enumerate(MODELS_UNDER_TEST)]


def user_model(order: int, rng: random.Random) -> ExpressionModel:
    """A generated order-n model as a user states it: each φ_k a sum of a trig term, a
    polynomial and a rational term in y over generated parameters."""
    namespace = {"__annotations__": {}, "__module__": __name__}
    phi = []
    for k in range(order):
        names = [f"a{k}", f"w{k}", f"p{k}", f"q{k}"]
        for name in names:
            namespace["__annotations__"][name] = "float"
            namespace[name] = round(rng.uniform(0.2, 3.0), 3)
        power = rng.randint(1, 4)
        phi.append(f"a{k} * sin(w{k} * y) + p{k} * y**{power} - q{k} / (1 + y**2)"
                   if rng.random() < 0.7 else "0")
    namespace |= {"derived": {"scale": "a0 * w0 + 1"}, "input_gain": "1 / scale",
                  "phi": tuple(phi), "natural_frequency": 1.0}
    return dataclasses.dataclass(frozen=True)(type(f"Generated{order}", (ExpressionModel,),
                                                   namespace))()


def sympy_model(order: int, rng: random.Random) -> ExpressionModel:
    """A generated order-n model stated with sympy objects instead of strings."""
    import sympy

    y = sympy.Symbol("y")
    namespace = {"__annotations__": {}, "__module__": __name__}
    phi = []
    for k in range(order):
        a, w = sympy.symbols(f"a{k} w{k}")
        namespace["__annotations__"] |= {f"a{k}": "float", f"w{k}": "float"}
        namespace |= {f"a{k}": round(rng.uniform(0.2, 3.0), 3),
                      f"w{k}": round(rng.uniform(0.2, 3.0), 3)}
        phi.append(a * sympy.cos(w * y) - a * y**2 / (2 + y**2))
    namespace |= {"input_gain": sympy.Symbol("a0") + 1, "phi": tuple(phi),
                  "natural_frequency": 1.0}
    return dataclasses.dataclass(frozen=True)(type(f"Sympy{order}", (ExpressionModel,),
                                                   namespace))()


USER_MODELS = [user_model(order, random.Random(order)) for order in range(1, 6)
               for _ in range(2)] + [sympy_model(order, random.Random(order))
                                     for order in (2, 4)]


def angles(count: int, seed: int) -> list[float]:
    rng = random.Random(seed)
    return [0.0, -0.0, math.pi, -math.pi / 2, 1e-300] + \
        [rng.uniform(-4 * math.pi, 4 * math.pi) for _ in range(count)]


@pytest.mark.parametrize("model", MODELS_UNDER_TEST + USER_MODELS,
                         ids=IDS + [f"user-{i}" for i in range(len(USER_MODELS))])
def test_each_derivative_is_the_finite_difference_of_the_one_below(model):
    """The five-point difference (−f(y+2h) + 8 f(y+h) − 8 f(y−h) + f(y−2h))/12h is
    f'(y) − f⁽⁵⁾(ξ) h⁴/30, in a rounding of 1.5 δ/h for an error δ of each f. Here f is
    the (j−1)-th y-derivative of a φ made of sines of frequencies ≤ 3, polynomials and
    1/(1 + y²) (whose n-th derivative is below n!): f⁽⁵⁾ is below C S, S = max |f|, |f'|
    over the angles, C = max(3⁵, (j+4)!/(j−1)!); δ is a few ε S. With h = 1e-3 the bound
    is (h⁴/30 · C + 30 ε/h) S, 1e-11 to 2e-10 S: a derivative off by more fails."""
    h = 1e-3
    points = angles(200, seed=7)
    jets = {y: model.terms(y) for y in points}
    for k in range(model.order):
        for j in range(1, k + 1):
            scale = max(max(abs(rows[k][j - 1]), abs(rows[k][j])) for rows in jets.values())
            growth = max(3**5, math.factorial(j + 4) // math.factorial(j - 1))
            tolerance = (h**4 / 30 * growth + 30 * EPS / h) * scale
            for y in points:
                f = [model.terms(y + step * h)[k][j - 1] for step in (2, 1, -1, -2)]
                difference = (-f[0] + 8 * f[1] - 8 * f[2] + f[3]) / (12 * h)
                assert abs(difference - jets[y][k][j]) <= tolerance, (k, j, y)
    assert all(len(row) == k + 1 for k, row in enumerate(jets[0.0]))


def c_terms_library(model, folder):
    """``void jets_of(double y, double *out)``: the model's c_terms() into a 6×6 array."""
    source = ("#include <math.h>\n#include <string.h>\n"
              f"void jets_of(double y, double *out) {{\n"
              f"    double jets[{MAX_ORDER}][{MAX_ORDER}];\n"
              "    memset(jets, 0, sizeof jets);\n"
              + "".join(f"    {line}\n" for line in model.c_terms().splitlines()) +
              "    memcpy(out, jets, sizeof jets);\n}\n")
    library = compile_library(source, folder, "terms")
    library.jets_of.argtypes = (ctypes.c_double, ctypes.POINTER(ctypes.c_double))
    return library.jets_of


def bits(x: float) -> int:
    return struct.unpack("<q", struct.pack("<d", x))[0]


@pytest.mark.parametrize("model", MODELS_UNDER_TEST + USER_MODELS,
                         ids=IDS + [f"user-{i}" for i in range(len(USER_MODELS))])
def test_the_c_terms_are_the_python_terms_to_the_last_bit(model, tmp_path):
    jets_of = c_terms_library(model, tmp_path)
    out = (ctypes.c_double * (MAX_ORDER * MAX_ORDER))()
    differ = []
    for y in angles(3000, seed=11):
        jets_of(y, out)
        for k, row in enumerate(model.terms(y)):
            for j, value in enumerate(row):
                if bits(out[k * MAX_ORDER + j]) != bits(value):
                    differ.append((y, k, j, out[k * MAX_ORDER + j], value))
    assert differ == []


# --- the models against their plants' equations -----------------------------------------

def chain(row, rates) -> float:
    """d^k/dt^k φ(y(t)) from φ's y-derivatives ``row`` (φ, φ', …, φ^(k)) and y's time
    derivatives ``rates`` (y', y'', y'''), k ≤ 3 (Faà di Bruno, written out)."""
    k = len(row) - 1
    y1, y2, y3 = (list(rates) + [0.0, 0.0, 0.0])[:3]
    if k == 0:
        return row[0]
    if k == 1:
        return row[1] * y1
    if k == 2:
        return row[2] * y1**2 + row[1] * y2
    return row[3] * y1**3 + 3 * row[2] * y1 * y2 + row[1] * y3


def model_rate(model, y: float, rates, u: float) -> float:
    """y^(n) as the model states it: Σ_k d^k/dt^k φ_k(y) + b u."""
    return sum(chain(row, rates) for row in model.terms(y)) + model.b * u


def plant_rate(model, state: dict, u: float) -> tuple[float, list[float], float]:
    """(y, [y', …, y^(n−1)], y^(n)) of the plant the model stands for, from the plant's
    own equations (fmus/<Plant>/model.toml), at ``state`` and input ``u``."""
    p = {f.name: getattr(model, f.name) for f in dataclasses.fields(model)}
    if isinstance(model, SingleLink):   # m l² θ'' = m g l sin θ − c ω + T
        theta, omega = state["y"], state["w"]
        acceleration = (p["m"] * p["g"] * p["l"] * math.sin(theta) - p["c"] * omega + u) / \
            (p["m"] * p["l"] ** 2)
        return theta, [omega], acceleration
    if isinstance(model, InertiaWheelPendulum):   # with c2 = 0
        d11 = p["m1"] * p["lc1"] ** 2 + p["m2"] * p["l1"] ** 2 + p["I1"] + p["I2"]
        moment = p["m1"] * p["lc1"] + p["m2"] * p["l1"]
        q1, w1 = state["y"], state["w"]
        return q1, [w1], (moment * p["g"] * math.sin(q1) - p["c1"] * w1 - u) / (d11 - p["I2"])
    if isinstance(model, RigidInertia):   # J y'' = −c y' + k u
        return state["y"], [state["w"]], (-p["c"] * state["w"] + p["k"] * u) / p["J"]
    if isinstance(model, DCMotor):
        return dc_motor_rate(p, state, u)
    assert isinstance(model, FlexibleJoint)
    return flexible_joint_rate(p, state, u)


def dc_motor_rate(p: dict, state: dict, u: float):
    """(J + m l²) θ'' = m g l sin θ − d ω + k i and L i' = U − R i − k ω; order 2: L = 0."""
    jt, weight = p["J"] + p["m"] * p["l"] ** 2, p["m"] * p["g"] * p["l"]
    theta, omega = state["y"], state["w"]
    if p["order"] == 2:
        current = (u - p["k"] * omega) / p["R"]
        return theta, [omega], (weight * math.sin(theta) - p["damping"] * omega +
                                p["k"] * current) / jt
    current = state["i"]
    acceleration = (weight * math.sin(theta) - p["damping"] * omega + p["k"] * current) / jt
    current_rate = (u - p["R"] * current - p["k"] * omega) / p["L"]
    jerk = (weight * math.cos(theta) * omega - p["damping"] * acceleration +
            p["k"] * current_rate) / jt
    return theta, [omega, acceleration], jerk


def flexible_joint_rate(p: dict, state: dict, u: float):
    """I q1'' − m g l sin q1 + K (q1 − q2) = 0 and J q2'' − K (q1 − q2) = u."""
    weight = p["m"] * p["g"] * p["l"]
    q1, w1, q2, w2 = state["y"], state["w"], state["q2"], state["w2"]
    a1 = (weight * math.sin(q1) - p["K"] * (q1 - q2)) / p["I"]
    a2 = (p["K"] * (q1 - q2) + u) / p["J"]
    j1 = (weight * math.cos(q1) * w1 - p["K"] * (w1 - w2)) / p["I"]
    s1 = (weight * (math.cos(q1) * a1 - math.sin(q1) * w1**2) - p["K"] * (a1 - a2)) / p["I"]
    return q1, [w1, a1, j1], s1


@pytest.mark.parametrize("model", MODELS_UNDER_TEST, ids=IDS)
def test_the_model_is_its_plant_seen_from_the_angle(model):
    rng = random.Random(5)
    for _ in range(300):
        state = {"y": rng.uniform(-2 * math.pi, 2 * math.pi), "w": rng.uniform(-10, 10),
                 "i": rng.uniform(-5, 5), "q2": rng.uniform(-4, 4), "w2": rng.uniform(-10, 10)}
        u = rng.uniform(-10, 10)
        y, rates, expected = plant_rate(model, state, u)
        assert len(rates) == model.order - 1
        got = model_rate(model, y, rates, u)
        magnitude = sum(abs(chain(row, rates)) for row in model.terms(y)) + abs(model.b * u)
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-12 * magnitude)


def test_a_statement_is_derived_once_for_all_its_values():
    """A sweep builds many models of one class: sympy runs once per statement."""
    from gpi_cosim.models.expression import derivation, python_source

    DCMotor(order=3)
    before, derived = python_source.cache_info(), derivation.cache_info()
    for scale in (0.5, 1.5, 2.5):
        DCMotor(order=3, m=scale).terms(0.1)
    after = python_source.cache_info()
    assert after.misses == before.misses and after.hits > before.hits
    assert derivation.cache_info().misses == derived.misses


def _fresh_process(cache, code: str) -> str:
    """stdout of ``code`` in a new interpreter whose FMU (and model) cache is ``cache``."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    environment = {**os.environ, "GPI_COSIM_CACHE": str(cache)}
    return subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                          text=True, env=environment,
                          cwd=Path(__file__).resolve().parents[1]).stdout


SINGLE_LINK = ("import sys; from gpi_cosim.models import SingleLink; m = SingleLink(l=0.7); "
               "print(repr((m.terms(0.3), m.b)), 'sympy' in sys.modules)")


def test_a_later_process_builds_a_model_from_the_disk_without_sympy(tmp_path):
    """The first process derives (sympy) and writes the source; the next compiles it and
    never imports sympy (``gpi-cosim run`` saves its 0.5 s), with the same doubles."""
    first = _fresh_process(tmp_path, SINGLE_LINK).split()
    second = _fresh_process(tmp_path, SINGLE_LINK).split()
    assert first[-1] == "True" and second[-1] == "False"
    assert first[:-1] == second[:-1]
    assert first[:-1] == repr((SingleLink(l=0.7).terms(0.3), SingleLink(l=0.7).b)).split()
    assert len(list((tmp_path / "models").glob("*.py"))) == 1


@pytest.mark.parametrize("damage", ["", "# another statement\ndef terms(): pass\n",
                                    "garbage ((("])
def test_a_damaged_cache_file_is_derived_again_and_repaired(tmp_path, damage):
    _fresh_process(tmp_path, SINGLE_LINK)
    (cached,) = (tmp_path / "models").glob("*.py")
    good = cached.read_text()
    cached.write_text(damage)
    out = _fresh_process(tmp_path, SINGLE_LINK).split()
    assert out[-1] == "True"  # derived again
    assert out[:-1] == repr((SingleLink(l=0.7).terms(0.3), SingleLink(l=0.7).b)).split()
    assert cached.read_text() == good


def test_each_statement_has_its_own_cache_file(tmp_path):
    for code in (SINGLE_LINK, SINGLE_LINK.replace("SingleLink", "RigidInertia").replace(
            "(l=0.7)", "(J=0.1, c=0.2)")):
        _fresh_process(tmp_path, code)
    assert len(list((tmp_path / "models").glob("*.py"))) == 2


def test_a_model_unpickles_in_a_worker_without_sympy():
    """A sweep's worker gets its models pickled: their generated Python comes along, so
    the worker neither imports sympy nor derives again (nor waits for it, in its timeout)."""
    import pickle
    import subprocess
    import sys
    from pathlib import Path

    model = DCMotor(order=2, m=0.3)
    code = ("import pickle, sys; m = pickle.loads(sys.stdin.buffer.read()); "
            "print(repr((m.terms(0.7), m.b, m.inertia)), 'sympy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], input=pickle.dumps(model), check=True,
                         capture_output=True, cwd=Path(__file__).resolve().parents[1]).stdout
    assert out.decode().split()[-1] == "False"
    assert out.decode().rsplit(" ", 1)[0] == repr((model.terms(0.7), model.b, model.inertia))
    assert pickle.loads(pickle.dumps(model)) == model


def test_a_statement_that_names_an_unknown_quantity_says_which():
    namespace = {"__annotations__": {"a": "float"}, "a": 1.0, "phi": ("a * sin(y) + q * y",),
                 "natural_frequency": 1.0}
    cls = dataclasses.dataclass(frozen=True)(type("Unknown", (ExpressionModel,), namespace))
    with pytest.raises(ValueError, match=r"phi\[0\].*'q'"):
        cls()


def test_an_expression_model_that_is_no_dataclass_says_so():
    cls = type("Plain", (ExpressionModel,), {"phi": ("sin(y)",), "natural_frequency": 1.0})
    with pytest.raises(TypeError, match=r"dataclass\(frozen=True\)"):
        cls()


def test_a_degenerate_motor_names_its_parameter():
    with pytest.raises(ParameterError) as raised:
        DCMotor(J=0.0, m=0.0)
    assert raised.value.key == "J" and "J + m l²" in str(raised.value)
