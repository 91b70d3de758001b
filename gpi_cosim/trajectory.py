"""Reference trajectories: the paper's smooth step (2.14).

The smooth step (paper eq. 2.14, corrected in NOTES.md) is

    φ(s) = s⁵ (252 − 1050 s + 1800 s² − 1575 s³ + 700 s⁴ − 126 s⁵),

with s = (t − t1)/(t2 − t1) clipped to [0, 1]. Its derivative factors as
φ'(s) = 1260 s⁴ (1 − s)⁵, so the first four derivatives vanish at both ends.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Coefficients of φ(s), lowest power first.
SMOOTH_STEP_COEFFICIENTS = (0, 0, 0, 0, 0, 252, -1050, 1800, -1575, 700, -126)


def smooth_step(t, t_start: float, t_end: float):
    """The paper's smooth step φ and its time derivatives.

    Parameters
    ----------
    t : float or array_like
        Time [s].
    t_start, t_end : float
        Start t1 and end t2 of the transition [s], t_end > t_start.

    Returns
    -------
    phi, dphi, ddphi : ndarray
        φ [-], dφ/dt [1/s] and d²φ/dt² [1/s²] at ``t``.

    Examples
    --------
    >>> [float(v) for v in smooth_step(1.0, 0.0, 2.0)]
    [0.623046875, 1.23046875, -1.23046875]
    """
    duration = t_end - t_start
    s = np.clip((np.asarray(t, dtype=float) - t_start) / duration, 0.0, 1.0)
    phi = s**5 * (252 + s * (-1050 + s * (1800 + s * (-1575 + s * (700 - 126 * s)))))
    dphi = 1260 * s**4 * (1 - s) ** 5 / duration
    ddphi = 1260 * s**3 * (1 - s) ** 4 * (4 - 9 * s) / duration**2
    return phi, dphi, ddphi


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

    def evaluate(self, t):
        """Reference and its derivatives, ``(y*, y*', y*'')`` in rad, rad/s, rad/s²."""
        phi, dphi, ddphi = smooth_step(t, self.t_start, self.t_end)
        span = self.final - self.initial
        return self.initial + span * phi, span * dphi, span * ddphi
