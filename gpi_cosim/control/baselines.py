"""Baselines for comparison: exact linearization with derivatives from elsewhere.

Both use the same gains as the GPI law they are compared with, including its
integral action (see :mod:`gpi_cosim.control.linearizing`), so that with perfect
derivatives their error obeys the same polynomial:

- :class:`MeasuredVelocityController` reads the plant's true derivatives of the angle,
  ``y', …, y^(n−1)`` (ideal, not realistic: a real encoder gives no velocity);
- :class:`BackwardDifferenceController` differentiates the sampled angle: the i-th
  backward difference over h^i, ``(y_k − y_k−1) / h`` for the velocity.

Neither has options of its own; the measured one sets ``needs_velocity``, so a scenario
must name the plant's outputs (``plant.velocity`` for n = 2, ``plant.derivatives`` for
any n).

Imports: control.linearizing.
"""

from __future__ import annotations

from gpi_cosim.control.linearizing import LinearizingController


class MeasuredVelocityController(LinearizingController):
    """Exact linearization with the plant's measured derivatives (the ideal baseline)."""

    needs_velocity = True

    @classmethod
    def gain_checks(cls, order: int, bandwidth: float | None) -> tuple:
        """None of the constructor's refusals depends on the gains' values."""
        return ()

    def _rates(self, y, measured, jets):
        return measured


class BackwardDifferenceController(LinearizingController):
    """Exact linearization with backward differences of the sampled angle.

    ``ŷ^(i) = ∇^i y_k / h^i``, ``∇ y_k = y_k − y_k−1``: the velocity is ``(y_k − y_k−1)/h``.
    A derivative whose difference needs more samples than have been taken is zero
    (the first sample takes zero velocity).
    """

    @classmethod
    def gain_checks(cls, order: int, bandwidth: float | None) -> tuple:
        """None of the constructor's refusals depends on the gains' values."""
        return ()

    def _reset(self) -> None:
        super()._reset()
        self._history: list[float] = []

    def _rates(self, y, measured, jets):
        history = [y, *self._history][:self.order]
        self._history = history
        h = self.sample_period
        rates = []
        differences = history
        for i in range(1, self.order):
            if len(differences) < 2:
                rates.append(0.0)
                continue
            differences = [a - b for a, b in zip(differences[:-1], differences[1:], strict=True)]
            rates.append(differences[0] / h**i)
        return rates
