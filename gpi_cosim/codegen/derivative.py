"""Exact first derivatives of recorded expression trees: forward mode on the nodes.

A traced law (:mod:`gpi_cosim.codegen.expr`) is a tree of IEEE operations on named
inputs. :func:`evaluate_with_gradients` walks it once, bottom up, carrying each node's
value and its gradient with respect to chosen directions (dual numbers): the derivative
of the recorded operations themselves, with no step size and no re-derivation by hand.

A ``select`` is differentiated along the branch its condition takes at the point (the
derivative of a piecewise function inside a piece), so ``clip`` inside its limits is the
identity and a saturated one is a constant; comparisons and logic carry values only.

Imports: codegen.expr.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from gpi_cosim.codegen.expr import COMPARISONS, FUNCTIONS, Node

#: A dual number: the value and its gradient (a 1-D array, one entry per direction).
Dual = tuple[float, np.ndarray]


def _call(function: str, args: Sequence[Dual]) -> Dual:
    """The C library ``function`` of dual arguments."""
    value = getattr(math, FUNCTIONS[function])(*(a[0] for a in args))
    x, dx = args[0]
    slopes = {
        "sin": lambda: math.cos(x), "cos": lambda: -math.sin(x),
        "tan": lambda: 1.0 + value * value, "asin": lambda: 1.0 / math.sqrt(1.0 - x * x),
        "acos": lambda: -1.0 / math.sqrt(1.0 - x * x), "atan": lambda: 1.0 / (1.0 + x * x),
        "sinh": lambda: math.cosh(x), "cosh": lambda: math.sinh(x),
        "tanh": lambda: 1.0 - value * value, "exp": lambda: value, "log": lambda: 1.0 / x,
        "sqrt": lambda: 0.5 / value, "fabs": lambda: math.copysign(1.0, x),
    }
    if function == "atan2":
        (yv, dy), (xv, dxv) = args
        norm = xv * xv + yv * yv
        return value, (xv * dy - yv * dxv) / norm
    return value, slopes[function]() * dx


def _arithmetic(op: str, a: Dual, b: Dual) -> Dual:
    (x, dx), (y, dy) = a, b
    if op == "+":
        return x + y, dx + dy
    if op == "-":
        return x - y, dx - dy
    if op == "*":
        return x * y, y * dx + x * dy
    return x / y, (dx * y - x * dy) / (y * y)


def _compare(op: str, x: float, y: float) -> bool:
    return {"<": x < y, "<=": x <= y, ">": x > y, ">=": x >= y, "==": x == y,
            "!=": x != y}[op]


def _children(node: Node) -> list[Node]:
    if node.op in ("num", "name"):
        return []
    args = node.args[1:] if node.op == "call" else node.args
    if node.op == "select":
        return [args[0]]  # the branch is chosen once the condition is known
    return [a for a in args if isinstance(a, Node)]


class _Walker:
    """Evaluates nodes once each (shared nodes are shared), without recursion."""

    def __init__(self, leaf: Callable[[str], Dual], size: int):
        self.leaf, self.zero, self.done = leaf, np.zeros(size), {}

    def value(self, root: Node) -> Dual:
        stack = [root]
        while stack:
            node = stack[-1]
            if id(node) in self.done:
                stack.pop()
                continue
            pending = [c for c in self._needs(node) if id(c) not in self.done]
            if pending:
                stack.extend(pending)
                continue
            self.done[id(node)] = self._apply(node)
            stack.pop()
        return self.done[id(root)]

    def _needs(self, node: Node) -> list[Node]:
        children = _children(node)
        if node.op == "select" and id(node.args[0]) in self.done:
            return [node.args[1] if self.done[id(node.args[0])][0] else node.args[2]]
        return children

    def _apply(self, node: Node) -> Dual:
        op, args, got = node.op, node.args, self.done
        if op == "num":
            return args[0], self.zero
        if op == "name":
            return self.leaf(args[0])
        if op == "select":
            chosen = args[1] if got[id(args[0])][0] else args[2]
            return got[id(chosen)]
        if op == "call":
            return _call(args[0], [got[id(a)] for a in args[1:]])
        if op == "neg":
            x, dx = got[id(args[0])]
            return -x, -dx
        if op == "not":
            return float(not got[id(args[0])][0]), self.zero
        if op in ("and", "or"):
            x, y = (bool(got[id(a)][0]) for a in args)
            return float((x and y) if op == "and" else (x or y)), self.zero
        if op in COMPARISONS:
            return float(_compare(op, got[id(args[0])][0], got[id(args[1])][0])), self.zero
        return _arithmetic(op, got[id(args[0])], got[id(args[1])])


def evaluate_with_gradients(roots: Sequence[Node], leaf: Callable[[str], Dual] | Mapping,
                            size: int) -> tuple[np.ndarray, np.ndarray]:
    """The values of ``roots`` and their gradients, by forward mode on the trees.

    Parameters
    ----------
    roots : sequence of Node
        The trees (they may share nodes).
    leaf : callable or mapping
        ``leaf(name) -> (value, gradient)`` of each named input (a mapping of the same):
        the gradient is a length-``size`` array (its derivative along each direction).
    size : int
        The number of directions.

    Returns
    -------
    values : (len(roots),) ndarray
    jacobian : (len(roots), size) ndarray
        Row i is the gradient of root i.

    Raises
    ------
    KeyError
        If a tree names an input ``leaf`` does not know.

    Examples
    --------
    >>> from gpi_cosim.codegen import name
    >>> x = name("x")
    >>> values, jac = evaluate_with_gradients([x * x + 3.0 * x],
    ...                                       {"x": (2.0, np.array([1.0]))}, 1)
    >>> float(values[0]), float(jac[0, 0])
    (10.0, 7.0)
    """
    lookup = leaf.__getitem__ if isinstance(leaf, Mapping) else leaf
    walker = _Walker(lookup, size)
    values, rows = [], []
    for root in roots:
        value, gradient = walker.value(root) if isinstance(root, Node) else \
            (float(root), walker.zero)
        values.append(value)
        rows.append(gradient)
    return np.array(values, dtype=float), np.array(rows, dtype=float).reshape(len(rows), size)
