"""The linear model ``y^(n) = a_0 (y − y0) + Σ_{k≥1} a_k y^(k) + b (u − u0)``, from a
linearization without zeros about the operating point (y0, u0).

Imports: models.traced.
"""

from __future__ import annotations

from dataclasses import dataclass

from gpi_cosim.models.base import ParameterError
from gpi_cosim.models.traced import TracedModel, coefficients, finite


@dataclass(frozen=True)
class Linear(TracedModel):
    """A linear plant about an operating point (y0, u0):
    ``y^(n) = a_0 (y − y0) + a_1 y' + … + a_{n−1} y^(n−1) + b (u − u0)``, so
    φ_0 = a_0 (y − y0) − b u0 and φ_k = a_k y for k ≥ 1.

    The transfer function from u to y is ``b / (s^n − a_{n−1} s^{n−1} − … − a_0)``; a
    plant whose linearization has no finite zeros is of this form, seen from its output
    (``gpi-cosim identify`` proposes it, about the operating point it linearized at: at
    rest at y0 with the input u0, an equilibrium of the plant when y^(n) is 0 there).
    n is the number of a_k.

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
        ω0, the time scale of normalized-time gains [rad/s]; by default |a_0|^(1/n) (the
        geometric mean of the open-loop poles' magnitudes) if a_0 ≠ 0, else 1.
    y0 : float
        The output at the operating point [rad or m]; 0 by default.
    u0 : float
        The input that holds the plant at rest there [input unit] (N·m, V or N); 0 by
        default.
    """

    a: tuple[float, ...]
    b: float
    input_quantity: str = "torque"
    output_quantity: str = "angle"
    natural_frequency: float | None = None
    y0: float = 0.0
    u0: float = 0.0

    signed_parameters = ("a", "b", "y0", "u0")

    def check(self) -> None:
        """At least one a_k, all finite; y0 and u0 finite; ω0 finite and > 0
        (|a_0|^(1/n) or 1 if not given)."""
        a = coefficients("a", self.a)
        if not a:
            raise ParameterError("a", "must list a_0 … a_{n-1}, at least one (n >= 1)")
        object.__setattr__(self, "a", a)
        for key in ("y0", "u0"):
            object.__setattr__(self, key, finite(key, getattr(self, key)))
        if self.natural_frequency is None:
            frequency = abs(a[0]) ** (1.0 / len(a)) if a[0] != 0.0 else 1.0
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
        """φ_0 = a_0 (y − y0) − b u0 and its derivative a_0; φ_k = a_k y and a_k (k ≥ 1);
        higher derivatives 0."""
        a_0 = self.a[0]
        value = a_0 * (y - self.y0) if self.y0 else a_0 * y
        if self.u0:
            value = value - self.b * self.u0
        return ((value,), *((a_k * y, a_k) + (0.0,) * (k - 1)
                            for k, a_k in enumerate(self.a) if k))
