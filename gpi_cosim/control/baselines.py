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

from gpi_cosim.control.linearizing import LinearizingController, _as_list


class MeasuredVelocityController(LinearizingController):
    """Exact linearization with the plant's measured derivatives (the ideal baseline)."""

    needs_velocity = True

    @classmethod
    def gain_checks(cls, order: int, bandwidth: float | None) -> tuple:
        """None of the constructor's refusals depends on the gains' values."""
        return ()

    def derivative_estimates(self, memory, inputs, phase):
        return list(inputs.measured)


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

    @property
    def phases(self) -> int:
        """Samples 0 … n − 2 have fewer than n angles to difference; then every sample."""
        return max(self.order, 2)

    def estimator_layout(self) -> list[tuple[str, int]]:
        """The last n angles ``history``, newest first."""
        return [("history", self.order)]

    def derivative_estimates(self, memory, inputs, phase):
        n, h = self.order, self.sample_period
        kept = min(phase, n - 1)  # angles of earlier samples, up to n − 1
        history = [inputs.y, *_as_list(memory.history)[:kept]]
        memory.history = history + [0.0] * (n - len(history))
        rates, differences = [], history
        for i in range(1, n):
            if len(differences) < 2:
                rates.append(0.0)
                continue
            differences = [a - b for a, b in zip(differences[:-1], differences[1:], strict=True)]
            rates.append(differences[0] / h**i)
        return rates
