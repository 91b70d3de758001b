"""Reference trajectories: the paper's smooth step and flatness-based nominals.

The smooth step (paper eq. 2.14, corrected in NOTES.md) is

    φ(s) = s⁵ (252 − 1050 s + 1800 s² − 1575 s³ + 700 s⁴ − 126 s⁵),

with s = (t − t1)/(t2 − t1) clipped to [0, 1]. Its derivative factors as
φ'(s) = 1260 s⁴ (1 − s)⁵, so the first four derivatives vanish at both ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_simpson

from .models import InertiaWheelPendulum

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


def wheel_nominal(reference: SmoothStep, model: InertiaWheelPendulum, t,
                  wheel_angle_start: float = 0.0, refine: int = 8):
    """Flatness-based nominal wheel motion for a pendulum maneuver (paper 3.5–3.7).

    The flat output F = q1 + ε q2 obeys F'' = ω0² sin q1 in physical time. With the
    wheel at rest before the maneuver, F' = 0 there and F is constant, so
    q2* = (F* − q1*)/ε and the wheel speed is ω2* = (F*' − q1*')/ε. The paper takes
    F*(t1) = 0, i.e. q2*(t1) = −π/ε; here the constant is chosen so that q2* starts at
    ``wheel_angle_start``, the plant's own initial wheel angle, to compare with it. The
    double integral is taken by Simpson quadrature on ``t`` refined ``refine`` times.

    Parameters
    ----------
    reference : SmoothStep
        The pendulum-angle maneuver q1*(t).
    model : InertiaWheelPendulum
        Nominal pendulum parameters (ε, ω0).
    t : array_like
        Increasing time grid [s] starting at or before ``reference.t_start``.
    wheel_angle_start : float
        q2*(t[0]) [rad].
    refine : int
        Quadrature points per grid interval.

    Returns
    -------
    dict of ndarray
        ``flat_output`` F* [rad], ``wheel_angle_nominal`` q2* [rad] and
        ``wheel_speed_nominal`` ω2* [rad/s] on ``t``.
    """
    t = np.asarray(t, dtype=float)
    fine = np.linspace(t[0], t[-1], (len(t) - 1) * refine + 1)
    q1, dq1, _ = reference.evaluate(fine)
    ddf = model.natural_frequency**2 * np.sin(q1) * (fine >= reference.t_start)
    eps = model.epsilon
    df = cumulative_simpson(ddf, x=fine, initial=0.0)
    flat = q1[0] + eps * wheel_angle_start + cumulative_simpson(df, x=fine, initial=0.0)
    pick = slice(None, None, refine)
    return {
        "flat_output": flat[pick],
        "wheel_angle_nominal": (flat - q1)[pick] / eps,
        "wheel_speed_nominal": (df - dq1)[pick] / eps,
    }
