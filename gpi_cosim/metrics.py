"""Performance metrics of a closed-loop trace: pure functions of arrays.

Every function takes the time grid ``t`` [s] and a signal on it, and integrates by
the trapezoid rule, so each can be checked by hand on an analytic trace such as
``e(t) = exp(-t)``.
"""

from __future__ import annotations

import numpy as np

#: The metric keys of :attr:`SimulationResult.metrics`, besides ``status``.
METRIC_KEYS = ("iae", "ise", "itae", "max_abs_error", "final_abs_error", "peak_abs_control",
               "rms_control")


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
