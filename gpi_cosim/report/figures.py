"""The report's figures: sensitivity, heatmaps and time responses of a sweep's runs.

Each function takes a :class:`~gpi_cosim.report.data.Store` and returns a matplotlib
``Figure`` made outside pyplot (no global state, whatever backend the user has). A
figure with nothing to show says so in its axes instead of going missing:

- :func:`sensitivity_figure`: a metric against each swept numeric axis, one line per
  controller, with its median and 10–90 % band over the ok runs, and the fractions of
  runs ok and lost;
- :func:`heatmap_figure`: the median metric over two swept axes, cells with lost (○) or
  diverged or failed (×) runs marked and the boundary of the all-ok cells drawn;
- :func:`response_figure`: the controllers' responses on the perturbation where the
  worst run happened (lost and diverged ones dashed, their status in the legend), from
  the sweep's saved traces or simulated again.

Imports: errors, sim.loop (``simulate``, to repeat a run), sim.metrics (labels, units),
report.data.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from gpi_cosim.errors import GpiCosimError
from gpi_cosim.report.data import CONTROLLER_KEYS, VERDICTS, Store, plain
from gpi_cosim.sim.loop import simulate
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


def _label(store: Store, key: str) -> str:
    return f"{key} [{store.unit(key)}]"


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
            top.set_xlabel(_label(store, key))
            top.legend(fontsize="small")
            top.grid(True, alpha=0.3, which="both")
        else:
            _empty(top, f"{METRICS[metric].label}: no run finished ok with a positive "
                   "value: nothing to plot" if (runs["status"] == "ok").any() else
                   "no run finished ok: nothing to plot")
        bottom.set_ylim(-0.05, 1.05)
        bottom.set_ylabel("fraction of runs")
        bottom.legend(handles=_status_handles(), fontsize="small")
        bottom.set_xlabel(_label(store, key))
        bottom.grid(True, alpha=0.3)
    fig.suptitle(f"Sensitivity of {METRICS[metric].label}: median, 10–90 % band")
    return fig


def _status_handles():
    """The legend of the fraction panels: solid ok, dashed lost (colours: controllers)."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], color="k", marker="o", ms=3, label="ok (tracks)"),
            Line2D([], [], color="k", ls="--", marker="x", ms=4, label="lost")]


def binned_statistics(group: pd.DataFrame, key: str, metric: str):
    """Per value of ``key`` (or per decile bin, for over 25 values): the metric's bands.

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


def _bins(group: pd.DataFrame, key: str):
    """``(x, grouped)``: ``group`` by each value of ``key``, or by decile bin for over 25
    values (x, the bins' midpoints)."""
    values = group[key].astype(float)
    if values.nunique() > 25:
        edges = np.unique(np.quantile(values, np.linspace(0, 1, 11)))
        bins = pd.cut(values, edges, include_lowest=True)
        grouped = group.groupby(bins, observed=True)
        return [interval.mid for interval in grouped.groups], grouped
    grouped = group.groupby(values)
    return list(grouped.groups), grouped


def status_fraction(group: pd.DataFrame, key: str, status: str) -> list[float]:
    """The fraction of runs of ``status`` per value (or bin) of ``key``, as
    :func:`binned_statistics` bins them."""
    _, grouped = _bins(group, key)
    return [float((cell["status"] == status).mean()) for _, cell in grouped]


#: How the heatmap marks a cell that is not all ok: the mark of its worst status.
CELL_MARKS = {"lost": ("○", "darkorange"), "other": ("×", "red")}


def heatmap_figure(store: Store, metric: str = "max_abs_error"):
    """Median metric over the first two swept axes, per controller; failures marked."""
    axes_keys = [k for k in store.axes if store.runs[k].nunique() <= 40][:2]
    controllers = sorted(store.runs["controller"].unique())
    if len(axes_keys) < 2:
        fig, axes = _figure()
        _empty(axes[0][0], "heatmap: needs two swept numeric axes with two or more "
               f"values each; this sweep has {len(axes_keys)}")
        return fig
    x_key, y_key = axes_keys
    if not (store.runs["status"] == "ok").any():
        fig, axes = _figure()
        _empty(axes[0][0], "no run finished ok: nothing to plot")
        return fig
    fig, axes = _figure(1, len(controllers), size=(5.0 * len(controllers), 4.4))
    xs = np.sort(store.runs[x_key].unique())
    ys = np.sort(store.runs[y_key].unique())
    for ax, name in zip(axes[0], controllers, strict=True):
        runs = store.runs[store.runs["controller"] == name]
        value = np.full((len(ys), len(xs)), np.nan)
        success = np.full((len(ys), len(xs)), np.nan)
        marks = {}
        for (xv, yv), cell in runs.groupby([x_key, y_key]):
            i, j = np.searchsorted(ys, yv), np.searchsorted(xs, xv)
            ok = cell.loc[cell["status"] == "ok", metric].astype(float)
            value[i, j] = np.log10(ok.median()) if len(ok) and ok.median() > 0 else np.nan
            success[i, j] = (cell["status"] == "ok").mean()
            others = set(cell["status"]) - {"ok"}
            if others:
                marks[i, j] = "lost" if others == {"lost"} else "other"
        image = ax.pcolormesh(np.arange(len(xs) + 1), np.arange(len(ys) + 1), value,
                              cmap="viridis", shading="flat")
        fig.colorbar(image, ax=ax,
                     label=f"log10 {METRICS[metric].label} [{store.metric_unit(metric)}]")
        for (i, j), mark in marks.items():
            text, color = CELL_MARKS[mark]
            ax.text(j + 0.5, i + 0.5, text, ha="center", va="center", color=color,
                    fontsize=14)
        _stability_boundary(ax, success == 1)
        ax.set_xticks(np.arange(len(xs)) + 0.5, [f"{v:g}" for v in xs], rotation=45,
                      fontsize="small")
        ax.set_yticks(np.arange(len(ys)) + 0.5, [f"{v:g}" for v in ys], fontsize="small")
        ax.set_xlabel(_label(store, x_key))
        ax.set_ylabel(_label(store, y_key))
        ax.set_title(name, fontsize="small")
    fig.suptitle("Median over the ok runs; ○: a run lost, ×: a run diverged or failed; "
                 "red line: the boundary of the all-ok cells", fontsize="small")
    return fig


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
    """A run's trace: saved by the sweep in ``traces/``, or simulated again."""
    path = store.out / "traces" / f"{row['run_id']}.parquet"
    if path.is_file():
        return pd.read_parquet(path)
    return simulate(store.scenario_for(row)).trace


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
    for ax, label in zip(axes[:, 0], ("angle [rad]", "error [rad]",
                                      f"input u [{store.input_unit}]"), strict=True):
        for time in event_times:
            ax.axvline(time, color="red", ls=":", lw=1)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    axes[2][0].set_xlabel("time t [s]")
    values = ", ".join(f"{k} = {plain(shown.iloc[0][k])}" for k in store.axes)
    marked = " (red: parameter jump)" if event_times else ""
    fig.suptitle(f"Responses where the worst run happened{marked}\n{values}", fontsize="small")
    return fig, shown
