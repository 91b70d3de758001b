"""The verdict of a run that reached its stop time: does the loop track?

A run is ``ok`` when its |e| is below the settle tolerance over the last
:data:`GROWTH_WINDOW` (10 %) of the run (not only at its final sample, which a limit
cycle may cross near zero) and its error is no longer growing at the end; otherwise it is
``lost``. (A run that stops early at the
divergence limit is ``diverged``: :mod:`gpi_cosim.sim.loop` says so before any verdict.)

"No longer growing" is judged on the envelope of |e|: the largest |e| over the last
:data:`GROWTH_WINDOW` (10 %) of the run may be at most :data:`GROWTH_FACTOR` (1.1) times the
largest |e| over the 10 % before it. A loop that has settled, or holds a constant offset
(GPI with one integral under a step disturbance) or a limit cycle, passes; one whose
error still grows, however small, does not, once it is above the growth floor. Growth below
the floor (a tenth of the tolerance by default) is not judged: there |e| is sensor
quantization and round-off, e.g. a 4096 count/rev encoder leaves |e| jittering up to about
one count, 1.5e-3 rad, and its window peaks then vary by a factor of 2 or more.

The default tolerance (:func:`default_settle_tolerance`) is the settling band of control
engineering, 2 % of the maneuver's amplitude ``|final − initial|`` of the reference, and
at least :data:`SETTLE_FLOOR` (0.01 rad, or 1 mm for a position output) so that a
regulation task (no maneuver) has one.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: The default settle tolerance, as a fraction of the maneuver's amplitude.
SETTLE_FRACTION = 0.02
#: The least default settle tolerance [rad].
SETTLE_FLOOR = 0.01
#: The least default settle tolerance of a position output [m] (0.01 m would be a fifth of
#: a 5 cm step, where 0.01 rad is a three-hundredth of the paper's maneuver).
SETTLE_FLOOR_POSITION = 1e-3
#: The length of each of the two windows the growth test compares, as a fraction of the run.
GROWTH_WINDOW = 0.1
#: How much larger the last window's peak |e| may be than the window's before it.
GROWTH_FACTOR = 1.1
#: The growth floor as a fraction of the tolerance: below it growth is not judged.
GROWTH_FLOOR_FRACTION = 0.1

#: The verdicts in one sentence, for the docs' metrics page and the report's legend.
CRITERION = (
    "A run is ok if it reaches its stop time with its |e| below "
    f"simulation.settle_tolerance over the last {GROWTH_WINDOW:.0%} of the run "
    f"(by default {SETTLE_FRACTION:.0%} of the reference's "
    f"amplitude |final − initial|, at least {SETTLE_FLOOR:g} rad or "
    f"{SETTLE_FLOOR_POSITION * 1e3:g} mm) and no longer growing (its "
    f"max |e| over the last {GROWTH_WINDOW:.0%} of the run at most {GROWTH_FACTOR:g} times "
    f"that over the {GROWTH_WINDOW:.0%} before, or below {GROWTH_FLOOR_FRACTION:g} × the "
    "tolerance), lost if it reaches its stop time otherwise, and diverged if it stops early "
    "at simulation.divergence_limit.")


@dataclass(frozen=True)
class Verdict:
    """Whether a run that reached its stop time tracks.

    Attributes
    ----------
    status : str
        ``"ok"`` or ``"lost"``.
    final_abs_error : float
        |e| at the last sample [rad].
    tolerance : float
        The settle tolerance [rad].
    last_peak, previous_peak : float
        max |e| over the last window and over the window before it [rad]; NaN if the run
        is too short to have two windows (then growth is not judged).
    reason : str or None
        Why a ``lost`` run is lost, in one line; None if ``ok``.
    """

    status: str
    final_abs_error: float
    tolerance: float
    last_peak: float
    previous_peak: float
    reason: str | None = None


def default_settle_tolerance(initial: float, final: float,
                             output_quantity: str = "angle") -> float:
    """The settle tolerance [rad or m] of a maneuver from ``initial`` to ``final``.

    ``max(SETTLE_FRACTION · |final − initial|, floor)``: the 2 % settling band of the
    maneuver's amplitude, at least :data:`SETTLE_FLOOR` (0.01 rad), or for an
    ``output_quantity`` of ``"position"`` :data:`SETTLE_FLOOR_POSITION` (1 mm).

    Examples
    --------
    >>> round(default_settle_tolerance(3.141592653589793, 0.0), 6)
    0.062832
    >>> default_settle_tolerance(0.0, 0.0), default_settle_tolerance(0.0, 0.0, "position")
    (0.01, 0.001)
    """
    floor = SETTLE_FLOOR_POSITION if output_quantity == "position" else SETTLE_FLOOR
    return max(SETTLE_FRACTION * abs(final - initial), floor)


def tail_peaks(t, e, window: float = GROWTH_WINDOW) -> tuple[float, float]:
    """max |e| over the last ``window`` of the run and over the ``window`` before it [rad].

    Parameters
    ----------
    t, e : array_like
        Time [s], increasing, and error [rad].
    window : float
        Each window's length as a fraction of the run ``t[-1] − t[0]``: the last window
        is ``t > T − w``, the one before ``T − 2w < t ≤ T − w`` (w = window · run).

    Returns
    -------
    (last, previous) : tuple of float
        NaN for both if either window holds no sample.
    """
    t = np.asarray(t, dtype=float)
    width = window * (t[-1] - t[0])
    # t increases: the windows are slices, from the first t > T − w and > T − 2w on
    last, previous = np.searchsorted(t, (t[-1] - width, t[-1] - 2 * width), side="right")
    if last == len(t) or previous == last:
        return float("nan"), float("nan")
    tail = np.abs(np.asarray(e, dtype=float)[previous:])  # both windows, and only them
    return float(tail[last - previous:].max()), float(tail[:last - previous].max())


def verdict(t, e, tolerance: float, *, window: float = GROWTH_WINDOW,
            factor: float = GROWTH_FACTOR, floor: float | None = None,
            unit: str = "rad", peaks: tuple[float, float] | None = None) -> Verdict:
    """Whether a run that reached its stop time tracks: ``ok`` or ``lost``.

    A run is ``ok`` if its |e| is below ``tolerance`` over its last ``window`` (at its
    final sample if the run is too short for two windows) and its error is not growing
    at the end: the max |e| over its last ``window`` is at most ``factor`` times the max
    |e| over the ``window`` before (:func:`tail_peaks`), or at most ``floor``.

    Parameters
    ----------
    t, e : array_like
        Time [s], increasing, and the tracking error [rad] of the whole run.
    tolerance : float
        The settle tolerance [rad] (``simulation.settle_tolerance``).
    window : float
        Each window's length, as a fraction of the run (0.1).
    factor : float
        How much the last window's peak may exceed the one's before (1.1).
    floor : float, optional
        [rad] A last peak at or below it is not growth (sensor resolution, round-off);
        ``GROWTH_FLOOR_FRACTION · tolerance`` (a tenth) by default.
    unit : str
        The error's unit, as the reason writes it: rad, or m for a position loop.
    peaks : (float, float), optional
        ``tail_peaks(t, e, window)`` if the caller has them already (computed in C,
        :mod:`gpi_cosim.sim.native_metrics`).

    Returns
    -------
    Verdict

    Examples
    --------
    >>> t = np.linspace(0.0, 10.0, 1001)
    >>> verdict(t, np.exp(-t), 0.01).status
    'ok'
    >>> verdict(t, 0.02 + 0 * t, 0.01).reason
    'final |e| = 0.02 rad is not below settle_tolerance = 0.01 rad'
    >>> verdict(t, 1e-3 * np.exp(t / 2), 1.0).status  # small, but growing
    'lost'
    >>> verdict(t, 0.02 + 0 * t, 0.01, unit="m").reason  # a position loop's
    'final |e| = 0.02 m is not below settle_tolerance = 0.01 m'
    >>> cycle = verdict(t, np.round(0.4 * np.sin(np.pi * t), 9), 0.1)  # 0 at the end
    >>> cycle.status, cycle.final_abs_error, cycle.reason[:46]
    ('lost', 0.0, 'max |e| = 0.4 rad over the last 10% of the run')
    """
    final = float(abs(np.asarray(e, dtype=float)[-1]))
    floor = GROWTH_FLOOR_FRACTION * tolerance if floor is None else floor
    last, previous = tail_peaks(t, e, window) if peaks is None else peaks
    reason = _lost_because(final, last, previous, tolerance, window, factor, floor, unit)
    return Verdict("ok" if reason is None else "lost", final, tolerance, last, previous,
                   reason)


def _lost_because(final: float, last: float, previous: float, tolerance: float,
                  window: float, factor: float, floor: float, unit: str) -> str | None:
    """Why a run with these final |e| and window peaks (:func:`verdict`) is lost, or None."""
    if not final < tolerance:
        return f"final |e| = {final:.3g} {unit} is not below settle_tolerance = " \
               f"{tolerance:.3g} {unit}"
    if not last < tolerance and not math.isnan(last):
        return (f"max |e| = {last:.3g} {unit} over the last {window:.0%} of the run is not "
                f"below settle_tolerance = {tolerance:.3g} {unit} (final |e| = "
                f"{final:.2g} {unit}: a limit cycle, or a transient not over)")
    if last > floor and last > factor * previous:
        return (f"|e| still growing at the end: max |e| = {last:.3g} {unit} over the last "
                f"{window:.0%} of the run, {previous:.3g} {unit} over the {window:.0%} "
                "before")
    return None
