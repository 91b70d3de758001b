"""Robustness reports: one self-contained HTML file from a sweep's result store.

``build_report(DIR)`` reads ``DIR/runs.parquet`` and ``DIR/manifest.json`` and writes
``DIR/report.html`` with every figure embedded (nothing is fetched), and beside it the
figures as PNG and the tables as CSV:

- a summary: which controller wins on which metric, with numbers, and the worst runs,
  each with a ``gpi-cosim run`` command that reproduces it;
- responses: the controllers' time responses overlaid on the same perturbation, with
  parameter jumps marked;
- sensitivity: a metric against each swept numeric axis, one line per controller, with
  percentile bands and the success rate;
- heatmaps over two swept axes with diverged or failed cells marked and the stability
  boundary drawn;
- a sortable table of every run with its status and error text.

Controllers are told apart by the swept ``controller.kind`` (and
``controller.integrals``) when those are axes. A figure with nothing to show says so
instead of going missing. Traces come from ``DIR/traces`` when the sweep saved them;
otherwise the few runs shown are simulated again from the scenario file.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import shlex
import shutil
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from .exceptions import GpiCosimError
from .metrics import METRIC_KEYS, METRIC_UNITS

METRIC_NAMES = {"iae": "IAE", "ise": "ISE", "itae": "ITAE", "max_abs_error": "max |e|",
                "final_abs_error": "final |e|", "peak_abs_control": "peak |u|",
                "rms_control": "RMS u"}

#: Units of common swept keys; plant parameters take theirs from the FMU.
KEY_UNITS = {
    "controller.sample_period": "s", "controller.design.wn": "rad per time unit",
    "controller.design.beta": "rad per time unit", "controller.design.chi": "-",
    "controller.integrals": "count", "controller.delay": "samples",
    "controller.torque_limit": "N·m", "controller.observer_speed": "× controller poles",
    "disturbance.amplitude": "N·m", "disturbance.start": "s", "disturbance.frequency": "Hz",
    "sensor.noise_std": "rad", "sensor.counts_per_revolution": "counts/rev",
    "simulation.stop_time": "s", "reference.t_end": "s", "reference.t_start": "s",
}

CONTROLLER_KEYS = ("controller.kind", "controller.integrals")


@dataclass
class Store:
    """A sweep's results as the report reads them.

    Attributes
    ----------
    out : Path
    runs : DataFrame
        One row per run; swept values decoded; a ``controller`` label column added.
    manifest : dict
    keys : list of str
        The swept dotted keys.
    """

    out: Path
    runs: pd.DataFrame
    manifest: dict
    keys: list[str]
    _fmu_units: dict = field(default_factory=dict, repr=False)

    def color(self, controller: str) -> str:
        """The same matplotlib color for a controller in every figure."""
        names = sorted(self.runs["controller"].unique())
        return f"C{names.index(controller) % 10}"

    @property
    def axes(self) -> list[str]:
        """Swept numeric keys that take two or more values, besides the controller's."""
        axes = []
        for key in self.keys:
            if key in CONTROLLER_KEYS:
                continue
            values = self.runs[key]
            if pd.api.types.is_numeric_dtype(values) and values.nunique() > 1:
                axes.append(key)
        return axes

    def unit(self, key: str) -> str:
        if key in KEY_UNITS:
            return KEY_UNITS[key]
        if key.startswith("events[") and key.endswith(".factor"):
            return "× nominal"
        if key.startswith("events[") and key.endswith(".time"):
            return "s"
        if key.startswith("plant.parameters."):
            return self._fmu_unit(key.rsplit(".", 1)[1])
        return "as in the scenario"

    def _fmu_unit(self, name: str) -> str:
        if not self._fmu_units:
            import fmpy

            for path in self.manifest.get("fmu_paths", []):
                try:
                    md = fmpy.read_model_description(path)
                except Exception:  # noqa: BLE001 - the FMU moved: a neutral label instead
                    continue
                for v in md.modelVariables:
                    unit = v.unit or (v.declaredType.unit if v.declaredType else None)
                    self._fmu_units.setdefault(v.name, unit or "-")
        return self._fmu_units.get(name, "as in the FMU")


def load_store(out: str | Path) -> Store:
    """Read a sweep's result store for a report.

    Raises
    ------
    GpiCosimError
        If ``out`` holds no sweep results, or a corrupt or empty store.
    """
    from .store import RESULT_COLUMNS, read_manifest, read_runs

    out = Path(out)
    manifest_path = out / "manifest.json"
    if not manifest_path.exists():
        raise GpiCosimError(f"{out}: no manifest.json; run `gpi-cosim sweep SCENARIO --out "
                            f"{out}` first")
    manifest = read_manifest(out)
    keys = manifest.get("keys", [])
    kinds = {"column_types": dict, "fmu_sha256": dict, "packages": dict, "fmu_paths": list,
             "scenario": str, "scenario_file": str, "scenario_sha256": str}
    bad = [k for k, kind in kinds.items() if not isinstance(manifest.get(k, kind()), kind)]
    if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
        bad.insert(0, "keys")
    if bad:
        raise GpiCosimError(f"{manifest_path}: not a sweep manifest (bad {bad[0]}); pass a "
                            f"new --out or delete {out}")
    runs = read_runs(out)
    missing = [c for c in (*RESULT_COLUMNS, *keys) if c not in runs]
    if missing:
        raise GpiCosimError(f"{out / 'runs.parquet'}: not this sweep's runs table (no "
                            f"{missing[0]} column); pass a new --out or delete {out}")
    if runs.empty:
        raise GpiCosimError(f"{out}: the store holds no finished run yet; run `gpi-cosim "
                            f"sweep SCENARIO --out {out}` (it resumes) first")
    keys = list(keys)
    for key, kind in manifest.get("column_types", {}).items():
        if kind == "json" and key in runs:
            runs[key] = runs[key].map(lambda v: json.loads(v) if isinstance(v, str) else v)
    runs["controller"] = _controller_labels(runs, manifest)
    runs["plant"] = _plant_labels(runs, manifest)
    return Store(out, runs, manifest, keys)


def _base_scenario(manifest: dict):
    """The sweep's scenario, or None when its file is gone (labels then fall back)."""
    from .scenario import load_scenario

    try:
        return load_scenario(manifest["scenario_file"])
    except Exception:  # a moved scenario file costs only labels, never the report
        return None


def _plant_labels(runs: pd.DataFrame, manifest: dict) -> pd.Series:
    if "plant.model" in runs:
        return runs["plant.model"].astype(str)
    if "plant.fmu" in runs:
        return runs["plant.fmu"].map(lambda p: Path(str(p)).name)
    base = _base_scenario(manifest)
    plant = base.plant if base is not None else None
    name = (plant.model or plant.fmu.name) if plant is not None else "plant"
    return pd.Series(name, index=runs.index)


def _controller_labels(runs: pd.DataFrame, manifest: dict) -> pd.Series:
    if "controller.kind" in runs:
        label = runs["controller.kind"].astype(str)
    else:
        base = _base_scenario(manifest)
        label = pd.Series(base.controller.kind if base else "controller", index=runs.index)
    if "controller.integrals" in runs:
        label = label + " m=" + runs["controller.integrals"].astype(str)
    return label


# --- figures ------------------------------------------------------------------------------

def _figure(rows: int = 1, cols: int = 1, size=(7.5, 4.2)):
    """A figure outside pyplot: no global state, whatever backend the user has."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def _empty(fig, ax, message: str) -> None:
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
            _empty(fig, top, "no swept numeric axis with two or more values:\n"
                   "nothing to plot against")
            _empty(fig, bottom, "success rate: no swept numeric axis")
            continue
        plotted = False
        for name, group in runs.groupby("controller", sort=True):
            x, median, low, high, success = _binned(group, key, metric)
            color = store.color(name)
            values = np.asarray(median, dtype=float)
            if np.any(np.isfinite(values) & (values > 0)):
                top.plot(x, median, marker="o", ms=3, label=name, color=color)
                top.fill_between(x, low, high, color=color, alpha=0.15)
                plotted = True
            bottom.plot(x, success, marker="o", ms=3, color=color, label=name)
        if plotted:
            top.set_yscale("log")
            top.set_ylabel(f"{METRIC_NAMES[metric]} [{METRIC_UNITS[metric]}] (ok runs)")
            top.set_xlabel(_label(store, key))
            top.legend(fontsize="small")
            top.grid(True, alpha=0.3, which="both")
        else:
            _empty(fig, top, f"{METRIC_NAMES[metric]}: no run finished ok with a positive "
                   "value: nothing to plot" if (runs["status"] == "ok").any() else
                   "no run finished ok: nothing to plot")
        bottom.set_ylim(-0.05, 1.05)
        bottom.set_ylabel("success rate [fraction ok]")
        bottom.set_xlabel(_label(store, key))
        bottom.grid(True, alpha=0.3)
    fig.suptitle(f"Sensitivity of {METRIC_NAMES[metric]}: median, 10–90 % band")
    return fig


def _binned(group: pd.DataFrame, key: str, metric: str):
    """Per value of ``key`` (or per quantile bin for continuous draws): statistics."""
    values = group[key].astype(float)
    if values.nunique() > 25:
        edges = np.unique(np.quantile(values, np.linspace(0, 1, 11)))
        bins = pd.cut(values, edges, include_lowest=True)
        grouped = group.groupby(bins, observed=True)
        x = [interval.mid for interval in grouped.groups]
    else:
        grouped = group.groupby(values)
        x = list(grouped.groups)
    median, low, high, success = [], [], [], []
    for _, cell in grouped:
        ok = cell.loc[cell["status"] == "ok", metric].astype(float)
        median.append(ok.median() if len(ok) else np.nan)
        low.append(ok.quantile(0.1) if len(ok) else np.nan)
        high.append(ok.quantile(0.9) if len(ok) else np.nan)
        success.append(float((cell["status"] == "ok").mean()))
    return np.asarray(x, dtype=float), median, low, high, success


def heatmap_figure(store: Store, metric: str = "max_abs_error"):
    """Median metric over the first two swept axes, per controller; failures marked."""
    axes_keys = [k for k in store.axes if store.runs[k].nunique() <= 40][:2]
    controllers = sorted(store.runs["controller"].unique())
    if len(axes_keys) < 2:
        fig, axes = _figure()
        _empty(fig, axes[0][0], "heatmap: needs two swept numeric axes with two or more "
               f"values each; this sweep has {len(axes_keys)}")
        return fig
    x_key, y_key = axes_keys
    if not (store.runs["status"] == "ok").any():
        fig, axes = _figure()
        _empty(fig, axes[0][0], "no run finished ok: nothing to plot")
        return fig
    fig, axes = _figure(1, len(controllers), size=(5.0 * len(controllers), 4.4))
    xs = np.sort(store.runs[x_key].unique())
    ys = np.sort(store.runs[y_key].unique())
    for ax, name in zip(axes[0], controllers, strict=True):
        runs = store.runs[store.runs["controller"] == name]
        value = np.full((len(ys), len(xs)), np.nan)
        success = np.full((len(ys), len(xs)), np.nan)
        for (xv, yv), cell in runs.groupby([x_key, y_key]):
            i, j = np.searchsorted(ys, yv), np.searchsorted(xs, xv)
            ok = cell.loc[cell["status"] == "ok", metric].astype(float)
            value[i, j] = np.log10(ok.median()) if len(ok) and ok.median() > 0 else np.nan
            success[i, j] = (cell["status"] == "ok").mean()
        image = ax.pcolormesh(np.arange(len(xs) + 1), np.arange(len(ys) + 1), value,
                              cmap="viridis", shading="flat")
        fig.colorbar(image, ax=ax, label=f"log10 {METRIC_NAMES[metric]} [{METRIC_UNITS[metric]}]")
        bad = np.argwhere(success < 1)
        for i, j in bad:
            ax.text(j + 0.5, i + 0.5, "×", ha="center", va="center", color="red", fontsize=14)
        _stability_boundary(ax, success == 1)
        ax.set_xticks(np.arange(len(xs)) + 0.5, [f"{v:g}" for v in xs], rotation=45,
                      fontsize="small")
        ax.set_yticks(np.arange(len(ys)) + 0.5, [f"{v:g}" for v in ys], fontsize="small")
        ax.set_xlabel(_label(store, x_key))
        ax.set_ylabel(_label(store, y_key))
        ax.set_title(f"{name}  (× diverged or failed, red line: stability boundary)",
                     fontsize="small")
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
    """The runs of the perturbation where the worst ok run happened, one per controller."""
    runs = store.runs
    others = [k for k in store.keys if k not in CONTROLLER_KEYS]
    ok = runs[runs["status"] == "ok"]
    if ok.empty:
        return ok
    worst = ok.loc[ok["max_abs_error"].astype(float).idxmax()]
    same = ok
    for key in others:
        same = same[same[key].map(lambda v: json.dumps(_plain(v)))
                    == json.dumps(_plain(worst[key]))]
    return same.drop_duplicates("controller")


def _trace(store: Store, row: pd.Series) -> pd.DataFrame:
    path = store.out / "traces" / f"{row['run_id']}.parquet"
    if path.is_file():
        return pd.read_parquet(path)
    from .master import simulate

    return simulate(_run_scenario(store, row)).trace


def _run_scenario(store: Store, row: pd.Series):
    from .scenario import load_scenario
    from .sweep import scenario_for

    base = load_scenario(store.manifest["scenario_file"])
    return scenario_for(base, {k: _plain(row[k]) for k in store.keys})


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def response_figure(store: Store):
    """Reference, output, error and torque of each controller on the same perturbation."""
    shown = _shown_group(store)
    fig, axes = _figure(3, 1, size=(7.5, 8.5))
    if shown.empty:
        for ax in axes[:, 0]:
            _empty(fig, ax, "no run finished ok: no response to show")
        return fig, shown
    try:
        event_times = [e.time for e in _run_scenario(store, shown.iloc[0]).events]
        traces = [_trace(store, row) for _, row in shown.iterrows()]
    except Exception as error:  # noqa: BLE001 - a moved scenario, a bad trace file…
        detail = error if isinstance(error, GpiCosimError) else \
            f"{type(error).__name__}: {error}"
        for ax in axes[:, 0]:
            _empty(fig, ax, f"responses unavailable: the sweep saved no traces and the runs "
                   f"cannot be repeated ({detail})")
        return fig, shown
    for index, ((_, row), trace) in enumerate(zip(shown.iterrows(), traces, strict=True)):
        t = trace["time"]
        if index == 0:
            axes[0][0].plot(t, trace["reference"], "k--", lw=1, label="reference")
        style = {"label": row["controller"], "color": store.color(row["controller"])}
        axes[0][0].plot(t, trace["output"], **style)
        axes[1][0].plot(t, trace["error"], **style)
        axes[2][0].plot(t, trace["control"], **style)
    for ax, label in zip(axes[:, 0], ("angle [rad]", "error [rad]", "torque [N·m]"),
                         strict=True):
        for time in event_times:
            ax.axvline(time, color="red", ls=":", lw=1)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    axes[2][0].set_xlabel("time t [s]")
    values = ", ".join(f"{k} = {_plain(shown.iloc[0][k])}" for k in store.axes)
    marked = " (red: parameter jump)" if event_times else ""
    fig.suptitle(f"Responses where the worst run happened{marked}\n{values}", fontsize="small")
    return fig, shown


# --- tables ------------------------------------------------------------------------------

def summary_table(store: Store) -> pd.DataFrame:
    """Per controller: success rate and, over ok runs, median and worst of each metric."""
    rows = []
    for name, group in store.runs.groupby("controller", sort=True):
        ok = group[group["status"] == "ok"]
        row = {"controller": name, "runs": len(group), "ok": len(ok),
               "success_rate": len(ok) / len(group)}
        for metric in METRIC_KEYS:
            values = ok[metric].astype(float)
            row[f"{metric}_median"] = values.median() if len(values) else np.nan
            row[f"{metric}_worst"] = values.max() if len(values) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def winners(summary: pd.DataFrame) -> list[str]:
    """Sentences naming, for each metric, the controller with the lowest median."""
    sentences = []
    if len(summary) < 2:
        return ["only one controller was swept: nothing to compare"]
    for metric in METRIC_KEYS:
        column = summary[f"{metric}_median"]
        if column.isna().all():
            continue
        ranked = summary.assign(v=column).dropna(subset=["v"]).sort_values("v")
        best, runner = ranked.iloc[0], ranked.iloc[1] if len(ranked) > 1 else None
        text = (f"{METRIC_NAMES[metric]}: <b>{html.escape(best['controller'])}</b> "
                f"(median {best['v']:.3g} {METRIC_UNITS[metric]}")
        if runner is not None:
            text += f" vs {html.escape(runner['controller'])} {runner['v']:.3g}"
        sentences.append(text + ")")
    rates = ", ".join(f"{html.escape(r.controller)} {r.success_rate:.0%}"
                      for r in summary.itertuples())
    sentences.append(f"success rate: {rates}")
    return sentences


def reproduce_command(store: Store, row: pd.Series) -> str:
    """A ``gpi-cosim run`` command line that repeats one run of the sweep."""
    parts = ["gpi-cosim", "run", store.manifest.get("scenario_file", "SCENARIO"), "--out",
             f"out/{row['run_id']}"]
    for key in store.keys:
        parts += ["--set", f"{key}={toml_value(_plain(row[key]))}"]
    return shlex.join(parts)


def toml_value(value) -> str:
    """``value`` as a TOML inline value, as ``--set`` reads it (tables replace whole).

    Examples
    --------
    >>> toml_value({"theta0": "pi", "m": 0.5})
    '{theta0 = "pi", m = 0.5}'
    """
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k) if not k.isidentifier() else k} = "
                               f"{toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(float(value)) if isinstance(value, float) else repr(value)


def worst_runs(store: Store, count: int = 5) -> pd.DataFrame:
    """Every run that did not finish ok, then the ok runs with the largest max |e|."""
    runs = store.runs
    bad = runs[runs["status"] != "ok"]
    ok = runs[runs["status"] == "ok"].sort_values("max_abs_error", ascending=False)
    return pd.concat([bad.head(count), ok.head(count)])


# --- the HTML ----------------------------------------------------------------------------

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
table { border-collapse: collapse; font-size: .85em; }
th, td { border: 1px solid #ddd; padding: .25em .5em; text-align: right; }
th { background: #f3f3f3; cursor: pointer; } td.text { text-align: left; }
tr.bad td { background: #fdecea; } img { max-width: 100%; }
code { font-size: .85em; word-break: break-all; } footer { color: #666; font-size: .8em; }
div.wide { overflow-x: auto; }
"""

_SORT_SCRIPT = """
document.querySelectorAll("table.sortable th").forEach(function (th) {
  th.addEventListener("click", function () {
    var table = th.closest("table"), body = table.tBodies[0], column = th.cellIndex;
    var rows = Array.from(body.rows), up = th.dataset.order !== "up";
    th.dataset.order = up ? "up" : "down";
    rows.sort(function (a, b) {
      var x = a.cells[column].dataset.v || a.cells[column].textContent;
      var y = b.cells[column].dataset.v || b.cells[column].textContent;
      var nx = parseFloat(x), ny = parseFloat(y);
      var c = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : x.localeCompare(y);
      return up ? c : -c;
    });
    rows.forEach(function (row) { body.appendChild(row); });
  });
});
"""


def _png(fig, path: Path) -> str:
    fig.savefig(path, dpi=110)
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}">'


def _cell(value) -> str:
    if isinstance(value, float | np.floating):
        if math.isnan(value):
            return '<td data-v="">–</td>'
        return f'<td data-v="{value!r}">{value:.4g}</td>'
    if isinstance(value, dict | list):
        value = json.dumps(value)
    return f'<td class="text">{html.escape(str(value))}</td>'


def _table(frame: pd.DataFrame, css: str = "sortable", bad_status: bool = False) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    body = []
    for _, row in frame.iterrows():
        cls = ' class="bad"' if bad_status and row.get("status", "ok") != "ok" else ""
        body.append(f"<tr{cls}>" + "".join(_cell(row[c]) for c in frame.columns) + "</tr>")
    return (f'<table class="{css}"><thead><tr>{head}</tr></thead><tbody>'
            + "".join(body) + "</tbody></table>")


def _plant_section(store: Store, plant: str, index: int, metric: str,
                   folder: Path) -> tuple[str, pd.DataFrame]:
    """Summary, responses, sensitivity and heatmaps of one plant's runs: HTML and table;
    the PNG files go to ``folder``."""
    summary = summary_table(store)
    summary.insert(0, "plant", plant)
    stem = f"{index}_{''.join(c if c.isalnum() else '_' for c in plant)}"
    response, _ = response_figure(store)
    figures = {
        "responses": _png(response, folder / f"responses_{stem}.png"),
        "sensitivity": _png(sensitivity_figure(store, metric),
                            folder / f"sensitivity_{stem}.png"),
        "heatmap": _png(heatmap_figure(store, metric), folder / f"heatmap_{stem}.png"),
    }
    worst = worst_runs(store)
    worst_html = "".join(
        f"<li><b>{html.escape(r['run_id'])}</b> {html.escape(r['controller'])}: "
        f"{html.escape(r['status'])}"
        + (f", max |e| = {r['max_abs_error']:.3g} rad" if r["status"] == "ok" else
           f" — {html.escape(str(r['error'] or ''))}")
        + f"<br><code>{html.escape(reproduce_command(store, r))}</code></li>"
        for _, r in worst.iterrows())
    columns = ["controller", "runs", "ok", "success_rate"] + [
        f"{m}_{s}" for m in ("max_abs_error", "final_abs_error", "iae", "peak_abs_control")
        for s in ("median", "worst")]
    html_summary = '<div class="wide">' + _table(summary[columns]) + "</div>"
    return f"""<h2>{html.escape(plant)}</h2>
<h3>Summary</h3>
<ul>{"".join(f"<li>{s}</li>" for s in winners(summary))}</ul>
{html_summary}
<h3>Worst runs, and how to repeat them</h3><ul>{worst_html}</ul>
<h3>Responses</h3>{figures["responses"]}
<h3>Sensitivity</h3>{figures["sensitivity"]}
<h3>Heatmaps</h3>{figures["heatmap"]}
""", summary


def build_report(out: str | Path, metric: str = "max_abs_error") -> Path:
    """Write ``out/report.html`` (self-contained) and its PNG and CSV files beside it.

    Parameters
    ----------
    out : path
        A sweep's result folder.
    metric : str
        The metric of the sensitivity plots and heatmaps (one of ``METRIC_KEYS``).

    Returns
    -------
    Path
        The report file.

    Raises
    ------
    GpiCosimError
        If ``out`` holds no sweep results.
    """
    if metric not in METRIC_KEYS:
        raise GpiCosimError(f"unknown metric {metric!r}; use one of {', '.join(METRIC_KEYS)}")
    store = load_store(out)
    try:
        staging = Path(tempfile.mkdtemp(prefix=".report-", dir=store.out))
    except OSError as error:
        raise GpiCosimError(f"{store.out}: cannot write the report there "
                            f"({error.strerror or error}); make the folder writable") from None
    try:
        _write_report(store, metric, staging)
        # Everything is built: move it in, report.html last, so that a report.html
        # beside the store is always a complete one.
        names = sorted(p.name for p in staging.iterdir())
        for name in sorted(names, key=lambda n: n == "report.html"):
            os.replace(staging / name, store.out / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return store.out / "report.html"


def _write_report(store: Store, metric: str, folder: Path) -> None:
    """Write report.html, its PNG figures and the CSV tables of ``store`` into ``folder``."""
    sections, summaries = [], []
    for index, (plant, runs) in enumerate(store.runs.groupby("plant", sort=True)):
        part = Store(store.out, runs, store.manifest, store.keys, store._fmu_units)
        section, summary = _plant_section(part, plant, index, metric, folder)
        sections.append(section)
        summaries.append(summary)
    pd.concat(summaries).to_csv(folder / "summary.csv", index=False)
    table = store.runs[["run_id", *store.keys, "plant", "controller", "status", *METRIC_KEYS,
                        "diverged_at", "error"]]
    table.to_csv(folder / "runs.csv", index=False)
    counts = store.runs["status"].value_counts().to_dict()
    manifest = store.manifest
    fmus = "".join(f"<br>{html.escape(Path(p).name)}: <code>{h}</code>"
                   for p, h in manifest.get("fmu_sha256", {}).items())
    packages = ", ".join(f"{k} {v}" for k, v in manifest.get("packages", {}).items())
    swept = ", ".join(f"<code>{html.escape(k)}</code>" for k in store.keys) or "nothing"
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>gpi-cosim report: {html.escape(manifest.get('scenario', ''))}</title>
<style>{_STYLE}</style></head><body>
<h1>Robustness report: {html.escape(manifest.get('scenario', ''))}</h1>
<p>{len(store.runs)} runs of <code>{html.escape(manifest.get('scenario_file', ''))}</code>:
{", ".join(f"{v} {html.escape(k)}" for k, v in sorted(counts.items()))}. Swept: {swept}.
Metrics are over the runs that finished ok; the success rate counts the others.</p>
{"".join(sections)}
<h2>Every run</h2><p>Click a column to sort.</p>
<div class="wide">{_table(table, bad_status=True)}</div>
<footer><p>scenario sha256 <code>{manifest.get('scenario_sha256', '?')}</code>{fmus}<br>
{html.escape(packages)}<br>generated {datetime.now(timezone.utc):%Y-%m-%d %H:%M UTC}
by gpi-cosim</p></footer>
<script>{_SORT_SCRIPT}</script>
</body></html>
"""
    (folder / "report.html").write_text(page, encoding="utf-8")
