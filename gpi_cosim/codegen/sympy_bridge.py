"""sympy expressions as :mod:`gpi_cosim.codegen` trees, in their own argument order.

sympy orders an expression's operands canonically (even unevaluated ones), so a tree
made from sympy evaluates in sympy's order, not the order a formula was written in: what
must keep a written order (a model's φ_k as its author wrote them, today's bits) is read
by :func:`gpi_cosim.codegen.text.from_text` instead, and sympy serves what is derived
(the y-derivatives of φ_k). This module walks ``expr.args`` as they stand and folds each
n-ary ``Add`` and ``Mul`` from the left, as Python evaluates ``a + b + c``:

- a factor ``x**-1`` of a product divides by x (``g/l*sin(y)`` is ``(g / l) * sin(y)``),
  a term ``-1*x`` of a sum subtracts x, and ``-1*x`` alone negates it;
- an integer power is a product (:func:`~gpi_cosim.codegen.expr.power`); ``x**(k/2)``
  is ``sqrt(x)`` to the k; other powers are refused (the C library's ``pow`` is not correctly
  rounded, so no rendering could promise one result);
- a rational constant is the quotient of its integers (``1/3`` divides 1.0 by 3.0, as
  Python's ``1/3`` does), a float constant its double.

Imports: codegen.expr.
"""

from __future__ import annotations

from collections.abc import Mapping

from gpi_cosim.codegen.expr import FUNCTIONS, Node, num, power


def parse(text: str, symbols: Mapping[str, object] | None = None):
    """``text`` as a sympy expression (to differentiate; its order is sympy's).

    Parameters
    ----------
    text : str
        Python syntax: ``+ - * / **``, numbers, names, and the functions of
        :data:`gpi_cosim.codegen.expr.FUNCTIONS` (``abs`` for ``fabs``).
    symbols : mapping of str to sympy object, optional
        What names stand for; any other name is a real sympy Symbol.
    """
    import sympy
    from sympy.parsing.sympy_parser import parse_expr

    local = {name: getattr(sympy, name) for name in FUNCTIONS if hasattr(sympy, name)}
    local["fabs"] = sympy.Abs
    return parse_expr(text, local_dict={**local, **(symbols or {})})


def _is_minus_one(expr) -> bool:
    return expr.is_Number and expr == -1


def _inverse(factor):
    """The base of ``factor`` if it is ``x**-1``, else None."""
    if factor.is_Pow and factor.exp.is_Number and factor.exp == -1:
        return factor.base
    return None


def from_sympy(expr, names: Mapping[object, Node]) -> Node:
    """The tree of ``expr``.

    Parameters
    ----------
    expr : sympy.Expr
        Built of numbers, the symbols of ``names``, ``+ − × ÷``, integer powers, square
        roots, ``Abs`` and the functions of :data:`~gpi_cosim.codegen.expr.FUNCTIONS`.
    names : mapping of sympy.Symbol to Node
        The node each symbol stands for.

    Raises
    ------
    ValueError
        For a symbol not in ``names`` or an operation with no exact rendering, naming it.
    """
    import sympy

    if expr.is_Symbol:
        if expr not in names:
            raise ValueError(f"the symbol {expr} has no value (known: "
                             f"{', '.join(sorted(map(str, names))) or 'none'})")
        return names[expr]
    if expr.is_Integer or expr.is_Float:
        return num(float(expr))
    if expr.is_Rational:
        return num(float(expr.p)) / num(float(expr.q))
    if expr in (sympy.pi, sympy.E):
        return num(float(expr))
    if expr.is_Add:
        return _fold_sum(expr.args, names)
    if expr.is_Mul:
        return _fold_product(expr.args, names)
    if expr.is_Pow:
        return _power(expr, names)
    if isinstance(expr, sympy.Abs):
        return Node("call", "fabs", from_sympy(expr.args[0], names))
    function = type(expr).__name__
    if isinstance(expr, sympy.Function) and function in FUNCTIONS:
        return Node("call", function, *(from_sympy(a, names) for a in expr.args))
    raise ValueError(f"{expr}: {function} has no exact rendering in Python and C; use "
                     f"+ - * /, integer powers, sqrt, abs or {', '.join(FUNCTIONS)}")


def _negated(term):
    """``x`` if ``term`` is ``-1*x`` (or ``-x``), else None."""
    import sympy

    if term.is_Mul and term.args and _is_minus_one(term.args[0]):
        rest = term.args[1:]
        return rest[0] if len(rest) == 1 else sympy.Mul(*rest, evaluate=False)
    return None


def _fold_sum(terms, names) -> Node:
    result = None
    for term in terms:
        negated = _negated(term)
        if result is None:
            result = from_sympy(term, names)
        elif negated is not None:
            result = result - from_sympy(negated, names)
        else:
            result = result + from_sympy(term, names)
    return result


def _fold_product(factors, names) -> Node:
    import sympy

    if _is_minus_one(factors[0]) and len(factors) > 1:
        rest = factors[1:]
        inner = rest[0] if len(rest) == 1 else sympy.Mul(*rest, evaluate=False)
        return -from_sympy(inner, names)
    result = None
    for factor in factors:
        base = _inverse(factor)
        if result is None:
            result = num(1.0) / from_sympy(base, names) if base is not None else \
                from_sympy(factor, names)
        elif base is not None:
            result = result / from_sympy(base, names)
        else:
            result = result * from_sympy(factor, names)
    return result


def _power(expr, names) -> Node:

    base, exponent = expr.base, expr.exp
    if exponent.is_Rational and exponent.q in (1, 2):
        # x**(k/2) is sqrt(x)**k; a negative power is one over the positive one
        root = from_sympy(base, names)
        if exponent.q == 2:
            root = Node("call", "sqrt", root)
        value = power(root, abs(int(exponent.p)))
        return value if exponent.p >= 0 else num(1.0) / value
    raise ValueError(f"{expr}: only integer powers and square roots have an exact rendering")
