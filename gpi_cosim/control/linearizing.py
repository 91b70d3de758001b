"""Exact linearization with integral action: the law GPI and its baselines share.

For the nominal model ``y^(n) = Σ_k D^k φ_k(y) + b u`` (:mod:`gpi_cosim.models.base`)
and estimates ``ŷ', …, ŷ^(n−1)`` of the angle's derivatives,

    v = y*^(n) − Σ_{i<n} k_{m+i} (ŷ^(i) − y*^(i)) + ξ,   ξ = −k_{m−1} ∫e − … − k_0 ∫…∫e,
    u = (v − Σ_k D^k φ_k(y)) / b,                             e = y − y*, ŷ^(0) = y,

each ``D^k φ_k`` evaluated on the estimates by the chain rule
(:func:`gpi_cosim.control.structural.time_derivative`),
so that with perfect estimates the error obeys
``p(s) = s^(n+m) + k_{n+m−1} s^(n+m−1) + … + k_0``. For n = 2 this is
``u = (y*'' − k_{m+1}(ŷ' − y*') − k_m e + ξ − a(y) + c ŷ') / b``. The controllers differ
only in where the estimates come from: the GPI reconstructor, the plant's measured
derivatives, backward differences or an observer. The error integrals freeze while the
input saturates (anti-windup).

Imports: codegen, models, control.base, control.structural.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

from gpi_cosim.codegen import select
from gpi_cosim.control.base import Controller, ControllerOptions
from gpi_cosim.control.structural import time_derivative
from gpi_cosim.models import NominalModel
from gpi_cosim.models.base import model_order, terms_of


def integrate_errors(integrals: tuple[float, ...], e_previous: float, e_now: float, h: float,
                     trapezoid: bool) -> tuple[float, ...]:
    """Advance the iterated error integrals ``(∫e, ∫∫e, …)`` over one sample.

    Parameters
    ----------
    integrals : tuple of float
        ``(I1, I2, …, Im)`` at the previous sample, ``I1 = ∫e`` [rad·s], ``I2 = ∫I1``.
    e_previous, e_now : float
        Tracking error at the previous and current samples [rad].
    h : float
        Sample period [s].
    trapezoid : bool
        Trapezoid rule if true, forward Euler otherwise.
    """
    advanced = []
    lower_previous, lower_now = e_previous, e_now
    for value in integrals:
        if trapezoid:
            new = value + 0.5 * h * (lower_previous + lower_now)
        else:
            new = value + h * lower_previous
        advanced.append(new)
        lower_previous, lower_now = value, new
    return tuple(advanced)


def linearizing_input(y: float, rates: Sequence[float], reference: Sequence[float],
                      xi: float, jets: Sequence[Sequence[float]], gains: Sequence[float],
                      b: float) -> float:
    """The exactly linearizing input.

    Parameters
    ----------
    y : float
        Measured angle [rad].
    rates : sequence of float
        Estimates ``(ŷ', …, ŷ^(n−1))`` [rad/s, …].
    reference : sequence of float
        ``(y*, y*', …, y*^(n))`` [rad, rad/s, …].
    xi : float
        Integral action ξ [rad/s^n].
    jets : sequence of sequence of float
        The model's ``terms(y)``.
    gains : sequence of float
        ``(k_{n+m−1}, …, k_0)``; the first n multiply ``ŷ^(n−1) − y*^(n−1)``, …, ``e``.
    b : float
        Input gain [rad/s^n per input unit].

    Returns
    -------
    float
        The input u before saturation (N·m, V or N).
    """
    n = len(jets)
    v = reference[n]
    for i in range(n - 1):
        v -= gains[i] * (rates[n - 2 - i] - reference[n - 1 - i])
    v -= gains[n - 1] * (y - reference[0])
    v += xi
    v -= jets[0][0]
    if n > 1:
        v -= jets[1][1] * rates[0]
        for k in range(2, n):
            v -= time_derivative(jets[k], rates, k)
    return v / b


class LinearizingController(Controller):
    """Exact linearization with integral action; a subclass supplies the estimates.

    Parameters
    ----------
    model : NominalModel
        The controller's nominal model, of order n.
    gains : sequence of float
        ``(k_{n+m−1}, …, k_0)`` in physical time; ``m = len(gains) − n`` integrals.
    options : ControllerOptions
        Sample period, input limits and delay.
    trapezoid : bool
        Integrate the error by the trapezoid rule (else forward Euler).
    """

    #: Sample 0 has no integral step; every later one has.
    phases = 2

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions,
                 trapezoid: bool = True):
        self.model = model
        self.order = model_order(model)
        self.gains = tuple(gains)
        self.integrals = len(self.gains) - self.order
        if self.integrals < 0:
            raise ValueError(f"an order-{self.order} model needs at least {self.order} gains, "
                             f"got {len(self.gains)}")
        self.trapezoid = trapezoid
        self.reference_order = self.order
        self._b = model.b  # read once: models may compute it
        self._terms = terms_of(model)
        super().__init__(options)

    def memory_layout(self) -> list[tuple[str, int]]:
        """The base's slots, then ``y_previous`` [rad], ``e_previous`` [rad] and the m
        error integrals ``integral`` [rad·s, rad·s², …], then the estimator's
        (:meth:`estimator_layout`)."""
        return [*super().memory_layout(), ("y_previous", 1), ("e_previous", 1),
                ("integral", self.integrals), *self.estimator_layout()]

    def estimator_layout(self) -> list[tuple[str, int]]:
        """The slots of the subclass's estimator; none by default."""
        return []

    def law_inputs(self) -> tuple[int, int]:
        return (self.order - 1 if self.needs_velocity else 0), len(self.gains)

    def _arguments(self) -> tuple:
        low, high = self._limits
        return self.gains, low, high, self._b, self.constants, self._terms

    @abc.abstractmethod
    def derivative_estimates(self, memory, inputs, phase: int) -> list:
        """The estimates ``(ŷ', …, ŷ^(n−1))`` at this sample, the estimator's slots of
        ``memory`` updated."""

    def command(self, memory, inputs, phase):
        """The linearizing input on the estimates, the error integrals frozen while the
        last command saturated (anti-windup)."""
        y, reference, h = inputs.y, inputs.reference, self.sample_period
        e = y - reference[0]
        rates = self.derivative_estimates(memory, inputs, phase)
        if phase and self.integrals:
            advanced = integrate_errors(_as_list(memory.integral), memory.e_previous, e, h,
                                        self.trapezoid)
            held = memory.saturated != 0.0
            memory.integral = [select(held, old, new) for old, new in
                               zip(_as_list(memory.integral), advanced, strict=True)]
        memory.y_previous, memory.e_previous = y, e
        xi = 0.0
        for gain, value in zip(inputs.gains[self.order:], _as_list(memory.integral),
                               strict=True):
            xi -= gain * value
        command = linearizing_input(y, rates, reference, xi, inputs.jets, inputs.gains,
                                    inputs.b)
        return command, [rates[0] if rates else 0.0]


def _as_list(value) -> list:
    """A memory slot as a list (a slot of size 1 is its value)."""
    return value if isinstance(value, list) else [value]
