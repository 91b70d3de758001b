"""Baselines for comparison: exact linearization with a velocity from elsewhere.

Both use the same gains as the GPI law they are compared with, including its
integral action, so that with a perfect velocity their error obeys the same
polynomial:

- :class:`MeasuredVelocityController` reads the plant's true velocity output (ideal,
  not realistic: a real encoder gives no velocity);
- :class:`BackwardDifferenceController` differentiates the sampled angle,
  ``(y_k − y_k−1) / h``.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..models import NominalModel
from .base import Controller, ControllerOptions
from .gpi import gpi_torque, integrate_errors


class ExactLinearizationController(Controller):
    """Exact linearization ``u = (v − a(y) + c ω̂)/b`` with a velocity ω̂ from a subclass.

    Parameters
    ----------
    model : NominalModel
        The controller's nominal model.
    gains : sequence of float
        ``(k_{m+1}, …, k_0)`` in physical time, as for the GPI controller.
    options : ControllerOptions
        Sample period, torque limits and delay.
    """

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions):
        self.model = model
        self.gains = tuple(gains)
        self.integrals = len(self.gains) - 2
        self._b, self._c = model.b, model.c  # read once: models may compute them
        super().__init__(options)

    def _reset(self) -> None:
        self._y_previous = 0.0
        self._e_previous = 0.0
        self._error_integrals = (0.0,) * self.integrals

    def _velocity(self, y: float, velocity: float) -> float:
        """The velocity estimate ω̂ [rad/s] at this sample."""
        raise NotImplementedError

    def _command(self, y, velocity, r, dr, ddr):
        model = self.model
        e = y - r
        estimate = self._velocity(y, velocity)
        if self.steps and not self.saturated:
            self._error_integrals = integrate_errors(self._error_integrals, self._e_previous, e,
                                                     self.sample_period, True)
        self._y_previous, self._e_previous = y, e
        self.velocity_estimate = estimate
        gains = self.gains
        xi = 0.0
        for gain, value in zip(gains[2:], self._error_integrals, strict=True):
            xi -= gain * value
        return gpi_torque(e, estimate - dr, ddr, xi, model.a(y), estimate, gains[0], gains[1],
                          self._b, self._c)


class MeasuredVelocityController(ExactLinearizationController):
    """Exact linearization with the plant's measured velocity (the ideal baseline)."""

    needs_velocity = True

    def _velocity(self, y, velocity):
        return velocity


class BackwardDifferenceController(ExactLinearizationController):
    """Exact linearization with the backward difference ``(y_k − y_k−1)/h``.

    The first sample has no previous angle and takes zero velocity.
    """

    def _velocity(self, y, velocity):
        if not self.steps:
            return 0.0
        return (y - self._y_previous) / self.sample_period
