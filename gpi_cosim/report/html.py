"""Robustness reports: one self-contained HTML file from a sweep's result store.

``build_report(DIR)`` reads ``DIR/runs.parquet`` and ``DIR/manifest.json`` and writes
``DIR/report.html`` with every figure embedded (nothing is fetched), and beside it the
figures as PNG and the tables as CSV:

- a summary: which controller wins on which metric, with numbers, each controller's
  verdict counts (ok, lost, diverged, failed, and timeout or killed when a run has them:
  :func:`~gpi_cosim.report.data.verdict_columns`), and the worst runs, each with a
  ``gpi-cosim run`` command that reproduces it;
- the design of every controller in one table: kind, integrals, sample periods, gains,
  tracking poles, observer poles and torque limit, from the scenario of one of its runs;
- the analysis of every controller's sampled loop on the nominal plant, linearized
  (:mod:`gpi_cosim.report.loop_analysis`): spectral radius, margins, delay margin and
  the largest stable h at the reference's ends;
- responses: the controllers' time responses overlaid on the same perturbation, with
  parameter jumps marked;
- sensitivity: a metric against each swept numeric axis, one line per controller, with
  percentile bands and the success rate;
- heatmaps over two swept axes with lost and diverged or failed cells marked and the
  boundary of the all-ok cells drawn, the controllers' panels in a grid on one colour
  scale (a line plot for a sweep of one axis);
- a sortable table of every run with its status and error text, lost runs in orange and
  the others that did not end ok in red;
- the verdicts' criterion, :data:`gpi_cosim.sim.verdict.CRITERION`, as the legend.

A sweep that has not finished (fewer runs stored than its manifest plans) is said to
be incomplete at the top of the page, with the number of missing runs and the
``gpi-cosim sweep`` command that finishes it; runs that did not finish ok are counted
there too.

One section per plant. The data and tables are :mod:`gpi_cosim.report.data`'s, the
figures :mod:`gpi_cosim.report.figures`'; this module lays them out. Every file the
report writes is checked before anything is drawn, the files are built in a staging
folder and moved in, ``report.html`` last, all or none
(:mod:`gpi_cosim.report.publish`), so that a failure leaves the folder as it was.

Imports: errors, sim.metrics, sim.units, sim.verdict, report.data, report.designs,
report.figures, report.loop_analysis, report.publish.
"""

from __future__ import annotations

import base64
import html
import json
import math
import shlex
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from gpi_cosim.errors import GpiCosimError
from gpi_cosim.report.data import (
    Progress,
    Store,
    load_store,
    progress_of,
    reproduce_command,
    summary_table,
    verdict_columns,
    winners,
    worst_runs,
)
from gpi_cosim.report.designs import design_table, format_poles
from gpi_cosim.report.figures import heatmap_figure, response_figure, sensitivity_figure
from gpi_cosim.report.loop_analysis import analysis_html
from gpi_cosim.report.publish import (
    check_targets,
    publish,
    remove_staging,
    staging_folder,
    step,
)
from gpi_cosim.sim.metrics import METRIC_KEYS
from gpi_cosim.sim.units import NO_UNIT
from gpi_cosim.sim.verdict import CRITERION

# --- the page ----------------------------------------------------------------------------

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
table { border-collapse: collapse; font-size: .85em; }
th, td { border: 1px solid #ddd; padding: .25em .5em; text-align: right; }
th { background: #f3f3f3; cursor: pointer; } td.text { text-align: left; }
tr.bad td { background: #fdecea; } tr.lost td { background: #fef5e7; }
img { max-width: 100%; }
code { font-size: .85em; word-break: break-all; } footer { color: #666; font-size: .8em; }
div.wide { overflow-x: auto; }
div.incomplete, div.failures { border: 2px solid #c0392b; background: #fdecea;
  padding: .6em 1em; margin: 1em 0; } div.failures { border-color: #e67e22;
  background: #fef5e7; } div.incomplete b { color: #c0392b; }
div.incomplete code, div.failures code { word-break: normal; overflow-wrap: anywhere; }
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


def _table(frame: pd.DataFrame, css: str = "sortable", bad_status: bool = False,
           store: Store | None = None) -> str:
    """``frame`` as an HTML table; with ``store``, each header with its column's unit
    (:func:`_column_unit`)."""
    units = {c: _column_unit(store, str(c)) for c in frame.columns} if store else {}
    head = "".join(f"<th>{html.escape(str(c))}"
                   + (f" [{html.escape(units[c])}]" if units.get(c) else "") + "</th>"
                   for c in frame.columns)
    body = []
    for _, row in frame.iterrows():
        status = row.get("status", "ok") if bad_status else "ok"
        cls = "" if status == "ok" else f' class="{"lost" if status == "lost" else "bad"}"'
        body.append(f"<tr{cls}>" + "".join(_cell(row[c]) for c in frame.columns) + "</tr>")
    return (f'<table class="{css}"><thead><tr>{head}</tr></thead><tbody>'
            + "".join(body) + "</tbody></table>")


def _column_unit(store: Store, column: str) -> str | None:
    """The unit of a report table's column: a metric's (or its ``_median``, ``_worst``), a
    swept key's, ``diverged_at``'s s; None for counts, labels and text."""
    metric = column.rsplit("_", 1)[0] if column.endswith(("_median", "_worst")) else column
    if metric in METRIC_KEYS:
        return store.metric_unit(metric)
    if column == "diverged_at":
        return "s"
    if column in store.keys:
        unit = store.known_unit(column)
        return None if unit == NO_UNIT else unit
    return None


def _limits_text(limits: tuple[float, float], unit: str) -> str:
    low, high = limits
    if math.isinf(low) and math.isinf(high):
        return "none"
    if low == -high:
        return f"±{high:.4g} {unit}"
    return f"[{low:.4g}, {high:.4g}] {unit}"


def _designs_html(store: Store) -> str:
    """The design table of ``store``'s controllers, or why it cannot be drawn."""
    try:
        designs = design_table(store)
    except Exception as error:  # noqa: BLE001 - a moved scenario costs only this table
        return (f"<p>The designs are read from the sweep's scenario file, which could not "
                f"be loaded: {html.escape(str(error))}</p>")
    rows = []
    for d in designs:
        if d.observer_poles is None:
            observer = "–"
        else:
            observer = format_poles(d.observer_poles)
            if d.observer_bandwidth is not None:
                observer += f" (observer_bandwidth {d.observer_bandwidth:.4g} rad/s)"
        rows.append({
            "controller": d.controller, "kind": d.kind, "integrals m": str(d.integrals),
            "h [s]": ", ".join(f"{h:g}" for h in d.sample_periods),
            "gains k_{n+m−1} … k_0": ", ".join(f"{k:.4g}" for k in d.gains),
            "tracking poles: roots of p(s) [rad/s]": format_poles(d.tracking_poles),
            "observer poles [rad/s]": observer,
            "torque limit": _limits_text(d.torque_limits, store.input_unit)})
    return ('<div class="wide">' + _table(pd.DataFrame(rows), css="designs") + "</div>"
            "<p>Gains in physical time, p(s) = s^(n+m) + k_{n+m−1} s^(n+m−1) + … + k_0; "
            "observer poles are the eigenvalues z of the built observer's error matrix "
            "A − L C at its run's h, as ln(z)/h.</p>")


def _plant_section(store: Store, plant: str, index: int, metric: str,
                   folder: Path) -> tuple[str, pd.DataFrame]:
    """Summary, responses, sensitivity and heatmaps of one plant's runs: HTML and table;
    the PNG files go to ``folder``."""
    summary = summary_table(store)
    summary.insert(0, "plant", plant)
    stem = _stem(index, plant)
    response, _ = response_figure(store)
    figures = {
        "responses": _png(response, folder / f"responses_{stem}.png"),
        "sensitivity": _png(sensitivity_figure(store, metric),
                            folder / f"sensitivity_{stem}.png"),
        "heatmap": _png(heatmap_figure(store, metric), folder / f"heatmap_{stem}.png"),
    }
    worst_html = "".join(
        f"<li><b>{html.escape(r['run_id'])}</b> {html.escape(r['controller'])}: "
        f"{_outcome_text(r, store.output_unit)}<br>"
        f"<code>{html.escape(reproduce_command(store, r))}</code></li>"
        for _, r in worst_runs(store).iterrows())
    columns = ["controller", "runs", *verdict_columns(store.runs), "success_rate"] + [
        f"{m}_{s}" for m in ("max_abs_error", "final_abs_error", "iae", "peak_abs_control")
        for s in ("median", "worst")]
    html_summary = '<div class="wide">' + _table(summary[columns], store=store) + "</div>"
    return f"""<h2>{html.escape(plant)}</h2>
<h3>Summary</h3>
<ul>{"".join(f"<li>{s}</li>" for s in winners(summary, store.input_unit,
                                                              store.output_unit))}</ul>
{html_summary}
<h3>Designs</h3>
{_designs_html(store)}
<h3>The sampled loop, linearized (nominal plant)</h3>
{analysis_html(store, lambda frame: _table(frame, css="designs"))}
<h3>Worst runs, and how to repeat them</h3><ul>{worst_html}</ul>
<h3>Responses</h3>{figures["responses"]}
<h3>Sensitivity</h3>{figures["sensitivity"]}
<h3>Heatmaps</h3>{figures["heatmap"]}
""", summary


def _outcome_text(row: pd.Series, unit: str) -> str:
    """A run's status as the worst-runs list gives it: ``ok, max |e| = 0.1 rad, final
    |e| = 0.01 rad``, ``lost, max |e| = 0.1 rad — why``, ``diverged at t = 1.2 s, …`` or
    ``failed — why``, the errors in the loop's output ``unit`` (rad or m)."""
    status = row["status"]
    text = html.escape(status)
    if status == "diverged" and not pd.isna(row["diverged_at"]):
        text += f" at t = {row['diverged_at']:.4g} s"
    reason = row["error"] if status != "ok" and isinstance(row["error"], str) else ""
    if not pd.isna(row["max_abs_error"]):
        text += f", max |e| = {row['max_abs_error']:.3g} {unit}"
        if not reason:  # a lost run's reason gives its final |e| or its growth
            text += f", final |e| = {row['final_abs_error']:.3g} {unit}"
    return text + (f" — {html.escape(reason)}" if reason else "")


def _stem(index: int, plant: str) -> str:
    """The part of a plant's PNG file names after the figure's name."""
    return f"{index}_{''.join(c if c.isalnum() else '_' for c in plant)}"


def report_files(store: Store) -> list[str]:
    """The names of the files the report of ``store`` writes, ``report.html`` last."""
    plants = sorted(store.runs["plant"].unique())
    figures = [f"{figure}_{_stem(index, plant)}.png" for index, plant in enumerate(plants)
               for figure in ("responses", "sensitivity", "heatmap")]
    return sorted([*figures, "summary.csv", "runs.csv"]) + ["report.html"]


def build_report(out: str | Path | Store, metric: str = "max_abs_error") -> Path:
    """Write ``out/report.html`` (self-contained) and its PNG and CSV files beside it.

    All the files or none: each target is checked before anything is drawn, and a
    failure while moving them in puts back what was there.

    Parameters
    ----------
    out : path or Store
        A sweep's result folder (or the store :func:`~gpi_cosim.report.load_store`
        read from it).
    metric : str
        The metric of the sensitivity plots and heatmaps (one of ``METRIC_KEYS``).

    Returns
    -------
    Path
        The report file.

    Raises
    ------
    GpiCosimError
        If ``out`` holds no sweep results, or a file of the report cannot be written.
    """
    if metric not in METRIC_KEYS:
        raise GpiCosimError(f"unknown metric {metric!r}; use one of {', '.join(METRIC_KEYS)}")
    store = out if isinstance(out, Store) else load_store(out)
    names = report_files(store)
    again = shlex.join(["gpi-cosim", "report", str(store.out)])
    check_targets(store.out, names, again)
    step(f"{len(store.runs)} runs of {store.out}, {len(names)} files to write")
    staging = staging_folder(store.out)
    try:
        try:
            _write_report(store, metric, staging)
        except OSError as error:
            raise GpiCosimError(f"{store.out}: cannot write the report "
                                f"({error.strerror or error}); make room on the disk or "
                                f"make the folder writable, then run `{again}` again") \
                from None
        publish(staging, store.out, names, again)
    finally:
        remove_staging(staging)
    return store.out / "report.html"


def _write_report(store: Store, metric: str, folder: Path) -> None:
    """Write report.html, its PNG figures and the CSV tables of ``store`` into ``folder``."""
    sections, summaries = [], []
    for index, (plant, runs) in enumerate(store.runs.groupby("plant", sort=True)):
        part = store.subset(runs)
        step(f"figures and tables of {plant} ({len(runs)} runs)")
        section, summary = _plant_section(part, plant, index, metric, folder)
        sections.append(section)
        summaries.append(summary)
    step("summary.csv, runs.csv and report.html")
    pd.concat(summaries).to_csv(folder / "summary.csv", index=False)
    table = store.runs[["run_id", *store.keys, "plant", "controller", "status", *METRIC_KEYS,
                        "diverged_at", "error"]]
    table.to_csv(folder / "runs.csv", index=False)
    manifest = store.manifest
    fmus = "".join(f"<br>{html.escape(Path(p).name)}: <code>{h}</code>"
                   for p, h in manifest.get("fmu_sha256", {}).items())
    packages = ", ".join(f"{k} {v}" for k, v in manifest.get("packages", {}).items())
    swept = ", ".join(f"<code>{html.escape(k)}</code>" for k in store.keys) or "nothing"
    progress = store.progress or progress_of(store)
    title = "" if progress.complete else " (incomplete sweep)"
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>gpi-cosim report: {html.escape(manifest.get('scenario', ''))}{title}</title>
<style>{_STYLE}</style></head><body>
<h1>Robustness report: {html.escape(manifest.get('scenario', ''))}{title}</h1>
{_banners(progress)}
<p>{len(store.runs)} runs of <code>{html.escape(manifest.get('scenario_file', ''))}</code>:
{html.escape(progress.counts_text())}. Swept: {swept}.
Medians are over the runs that finished ok, the worst over every run
(a diverged or failed one as +inf); the success rate counts the runs not ok.</p>
<p class="legend"><b>Verdicts.</b> {html.escape(CRITERION)} Lost runs are marked in
orange, the others that did not end ok in red.</p>
{"".join(sections)}
<h2>Every run</h2><p>Click a column to sort.</p>
<div class="wide">{_table(table, bad_status=True, store=store)}</div>
<footer><p>scenario sha256 <code>{manifest.get('scenario_sha256', '?')}</code>{fmus}<br>
{html.escape(packages)}<br>generated {datetime.now(timezone.utc):%Y-%m-%d %H:%M UTC}
by gpi-cosim</p></footer>
<script>{_SORT_SCRIPT}</script>
</body></html>
"""
    (folder / "report.html").write_text(page, encoding="utf-8")


def _banners(progress: Progress) -> str:
    """The boxes at the top of the page: an incomplete sweep, runs that did not end ok."""
    boxes = []
    if not progress.complete:
        restore = ("Restore the scenario file it names (it is gone), then finish"
                   if progress.scenario_missing else "Finish")
        boxes.append(
            f'<div class="incomplete"><b>Incomplete sweep: {progress.missing} of the '
            f"{progress.planned} planned runs are missing.</b> This report shows the "
            f"{progress.stored} finished runs ({html.escape(progress.counts_text())})"
            f". {restore} the sweep with <code>{html.escape(progress.finish)}</code> "
            "(it resumes: it runs only what is missing), then build this report again with "
            f"<code>{html.escape(progress.report_again)}</code>.</div>")
    if progress.not_ok:
        bad = html.escape(progress.counts_text(ok=False))
        retry = (f" The {progress.retried} that timed out or were killed from outside run "
                 f"again with <code>{html.escape(progress.finish)}</code>."
                 if progress.retried else "")
        if progress.counts.get("failed"):
            retry += (" The failed ones run again with <code>"
                      f"{html.escape(progress.finish)} --retry-failed</code>.")
        boxes.append(
            f'<div class="failures"><b>{progress.not_ok} of the {progress.stored} runs '
            f"shown did not finish ok: {bad}.</b> They count against the success rates, and "
            f"are listed, lost ones in orange and the others in red, under Worst runs and "
            f"Every run.{retry}</div>")
    return "\n".join(boxes)
