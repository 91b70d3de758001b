"""How the report's figures are laid out: panel grids, wrapped titles and readable axes.

The rules every figure of :mod:`gpi_cosim.report.figures` follows:

- panels wrap into a grid of at most :data:`MAX_COLUMNS` columns, so a figure is never
  wider than ``MAX_COLUMNS * PANEL_WIDTH`` inches whatever the number of controllers
  (:func:`panel_grid`);
- titles wrap to the width of their panel (:func:`wrap_title`), and the figures use
  matplotlib's constrained layout, so no title is cut;
- a numeric axis whose positive values span more than a decade is logarithmic
  (:func:`spans_decades`), labelled at the decades (at 1, 2, 5 × 10ⁿ over fewer than
  :data:`FEW_DECADES`: :func:`log_axis`), else linear
  with at most five short labels (:func:`linear_axis`); :func:`numeric_axis` picks;
- a categorical axis (a heat map's cells) labels at most :data:`MAX_TICK_LABELS` of its
  values (:func:`category_ticks`), and a sample period there is written in ms
  (:func:`axis_scale`), as on a numeric axis.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

import math
import textwrap

import numpy as np

#: The most panels side by side; more wrap to the next row.
MAX_COLUMNS = 3
#: The width of one panel [in].
PANEL_WIDTH = 4.6
#: The height of one panel row [in].
PANEL_HEIGHT = 4.0
#: The most tick labels on a categorical axis.
MAX_TICK_LABELS = 10
#: Keys whose values [s] a categorical axis writes in ms.
MILLISECOND_KEYS = ("controller.sample_period",)


def panel_grid(count: int, max_columns: int = MAX_COLUMNS) -> tuple[int, int]:
    """``(rows, columns)`` of the grid that holds ``count`` panels, at most
    ``max_columns`` wide.

    Examples
    --------
    >>> panel_grid(1), panel_grid(3), panel_grid(4), panel_grid(8)
    ((1, 1), (1, 3), (2, 3), (3, 3))
    """
    columns = max(1, min(count, max_columns))
    return max(1, math.ceil(count / columns)), columns


def wrap_title(text: str, inches: float, fontsize: float = 10.0) -> str:
    """``text`` broken into lines that fit ``inches`` at ``fontsize`` [pt].

    A character is taken as 0.6 em wide, which is wider than the average of
    matplotlib's default font, so a wrapped line never overruns its panel.
    """
    characters = max(8, int(inches * 72.0 / (0.6 * fontsize)))
    return "\n".join(textwrap.fill(line, characters) for line in text.splitlines())


def spans_decades(values, decades: float = 1.0) -> bool:
    """Whether ``values`` are all positive and span more than ``decades`` decades.

    Examples
    --------
    >>> spans_decades([0.001, 0.005]), spans_decades([0.001, 0.02]), spans_decades([0, 1, 100])
    (False, True, False)
    """
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if len(values) < 2 or np.any(values <= 0):
        return False
    return bool(np.log10(values.max() / values.min()) > decades)


#: Below this many decades, a log axis labels 1, 2 and 5 × 10ⁿ, not only the decades.
FEW_DECADES = 2.5


def log_axis(ax, which: str = "x", factor: float = 1.0, values=None) -> None:
    """Make the ``which`` (``"x"`` or ``"y"``) axis of ``ax`` logarithmic with labels
    that never crowd.

    The labels are at the powers of ten, written as 10ⁿ, or, with a ``factor`` other
    than 1 (a period in s written in ms) or positive ``values`` spanning fewer than
    :data:`FEW_DECADES` decades (where the decades alone would leave one or two labels),
    at 1, 2 and 5 × 10ⁿ, written as the value times ``factor`` (0.2, 0.5, 1, …); the
    other minor ticks are drawn without labels.
    """
    from matplotlib.ticker import (
        FuncFormatter,
        LogFormatterSciNotation,
        LogLocator,
        NullFormatter,
    )

    getattr(ax, f"set_{which}scale")("log")
    axis = getattr(ax, f"{which}axis")
    few = values is not None and not spans_decades(values, FEW_DECADES)
    subs = (1.0, 2.0, 5.0) if few else (1.0,)
    axis.set_major_locator(LogLocator(base=10.0, subs=subs, numticks=12))
    axis.set_major_formatter(LogFormatterSciNotation(base=10.0)
                             if factor == 1.0 and not few else
                             FuncFormatter(lambda v, _: f"{v * factor:.4g}"))
    minor = [s for s in range(2, 10) if s not in subs]
    axis.set_minor_locator(LogLocator(base=10.0, subs=np.array(minor, float), numticks=12))
    axis.set_minor_formatter(NullFormatter())


def linear_axis(ax, which: str = "x", factor: float = 1.0) -> None:
    """At most five ticks on the ``which`` axis of ``ax``, written as the value times
    ``factor`` with four significant digits, so their labels stay short and apart."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    axis = getattr(ax, f"{which}axis")
    axis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v * factor:.4g}"))


def numeric_axis(ax, which: str, key: str, unit: str, values) -> None:
    """Scale and label the ``which`` axis of ``ax`` that carries the swept ``key``
    [``unit``]: logarithmic if ``values`` span more than a decade (:func:`spans_decades`),
    else linear; a sample period written in ms (:func:`axis_scale`)."""
    factor, shown = axis_scale(key, unit)
    if spans_decades(values):
        log_axis(ax, which, factor, values)
    else:
        linear_axis(ax, which, factor)
    getattr(ax, f"set_{which}label")(f"{key} [{shown}]")


def axis_limits(values, log: bool, margin: float = 0.05) -> tuple[float, float]:
    """Axis limits that show every one of ``values``, with ``margin`` of the span (of its
    logarithm, on a ``log`` axis) each side; ±5 % (or ±0.5) around a single value.

    Examples
    --------
    >>> axis_limits([1.0, 3.0], False), axis_limits([2.0], False)
    ((0.9, 3.1), (1.9, 2.1))
    """
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values) & ((values > 0) if log else True)]
    low, high = (np.log10(values.min()), np.log10(values.max())) if log else \
        (values.min(), values.max())
    pad = margin * (high - low) if high > low else (0.05 * abs(low) or 0.5)
    low, high = low - pad, high + pad
    return (10.0 ** low, 10.0 ** high) if log else (float(low), float(high))


def axis_scale(key: str, unit: str) -> tuple[float, str]:
    """``(factor, unit)`` a categorical axis writes ``key``'s values in: ms for a sample
    period in s, else the values as they are.

    Examples
    --------
    >>> axis_scale("controller.sample_period", "s"), axis_scale("plant.parameters.m", "kg")
    ((1000.0, 'ms'), (1.0, 'kg'))
    """
    if key in MILLISECOND_KEYS and unit == "s":
        return 1000.0, "ms"
    return 1.0, unit


def category_ticks(values, factor: float = 1.0,
                   most: int = MAX_TICK_LABELS) -> tuple[np.ndarray, list[str]]:
    """Tick positions (cell centres) and labels for a categorical axis of ``values``,
    every k-th value labelled so that at most ``most`` are.

    Examples
    --------
    >>> category_ticks([0.001, 0.002], 1000.0)
    (array([0.5, 1.5]), ['1', '2'])
    """
    step = max(1, math.ceil(len(values) / most))
    positions = np.arange(0, len(values), step)
    return positions + 0.5, [f"{values[i] * factor:.4g}" for i in positions]
