"""The model-free chain of integrators ``y^(n) = b u``, for the GPI observer (ADRC).

Imports: models.traced.
"""

from __future__ import annotations

from dataclasses import dataclass

from gpi_cosim.models.base import ParameterError
from gpi_cosim.models.traced import TracedModel, finite


@dataclass(frozen=True)
class Chain(TracedModel):
    """A chain of n integrators ``y^(n) = b u`` (+ the total disturbance): every φ_k = 0.

    It knows only the relative degree n and the high-frequency gain b of the plant, so
    it suits any plant with a well-defined relative degree; with ``controller.kind =
    "gpi_observer"`` the observer estimates everything else (the total disturbance),
    which is the model-free GPI observer, or active disturbance rejection (ADRC).

    Parameters
    ----------
    order : int
        n, the relative degree of the output with respect to the input.
    b : float
        The high-frequency gain [output unit/s^n per input unit]: rad/s^n or m/s^n per
        N·m, V or N; any sign, not 0.
    input_quantity : str
        What the input u is: a torque (N·m), a voltage (V) or a force (N).
    output_quantity : str
        What the output y is: an angle (rad) or a position (m).
    natural_frequency : float
        ω0, the time scale of normalized-time gains [rad/s].
    """

    order: int
    b: float
    input_quantity: str = "torque"
    output_quantity: str = "angle"
    natural_frequency: float = 1.0

    def check(self) -> None:
        """order >= 1, ω0 finite and > 0."""
        if isinstance(self.order, bool) or not isinstance(self.order, int) or self.order < 1:
            raise ParameterError("order", f"must be an integer >= 1, got {self.order!r}")
        frequency = finite("natural_frequency", self.natural_frequency)
        if frequency <= 0:
            raise ParameterError("natural_frequency", f"must be > 0, got {frequency}")
        object.__setattr__(self, "natural_frequency", frequency)

    def jets(self, y):
        """Every φ_k and its derivatives: zero."""
        return tuple((0.0,) * (k + 1) for k in range(self.order))
