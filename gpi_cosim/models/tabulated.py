"""The paper's second-order class with a tabulated a(y): ``y'' = a(y) − c y' + b u``.

a(y) is the Chebyshev interpolant through the table's samples on [y_0, y_last] (exact
interpolation, well conditioned at Chebyshev points, which ``gpi-cosim identify``
samples), evaluated by the Clenshaw recurrence written as plain arithmetic, so that the
Python loop and the exported controller's C compute it with one operation order
(:mod:`gpi_cosim.models.traced`). Outside the table the argument is clipped: a(y) holds
its end value and a'(y) is 0.

Imports: models.traced; numpy (the fit, once per model).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from gpi_cosim.codegen import clip, select
from gpi_cosim.models.base import ParameterError
from gpi_cosim.models.traced import TracedModel, coefficients, finite

#: The fewest samples a table may have.
MIN_SAMPLES = 3
#: The spacing of doubles at 1.
EPSILON = 2.0**-52


def clenshaw(series: Sequence[float], x: Any) -> Any:
    """``Σ_j series[j] T_j(x)`` by the Clenshaw recurrence, as plain arithmetic.

    ``b_j = c_j + 2x b_{j+1} − b_{j+2}`` from the last coefficient down to j = 1, then
    ``c_0 + x b_1 − b_2``: on floats, arrays or traced nodes alike, one operation order.

    Parameters
    ----------
    series : sequence of float
        The Chebyshev coefficients c_0 … c_N, at least one.
    x : float, ndarray or Node
        The argument, in [−1, 1] for a well-conditioned sum.

    Examples
    --------
    >>> clenshaw([0.0, 0.0, 1.0], 0.5)  # T_2(x) = 2x² − 1
    -0.5
    """
    if len(series) == 1:
        return series[0] + 0.0 * x
    two_x = 2.0 * x
    later, latest = 0.0, series[-1]
    for coefficient in series[-2:0:-1]:
        later, latest = latest, coefficient + two_x * latest - later
    return series[0] + x * latest - later


@dataclass(frozen=True)
class Tabulated(TracedModel):
    """``y'' = a(y) − c y' + b u`` with a(y) interpolated from samples: φ_0 = a(y), φ_1 = −c y.

    a(y) is the Chebyshev interpolant of degree len(y) − 1 through the samples
    ``(y[i], a[i])`` on [y[0], y[-1]], its argument clipped to that range (outside it
    a(y) is its end value, a'(y) is 0). It is smooth, so the law may use a'(y).

    Parameters
    ----------
    y : list of float
        The sample points [output unit: rad or m], strictly increasing, at least 3.
    a : list of float
        The value of a at each sample point [output unit/s²]: a_i = a(y_i).
    b : float
        The input gain [output unit/s² per input unit]: rad/s² or m/s² per N·m, V or N;
        any sign, not 0.
    c : float
        The viscous rate: y'' has the term −c y' [1/s]; 0 for none.
    input_quantity : str
        What the input u is: a torque (N·m), a voltage (V) or a force (N).
    output_quantity : str
        What the output y is: an angle (rad) or a position (m).
    natural_frequency : float
        ω0, the time scale of normalized-time gains [rad/s]; by default √(max |a'(y)|)
        over the sample points, or 1 if that is 0.
    """

    y: tuple[float, ...]
    a: tuple[float, ...]
    b: float
    c: float
    input_quantity: str = "torque"
    output_quantity: str = "angle"
    natural_frequency: float | None = None

    order = 2
    signed_parameters = ("y", "a", "b", "c")

    def check(self) -> None:
        """At least 3 finite samples, y strictly increasing, as many a as y; then the fit."""
        import numpy as np

        points, values = coefficients("y", self.y), coefficients("a", self.a)
        if len(points) < MIN_SAMPLES:
            raise ParameterError("y", f"must list at least {MIN_SAMPLES} sample points, got "
                                 f"{len(points)}")
        if len(values) != len(points):
            raise ParameterError("a", f"must list one value per sample point of y "
                                 f"({len(points)}), got {len(values)}")
        for i in range(1, len(points)):
            if not points[i] > points[i - 1]:
                raise ParameterError(f"y[{i}]", f"the sample points must be strictly "
                                     f"increasing: y[{i}] = {points[i]!r} follows "
                                     f"y[{i - 1}] = {points[i - 1]!r}")
        object.__setattr__(self, "y", points)
        object.__setattr__(self, "a", values)
        object.__setattr__(self, "c", finite("c", self.c))
        fit = np.polynomial.Chebyshev.fit(points, values, len(points) - 1,
                                          domain=[points[0], points[-1]])
        offset, scale = (float(v) for v in fit.mapparms())
        object.__setattr__(self, "_mapping", (offset, scale))
        object.__setattr__(self, "_series", tuple(float(v) for v in fit.coef))
        object.__setattr__(self, "_slope_series", tuple(float(v) for v in fit.deriv().coef))
        if self.natural_frequency is None:
            steepest = max(abs(self.slope_at(point)) for point in points)
            frequency = math.sqrt(steepest) if steepest > self._slope_noise() else 1.0
        else:
            frequency = finite("natural_frequency", self.natural_frequency)
        if not frequency > 0:
            raise ParameterError("natural_frequency", f"must be > 0, got {frequency}")
        object.__setattr__(self, "natural_frequency", frequency)

    def _slope_noise(self) -> float:
        """The round-off of a'(y) [1/s²]: the derivative of a degree-N Chebyshev sum
        amplifies the values' rounding by up to N² per half-span; a steepest slope below
        it is a flat table's (ω0 is then 1, not √ of rounding noise)."""
        half_span = (self.y[-1] - self.y[0]) / 2
        return 16 * len(self.y) ** 2 * EPSILON * max(abs(v) for v in self.a) / half_span

    def _argument(self, y: Any) -> Any:
        """y clipped to the table, mapped onto [−1, 1]."""
        offset, scale = self._mapping
        return offset + scale * clip(y, self.y[0], self.y[-1])

    def a_at(self, y: Any) -> Any:
        """a(y) [output unit/s²], y a float, an array or a traced node [rad or m]."""
        return clenshaw(self._series, self._argument(y))

    def slope_at(self, y: Any) -> Any:
        """a'(y) [1/s²]: the interpolant's derivative inside the table, 0 outside it."""
        slope = clenshaw(self._slope_series, self._argument(y))
        return select(y < self.y[0], 0.0, select(y > self.y[-1], 0.0, slope))

    def jets(self, y):
        """``((a(y),), (−c y, −c))``."""
        minus_c = -self.c
        return ((self.a_at(y),), (minus_c * y, minus_c))
