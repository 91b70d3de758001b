"""The codegen layer: one tree, the same doubles as Python floats, Python text and C.

Random trees over four inputs (every operation the renderers know, shared subtrees,
selects, library calls) are evaluated three ways: the law run directly on floats, the
tree printed as Python and compiled, and the tree printed as C, compiled with the FMUs'
flags and called through ctypes. All three must agree to the last bit on thousands of
inputs. The text and sympy readers are checked against Python's own evaluation of the
same formula and against sympy's value.
"""

from __future__ import annotations

import ctypes
import math
import random
import struct

import pytest
from c_library import compile_library

from gpi_cosim.codegen import Program, clip, math_function, name, power, select, total
from gpi_cosim.codegen.render import compile_python, python_expression
from gpi_cosim.codegen.sympy_bridge import from_sympy, parse
from gpi_cosim.codegen.text import from_text

INPUTS = ("x0", "x1", "x2", "x3")


def _bits(value: float) -> int:
    return struct.unpack("<q", struct.pack("<d", value))[0]


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or _bits(a) == _bits(b)


def random_law(rng: random.Random, depth: int):
    """A law as a Python function of four values: run on floats or on nodes alike."""
    def build(level: int, values):
        if level == 0 or rng.random() < 0.2:
            pick = rng.random()
            if pick < 0.6:
                return rng.choice(values)
            return rng.choice((0.5, -1.25, 3.0, 1e-3, 7.0, -0.1))
        kind = rng.choice(("+", "-", "*", "/", "neg", "select", "clip", "power", "call",
                           "total", "share"))
        a = build(level - 1, values)
        if kind == "neg":
            return -a
        if kind == "power":
            return power(a, rng.randint(0, 4))
        if kind == "call":
            function = rng.choice(("sin", "cos", "tanh", "atan", "fabs"))
            return math_function(function, a)
        if kind == "total":
            return total([a, build(level - 1, values), build(level - 1, values)])
        if kind == "share":
            return a * a - a
        b = build(level - 1, values)
        if kind == "select":
            return select(a < b, a, build(level - 1, values))
        if kind == "clip":
            return clip(a, -2.0, 2.0)
        return {"+": lambda: a + b, "-": lambda: a - b, "*": lambda: a * b,
                "/": lambda: a / b}[kind]()

    state = rng.getstate()

    def law(*values):
        rng.setstate(state)  # the same law each call
        return build(depth, list(values))

    return law


@pytest.fixture(scope="module")
def laws():
    rng = random.Random(20261220)
    return [random_law(rng, rng.randint(2, 7)) for _ in range(60)]


def test_python_text_and_c_give_the_floats_bits(laws, tmp_path):
    symbols = [name(n) for n in INPUTS]
    laws = [law for law in laws if not isinstance(law(*symbols), float)]  # not constants
    trees = [law(*symbols) for law in laws]
    program = Program([(f"out[{i}]", tree) for i, tree in enumerate(trees)])
    body = "".join(f"    {line}\n" for line in program.python_lines())
    python = compile_python(f"def f(x0, x1, x2, x3):\n    out = [0.0] * {len(trees)}\n{body}"
                            "    return out\n", "f")
    c_source = ("#include <math.h>\nvoid f(double x0, double x1, double x2, double x3, "
                "double *out)\n{\n" + "".join(f"    {line}\n" for line in program.c_lines()) +
                "}\n")
    library = compile_library(c_source, tmp_path)
    library.f.argtypes = [ctypes.c_double] * 4 + [ctypes.POINTER(ctypes.c_double)]
    out = (ctypes.c_double * len(trees))()
    rng = random.Random(5)
    compared = 0
    for _ in range(1500):
        values = [rng.uniform(-3, 3) * 10 ** rng.randint(-3, 3) for _ in INPUTS]
        floats = []
        for law in laws:
            try:
                floats.append(float(law(*values)))
            except (ZeroDivisionError, OverflowError, ValueError):
                floats.append(None)
        try:
            generated = python(*values)
        except (ZeroDivisionError, OverflowError, ValueError):
            continue  # Python raises where C gives inf: no value to compare
        library.f(*values, out)
        for i, direct in enumerate(floats):
            if direct is None:
                continue
            assert _same(direct, generated[i]), (i, python_expression(trees[i]), values)
            assert _same(direct, out[i]), (i, python_expression(trees[i]), values)
            compared += 1
    assert compared > 50_000


def test_power_is_a_product_and_total_a_left_fold():
    x = name("x")
    assert python_expression(power(x, 3)) == "x * x * x"
    assert python_expression(total([x, 2.0, x])) == "x + 2.0 + x"
    # the built-in sum is compensated from Python 3.12; total never is
    values = [1e16, 1.0, -1e16, 1.0]
    assert total(values) == ((1e16 + 1.0) - 1e16) + 1.0


def test_a_branch_on_a_traced_value_refuses():
    x = name("x")
    with pytest.raises(TypeError, match="select"):
        bool(x < 1.0)
    with pytest.raises(TypeError, match="power"):
        x ** 2  # noqa: B018


@pytest.mark.parametrize("formula", [
    "m1 * lc1**2 + m2 * l1**2 + I1 + I2", "g / l * sin(y)", "-c / J * y",
    "mm * g * sin(y) / (d11 - I2)", "1.0 / (m * l**2) - 1/3", "x**-2 + abs(x) - pi",
    "cos(y) * (a - b - c) / (a * (b - c))", "-(a * b) + -a * b", "tanh(x) * 2 - -x"])
def test_text_keeps_pythons_order(formula):
    rng = random.Random(formula)
    names = sorted({n for n in __import__("re").findall(r"[A-Za-z_]\w*", formula)} -
                   {"sin", "cos", "abs", "tanh", "pi"})
    tree = from_text(formula, {n: name(n) for n in names})
    source = f"def f({', '.join(names)}):\n    return {python_expression(tree)}\n"
    generated = compile_python(source, "f")
    for _ in range(2000):
        values = {n: rng.uniform(0.1, 3.0) for n in names}
        # Python's own value, with each x**k as the product the tree computes
        expected = eval(compile(_products(formula), "<formula>", "eval"),  # noqa: S307
                        {"sin": math.sin, "cos": math.cos, "abs": abs, "tanh": math.tanh,
                         "pi": math.pi}, values)
        assert _same(generated(**values), expected), (formula, values)


def _products(formula: str) -> str:
    """``x**k`` written as ``(x*x*…)`` (and ``x**-k`` as ``1.0/(…)``), for Python's eval."""
    import re

    def product(match):
        base, sign, k = match.group(1), match.group(2), int(match.group(3))
        text = "(" + "*".join([base] * k) + ")"
        return f"(1.0/{text})" if sign else text

    return re.sub(r"([A-Za-z_]\w*)\*\*(-?)(\d+)", product, formula)


def test_sympy_derivatives_render_to_their_value():
    import sympy

    expression = parse("g / l * sin(y) - c * y**3 + sqrt(y) * exp(-y)")
    symbols = {s: name(str(s)) for s in expression.free_symbols}
    rng = random.Random(2)
    for order in range(4):
        derivative = sympy.diff(expression, sympy.Symbol("y"), order)
        tree = from_sympy(derivative, symbols)
        arguments = sorted(str(s) for s in symbols)
        generated = compile_python(f"def f({', '.join(arguments)}):\n"
                                   f"    return {python_expression(tree)}\n", "f")
        for _ in range(200):
            values = {n: rng.uniform(0.2, 2.0) for n in arguments}
            exact = float(derivative.evalf(30, subs={sympy.Symbol(k): v
                                                     for k, v in values.items()}))
            assert generated(**values) == pytest.approx(exact, rel=1e-12, abs=1e-12)


def test_unrenderable_formulas_are_refused_in_one_line():
    with pytest.raises(ValueError, match="integer powers"):
        from_text("x**0.5", {"x": name("x")})
    with pytest.raises(ValueError, match="unknown name 'z'"):
        from_text("x + z", {"x": name("x")})
    with pytest.raises(ValueError, match="no exact rendering"):
        from_text("gamma(x)", {"x": name("x")})
