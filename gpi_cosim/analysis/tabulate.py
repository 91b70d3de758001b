"""a(y) of a plant of relative degree 2, sampled at Chebyshev points from its derivatives.

The ``tabulated`` nominal model is ``y'' = a(y) − c y' + b u``, a(y) the Chebyshev
interpolant through samples on [y_0, y_last] (:class:`gpi_cosim.models.tabulated`'s fit).
Here a(y) = y'' at rest: the output's state at y, every other state at its operating-point
value (the velocity 0), the input at its start. y'' = ∇f_y · f is the derivative of the
output's state derivative along the flow, by a central difference along f (exact to rounding
when f_y is linear, as ``der(position) = velocity`` is).

The samples are the Chebyshev points of the second kind (the ends included), doubled
(9, 17, 33, … nested, so each sample is taken once) until the interpolant of the coarser
set predicts the new samples within :data:`TOLERANCE` relative to max |a|.

Owns :func:`chebyshev_points`, :func:`sample_a`, :class:`Table` and :data:`TOLERANCE`.

Imports: errors, analysis.rhs (through the caller's view).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpi_cosim.errors import FmuError

#: The interpolant's accuracy the sampling aims at, relative to max |a| over the range.
TOLERANCE = 1e-10
#: The most sample points (the doubling stops there, and says so).
MAX_POINTS = 513


@dataclass(frozen=True)
class Table:
    """The samples of a(y).

    Attributes
    ----------
    y : numpy.ndarray
        Sample points [rad or m], increasing, the ends of the range included.
    a : numpy.ndarray
        a(y) [rad/s² or m/s²].
    accuracy : float
        The largest difference, relative to max |a|, between the previous (coarser)
        interpolant and the last samples: the interpolant's accuracy, conservatively.
    converged : bool
        Whether ``accuracy`` reached :data:`TOLERANCE` within :data:`MAX_POINTS`.
    """

    y: np.ndarray
    a: np.ndarray
    accuracy: float
    converged: bool


def chebyshev_points(low: float, high: float, count: int) -> np.ndarray:
    """``count`` Chebyshev points of the second kind on [low, high], increasing.

    Examples
    --------
    >>> chebyshev_points(-1.0, 1.0, 3).tolist()
    [-1.0, 0.0, 1.0]
    """
    k = np.arange(count)
    points = 0.5 * (low + high) - 0.5 * (high - low) * np.cos(np.pi * k / (count - 1))
    points[0], points[-1] = low, high
    if count % 2:
        points[count // 2] = 0.5 * (low + high)
    return points


def _interpolant(y: np.ndarray, a: np.ndarray):
    """The Chebyshev interpolant through the samples, as the tabulated model fits it."""
    return np.polynomial.Chebyshev.fit(y, a, len(y) - 1, domain=[y[0], y[-1]])


def sample_a(evaluate, low: float, high: float) -> Table:
    """Sample a(y) = ``evaluate(y)`` on [low, high] until its interpolant is accurate.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(y) -> a(y)`` [rad/s² or m/s²], y in rad or m.
    low, high : float
        The range [rad or m], low < high.

    Returns
    -------
    Table
    """
    count = 9
    y = chebyshev_points(low, high, count)
    a = np.array([evaluate(v) for v in y])
    while True:
        finer = chebyshev_points(low, high, 2 * count - 1)
        new = finer[1::2]
        values = np.array([evaluate(v) for v in new])
        scale = max(np.max(np.abs(a)), np.max(np.abs(values)), 1e-300)
        accuracy = float(np.max(np.abs(_interpolant(y, a)(new) - values)) / scale)
        merged = np.empty(len(finer))
        merged[0::2], merged[1::2] = a, values
        y, a, count = finer, merged, len(finer)
        if accuracy <= TOLERANCE or count >= MAX_POINTS:
            return Table(y=y, a=a, accuracy=accuracy, converged=accuracy <= TOLERANCE)


def acceleration_at_rest(rhs, x_rest: np.ndarray, u0: float, index: int,
                         factor: float, offset: float):
    """``evaluate(y) -> y''`` at rest for :func:`sample_a`, in the loop's units.

    Parameters
    ----------
    rhs : FmuRhs or SystemRhs
        The started plant's right-hand side.
    x_rest : numpy.ndarray
        The other states' values (the FMU's units).
    u0 : float
        The input's start (the FMU's unit).
    index : int
        The output's state.
    factor, offset : float
        The output's conversion to SI (``SI = factor · value + offset``).
    """
    def evaluate(y: float) -> float:
        x = x_rest.copy()
        x[index] = (y - offset) / factor
        flow = _derivatives(rhs, x, u0)
        size = float(np.max(np.abs(flow)))
        if size == 0.0:
            return 0.0
        step = 1e-5 * max(float(np.max(np.abs(x))), 1.0) / size
        ahead = _derivatives(rhs, x + step * flow, u0)[index]
        behind = _derivatives(rhs, x - step * flow, u0)[index]
        return factor * (ahead - behind) / (2.0 * step)
    return evaluate


def _derivatives(rhs, x, u0) -> np.ndarray:
    try:
        rhs.set_input(u0)
        rhs.set_states(x)
        return rhs.derivatives()
    except FmuError as error:
        values = ", ".join(f"{name} = {value:.6g}" for name, value
                           in zip(rhs.states_names, x, strict=True))
        raise FmuError(f"its derivatives fail while sampling a(y) ({values}): "
                       f"{error.problem}", source=rhs.label,
                       fix="narrow the range (--range LOW:HIGH) to where the model is "
                       "defined") from None
