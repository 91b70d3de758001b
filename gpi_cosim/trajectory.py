"""Reference trajectories: the paper's smooth step (2.14).

The smooth step (paper eq. 2.14, corrected in NOTES.md) is

    φ(s) = s⁵ (252 − 1050 s + 1800 s² − 1575 s³ + 700 s⁴ − 126 s⁵),

with s = (t − t1)/(t2 − t1) clipped to [0, 1]. Its derivative factors as
φ'(s) = 1260 s⁴ (1 − s)⁵, so the first four derivatives vanish at both ends: the step is
C⁴ (:data:`SMOOTH_STEP_SMOOTHNESS`), and serves plants of order n ≤ 4, whose controllers
need y*, …, y*^(n). Its fifth derivative jumps at both ends.

The step is plain arithmetic on its arguments (:mod:`gpi_cosim.codegen`): the loop
evaluates it on a NumPy time grid, and an exported controller FMU runs the same
operations, traced into C.

Imports: codegen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpi_cosim.codegen import clip, power, select
from gpi_cosim.codegen.expr import traced

#: Coefficients of φ(s), lowest power first.
SMOOTH_STEP_COEFFICIENTS = (0, 0, 0, 0, 0, 252, -1050, 1800, -1575, 700, -126)

#: The highest derivative of the smooth step that is continuous.
SMOOTH_STEP_SMOOTHNESS = 4


def smooth_step(t, t_start: float, t_end: float, order: int = 2):
    """The paper's smooth step φ and its time derivatives.

    Parameters
    ----------
    t : float or array_like
        Time [s].
    t_start, t_end : float
        Start t1 and end t2 of the transition [s], t_end > t_start.
    order : int
        The highest time derivative returned (0, 1, 2, …).

    Returns
    -------
    tuple of ndarray
        φ [-], dφ/dt [1/s], …, d^order φ/dt^order [1/s^order] at ``t``; derivatives
        above the second are zero outside (t1, t2).

    Examples
    --------
    >>> [float(v) for v in smooth_step(1.0, 0.0, 2.0)]
    [0.623046875, 1.23046875, -1.23046875]
    """
    duration = t_end - t_start
    if not traced(t, t_start, t_end):
        t = np.asarray(t, dtype=float)
    s = clip((t - t_start) / duration, 0.0, 1.0)
    # Integer powers by products (codegen.power): the C library's pow differs from a
    # product in the last bit for some doubles, and NumPy's SIMD pow from both.
    s2, rest = s * s, 1 - s
    s3, s4, rest2 = s2 * s, s2 * s2, rest * rest
    rest4 = rest2 * rest2
    phi = s4 * s * (252 + s * (-1050 + s * (1800 + s * (-1575 + s * (700 - 126 * s)))))
    dphi = 1260 * s4 * (rest4 * rest) / duration
    ddphi = 1260 * s3 * rest4 * (4 - 9 * s) / power(duration, 2)
    values = [phi, dphi, ddphi][:order + 1]
    for j in range(3, order + 1):
        # d^j φ/ds^j by Horner's rule, lowest power first (as numpy.polynomial's polyval)
        coefficients = _derivative_coefficients(j)
        derivative = coefficients[-1]
        for c in reversed(coefficients[:-1]):
            derivative = c + derivative * s
        inside = select(s > 0.0, select(s < 1.0, derivative, 0.0), 0.0)
        values.append(inside / power(duration, j))
    return tuple(values)


def _derivative_coefficients(j: int) -> list[float]:
    """The coefficients of d^j φ/ds^j, lowest power first."""
    from numpy.polynomial import polynomial

    return [float(c) for c in
            polynomial.polyder(np.asarray(SMOOTH_STEP_COEFFICIENTS, dtype=float), j)]


@dataclass(frozen=True)
class SmoothStep:
    """A maneuver from ``initial`` to ``final`` [rad] along the smooth step.

    Parameters
    ----------
    initial, final : float
        Angle before ``t_start`` and after ``t_end`` [rad].
    t_start, t_end : float
        The transition interval [s].
    """

    initial: float
    final: float
    t_start: float
    t_end: float

    #: Continuous derivatives: a plant of order n needs n.
    smoothness = SMOOTH_STEP_SMOOTHNESS

    def evaluate(self, t, order: int = 2):
        """Reference and its derivatives ``(y*, y*', …, y*^(order))`` [rad, rad/s, …]."""
        phi, *rates = smooth_step(t, self.t_start, self.t_end, order)
        span = self.final - self.initial
        return (self.initial + span * phi, *(span * rate for rate in rates))
