"""The report's figures: sensitivity, heatmaps and time responses of a sweep's runs.

Each function takes a :class:`~gpi_cosim.report.data.Store` and returns a matplotlib
``Figure`` made outside pyplot (no global state, whatever backend the user has). A
figure with nothing to show says so in its axes instead of going missing:

- :func:`sensitivity_figure`: a metric against each swept numeric axis, one line per
  controller, with its median and 10–90 % band over the ok runs, and the fractions of
  runs ok and lost;
- :func:`heatmap_figure`: the median metric over two swept axes, cells with lost (○) or
  diverged or failed (×) runs marked and the boundary of the all-ok cells drawn, the
  controllers' panels in a grid on one shared colour scale with one colour bar; for a
  sweep of one swept axis, :func:`line_figure` instead;
- :func:`response_figure`: the controllers' responses on the perturbation where the
  worst run happened (lost and diverged ones dashed, their status in the legend), from
  the sweep's saved traces or simulated again.

Their layout rules (grids, wrapped titles, log axes over more than a decade, readable
ticks) are :mod:`gpi_cosim.report.layout`'s.

Imports: errors, batch.child_calls (to repeat a run), sim.metrics (labels, units),
report.data, report.layout.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from gpi_cosim.batch.child_calls import Isolated
from gpi_cosim.errors import GpiCosimError
from gpi_cosim.report.data import CONTROLLER_KEYS, VERDICTS, Store, plain
from gpi_cosim.report.layout import (
    PANEL_HEIGHT,
    PANEL_WIDTH,
    axis_limits,
    axis_scale,
    category_ticks,
    log_axis,
    numeric_axis,
    panel_grid,
    wrap_title,
)
from gpi_cosim.sim.metrics import METRICS


def _figure(rows: int = 1, cols: int = 1, size=(7.5, 4.2)):
    """A figure outside pyplot: no global state, whatever backend the user has."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def _empty(ax, message: str) -> None:
    """Say in ``ax`` why it shows nothing, instead of leaving it blank."""
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True, transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def sensitivity_figure(store: Store, metric: str = "max_abs_error"):
    """Metric against each swept axis, one line per controller, 10–90 % band, success."""
    axes_keys = store.axes[:3] or [None]
    fig, axes = _figure(2, len(axes_keys), size=(5.0 * len(axes_keys), 6.5))
    runs = store.runs
    for col, key in enumerate(axes_keys):
        top, bottom = axes[0][col], axes[1][col]
        if key is None:
            _empty(top, "no swept numeric axis with two or more values:\n"
                   "nothing to plot against")
            _empty(bottom, "success rate: no swept numeric axis")
            continue
        plotted = False
        for name, group in runs.groupby("controller", sort=True):
            x, median, low, high, success = binned_statistics(group, key, metric)
            color = store.color(name)
            values = np.asarray(median, dtype=float)
            if np.any(np.isfinite(values) & (values > 0)):
                top.plot(x, median, marker="o", ms=3, label=name, color=color)
                top.fill_between(x, low, high, color=color, alpha=0.15)
                plotted = True
            bottom.plot(x, success, marker="o", ms=3, color=color)
            bottom.plot(x, status_fraction(group, key, "lost"), ls="--", marker="x", ms=4,
                        color=color)
        if plotted:
            top.set_yscale("log")
            top.set_ylabel(f"{METRICS[metric].label} [{store.metric_unit(metric)}] (ok runs)")
            numeric_axis(top, "x", key, store.unit(key), runs[key])
            top.legend(fontsize="small")
            top.grid(True, alpha=0.3, which="both")
        else:
            _empty(top, f"{METRICS[metric].label}: no run finished ok with a positive "
                   "value: nothing to plot" if (runs["status"] == "ok").any() else
                   "no run finished ok: nothing to plot")
        bottom.set_ylim(-0.05, 1.05)
        bottom.set_ylabel("fraction of runs")
        bottom.legend(handles=_status_handles(), fontsize="small")
        numeric_axis(bottom, "x", key, store.unit(key), runs[key])
        bottom.grid(True, alpha=0.3)
    fig.suptitle(wrap_title(f"Sensitivity of {METRICS[metric].label}: median, 10–90 % band",
                            5.0 * len(axes_keys), 12))
    return fig


def _status_handles():
    """The legend of the fraction panels: solid ok, dashed lost (colours: controllers)."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], color="k", marker="o", ms=3, label="ok (tracks)"),
            Line2D([], [], color="k", ls="--", marker="x", ms=4, label="lost")]


def binned_statistics(group: pd.DataFrame, key: str, metric: str):
    """Per value of ``key`` (or per decile bin, for over :data:`BINNED_ABOVE` values): the
    metric's bands.

    Parameters
    ----------
    group : DataFrame
        Runs (one controller's), with columns ``key``, ``metric`` and ``status``.
    key : str
        A swept numeric key.
    metric : str
        A metric column; its statistics are over the runs that finished ``ok``.

    Returns
    -------
    x : ndarray
        The key's values (or the bins' midpoints).
    median, low, high : list of float
        The metric's median and its 10 % and 90 % quantiles (linear interpolation) in
        each bin; NaN where no run finished ok.
    success : list of float
        The fraction of ok runs in each bin.
    """
    x, grouped = _bins(group, key)
    median, low, high, success = [], [], [], []
    for _, cell in grouped:
        ok = cell.loc[cell["status"] == "ok", metric].astype(float)
        median.append(ok.median() if len(ok) else np.nan)
        low.append(ok.quantile(0.1) if len(ok) else np.nan)
        high.append(ok.quantile(0.9) if len(ok) else np.nan)
        success.append(float((cell["status"] == "ok").mean()))
    return np.asarray(x, dtype=float), median, low, high, success


#: A sensitivity curve's axis of more distinct values than this is binned by deciles (a
#: Monte Carlo draw's, a fine grid's).
BINNED_ABOVE = 25
#: A heat map's axis of more distinct values than this is binned by deciles too.
HEATMAP_CELLS = 40


def binned(values: pd.Series, above: int = BINNED_ABOVE) -> tuple[pd.Series, bool]:
    """``values`` as floats, or for over ``above`` distinct values each one's decile bin
    midpoint; and whether they were binned."""
    values = values.astype(float)
    if values.nunique() <= above:
        return values, False
    edges = np.unique(np.quantile(values, np.linspace(0, 1, 11)))
    bins = pd.cut(values, edges, include_lowest=True)
    return bins.map(lambda interval: interval.mid).astype(float), True


def _bins(group: pd.DataFrame, key: str):
    """``(x, grouped)``: ``group`` by each value of ``key``, or by decile bin for over
    :data:`BINNED_ABOVE` values (x, the bins' midpoints)."""
    grouped = group.groupby(binned(group[key])[0])
    return list(grouped.groups), grouped


def status_fraction(group: pd.DataFrame, key: str, status: str) -> list[float]:
    """The fraction of runs of ``status`` per value (or bin) of ``key``, as
    :func:`binned_statistics` bins them."""
    _, grouped = _bins(group, key)
    return [float((cell["status"] == status).mean()) for _, cell in grouped]


#: How the heatmap marks a cell that is not all ok: the mark of its worst status.
CELL_MARKS = {"lost": ("○", "darkorange"), "other": ("×", "red")}


def _mark(statuses) -> str | None:
    """The :data:`CELL_MARKS` key of a cell's runs' statuses (None: all ok)."""
    others = set(statuses) - {"ok"}
    if not others:
        return None
    return "lost" if others == {"lost"} else "other"


def heatmap_figure(store: Store, metric: str = "max_abs_error"):
    """Median metric over the first two swept axes, per controller; failures marked.

    The panels (one per controller) wrap into a grid of at most
    :data:`~gpi_cosim.report.layout.MAX_COLUMNS` columns and share one logarithmic colour
    scale, so that their colours compare: one colour bar, labelled with the metric and
    its unit. A sweep with one swept numeric axis gets a line plot of the metric against
    it instead (:func:`line_figure`).
    """
    axes_keys = store.axes[:2]
    if not axes_keys:
        fig, axes = _figure()
        _empty(axes[0][0], "heatmap: needs a swept numeric axis with two or more values; "
               "this sweep has none")
        return fig
    if len(axes_keys) == 1:
        return line_figure(store, axes_keys[0], metric)
    x_key, y_key = axes_keys
    runs = store.runs.copy()
    decile = {}
    for key in axes_keys:  # an axis of many values, in decile bins: cells that hold runs
        runs[key], decile[key] = binned(runs[key], HEATMAP_CELLS)
    xs, ys = np.sort(runs[x_key].unique()), np.sort(runs[y_key].unique())
    controllers = sorted(runs["controller"].unique())
    cells = {name: _cells(runs[runs["controller"] == name], x_key, xs, y_key, ys, metric)
             for name in controllers}
    norm = shared_norm([value for value, _, _ in cells.values()])
    if norm is None:
        fig, axes = _figure()
        _empty(axes[0][0], f"{METRICS[metric].label}: no run finished ok with a positive "
               "value: nothing to plot" if (store.runs["status"] == "ok").any() else
               "no run finished ok: nothing to plot")
        return fig
    rows, cols = panel_grid(len(controllers))
    fig, axes = _figure(rows, cols, size=(PANEL_WIDTH * cols + 1.3, PANEL_HEIGHT * rows + 0.9))
    used = list(axes.flat[:len(controllers)])
    for ax in axes.flat[len(controllers):]:
        ax.remove()
    for ax, name in zip(used, controllers, strict=True):
        image = _heatmap_panel(ax, cells[name], norm)
        _category_axis(store, ax, "x", x_key, xs, decile[x_key])
        _category_axis(store, ax, "y", y_key, ys, decile[y_key])
        ax.set_title(wrap_title(name, PANEL_WIDTH, 9), fontsize="small")
    fig.colorbar(image, ax=used, label=_metric_label(store, metric))
    fig.suptitle(wrap_title(
        "Median over the ok runs; ○: a run lost, ×: a run diverged or failed; red line: "
        f"the boundary of the all-ok cells{merged_note(store, axes_keys)}",
        PANEL_WIDTH * cols, 9), fontsize="small")
    return fig


def merged_note(store: Store, shown) -> str:
    """``"; each cell holds every value of k1, k2"``: the swept keys a figure drawn over
    the keys ``shown`` (and the controllers) merges, or ``""``."""
    merged = [k for k in store.keys if k not in CONTROLLER_KEYS and k not in shown
              and store.runs[k].map(lambda v: json.dumps(plain(v))).nunique() > 1]
    return f"; each cell holds every value of {', '.join(merged)}" if merged else ""


def _metric_label(store: Store, metric: str) -> str:
    """``"max |e| [rad], median of the ok runs"``: a colour bar's or an axis' label."""
    return f"{METRICS[metric].label} [{store.metric_unit(metric)}], median of the ok runs"


def _cells(runs: pd.DataFrame, x_key: str, xs, y_key: str, ys, metric: str):
    """``(value, success, marks)`` of one controller's heat map: the median metric of
    each cell's ok runs (NaN if none, or not positive), the fraction ok, and the
    :data:`CELL_MARKS` key of each cell with runs not ok, by ``(row, column)``."""
    value = np.full((len(ys), len(xs)), np.nan)
    success = np.full((len(ys), len(xs)), np.nan)
    marks = {}
    for (xv, yv), cell in runs.groupby([x_key, y_key]):
        i, j = np.searchsorted(ys, yv), np.searchsorted(xs, xv)
        ok = cell.loc[cell["status"] == "ok", metric].astype(float)
        median = ok.median() if len(ok) else np.nan
        value[i, j] = median if median > 0 else np.nan
        success[i, j] = (cell["status"] == "ok").mean()
        if (mark := _mark(cell["status"])) is not None:
            marks[i, j] = mark
    return value, success, marks


def shared_norm(values):
    """The logarithmic colour scale of heat maps ``values`` (arrays): from their smallest
    to their largest positive finite value (a factor 2 each side if those are equal);
    None if they hold none."""
    from matplotlib.colors import LogNorm

    finite = np.concatenate([np.ravel(v) for v in values])
    finite = finite[np.isfinite(finite) & (finite > 0)]
    if not len(finite):
        return None
    low, high = float(finite.min()), float(finite.max())
    if low == high:
        low, high = low / 2.0, high * 2.0
    return LogNorm(vmin=low, vmax=high)


def _heatmap_panel(ax, cells, norm):
    """Draw one controller's cells on ``norm``, their marks and the all-ok boundary."""
    value, success, marks = cells
    rows, cols = value.shape
    image = ax.pcolormesh(np.arange(cols + 1), np.arange(rows + 1), value, cmap="viridis",
                          norm=norm, shading="flat")
    for (i, j), mark in marks.items():
        text, color = CELL_MARKS[mark]
        ax.text(j + 0.5, i + 0.5, text, ha="center", va="center", color=color, fontsize=14)
    _stability_boundary(ax, success == 1)
    return image


def _category_axis(store: Store, ax, which: str, key: str, values,
                   decile: bool = False) -> None:
    """Label a heat map's categorical axis: at most MAX_TICK_LABELS values, a sample
    period in ms; an axis in decile bins labelled by their midpoints, and says so."""
    factor, unit = axis_scale(key, store.unit(key))
    positions, labels = category_ticks(values, factor)
    label = f"{key} [{unit}]" + (", decile bins (midpoints)" if decile else "")
    if which == "x":
        ax.set_xticks(positions, labels, rotation=45, fontsize="small")
        ax.set_xlabel(label)
    else:
        ax.set_yticks(positions, labels, fontsize="small")
        ax.set_ylabel(label)


def line_figure(store: Store, key: str, metric: str = "max_abs_error"):
    """The median metric of the ok runs against one swept axis, one line per controller.

    What a heat map shows for a sweep with a single swept numeric axis. Where a
    controller had lost runs, ○ in its colour marks their median metric at its true value
    (a lost run ran to its stop time); where it had runs that diverged or failed, × marks
    the value along the top, a row per controller. The axis is logarithmic when its
    values span more than a decade (:func:`~gpi_cosim.report.layout.spans_decades`), as
    the metric's always is.
    """
    fig, axes = _figure(size=(7.5, 4.6))
    ax = axes[0][0]
    plotted, lost = False, []
    marks = ax.get_xaxis_transform()  # x in data, y in axes fractions
    for index, (name, group) in enumerate(store.runs.groupby("controller", sort=True)):
        x, median, _, _, _ = binned_statistics(group, key, metric)
        color = store.color(name)
        values = np.asarray(median, dtype=float)
        if np.any(np.isfinite(values) & (values > 0)):
            ax.plot(x, values, marker="o", ms=4, label=name, color=color)
            plotted = True
        _, grouped = _bins(group, key)
        for xv, (_, cell) in zip(x, grouped, strict=True):
            value = cell.loc[cell["status"] == "lost", metric].astype(float).median()
            if value > 0:
                lost.append((xv, value, color))
            if set(cell["status"]) - {"ok", "lost"}:  # a row per controller, at the top
                ax.text(xv, 0.96 - 0.05 * index, CELL_MARKS["other"][0], transform=marks,
                        ha="center", va="center", color=color, fontsize=12,
                        in_layout=False)
    if not plotted:
        _empty(ax, f"{METRICS[metric].label}: no run finished ok with a positive value: "
               "nothing to plot")
        return fig
    _lost_marks(ax, lost)
    log_axis(ax, "y")
    numeric_axis(ax, "x", key, store.unit(key), store.runs[key])
    ax.set_xlim(*axis_limits(store.runs[key], ax.get_xscale() == "log"))  # every mark shown
    ax.set_ylabel(wrap_title(_metric_label(store, metric), 4.0, 10))
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(fontsize="small")
    fig.suptitle(wrap_title(f"{METRICS[metric].label} against {key}; ○: the median of the "
                            "lost runs there, ×: a run diverged or failed"
                            f"{merged_note(store, [key])}", 7.0, 10), fontsize="small")
    return fig


def _lost_marks(ax, lost: list[tuple[float, float, str]]) -> None:
    """○ at each ``(x, metric, colour)`` of ``lost``, the metric axis widened to them."""
    for x, value, color in lost:
        ax.text(x, value, CELL_MARKS["lost"][0], ha="center", va="center", color=color,
                fontsize=12)
    if lost:
        ax.update_datalim([(x, value) for x, value, _ in lost])
        ax.autoscale_view()


def _stability_boundary(ax, stable: np.ndarray) -> None:
    """Draw the cell edges between all-ok cells and the others, as a staircase."""
    rows, cols = stable.shape
    style = {"color": "red", "lw": 2}
    for i in range(rows):
        for j in range(cols):
            if j + 1 < cols and stable[i, j] != stable[i, j + 1]:
                ax.plot([j + 1, j + 1], [i, i + 1], **style)
            if i + 1 < rows and stable[i, j] != stable[i + 1, j]:
                ax.plot([j, j + 1], [i + 1, i + 1], **style)


def _shown_group(store: Store) -> pd.DataFrame:
    """The runs of the perturbation where the worst run that ran to its end (ok or lost,
    the largest max |e|) happened, one per controller that has a trace there (ok, lost or
    diverged)."""
    runs = store.runs
    others = [k for k in store.keys if k not in CONTROLLER_KEYS]
    traced = runs[runs["status"].isin(VERDICTS)]
    ended = traced[traced["status"] != "diverged"]
    if ended.empty:
        return ended
    worst = ended.loc[ended["max_abs_error"].astype(float).idxmax()]
    same = traced
    for key in others:
        same = same[same[key].map(lambda v: json.dumps(plain(v)))
                    == json.dumps(plain(worst[key]))]
    return same.drop_duplicates("controller")


def _trace(store: Store, row: pd.Series) -> pd.DataFrame:
    """A run's trace: saved by the sweep in ``traces/``, or simulated again (in a process
    of its own for code not ours: a crash is an error naming the FMU)."""
    path = store.out / "traces" / f"{row['run_id']}.parquet"
    if path.is_file():
        return pd.read_parquet(path)
    scenario = store.scenario_for(row)
    with Isolated(scenario, "the report's process") as isolated:
        return isolated("gpi_cosim.sim.loop:simulate", scenario,
                        during=f"while run {row['run_id']} was simulated again").trace


def response_figure(store: Store):
    """Reference, output, error and torque of each controller on the same perturbation."""
    shown = _shown_group(store)
    fig, axes = _figure(3, 1, size=(7.5, 8.5))
    if shown.empty:
        for ax in axes[:, 0]:
            _empty(ax, "no run ran to its stop time: no response to show")
        return fig, shown
    try:
        event_times = [e.time for e in store.scenario_for(shown.iloc[0]).events]
        traces = [_trace(store, row) for _, row in shown.iterrows()]
    except Exception as error:  # noqa: BLE001 - a moved scenario, a bad trace file…
        detail = error if isinstance(error, GpiCosimError) else \
            f"{type(error).__name__}: {error}"
        for ax in axes[:, 0]:
            _empty(ax, f"responses unavailable: the sweep saved no traces and the runs "
                   f"cannot be repeated ({detail})")
        return fig, shown
    for index, ((_, row), trace) in enumerate(zip(shown.iterrows(), traces, strict=True)):
        t = trace["time"]
        if index == 0:
            axes[0][0].plot(t, trace["reference"], "k--", lw=1, label="reference")
        verdict = "" if row["status"] == "ok" else f" ({row['status']})"
        style = {"label": row["controller"] + verdict, "color": store.color(row["controller"]),
                 "ls": "-" if row["status"] == "ok" else "--"}
        axes[0][0].plot(t, trace["output"], **style)
        axes[1][0].plot(t, trace["error"], **style)
        axes[2][0].plot(t, trace["control"], **style)
    output = "angle" if store.output_unit == "rad" else "position"
    for ax, label in zip(axes[:, 0], (f"{output} [{store.output_unit}]",
                                      f"error [{store.output_unit}]",
                                      f"input u [{store.input_unit}]"), strict=True):
        for time in event_times:
            ax.axvline(time, color="red", ls=":", lw=1)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    axes[2][0].set_xlabel("time t [s]")
    values = ", ".join(f"{k} = {plain(shown.iloc[0][k])}" for k in store.keys
                       if k not in CONTROLLER_KEYS)  # a text axis's too (which parameter)
    marked = " (red: parameter jump)" if event_times else ""
    fig.suptitle(wrap_title(f"Responses where the worst run happened{marked}\n{values}", 7.0,
                            9), fontsize="small")
    return fig, shown
