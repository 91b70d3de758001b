"""Robustness reports: complete in the awkward cases, and rendered by a real browser."""

import html
import re
from pathlib import Path

import browser
import numpy as np
import pandas as pd
import pytest
from paper import paper_data, write_scenario
from third_party_fmus import built

from gpi_cosim.batch.sweep import SweepOptions, run_sweep
from gpi_cosim.errors import GpiCosimError
from gpi_cosim.report import (
    Store,
    binned_statistics,
    build_report,
    heatmap_figure,
    load_store,
    sensitivity_figure,
    summary_table,
    winners,
)
from gpi_cosim.sim.metrics import METRIC_KEYS
from gpi_cosim.sim.verdict import CRITERION

ROOT = Path(__file__).resolve().parents[1]
SERIAL = SweepOptions(executor="serial", progress=False)


def sweep(tmp_path, name, data, options=SERIAL):
    """Write the scenario file, run its sweep (serially by default) into tmp_path/name."""
    path = write_scenario(tmp_path, data, f"{name}.toml")
    out = tmp_path / name
    run_sweep(path, out, options)
    return out


@pytest.fixture(scope="module")
def awkward(tmp_path_factory):
    """A diverged run, a failed run (a crash in the FMU) and a single-valued axis."""
    fmu = built("FaultyLink")[2]
    data = paper_data("single_link", simulation__stop_time=1.5)
    data["plant"] = {"fmu": str(fmu), "input": "T", "output": "theta", "velocity": "omega",
                     "parameters": {"m": 0.5, "l": 0.4, "g": 9.8, "theta0": "pi",
                                    "crash_above": 0.6}}
    data["controller"]["model"] = {"kind": "single_link"}  # an FMU file names no model
    data["events"] = [{"time": 0.8, "parameter": "m", "factor": 1.5}]
    data["sweep"] = {"grid": {
        "controller.sample_period": [0.001, 0.2],       # 0.2 s diverges
        "events[0].parameter": ["m", "l"],               # m jumps past crash_above: failed
        "controller.design.chi": [0.85],                 # single-valued
    }}
    return sweep(tmp_path_factory.mktemp("report"), "awkward", data,
                 SweepOptions(workers=2, progress=False))


def test_awkward_sweep_still_yields_a_complete_report(awkward):
    statuses = set(pd.read_parquet(awkward / "runs.parquet")["status"])
    # GPI m = 1 ends 1.5 s with the offset of the heavier link: lost, not ok
    assert {"lost", "diverged", "failed"} <= statuses
    page = build_report(awkward).read_text()
    assert html.escape(CRITERION) in page and '<tr class="lost">' in page
    for heading in ("Summary", "Worst runs", "Responses", "Sensitivity", "Heatmaps",
                    "Every run"):
        assert f">{heading}" in page
    assert len(re.findall(r'<img alt="[^"]+" src="data:image/png;base64,', page)) == 3
    assert "died of SIGSEGV" in page  # the failed run's reason, in the table
    for name in ("summary.csv", "runs.csv"):
        assert (awkward / name).is_file()
    assert len(list(awkward.glob("*.png"))) == 3
    assert "scenario sha256" in page and "FaultyLink_fmi2.fmu" in page
    assert not list(awkward.glob(".report-*"))  # the staging folder is gone


def texts(fig):
    return " ".join(t.get_text() for ax in fig.axes for t in ax.texts)


def test_empty_plots_are_labelled(awkward):
    store = load_store(awkward)
    assert store.axes == ["controller.sample_period"]
    line = heatmap_figure(store)  # one swept axis: a line plot (here none ok: its marks)
    assert "needs" not in texts(line) and "×" in texts(line)
    store.keys = ["controller.design.chi"]
    assert "no swept numeric axis" in texts(sensitivity_figure(store))
    assert "needs a swept numeric axis" in texts(heatmap_figure(store))


def known_store(tmp_path):
    """Two controllers whose runs have metric values known by construction.

    ``a``: 9 ok runs with max |e| = 1, …, 9 rad and IAE ten times that, and one
    diverged run with max |e| = 100 rad that no statistic may count; ``b``: 9 ok runs
    with max |e| = 11, …, 19 rad and IAE = 1, …, 9 rad·s, and one lost run with the
    smallest values of all, which must not win either. So ``a`` wins on max |e| (median
    5 vs 15), ``b`` on IAE (median 5 vs 50), and 90 % of each succeed.
    """
    k = np.arange(1.0, 10.0)
    rows = [{"controller": "a", "status": "ok", "max_abs_error": v, "iae": 10 * v} for v in k]
    rows.append({"controller": "a", "status": "diverged", "max_abs_error": 100.0,
                 "iae": 0.01})
    rows += [{"controller": "b", "status": "ok", "max_abs_error": 10 + v, "iae": v} for v in k]
    rows.append({"controller": "b", "status": "lost", "max_abs_error": 1e-3, "iae": 1e-3})
    runs = pd.DataFrame(rows)
    for metric in METRIC_KEYS:
        if metric not in runs:
            runs[metric] = np.nan
    runs["run_id"] = [f"r{i}" for i in range(len(runs))]
    return Store(tmp_path, runs, {}, [])


def test_summary_and_winners_follow_the_runs_by_construction(tmp_path):
    summary = summary_table(known_store(tmp_path)).set_index("controller")
    a, b = summary.loc["a"], summary.loc["b"]
    assert (a["runs"], a["ok"], a["lost"], a["diverged"], a["success_rate"]) == \
        (10, 9, 0, 1, 0.9)
    assert (b["runs"], b["ok"], b["lost"], b["diverged"], b["success_rate"]) == \
        (10, 9, 1, 0, 0.9)
    # the median is over the ok runs; the worst over every run: a diverged run is +inf,
    # a lost one (which ran to its stop time) counts with its value
    assert (a["max_abs_error_median"], a["max_abs_error_worst"]) == (5.0, np.inf)
    assert (b["max_abs_error_median"], b["max_abs_error_worst"]) == (15.0, 19.0)
    assert (a["iae_median"], b["iae_median"]) == (50.0, 5.0)
    sentences = winners(summary.reset_index())
    assert sentences == ["IAE: <b>b</b> (median 5 rad·s, 9 of 10 runs ok; a 50, 9 of 10 "
                         "runs ok)",
                         "max |e|: <b>a</b> (median 5 rad, 9 of 10 runs ok; b 15, 9 of 10 "
                         "runs ok)",
                         "success rate: a 90% (1 diverged), b 90% (1 lost)"]
    assert winners(summary.reset_index().iloc[:1]) == [
        "only one controller was swept: nothing to compare"]


def test_a_controller_that_tracks_in_fewer_runs_never_wins_on_the_runs_it_kept(tmp_path):
    """A robustness sweep: ``fragile`` is ok only without the jump, where its error is the
    smallest of all, and lost in the 6 jumped runs (up to 1.28 rad); ``robust`` is ok in
    all 7. ``robust`` wins every metric, and ``fragile``'s worst is its lost runs'."""
    rows = [{"controller": "fragile", "status": "ok", "max_abs_error": 0.002, "iae": 7e-4}]
    rows += [{"controller": "fragile", "status": "lost", "max_abs_error": v, "iae": 2 * v}
             for v in (0.2, 0.4, 0.6, 0.8, 1.0, 1.28)]
    rows += [{"controller": "robust", "status": "ok", "max_abs_error": 0.01 * (k + 1),
              "iae": 0.04} for k in range(7)]
    runs = pd.DataFrame(rows)
    for metric in METRIC_KEYS:
        if metric not in runs:
            runs[metric] = np.nan
    runs["run_id"] = [f"r{i}" for i in range(len(runs))]
    summary = summary_table(Store(tmp_path, runs, {}, []))
    worst = summary.set_index("controller")["max_abs_error_worst"]
    assert (worst["fragile"], worst["robust"]) == (1.28, 0.07)
    sentences = winners(summary)
    assert sentences[0].startswith("IAE: <b>robust</b> (median 0.04 rad·s, 7 of 7 runs ok; "
                                   "fragile 0.0007, 1 of 7 runs ok)"), sentences
    assert sentences[1].startswith("max |e|: <b>robust</b>"), sentences


def test_percentile_bands_are_the_ok_runs_deciles():
    """Per swept value: 10/50/90 % of the ok runs (linear interpolation), and success."""
    ok = [{"h": 0.1, "status": "ok", "max_abs_error": float(v)} for v in range(11)]
    group = pd.DataFrame(ok + [
        {"h": 0.1, "status": "failed", "max_abs_error": 1000.0},   # not in the bands
        {"h": 0.2, "status": "diverged", "max_abs_error": 7.0},
        {"h": 0.2, "status": "failed", "max_abs_error": np.nan},
    ])
    x, median, low, high, success = binned_statistics(group, "h", "max_abs_error")
    assert list(x) == [0.1, 0.2]
    assert (low[0], median[0], high[0]) == (1.0, 5.0, 9.0)  # 0..10: deciles 1, 5, 9
    assert success == [11 / 12, 0.0]
    assert all(np.isnan(v[1]) for v in (low, median, high))  # no ok run at h = 0.2


def test_worst_run_command_reproduces_it(awkward, tmp_path):
    store = load_store(awkward)
    from gpi_cosim.report import reproduce_command, worst_runs

    for status in ("lost", "diverged"):  # the run and its verdict, repeated
        run = worst_runs(store).query(f"status == '{status}'").iloc[0]
        command = reproduce_command(store, run).replace(f"out/{run['run_id']}",
                                                        str(tmp_path / status))
        import shlex

        from gpi_cosim.cli import main

        assert main(shlex.split(command)[1:]) == 1  # not ok
        import json

        metrics = json.loads((tmp_path / status / "metrics.json").read_text())
        assert metrics["status"] == status
        assert metrics["max_abs_error"] == pytest.approx(run["max_abs_error"], rel=1e-12)


@pytest.mark.chromium
def test_report_renders_in_headless_chromium(awkward):
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is a test extra")
    from selenium.webdriver.chrome.service import Service

    binary, driver_path = browser.chromium()
    path = build_report(awkward)
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--disable-quic", "--window-size=1200,900"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    try:
        driver.get(path.as_uri())
        sizes = driver.execute_script(
            "return Array.from(document.images).map(i => [i.complete, i.naturalWidth, "
            "i.naturalHeight])")
        assert len(sizes) == 3
        assert all(done and w > 0 and h > 0 for done, w, h in sizes), sizes
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert errors == []
        # the run table sorts on a click, by the page's own script
        table = driver.find_elements("css selector", "table.sortable")[-1]
        status = [th.text for th in table.find_elements("css selector", "th")].index("status")
        table.find_elements("css selector", "th")[status].click()
        column = driver.execute_script(
            f"return Array.from(arguments[0].tBodies[0].rows).map(r => r.cells[{status}]"
            ".textContent)", table)
        assert column == sorted(column) and len(set(column)) == 3
    finally:
        driver.quit()


def test_sweep_report_from_the_command_line(tmp_path, capsys):
    from gpi_cosim.cli import main

    data = paper_data("single_link", simulation__stop_time=1.0)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]}}
    path = write_scenario(tmp_path, data)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--serial", "--report"]) == 0
    assert (out / "report.html").is_file()
    assert main(["report", str(out)]) == 0
    capsys.readouterr()  # the sweep's progress bar
    assert main(["report", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no manifest.json" in err[0]


def test_axis_units_come_from_the_key_or_the_fmu(tmp_path):
    data = paper_data("single_link", simulation__stop_time=0.5)
    data["sweep"] = {"grid": {"plant.parameters.m": [0.5, 0.6]}}
    store = load_store(sweep(tmp_path, "units", data))
    assert store.unit("plant.parameters.m") == "kg"  # declared by the FMU
    assert store.unit("controller.sample_period") == "s"
    assert store.unit("events[0].factor") == "× nominal"


def all_diverged(tmp_path):
    data = paper_data("single_link", simulation__stop_time=1.5)
    data["sweep"] = {"grid": {"controller.sample_period": [0.15, 0.2, 0.25],
                              "controller.kind": ["gpi", "backward_difference"],
                              "controller.design.wn": [2.0, 2.5]}}
    return write_scenario(tmp_path, data, "diverged.toml")


def test_a_sweep_where_no_run_finished_ok_still_gets_a_complete_report(tmp_path, capsys):
    from gpi_cosim.cli import main

    path, out = all_diverged(tmp_path), tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--serial", "--report"]) == 0
    assert set(pd.read_parquet(out / "runs.parquet")["status"]) == {"diverged"}
    page = (out / "report.html").read_text()
    assert len(re.findall(r'<img alt="[^"]+" src="data:image/png;base64,', page)) == 3
    assert len(list(out.glob("*.png"))) == 3 and (out / "summary.csv").is_file()
    store = load_store(out)
    for figure in (sensitivity_figure(store), heatmap_figure(store)):
        assert "no run finished ok: nothing to plot" in texts(figure)
    # the same when every run failed
    store.runs["status"] = "failed"
    for figure in (sensitivity_figure(store), heatmap_figure(store)):
        assert "no run finished ok: nothing to plot" in texts(figure)


def test_a_report_that_fails_leaves_nothing_half_written(tmp_path, monkeypatch):
    import gpi_cosim.report.html

    data = paper_data("single_link", simulation__stop_time=0.5)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]}}
    out = sweep(tmp_path, "store", data)
    before = sorted(p.name for p in out.iterdir())

    def broken(*args, **kwargs):
        raise RuntimeError("test: the heatmap failed")

    monkeypatch.setattr(gpi_cosim.report.html, "heatmap_figure", broken)
    with pytest.raises(RuntimeError, match="the heatmap failed"):
        build_report(out)
    assert sorted(p.name for p in out.iterdir()) == before
    monkeypatch.undo()
    assert build_report(out) == out / "report.html"
    assert not list(out.glob(".report-*"))


def test_a_store_without_rows_gives_one_line(tmp_path, capsys):
    import pyarrow.parquet as pq

    from gpi_cosim.cli import main

    data = paper_data("single_link", simulation__stop_time=0.5)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"]}}
    out = sweep(tmp_path, "store", data)
    runs = pq.read_table(out / "runs.parquet")
    pq.write_table(runs.slice(0, 0), out / "runs.parquet")
    (out / "journal.jsonl").unlink()
    capsys.readouterr()
    assert main(["report", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"gpi-cosim: error: {out}: the store holds no finished run yet; run "
                   f"`gpi-cosim sweep {tmp_path / 'store.toml'} --out {out.resolve()}` "
                   "(it resumes) first"]
    assert not (out / "report.html").exists() and not list(out.glob("*.png"))
    with pytest.raises(GpiCosimError, match="unknown metric 'nosuch'"):
        build_report(out, metric="nosuch")


def test_the_design_table_states_every_controller_and_its_poles_are_the_gains_roots(
        tmp_path):
    """One row per controller, from the scenario of one of its runs. Its tracking poles
    are the roots of s^(n+m) + k_{n+m−1} s^(n+m−1) + … + k_0 (so their polynomial gives
    the gains back); the observer's are observer_speed times the roots of the leading
    part s^2 + k_{n+m−1} s + k_{n+m−2} (n = 2), the GPI observer's n + p = 3 all at
    −observer_speed times its tracking poles' modulus wn (a complex pair: |root| = wn)."""
    from gpi_cosim.report.designs import design_table

    data = paper_data("single_link", simulation__stop_time=0.3)
    data["controller"]["torque_limit"] = 20.0
    data["sweep"] = {"zip": {"controller": {
        "controller.kind": ["gpi", "gpi", "observer", "backward_difference", "gpi_observer"],
        "controller.integrals": [1, 2, 1, 1, 0]}},
        "grid": {"controller.sample_period": [0.001, 0.002]}}
    store = load_store(sweep(tmp_path, "designs", data))
    designs = {d.controller: d for d in design_table(store)}
    assert sorted(designs) == ["backward_difference m=1", "gpi m=1", "gpi m=2",
                               "gpi_observer m=0", "observer m=1"]
    speed = 5.0  # observer_speed's default
    for d in designs.values():
        assert d.sample_periods == (0.001, 0.002) and d.torque_limits == (-20.0, 20.0)
        assert len(d.gains) == 2 + d.integrals and len(d.tracking_poles) == len(d.gains)
        assert np.allclose(np.poly(d.tracking_poles)[1:], d.gains, rtol=1e-9)
        assert np.all(d.tracking_poles.real < 0)
    observer = designs["observer m=1"]
    leading = np.roots([1.0, *observer.gains[:2]])
    assert np.allclose(sorted(observer.observer_poles, key=lambda s: s.imag),
                       sorted(speed * leading, key=lambda s: s.imag), rtol=1e-9)
    gpi_observer = designs["gpi_observer m=0"]
    wn = abs(gpi_observer.tracking_poles[0])  # the design's wn in physical time:
    assert wn == pytest.approx(2.0 * (9.8 / 0.4) ** 0.5, rel=1e-12)  # 2 at ω0 = √(g/l)
    assert gpi_observer.observer_bandwidth == pytest.approx(speed * wn, rel=1e-12)
    assert len(gpi_observer.observer_poles) == 3  # n + p = 2 + 1
    # a triple eigenvalue is computed to about eps^(1/3) of its size
    assert np.allclose(gpi_observer.observer_poles, -speed * wn, rtol=1e-3)
    for name in ("gpi m=1", "gpi m=2", "backward_difference m=1"):
        assert designs[name].observer_poles is None
    page = build_report(store).read_text()
    table = page[page.index("<h3>Designs</h3>"):page.index("<h3>Worst runs")]
    for name in designs:
        assert f">{name}<" in table
    assert "±20 N·m" in table and "observer_bandwidth" in table
