"""Nominal models whose terms are plain arithmetic, traced once into C: :class:`TracedModel`.

The models that ``gpi-cosim identify`` proposes (``chain``, ``linear``, ``tabulated``)
carry per-instance coefficient lists: a table of a(y) samples, the a_k of a linear
model. :class:`~gpi_cosim.models.expression.ExpressionModel` states a model as formulas
over named scalar parameters and derives its y-derivatives with sympy; a list of, say,
33 Chebyshev coefficients is neither a formula's parameter nor worth a symbolic
derivative. So these models are written on :mod:`gpi_cosim.codegen` directly: a subclass
writes :meth:`TracedModel.jets`, φ_k and its y-derivatives as plain arithmetic (``+ − ×
÷`` and :func:`~gpi_cosim.codegen.select`, its coefficients as float constants), and

- :meth:`TracedModel.terms` runs it on the float ``y`` (what the Python loop calls);
- :meth:`TracedModel.c_terms` runs the same code on the traced ``y``
  (:func:`gpi_cosim.codegen.name`) and prints the recorded trees as C, the coefficients
  as exact literals: the same operations in the same order, so the exported controller
  computes the same doubles.

No compiled source is kept: the instance (a frozen dataclass of numbers) pickles as it is.

Imports: models.base, codegen.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Iterable
from typing import Any, ClassVar

from gpi_cosim.codegen import Node, Program, name
from gpi_cosim.codegen.render import c_number
from gpi_cosim.models.base import INPUT_QUANTITIES, OUTPUT_QUANTITIES, ParameterError

#: The measured output's name in the generated C (``double y``).
OUTPUT = "y"


def finite(key: str, value: float) -> float:
    """``value`` as a float, or a :class:`ParameterError` naming ``key`` if not finite."""
    number = float(value)
    if not math.isfinite(number):
        raise ParameterError(key, f"must be a finite number, got {value!r}")
    return number


class TracedModel(abc.ABC):
    """Base of the nominal models written as plain arithmetic (see the module).

    A subclass is a frozen dataclass with the fields ``b``, ``input_quantity`` and
    ``output_quantity`` (besides its own) and writes :meth:`jets`; it checks its own
    fields in :meth:`check`, called after the shared ones.
    """

    #: The string fields and the values each may take (config reads them as choices).
    choices: ClassVar[dict[str, tuple[str, ...]]] = {"input_quantity": INPUT_QUANTITIES,
                                                      "output_quantity": OUTPUT_QUANTITIES}
    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters: ClassVar[tuple[str, ...]] = ("b",)

    order: int
    b: float
    input_quantity: str
    output_quantity: str

    def __post_init__(self):
        object.__setattr__(self, "b", finite("b", self.b))
        if self.b == 0.0:
            raise ParameterError("b", "must not be 0 (the input would not reach the output): "
                                 "give the high-frequency gain [output unit/s^n per input "
                                 "unit]")
        for key, allowed in self.choices.items():
            if getattr(self, key) not in allowed:
                raise ParameterError(key, f"must be one of {list(allowed)}, got "
                                     f"{getattr(self, key)!r}")
        self.check()

    def check(self) -> None:  # noqa: B027 - an optional hook: a kind without checks skips it
        """Refuse this kind's inconsistent fields (:class:`ParameterError`); none here."""

    @abc.abstractmethod
    def jets(self, y: Any) -> tuple[tuple[Any, ...], ...]:
        """``(φ_k(y), φ_k'(y), …, φ_k^(k)(y))`` for k = 0 … n−1, as plain arithmetic on a
        float or a traced :class:`~gpi_cosim.codegen.Node` ``y``."""

    def terms(self, y: float) -> tuple[tuple[float, ...], ...]:
        """:meth:`jets` at the measured output ``y`` [rad or m] (the protocol's)."""
        return self.jets(float(y))

    def c_terms(self, number=None) -> str:
        """:meth:`jets` as C statements that set ``jets[k][j]`` from ``double y``.

        A constant entry is its literal (none for a +0.0, which the export's zeroed array
        holds); the others are their traced trees, each value that several operations
        share (the Clenshaw recurrence's) computed once into a ``const double _m<i>``.
        ``number(value)``, if given, spells each number instead of its literal (the loop
        in C reads them from its argument array).
        """
        rows = self.jets(name(OUTPUT))
        traced, constants = [], []
        for k, row in enumerate(rows):
            for j, entry in enumerate(row):
                target = f"jets[{k}][{j}]"
                if isinstance(entry, Node):
                    traced.append((target, entry))
                elif float(entry) != 0.0 or math.copysign(1.0, float(entry)) < 0:
                    spelled = c_number(float(entry)) if number is None else \
                        number(float(entry))
                    constants.append(f"{target} = {spelled};\n")
        lines = Program(traced, prefix="_m").c_lines(number=number) if traced else []
        return "".join(line + "\n" for line in lines) + "".join(constants)


def coefficients(key: str, values: Iterable[float]) -> tuple[float, ...]:
    """``values`` (a list, a tuple, a NumPy array) as a tuple of finite floats, refusing
    others naming ``key`` or ``key[i]``."""
    try:
        if isinstance(values, (str, bytes)):
            raise TypeError
        items = tuple(values)
    except TypeError:
        raise ParameterError(key, f"must be a list of numbers, got {values!r}") from None
    numbers = []
    for i, value in enumerate(items):
        try:
            numbers.append(finite(f"{key}[{i}]", value))
        except (TypeError, ValueError) as error:
            if isinstance(error, ParameterError):
                raise
            raise ParameterError(f"{key}[{i}]", f"must be a number, got {value!r}") from None
    return tuple(numbers)
