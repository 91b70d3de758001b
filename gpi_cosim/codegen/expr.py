"""Expression trees that record arithmetic in Python's evaluation order.

A :class:`Node` is a leaf (a number, or a named input) or an operation on nodes. Its
operators build nodes, so law code written for floats, run on nodes, records what it
computes: ``a - b * c`` is ``("-", a, ("*", b, c))``, exactly the operations Python
performs on floats, in the same order. A node shared by several parents (a value the
law computes once and uses twice) stays one object; the renderers bind it to one
temporary.

The helpers :func:`select`, :func:`clip`, :func:`power`, :func:`total` and
:func:`math_function` take floats, NumPy arrays or nodes alike, so one law serves the
Python loop (floats), the reference on a whole time grid (arrays) and the generated C
(nodes), with one operation order.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

#: The binary arithmetic operators, as both languages spell them.
ARITHMETIC = ("+", "-", "*", "/")
#: The comparisons, as both languages spell them.
COMPARISONS = ("<", "<=", ">", ">=", "==", "!=")
#: The C library functions a tree may call, each as Python's :mod:`math` names it.
FUNCTIONS = {"sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos",
             "atan": "atan", "atan2": "atan2", "sinh": "sinh", "cosh": "cosh",
             "tanh": "tanh", "exp": "exp", "log": "log", "sqrt": "sqrt", "fabs": "fabs"}


class Node:
    """One value of a traced computation.

    Parameters
    ----------
    op : str
        ``"num"`` (a double), ``"name"`` (an input), an operator of :data:`ARITHMETIC` or
        :data:`COMPARISONS`, ``"neg"``, ``"not"``, ``"and"``, ``"or"``, ``"select"``
        (condition, if true, if false) or ``"call"``.
    args : tuple
        The number, the name, the operands, or the function's name then its arguments.
    """

    __slots__ = ("op", "args")

    def __init__(self, op: str, *args: Any):
        self.op, self.args = op, args

    def __repr__(self) -> str:
        return f"Node({self.op!r}, {', '.join(map(repr, self.args))})"

    # arithmetic, as Python evaluates it on floats
    def __add__(self, other): return Node("+", self, lift(other))
    def __radd__(self, other): return Node("+", lift(other), self)
    def __sub__(self, other): return Node("-", self, lift(other))
    def __rsub__(self, other): return Node("-", lift(other), self)
    def __mul__(self, other): return Node("*", self, lift(other))
    def __rmul__(self, other): return Node("*", lift(other), self)
    def __truediv__(self, other): return Node("/", self, lift(other))
    def __rtruediv__(self, other): return Node("/", lift(other), self)
    def __neg__(self): return Node("neg", self)
    def __pos__(self): return self
    def __abs__(self): return Node("call", "fabs", self)

    def __pow__(self, other):
        raise TypeError("a traced value's power: write power(x, k) (a product, as in C)")

    __rpow__ = __pow__

    # comparisons build conditions for select()
    def __lt__(self, other): return Node("<", self, lift(other))
    def __le__(self, other): return Node("<=", self, lift(other))
    def __gt__(self, other): return Node(">", self, lift(other))
    def __ge__(self, other): return Node(">=", self, lift(other))
    def __eq__(self, other): return Node("==", self, lift(other))  # type: ignore[override]
    def __ne__(self, other): return Node("!=", self, lift(other))  # type: ignore[override]
    __hash__ = object.__hash__

    def __bool__(self):
        raise TypeError("a branch on a traced value: write select(condition, a, b)")

    def __float__(self):
        raise TypeError("a traced value has no float: the law must not leave the trace")

    __index__ = __int__ = __float__


def num(value: float) -> Node:
    """A double constant (an int becomes the double Python would convert it to)."""
    if isinstance(value, bool):
        raise TypeError("a boolean is not a number of a trace")
    return Node("num", float(value))


def name(text: str) -> Node:
    """A named input; the renderers spell it (``text`` by default)."""
    return Node("name", text)


def lift(value: Any) -> Node:
    """``value`` as a node: nodes as they are, numbers as :func:`num`."""
    if isinstance(value, Node):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return num(value)
    raise TypeError(f"cannot trace {type(value).__name__} {value!r}")


def traced(*values: Any) -> bool:
    """Whether any of ``values`` is a node."""
    return any(isinstance(v, Node) for v in values)


def _is_array(*values: Any) -> bool:
    return any(type(v).__module__ == "numpy" and hasattr(v, "shape") and v.shape
               for v in values)


def select(condition: Any, if_true: Any, if_false: Any) -> Any:
    """``if_true`` where ``condition`` holds, else ``if_false``: on floats, arrays or nodes."""
    if traced(condition, if_true, if_false):
        return Node("select", lift(condition) if isinstance(condition, Node) else
                    Node("num", 1.0 if condition else 0.0), lift(if_true), lift(if_false))
    if _is_array(condition, if_true, if_false):
        import numpy as np

        return np.where(condition, if_true, if_false)
    return if_true if condition else if_false


def clip(x: Any, low: Any, high: Any) -> Any:
    """``low`` below it, ``high`` above it, else ``x`` (the C ``x < low ? low : …``)."""
    return select(x < low, low, select(x > high, high, x))


def power(x: Any, k: int) -> Any:
    """``x^k`` for an integer k ≥ 0 as the left product ``((x·x)·x)…``, 1.0 for k = 0.

    Examples
    --------
    >>> power(3.0, 3), power(2.0, 0)
    (27.0, 1.0)
    """
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise ValueError(f"power: the exponent must be an integer >= 0, got {k!r}")
    if k == 0:
        return 1.0 if not traced(x) else num(1.0)
    result = x
    for _ in range(k - 1):
        result = result * x
    return result


def total(terms: Iterable[Any], start: Any = None) -> Any:
    """``((t0 + t1) + t2) + …``: the left fold C loops compute.

    The built-in ``sum`` of floats is compensated from Python 3.12 and rounds like no C
    loop. With ``start``, the fold begins from it (``((start + t0) + t1) …``), as a C
    accumulator initialized to ``start`` does.

    Examples
    --------
    >>> total([0.1, 0.2, 0.3]) == (0.1 + 0.2) + 0.3
    True
    """
    result = start
    for term in terms:
        result = term if result is None else result + term
    return 0.0 if result is None else result


def math_function(function: str, *args: Any) -> Any:
    """The C library's ``function`` of ``args``: a call node if traced, else :mod:`math`
    on floats or NumPy's function on arrays (for the plotting paths; a law that must
    match C runs on floats)."""
    if function not in FUNCTIONS:
        raise ValueError(f"{function!r} is not one of {', '.join(FUNCTIONS)}")
    if traced(*args):
        return Node("call", function, *(lift(a) for a in args))
    if _is_array(*args):
        import numpy as np

        return getattr(np, {"fabs": "abs", "asin": "arcsin", "acos": "arccos",
                            "atan": "arctan", "atan2": "arctan2"}.get(function, function))(*args)
    return getattr(math, FUNCTIONS[function])(*args)
