"""The nominal-model protocol the controllers are built on, of any order n.

Each plant, seen from its measured angle ``y``, is written as

    y^(n) = Σ_{k=0}^{n-1} d^k/dt^k φ_k(y) + b u

with ``u`` the applied input (a torque [N·m], a voltage [V] or a force [N]), ``b``
constant and each ``φ_k`` a function of the measured angle alone. This is the class the
paper names in its introduction: every derivative of ``y`` up to ``n − 1`` is rebuilt
from iterated integrals of ``u`` and of the ``φ_k(y)``, up to a polynomial in t set by
the unknown initial conditions (:mod:`gpi_cosim.control.structural`). The paper's two
plants are ``n = 2``: ``y'' = a(y) − c y' + b u`` is ``φ_0 = a(y)``, ``φ_1 = −c y``.

A nominal model is any object with the attributes of :class:`NominalModel`; the
controllers use nothing else. The built-in models, and any user's that wants its
controller exported for free, state φ_k and b once as expressions
(:class:`gpi_cosim.models.expression.ExpressionModel`), which derives ``terms``, its
derivatives and ``c_terms`` from them; the hand-written protocol below still serves a
user's Python-only model. ``terms(y)`` gives, for each k, ``φ_k(y)`` and its first
k derivatives with respect to y: the estimates need ``d^l/dt^l φ_k(y(t))``, which the
chain rule (Faà di Bruno) builds from them. A second-order model may instead give only
``a(y)``, ``b`` and ``c``, the protocol of gpi-cosim 0.2 (:class:`SecondOrder` derives
the rest); :func:`model_order`, :func:`input_quantity` and :func:`terms_of` read either.

A model may also carry optional hooks, for what only it knows about its plant:

- ``c_terms() -> str``: ``terms(y)`` as C statements, for the controller FMU that
  ``gpi-cosim export`` writes: they set ``jets[k][j]`` (φ_k's j-th y-derivative, k < n,
  j ≤ k; the rest is zero) from ``double y``, with ``<math.h>``, the parameters as
  literals (:func:`c_literal`), the operations in the Python order so that both round
  alike. A :class:`SecondOrder` model gives ``c_a()``, the C expression of a(y), instead;

- ``derived_signals(reference, trace) -> dict of str to ndarray``: columns added to a
  run's trace after the run (the pendulum's flatness-based wheel nominal);
- ``response_style(trace) -> ResponseStyle or None``: how ``response.png`` names the
  angle and the input, and what its middle panel draws (the pendulum's wheel speed).

:func:`derived_signals` and :func:`response_style` call them, with defaults for models
(built-in or a user's ``package.module:Class``) that lack them, so that the sim code
never needs to know which model it has. A built-in model refuses inconsistent
parameters with :class:`ParameterError`, which config turns into one line naming the key.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

#: What a model's input may be; ``fmi.units`` knows their dimensions and SI units.
INPUT_QUANTITIES = ("torque", "voltage", "force")
#: What a model's output may be: an angle [rad] or a position [m]; ``fmi.units`` knows
#: the dimensions and SI units of each and of its derivatives.
OUTPUT_QUANTITIES = ("angle", "position")
#: The version whose built-in models took their plants' names (a model's
#: ``renamed_parameters``: ``friction`` is the single link's ``c``).
RENAMED_IN = "0.3"

#: One row of :meth:`NominalModel.terms`: ``(φ_k(y), dφ_k/dy, …, d^kφ_k/dy^k)``.
Jet = Sequence[float]


@runtime_checkable
class NominalModel(Protocol):
    """The nominal-model protocol: ``y^(n) = Σ_k d^k/dt^k φ_k(y) + b u``.

    Attributes
    ----------
    order : int
        n, the relative degree of the angle with respect to the input.
    input_quantity : {"torque", "voltage", "force"}
        What the input ``u`` is; the loop checks the FMU's input unit against it.
    b : float
        Input gain [rad/s^n per input unit].
    natural_frequency : float
        ω0 [rad/s], the time scale that normalizes time (τ = ω0 t). Gains designed
        in normalized time scale by ω0, ω0², ω0³, ….

    A model may also state ``output_quantity``, ``"angle"`` (the default: y in rad) or
    ``"position"`` (y in m, its derivatives in m/s, m/s², …; b in m/s^n per input unit,
    φ_k in m/s^(n−k)): the loop converts the FMU's output to it (:func:`output_quantity`).
    """

    order: int
    input_quantity: str
    b: float
    natural_frequency: float

    def terms(self, y: float) -> Sequence[Jet]:
        """For k = 0 … n−1, ``(φ_k(y), φ_k'(y), …, φ_k^(k)(y))``: φ_k in rad/s^(n−k), its
        j-th derivative in y in rad/s^(n−k) per rad^j."""
        ...


class ParameterError(ValueError):
    """A built-in model's parameter is missing or inconsistent with the others.

    Parameters
    ----------
    key : str
        The parameter, as the scenario names it under ``[controller.model]``.
    message : str
        What is wrong and the fix.
    """

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key


class SecondOrder:
    """The ``n = 2`` torque-driven models ``y'' = a(y) − c y' + b u`` as the protocol.

    A subclass gives ``a(y)`` [rad/s²], ``b`` [rad/s² per N·m] and ``c`` [1/s].
    """

    order = 2
    input_quantity = "torque"

    def terms(self, y: float) -> tuple[Jet, Jet]:
        return second_order_terms(self.a, self.c)(y)

    def c_terms(self) -> str:
        """:meth:`terms` in C (see the module): a(y) from the subclass's ``c_a()``."""
        minus_c = c_literal(-self.c)
        return (f"jets[0][0] = {self.c_a()};\n"
                f"jets[1][0] = {minus_c} * y;\n"
                f"jets[1][1] = {minus_c};\n")


def c_literal(x: float) -> str:
    """``x`` as a C double literal that parses back to the same double, in parentheses.

    Examples
    --------
    >>> c_literal(-0.1)
    '(-0.1)'
    """
    return f"({float(x)!r})"


def second_order_terms(a: Callable[[float], float], c: float):
    """``terms(y)`` of ``y'' = a(y) − c y' + b u``: φ_0 = a(y), φ_1 = −c y."""
    return lambda y: ((a(y),), (-c * y, -c))


def model_order(model: Any) -> int:
    """n of ``model``: its ``order``, or 2 for a model of the ``a``, ``b``, ``c`` protocol."""
    return getattr(model, "order", 2)


def input_quantity(model: Any) -> str:
    """What ``model``'s input is: its ``input_quantity``, or ``"torque"``."""
    return getattr(model, "input_quantity", "torque")


def output_quantity(model: Any) -> str:
    """What ``model``'s output y is: its ``output_quantity`` (``"angle"`` [rad] or
    ``"position"`` [m]), or ``"angle"``."""
    return getattr(model, "output_quantity", "angle")


def terms_of(model: Any) -> Callable[[float], Sequence[Jet]]:
    """``model.terms``, or :meth:`SecondOrder.terms` built from its ``a`` and ``c``.

    A second-order model's ``c`` is read once here (models may compute it), as the
    controllers read ``b``.
    """
    terms = getattr(model, "terms", None)
    if terms is not None and getattr(type(model), "terms", None) is not SecondOrder.terms:
        return terms
    return second_order_terms(model.a, model.c)


def draw_error_panel(ax, trace, symbol: str = "θ", unit: str = "rad") -> None:
    """The default middle panel of ``response.png``: the error θ − θ* [rad] over time
    (``symbol`` and ``unit`` those of the output: x [m] for a position)."""
    ax.plot(trace["time"], trace["error"], color="C3")
    ax.set_ylabel(f"error {symbol} − {symbol}* [{unit}]")


@dataclass(frozen=True)
class ResponseStyle:
    """How a model's ``response.png`` names its signals and fills its middle panel.

    Attributes
    ----------
    angle : str
        Symbol of the measured output, e.g. ``"θ1"`` (``"x"`` for a position); its axis
        is labelled in the output's unit (rad, or m).
    input_label : str
        Name of the input on the bottom panel, before its unit, e.g. ``"voltage U"``;
        empty for the name of the model's input quantity.
    middle_panel : callable
        ``middle_panel(ax, trace) -> None`` draws the middle panel on a matplotlib
        ``Axes``, labelling its y axis with a unit; ``trace`` has the time [s] column.
    """

    angle: str = "θ"
    input_label: str = ""
    middle_panel: Callable[[Any, Any], None] = draw_error_panel


def derived_signals(model: Any, reference: Any, trace: Any) -> dict:
    """The model's extra trace columns after a run; none if it has no such hook.

    A model states their units as its ``derived_units`` mapping, column name to unit
    (e.g. ``{"current_nominal": "A"}``), which ``units.json`` reports
    (:func:`gpi_cosim.sim.units.trace_units`).

    Parameters
    ----------
    model : object
        The controller's nominal model.
    reference : object
        ``reference.evaluate(t, order) -> (y*, y*', …)`` [rad, rad/s, …].
    trace : mapping of str to array_like
        The run's columns (``time`` [s], ``output`` [rad], recorded variables).

    Returns
    -------
    dict of str to ndarray
        Columns on the trace's rows, in SI units.
    """
    hook = getattr(model, "derived_signals", None)
    return hook(reference, trace) if hook is not None else {}


def response_style(model: Any, trace: Any) -> ResponseStyle:
    """How ``response.png`` draws this model's run; the generic style by default."""
    hook = getattr(model, "response_style", None)
    style = hook(trace) if hook is not None else None
    if style is not None:
        return style
    return ResponseStyle(angle="x") if output_quantity(model) == "position" else ResponseStyle()
