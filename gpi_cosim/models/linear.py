"""The linear model ``y^(n) = Σ_k a_k y^(k) + b u``, from a linearization without zeros.

Imports: models.traced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpi_cosim.models.base import ParameterError
from gpi_cosim.models.traced import TracedModel, coefficients, finite


@dataclass(frozen=True)
class Linear(TracedModel):
    """A linear plant ``y^(n) = a_0 y + a_1 y' + … + a_{n−1} y^(n−1) + b u``: φ_k = a_k y.

    The transfer function from u to y is ``b / (s^n − a_{n−1} s^{n−1} − … − a_0)``; a
    plant whose linearization has no finite zeros is of this form, seen from its output
    (``gpi-cosim identify`` proposes it). n is the number of a_k.

    Parameters
    ----------
    a : list of float
        a_0 … a_{n−1}, the coefficient of y^(k) [1/s^(n−k)]; at least one.
    b : float
        The high-frequency gain [output unit/s^n per input unit]: rad/s^n or m/s^n per
        N·m, V or N; any sign, not 0.
    input_quantity : str
        What the input u is: a torque (N·m), a voltage (V) or a force (N).
    output_quantity : str
        What the output y is: an angle (rad) or a position (m).
    natural_frequency : float
        ω0, the time scale of normalized-time gains [rad/s]; by default √|a_0| if
        a_0 ≠ 0, else 1.
    """

    a: tuple[float, ...]
    b: float
    input_quantity: str = "torque"
    output_quantity: str = "angle"
    natural_frequency: float | None = None

    signed_parameters = ("a", "b")

    def check(self) -> None:
        """At least one a_k, all finite; ω0 finite and > 0 (√|a_0| or 1 if not given)."""
        a = coefficients("a", self.a)
        if not a:
            raise ParameterError("a", "must list a_0 … a_{n-1}, at least one (n >= 1)")
        object.__setattr__(self, "a", a)
        if self.natural_frequency is None:
            frequency = math.sqrt(abs(a[0])) if a[0] != 0.0 else 1.0
        else:
            frequency = finite("natural_frequency", self.natural_frequency)
        if not frequency > 0:
            raise ParameterError("natural_frequency", f"must be > 0, got {frequency}")
        object.__setattr__(self, "natural_frequency", frequency)

    @property
    def order(self) -> int:
        """n, the number of a_k."""
        return len(self.a)

    def jets(self, y):
        """φ_k = a_k y: the value a_k y and the derivative a_k (higher ones 0)."""
        return tuple((a_k * y, a_k) + (0.0,) * (k - 1) if k else (a_k * y,)
                     for k, a_k in enumerate(self.a))
