"""Arithmetic written once, run as Python and compiled as C with one operation order.

The controllers' laws and the nominal models' terms must give the same doubles in the
Python loop and in an exported controller FMU. Rather than port them, gpi-cosim writes
each once as plain Python arithmetic and *traces* it: run on :class:`~gpi_cosim.codegen.
expr.Node` symbols instead of floats, the same code records its expression tree in the
order Python evaluates it (:mod:`gpi_cosim.codegen.expr`); :mod:`gpi_cosim.codegen.render`
prints that tree as Python and as C, binary operation for binary operation, so that both
round alike (the C is compiled with ``-ffp-contract=off``: no fused multiply-adds).
:mod:`gpi_cosim.codegen.sympy_bridge` turns a sympy expression into such a tree, keeping
its own argument order, for the models stated as expressions.

What keeps the two renderings equal:

- every operation is an IEEE binary64 ``+ − × ÷``, a comparison, a choice, or a call of
  a C library function that Python's :mod:`math` calls too (``sin``, ``exp``, …);
- integer powers are products (:func:`~gpi_cosim.codegen.expr.power`): the C library's
  ``pow`` is not correctly rounded (``x**2 != x*x`` for about one double in a thousand),
  and a C compiler folds ``pow(x, 2.0)`` into ``x*x``;
- sums are folds from the left (:func:`~gpi_cosim.codegen.expr.total`): from Python 3.12
  the built-in ``sum`` of floats is compensated, so it rounds unlike any C loop;
- a branch on a traced value is a :func:`~gpi_cosim.codegen.expr.select`; an ``if`` on
  one raises, so a law cannot silently take a branch at trace time.

Imports: nothing of gpi_cosim (numpy and sympy only where asked for).
"""

from gpi_cosim.codegen.expr import (
    Node,
    clip,
    math_function,
    name,
    num,
    power,
    select,
    total,
)
from gpi_cosim.codegen.render import Program, c_expression, python_expression

__all__ = ["Node", "Program", "c_expression", "clip", "math_function", "name", "num",
           "power", "python_expression", "select", "total"]
