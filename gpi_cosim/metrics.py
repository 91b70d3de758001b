"""Performance metrics of a closed-loop trace: pure functions of arrays.

Every function takes the time grid ``t`` [s] and a signal on it, and integrates by
the trapezoid rule, so each can be checked by hand on an analytic trace such as
``e(t) = exp(-t)``.
"""

from __future__ import annotations

import numpy as np

#: The units of the metrics of :attr:`SimulationResult.metrics`, besides ``status``.
METRIC_UNITS = {"iae": "rad·s", "ise": "rad²·s", "itae": "rad·s²", "max_abs_error": "rad",
                "final_abs_error": "rad", "peak_abs_control": "N·m", "rms_control": "N·m"}
#: The metric keys, in order.
METRIC_KEYS = tuple(METRIC_UNITS)


def iae(t, e) -> float:
    """Integral of the absolute error, ∫|e| dt [rad·s]."""
    return float(np.trapezoid(np.abs(e), t))


def ise(t, e) -> float:
    """Integral of the squared error, ∫e² dt [rad²·s]."""
    return float(np.trapezoid(np.square(e), t))


def itae(t, e) -> float:
    """Time-weighted absolute error, ∫(t − t0)|e| dt [rad·s²], t0 the first time."""
    t = np.asarray(t, dtype=float)
    return float(np.trapezoid((t - t[0]) * np.abs(e), t))


def max_abs_error(e) -> float:
    """max |e| [rad]."""
    return float(np.max(np.abs(e)))


def final_abs_error(e) -> float:
    """|e| at the last sample [rad]."""
    return float(abs(np.asarray(e)[-1]))


def peak_abs_control(u) -> float:
    """max |u| [N·m]."""
    return float(np.max(np.abs(u)))


def rms_control(t, u) -> float:
    """Root mean square torque over the run, sqrt(∫u² dt / T) [N·m]."""
    t = np.asarray(t, dtype=float)
    return float(np.sqrt(np.trapezoid(np.square(u), t) / (t[-1] - t[0])))


def settling_time(t, e, band: float, after: float | None = None) -> float:
    """Time from ``after`` until |e| enters ``band`` for good [s].

    This is the recovery time after an event (a parameter jump at ``after``). The
    crossing is interpolated linearly between samples.

    Parameters
    ----------
    t, e : array_like
        Time [s] and error [rad].
    band : float
        Half-width of the tolerance band [rad].
    after : float, optional
        Start of the interval [s]; the first time by default.

    Returns
    -------
    float
        0 if |e| stays in the band from ``after`` on; ``inf`` if it is outside at the end.
    """
    t = np.asarray(t, dtype=float)
    e = np.abs(np.asarray(e, dtype=float))
    start = t[0] if after is None else after
    inside = t >= start
    t, e = t[inside], e[inside]
    if e[-1] > band:
        return float("inf")
    outside = np.nonzero(e > band)[0]
    if len(outside) == 0:
        return 0.0
    i = outside[-1]
    crossing = t[i] + (e[i] - band) / (e[i] - e[i + 1]) * (t[i + 1] - t[i])
    return float(crossing - start)


def time_in_saturation(t, u, limits: tuple[float, float]) -> float:
    """Time the held torque sits at a limit [s] (each sample holds until the next).

    Parameters
    ----------
    t : array_like
        Time [s].
    u : array_like
        Applied torque [N·m], held from each time to the next.
    limits : tuple of float
        (low, high) [N·m].
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)[:-1]
    at_limit = (u <= limits[0]) | (u >= limits[1])
    return float(np.sum(np.diff(t)[at_limit]))


def peak_abs(x) -> float:
    """max |x|, e.g. the peak wheel speed of the pendulum [rad/s]."""
    return float(np.max(np.abs(x)))


def trace_metrics(t, e, u) -> dict[str, float]:
    """All of :data:`METRIC_KEYS` for one trace.

    Parameters
    ----------
    t : array_like
        Time [s].
    e : array_like
        Tracking error [rad].
    u : array_like
        Applied torque [N·m].
    """
    return {
        "iae": iae(t, e),
        "ise": ise(t, e),
        "itae": itae(t, e),
        "max_abs_error": max_abs_error(e),
        "final_abs_error": final_abs_error(e),
        "peak_abs_control": peak_abs_control(u),
        "rms_control": rms_control(t, u),
    }
