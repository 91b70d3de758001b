"""Baselines for comparison: exact linearization with a velocity from elsewhere.

Both use the same gains as the GPI law they are compared with, including its
integral action (see :mod:`gpi_cosim.control.linearizing`), so that with a perfect
velocity their error obeys the same polynomial:

- :class:`MeasuredVelocityController` reads the plant's true velocity output (ideal,
  not realistic: a real encoder gives no velocity);
- :class:`BackwardDifferenceController` differentiates the sampled angle,
  ``(y_k − y_k−1) / h``.

Neither has options of its own; the measured-velocity one sets ``needs_velocity``, so
a scenario must name the plant's velocity output (``plant.velocity``).

Imports: control.linearizing.
"""

from __future__ import annotations

from gpi_cosim.control.linearizing import LinearizingController


class MeasuredVelocityController(LinearizingController):
    """Exact linearization with the plant's measured velocity (the ideal baseline)."""

    needs_velocity = True

    def _velocity(self, y, velocity, a_y):
        return velocity


class BackwardDifferenceController(LinearizingController):
    """Exact linearization with the backward difference ``(y_k − y_k−1)/h``.

    The first sample has no previous angle and takes zero velocity.
    """

    def _velocity(self, y, velocity, a_y):
        if not self.steps:
            return 0.0
        return (y - self._y_previous) / self.sample_period
