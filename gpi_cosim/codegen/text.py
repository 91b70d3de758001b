"""A formula written as Python text, as the tree Python would evaluate it by.

``from_text("m1 * lc1**2 + m2 * l1**2 + I1 + I2", names)`` is
``((m1·(lc1·lc1) + m2·(l1·l1)) + I1) + I2``: Python's own grouping and order (its
:mod:`ast`), integer powers as products. A model states its φ_k this way, so that their
values are computed in the order the author wrote, in Python and in C alike.

Imports: codegen.expr.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping

from gpi_cosim.codegen.expr import FUNCTIONS, Node, lift, num, power

_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
#: Constants a formula may name.
CONSTANTS = {"pi": 3.141592653589793, "e": 2.718281828459045}


def from_text(text: str, names: Mapping[str, Node]) -> Node:
    """The tree of the Python expression ``text``.

    Parameters
    ----------
    text : str
        Numbers, the names of ``names`` (and ``pi``, ``e``), ``+ - * /``, unary minus,
        ``**`` with an integer exponent, and calls of the functions of
        :data:`~gpi_cosim.codegen.expr.FUNCTIONS` (``abs`` for ``fabs``).
    names : mapping of str to Node
        The node each name stands for.

    Raises
    ------
    ValueError
        One line naming what in ``text`` cannot be rendered, or the unknown name.
    """
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as error:
        raise ValueError(f"{text!r} is not a formula: {error.msg}") from None
    return _node(tree.body, names, text)


def _node(item: ast.AST, names: Mapping[str, Node], text: str) -> Node:
    if isinstance(item, ast.Constant) and isinstance(item.value, (int, float)) \
            and not isinstance(item.value, bool):
        return num(item.value)
    if isinstance(item, ast.Name):
        if item.id in names:
            return lift(names[item.id])
        if item.id in CONSTANTS:
            return num(CONSTANTS[item.id])
        raise ValueError(f"{text!r}: unknown name {item.id!r} (known: "
                         f"{', '.join(sorted(names)) or 'none'})")
    if isinstance(item, ast.UnaryOp) and isinstance(item.op, (ast.USub, ast.UAdd)):
        operand = _node(item.operand, names, text)
        return -operand if isinstance(item.op, ast.USub) else operand
    if isinstance(item, ast.BinOp) and type(item.op) in _BINARY:
        left, right = _node(item.left, names, text), _node(item.right, names, text)
        return Node(_BINARY[type(item.op)], left, right)
    if isinstance(item, ast.BinOp) and isinstance(item.op, ast.Pow):
        exponent = item.right
        if isinstance(exponent, ast.UnaryOp) and isinstance(exponent.op, ast.USub) and \
                isinstance(exponent.operand, ast.Constant):
            k = -exponent.operand.value
        else:
            k = exponent.value if isinstance(exponent, ast.Constant) else None
        if not isinstance(k, int) or isinstance(k, bool):
            raise ValueError(f"{text!r}: only integer powers have an exact rendering "
                             "(write sqrt(x) for x**0.5)")
        base = power(_node(item.left, names, text), abs(k))
        return base if k >= 0 else num(1.0) / base
    if isinstance(item, ast.Call) and isinstance(item.func, ast.Name) and not item.keywords:
        function = "fabs" if item.func.id == "abs" else item.func.id
        if function in FUNCTIONS:
            return Node("call", function, *(_node(a, names, text) for a in item.args))
    raise ValueError(f"{text!r}: {ast.unparse(item)!r} has no exact rendering in Python and "
                     f"C; use + - * /, integer powers, abs or {', '.join(FUNCTIONS)}")
