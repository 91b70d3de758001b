"""Stability margins of a sampled loop transfer, from its exact frequency response.

``L(z) = C (z I − A)⁻¹ B + D`` is evaluated by python-control (``frequency_response``
of the discrete state-space, exact at each point) on the unit circle, ``z = e^{jωh}``
for ω up to the Nyquist frequency π/h, on a dense logarithmic grid
(:data:`GRID_POINTS` points over :data:`GRID_DECADES` decades); each crossing the grid
brackets is then refined by Brent's method (scipy) to round-off:

- a **gain crossover** is where ``|L| = 1``; the phase margin there is the phase change
  (lag or lead) that puts L on −1, and the lag alone, which a delay τ adds as ω τ, gives
  the delay margin ``τ = lag / ω``;
- a **phase crossover** is where L is real and negative; ``1 / |L|`` there is a gain
  margin, an upper one (> 1) or, around an unstable or integrating plant, a lower one.
  The Nyquist frequency itself is one when ``L(−1) < 0`` (a gain that large puts a
  closed-loop pole at z = −1).

python-control's own ``stability_margins`` is not used: on these loops (poles on the
unit circle, orders up to a dozen) its polynomial method warns of inaccuracy and its
fallback, on a frequency grid of its own, misses crossovers and reports spurious ones
(the single link's observer loop at h = 10 ms: three gain crossovers where there is
one, and a delay margin of 1.1 samples for a loop that tolerates 3).

Imports: nothing of gpi_cosim (numpy, scipy, python-control).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

#: The frequency grid: this many points, log-spaced over this many decades below π/h.
GRID_POINTS, GRID_DECADES = 20000, 7


@dataclass(frozen=True)
class Margins:
    """The margins of one loop transfer (see the module).

    Attributes
    ----------
    gain_margin, phase_crossover : float
        The smallest upper gain margin (> 1; inf if none) and its ω [rad/s].
    lower_gain_margin, lower_phase_crossover : float
        The largest lower gain margin (< 1; 0.0 if none) and its ω [rad/s].
    phase_margin, gain_crossover : float
        The smallest phase margin [deg] over the gain crossovers (inf if none) and its ω.
    delay_margin : float
        The smallest delay [s] that puts L on −1 (inf without a gain crossover).
    gain_crossovers : tuple of float
        Every gain crossover ω [rad/s].
    """

    gain_margin: float
    phase_crossover: float
    lower_gain_margin: float
    lower_phase_crossover: float
    phase_margin: float
    gain_crossover: float
    delay_margin: float
    gain_crossovers: tuple[float, ...]


def frequency_response(system: tuple, h: float, omega: np.ndarray) -> np.ndarray:
    """``L(e^{jωh})`` of ``(A, B, C, D)`` (one input, one output) at each ω [rad/s], by
    python-control."""
    import control

    response = control.frequency_response(control.ss(*system, dt=h), np.atleast_1d(omega))
    return np.asarray(response.complex).reshape(-1)


def _brackets(values: np.ndarray) -> np.ndarray:
    """Indices i where ``values`` changes sign between i and i + 1."""
    signs = np.sign(values)
    return np.nonzero(signs[:-1] * signs[1:] < 0)[0]


def margins(system: tuple, h: float) -> Margins:
    """The margins of ``L(z)`` for ``(A, B, C, D)`` at sample period h [s] (see the module)."""
    nyquist = math.pi / h
    omega = np.logspace(math.log10(nyquist) - GRID_DECADES, math.log10(nyquist), GRID_POINTS)
    omega[-1] = nyquist * (1.0 - 1e-12)  # L is real at π/h itself: keep its sign defined

    def response(w: float) -> complex:
        return complex(frequency_response(system, h, np.array([w]))[0])

    values = frequency_response(system, h, omega)
    gains = []
    with np.errstate(divide="ignore"):  # |L| = 0 (a loop the saturation opens): no crossing
        logs = np.log(np.abs(values))
    for i in _brackets(logs):
        w = brentq(lambda x: math.log(abs(response(x))), omega[i], omega[i + 1], xtol=1e-14,
                   rtol=1e-13)
        lag = (math.degrees(np.angle(response(w))) + 180.0) % 360.0  # to reach −1
        gains.append((w, min(lag, 360.0 - lag), math.radians(lag) / w))
    upper, lower = [], []
    for i in _brackets(values.imag):
        if values.real[i] >= 0.0 and values.real[i + 1] >= 0.0:
            continue
        w = brentq(lambda x: response(x).imag, omega[i], omega[i + 1], xtol=1e-14, rtol=1e-13)
        point = response(w)
        # a true crossing, not Im L jumping through infinity at a pole on the circle
        if point.real < 0.0 and abs(point.imag) <= 1e-6 * abs(point):
            factor = 1.0 / abs(point)
            (upper if factor > 1.0 else lower).append((factor, w))
    end = response(nyquist)
    if end.real < 0.0 and abs(end.imag) <= 1e-9 * abs(end):  # L(−1), real for a real loop
        factor = 1.0 / abs(end)
        (upper if factor > 1.0 else lower).append((factor, nyquist))
    gain, crossing = min(upper, default=(math.inf, math.nan))
    lower_gain, lower_crossing = max(lower, default=(0.0, math.nan))
    phase, gain_crossing = min(((p, w) for w, p, _ in gains), default=(math.inf, math.nan))
    return Margins(gain, crossing, lower_gain, lower_crossing, phase, gain_crossing,
                   min((tau for _, _, tau in gains), default=math.inf),
                   tuple(w for w, _, _ in gains))
