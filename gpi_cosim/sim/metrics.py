"""Performance metrics of a closed-loop trace: pure functions of arrays, and their registry.

Every function takes the time grid ``t`` [s] and a signal on it, and integrates by
the trapezoid rule, so each can be checked by hand on an analytic trace such as
``e(t) = exp(-t)``. :data:`METRICS` is the only list of the metrics every run reports
(:attr:`SimulationResult.metrics`, the sweep's table, the report): a new one is its
function plus one line there.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Stands for the input's unit (N·m, V or N) in a :attr:`Metric.unit`.
INPUT = "{input}"
#: Stands for the output's unit (rad, or m for a position) in a :attr:`Metric.unit`.
OUTPUT = "{output}"


@dataclass(frozen=True)
class Metric:
    """One reported metric of a trace.

    Attributes
    ----------
    function : callable
        ``function(*signals) -> float``, on the trace's columns named by ``signals``; one
        that takes ``"time"`` integrates over it and also takes the steps ``dt=diff(t)``
        [s] by keyword (:func:`trace_metrics` computes them once for all).
    signals : tuple of str
        Its arguments, among ``"time"`` [s], ``"error"`` (in the output's SI unit: rad,
        or m) and ``"control"`` (the input, in its SI unit: N·m, V or N).
    unit : str
        The unit of its value, e.g. ``"{output}·s"``; :data:`INPUT` and :data:`OUTPUT`
        stand for the input's and the output's units (:func:`metric_unit`).
    label : str
        Its short name in figures and tables, e.g. ``"max |e|"``.
    """

    function: Callable[..., float]
    signals: tuple[str, ...]
    unit: str
    label: str


def trapezoid(y, t, dt=None) -> float:
    """∫y dt by the trapezoid rule on the grid ``t`` [s], with the arithmetic of
    ``np.trapezoid`` (the same bits); ``dt = diff(t)`` if the caller has it already."""
    y = np.asarray(y, dtype=float)
    dt = np.diff(np.asarray(t, dtype=float)) if dt is None else dt
    return float((dt * (y[1:] + y[:-1]) / 2.0).sum())


def iae(t, e, *, dt=None) -> float:
    """Integral of the absolute error, ∫|e| dt [rad·s]."""
    return trapezoid(np.abs(e), t, dt)


def ise(t, e, *, dt=None) -> float:
    """Integral of the squared error, ∫e² dt [rad²·s]."""
    return trapezoid(np.square(e), t, dt)


def itae(t, e, *, dt=None) -> float:
    """Time-weighted absolute error, ∫(t − t0)|e| dt [rad·s²], t0 the first time."""
    t = np.asarray(t, dtype=float)
    return trapezoid((t - t[0]) * np.abs(e), t, dt)


def max_abs_error(e) -> float:
    """max |e| [rad]."""
    return float(np.abs(e).max())


def final_abs_error(e) -> float:
    """|e| at the last sample [rad]."""
    return float(abs(np.asarray(e)[-1]))


def peak_abs_control(u) -> float:
    """max |u|, in the input's unit [N·m, V or N]."""
    return float(np.abs(u).max())


def rms_control(t, u, *, dt=None) -> float:
    """Root mean square input over the run, sqrt(∫u² dt / (T − t0)) [N·m, V or N]; over a
    single instant (a run that diverged at its first sample), |u| there."""
    t = np.asarray(t, dtype=float)
    if t[-1] == t[0]:
        return float(np.abs(np.asarray(u, dtype=float)[-1]))
    return float(np.sqrt(trapezoid(np.square(u), t, dt) / (t[-1] - t[0])))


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
    """Time the held input sits at a limit [s] (each sample holds until the next).

    Parameters
    ----------
    t : array_like
        Time [s].
    u : array_like
        Applied input [N·m, V or N], held from each time to the next.
    limits : tuple of float
        (low, high), in the input's unit.
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)[:-1]
    at_limit = (u <= limits[0]) | (u >= limits[1])
    return float(np.sum(np.diff(t)[at_limit]))


def peak_abs(x) -> float:
    """max |x|, e.g. the peak wheel speed of the pendulum [rad/s]."""
    return float(np.max(np.abs(x)))


#: The metrics of :attr:`SimulationResult.metrics` (besides ``status``), in order.
METRICS: dict[str, Metric] = {
    "iae": Metric(iae, ("time", "error"), f"{OUTPUT}·s", "IAE"),
    "ise": Metric(ise, ("time", "error"), f"{OUTPUT}²·s", "ISE"),
    "itae": Metric(itae, ("time", "error"), f"{OUTPUT}·s²", "ITAE"),
    "max_abs_error": Metric(max_abs_error, ("error",), OUTPUT, "max |e|"),
    "final_abs_error": Metric(final_abs_error, ("error",), OUTPUT, "final |e|"),
    "peak_abs_control": Metric(peak_abs_control, ("control",), INPUT, "peak |u|"),
    "rms_control": Metric(rms_control, ("time", "control"), INPUT, "RMS u"),
}
#: The metric keys, in order.
METRIC_KEYS: tuple[str, ...] = tuple(METRICS)


def metric_unit(name: str, input_unit: str = "N·m", output_unit: str = "rad") -> str:
    """The unit of metric ``name`` for a loop whose input is in ``input_unit`` and whose
    output (the angle, or a position) is in ``output_unit``.

    Examples
    --------
    >>> metric_unit("peak_abs_control", "V"), metric_unit("iae", "V")
    ('V', 'rad·s')
    >>> metric_unit("ise", "N", "m")
    'm²·s'
    """
    return METRICS[name].unit.replace(INPUT, input_unit).replace(OUTPUT, output_unit)


#: The label of each metric in figures and tables.
METRIC_LABELS: dict[str, str] = {name: metric.label for name, metric in METRICS.items()}


def trace_metrics(t, e, u) -> dict[str, float]:
    """All of :data:`METRIC_KEYS` for one trace.

    Parameters
    ----------
    t : array_like
        Time [s].
    e : array_like
        Tracking error [rad].
    u : array_like
        Applied input [N·m, V or N].
    """
    t, e, u = (np.asarray(x, dtype=float) for x in (t, e, u))
    signals, steps = {"time": t, "error": e, "control": u}, {"dt": np.diff(t)}
    return {name: metric.function(*(signals[s] for s in metric.signals),
                                  **(steps if "time" in metric.signals else {}))
            for name, metric in METRICS.items()}
