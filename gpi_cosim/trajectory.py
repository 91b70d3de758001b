"""Reference trajectories: the paper's smooth step (2.14).

The smooth step (paper eq. 2.14, corrected in NOTES.md) is

    φ(s) = s⁵ (252 − 1050 s + 1800 s² − 1575 s³ + 700 s⁴ − 126 s⁵),

with s = (t − t1)/(t2 − t1) clipped to [0, 1]. Its derivative factors as
φ'(s) = 1260 s⁴ (1 − s)⁵, so the first four derivatives vanish at both ends: the step is
C⁴ (:data:`SMOOTH_STEP_SMOOTHNESS`), and serves plants of order n ≤ 4, whose controllers
need y*, …, y*^(n). Its fifth derivative jumps at both ends.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    s = np.clip((np.asarray(t, dtype=float) - t_start) / duration, 0.0, 1.0)
    # Integer powers by products, not NumPy's power: its SIMD pow differs from the C
    # library's in the last bit on some CPUs, and the exported controller FMU
    # (fmus/controller/gpi_controller.c) must compute the same bits in C.
    s2, rest = s * s, 1 - s
    s3, s4, rest2 = s2 * s, s2 * s2, rest * rest
    rest4 = rest2 * rest2
    phi = s4 * s * (252 + s * (-1050 + s * (1800 + s * (-1575 + s * (700 - 126 * s)))))
    dphi = 1260 * s4 * (rest4 * rest) / duration
    ddphi = 1260 * s3 * rest4 * (4 - 9 * s) / duration**2
    values = [phi, dphi, ddphi][:order + 1]
    if order > 2:
        from numpy.polynomial import polynomial

        inside = (s > 0.0) & (s < 1.0)
        coefficients = np.asarray(SMOOTH_STEP_COEFFICIENTS, dtype=float)
        for j in range(3, order + 1):
            derivative = polynomial.polyval(s, polynomial.polyder(coefficients, j))
            values.append(np.where(inside, derivative, 0.0) / duration**j)
    return tuple(values)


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
