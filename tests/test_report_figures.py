"""The report's figures compare: one colour scale, panels in a grid, readable axes.

Every store here is built by hand (no simulation), with metric values known by
construction, so each figure's numbers are checked against an independent computation.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gpi_cosim.report import Store, heatmap_figure, sensitivity_figure, summary_table
from gpi_cosim.report.data import COUNTED, verdict_columns
from gpi_cosim.report.figures import line_figure
from gpi_cosim.report.layout import MAX_COLUMNS, PANEL_WIDTH, spans_decades
from gpi_cosim.sim.metrics import METRIC_KEYS, METRICS

H = "controller.sample_period"
WN = "controller.design.wn"


def make_store(rows: list[dict], keys: list[str]) -> Store:
    runs = pd.DataFrame(rows)
    for metric in METRIC_KEYS:
        if metric not in runs:
            runs[metric] = np.nan
    runs["run_id"] = [f"r{i}" for i in range(len(runs))]
    return Store(Path("."), runs, {}, keys)


def grid_store(scales: list[float], names=None, hs=(0.001, 0.002, 0.005, 0.01),
               wns=(1.0, 2.0, 3.0), lost_above: float = 0.008) -> Store:
    """Controller c has max |e| = scale_c · h · wn on each cell, ok below ``lost_above``."""
    names = names or [f"c{i}" for i in range(len(scales))]
    rows = [{"controller": name, H: h, WN: wn, "status": "ok" if h < lost_above else "lost",
             "max_abs_error": scale * h * wn}
            for name, scale in zip(names, scales, strict=True) for h in hs for wn in wns]
    return make_store(rows, [H, WN])


def render(fig):
    """Draw ``fig`` on an Agg canvas (as the report's PNGs are); its renderer."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def colorbars(fig):
    return [ax for ax in fig.axes if getattr(ax, "_colorbar", None) is not None]


def meshes(fig):
    from matplotlib.collections import QuadMesh

    return [c for ax in fig.axes if ax not in colorbars(fig) for c in ax.collections
            if isinstance(c, QuadMesh)]


@pytest.mark.parametrize("scales", [[1.0, 1e3], [1e-4, 1.0, 50.0], [2.0, 3.0, 1e5, 7.0, 1e-2]])
def test_heat_maps_share_one_colour_scale_and_one_colour_bar(scales):
    store = grid_store(scales)
    fig = heatmap_figure(store)
    images = meshes(fig)
    assert len(images) == len(scales)
    # the ok medians of every cell of every controller, computed here: scale · h · wn
    ok = store.runs[store.runs["status"] == "ok"]["max_abs_error"]
    for image in images:
        assert (image.norm.vmin, image.norm.vmax) == pytest.approx((ok.min(), ok.max()))
        assert image.norm is images[0].norm
    bars = colorbars(fig)
    assert len(bars) == 1
    label = bars[0].get_ylabel()
    assert METRICS["max_abs_error"].label in label and "[rad]" in label


@pytest.mark.parametrize("count", range(1, 9))
def test_panels_wrap_into_a_grid_and_titles_are_never_cut(count):
    """Width bounded whatever the number of controllers; long names wrap inside."""
    names = [f"gpi_observer m={i} with a rather long controller label number {i}"
             for i in range(count)]
    fig = heatmap_figure(grid_store([10.0 ** i for i in range(count)], names))
    width, _ = fig.get_size_inches()
    assert width <= MAX_COLUMNS * PANEL_WIDTH + 1.5
    columns = min(count, MAX_COLUMNS)
    assert len(meshes(fig)) == count
    renderer = render(fig)
    box = fig.bbox
    titles = [ax.title for ax in fig.axes if ax.get_title()] + [fig._suptitle]
    for title in titles:
        extent = title.get_window_extent(renderer)
        assert box.x0 - 1 <= extent.x0 and extent.x1 <= box.x1 + 1, title.get_text()
        assert box.y0 - 1 <= extent.y0 and extent.y1 <= box.y1 + 1, title.get_text()
    panel = box.width / columns
    for ax in fig.axes:
        if ax.get_title():  # wrapped to its panel, not wider
            assert ax.title.get_window_extent(renderer).width <= panel


def visible_tick_labels(ax, renderer, which="x"):
    axis = getattr(ax, f"{which}axis")
    return [t for t in axis.get_ticklabels(which="both")
            if t.get_visible() and t.get_text() and
            ax.bbox.x0 - 2 <= t.get_window_extent(renderer).x0 <= ax.bbox.x1 + 2]


def assert_no_overlap(labels, renderer):
    boxes = [t.get_window_extent(renderer) for t in labels]
    for a, b in itertools.combinations(boxes, 2):
        assert not a.overlaps(b), (a, b)


def sample_periods(rng, decades: float, count: int) -> np.ndarray:
    low = 10.0 ** rng.uniform(-4, -2)
    return np.unique(np.round(low * 10.0 ** np.linspace(0, decades, count), 12))


@pytest.mark.parametrize("seed", range(3))
def test_a_sample_period_axis_is_logarithmic_past_a_decade_with_readable_ticks(seed):
    rng = np.random.default_rng(seed)
    for decades, count in ((rng.uniform(0.2, 0.95), int(rng.integers(3, 12))),
                           (rng.uniform(1.05, 4.0), int(rng.integers(3, 30)))):
        hs = sample_periods(rng, decades, count)
        assert spans_decades(hs) == (decades > 1)
        rows = [{"controller": c, H: h, "status": "ok", "max_abs_error": k * h}
                for c, k in (("a", 1.0), ("b", 3.0)) for h in hs]
        store = make_store(rows, [H])
        for fig in (sensitivity_figure(store), line_figure(store, H)):
            renderer = render(fig)
            plotted = [ax for ax in fig.axes if ax.get_xlabel()]
            assert plotted
            for ax in plotted:
                assert ax.get_xscale() == ("log" if decades > 1 else "linear")
                labels = visible_tick_labels(ax, renderer)
                assert len(labels) >= 2  # enough to read the scale by
                if decades > 1:  # the labels are where they say: increasing, 1-2-5 steps
                    values = [float(t.get_text().replace("−", "-")) for t in labels
                              if "10^" not in t.get_text() and "$" not in t.get_text()]
                    assert values == sorted(values)
                assert_no_overlap(labels, renderer)


def test_a_categorical_sample_period_axis_is_in_ms_and_thinned():
    hs = np.round(np.linspace(0.001, 0.04, 40), 6)
    fig = heatmap_figure(grid_store([1.0, 2.0], hs=hs, lost_above=1.0))
    renderer = render(fig)
    for ax in fig.axes[:2]:
        assert ax.get_xlabel() == f"{H} [ms]"
        labels = [t for t in ax.get_xticklabels() if t.get_text()]
        shown = [float(t.get_text()) for t in labels]
        assert set(shown) <= {round(h * 1000, 4) for h in hs}
        assert_no_overlap(labels, renderer)


@pytest.mark.parametrize("count", [1, 2, 4])
def test_a_one_axis_sweep_gets_a_line_plot_of_the_medians(count):
    hs = [0.001, 0.002, 0.005, 0.01, 0.02]
    rows = [{"controller": f"c{c}", H: h, "status": status, "max_abs_error": (c + 1) * h * r}
            for c in range(count) for h in hs
            for r, status in ((1.0, "ok"), (3.0, "ok"), (100.0, "lost" if h > 0.01 else "ok"))]
    store = make_store(rows, [H])
    fig = heatmap_figure(store)
    text = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    assert "needs" not in text
    ax = fig.axes[0]
    # the lost runs at h = 0.02 s, at their true metric 100·k·h, inside the axis
    marks = sorted(t.get_position() for t in ax.texts if t.get_text() == "○")
    assert marks == sorted((0.02, 100.0 * (c + 1) * 0.02) for c in range(count))
    assert ax.get_ylim()[1] >= max(y for _, y in marks)
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert sorted(lines) == [f"c{c}" for c in range(count)]
    for c in range(count):
        x, y = lines[f"c{c}"].get_data()
        assert list(x) == hs
        # median of the ok runs: of (1, 3, 100)·k·h, or of (1, 3)·k·h where 100 is lost
        expected = [(c + 1) * h * (3.0 if h <= 0.01 else 2.0) for h in hs]
        assert np.allclose(y, expected)


@pytest.mark.parametrize("seed", range(5))
def test_verdict_counts_per_controller_are_the_stores(seed):
    rng = np.random.default_rng(seed)
    statuses = ["ok", "lost", "diverged", "failed", "timeout", "killed"]
    weights = rng.dirichlet(np.ones(len(statuses)))
    weights[4:] *= rng.integers(0, 2, size=2)  # timeout, killed: sometimes absent
    weights /= weights.sum()
    rows = [{"controller": f"c{int(rng.integers(0, 3))}", H: 0.001,
             "status": str(rng.choice(statuses, p=weights)), "max_abs_error": 1.0}
            for _ in range(int(rng.integers(20, 120)))]
    store = make_store(rows, [H])
    summary = summary_table(store).set_index("controller")
    counts = pd.crosstab(store.runs["controller"], store.runs["status"])
    present = set(store.runs["status"])
    columns = verdict_columns(store.runs)
    assert columns[:4] == list(COUNTED)
    assert set(columns[4:]) == present - set(COUNTED)
    for name in counts.index:
        for status in set(COUNTED) | present:
            expected = int(counts.loc[name, status]) if status in counts else 0
            assert summary.loc[name, status] == expected
        assert summary.loc[name, "runs"] == counts.loc[name].sum()


@pytest.mark.parametrize("ok_at", [0, 1, 3])
def test_a_line_plot_shows_every_swept_value_even_with_one_ok_run(ok_at):
    """The marks of the runs not ok lie inside the axes, and the layout holds."""
    import warnings

    rs = [0.8, 1.0, 1.2, 1.5]
    rows = [{"controller": "gpi m=2", "plant.parameters.motor.R": r,
             "status": "ok" if i == ok_at else "lost", "max_abs_error": 0.01 + i}
            for i, r in enumerate(rs)]
    fig = heatmap_figure(make_store(rows, ["plant.parameters.motor.R"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "constrained_layout not applied" is a warning
        render(fig)
    ax = fig.axes[0]
    low, high = ax.get_xlim()
    marked = [t.get_position()[0] for t in ax.texts]
    assert sorted(marked) == [r for i, r in enumerate(rs) if i != ok_at]
    assert all(low < x < high for x in rs)


def test_a_heatmap_of_two_drawn_axes_bins_them_by_deciles_and_names_merged_keys():
    """60 Monte Carlo draws of a jump's time and factor (60 distinct values each, more
    than a heat map can give a cell each) and a third key: 10 × 10 decile cells, each
    cell's median the median of the runs it holds (computed here), the axes saying so,
    and the title naming the key the cells merge."""
    rng = np.random.default_rng(4)
    times, factors = rng.uniform(0.5, 1.5, 60), rng.uniform(0.5, 2.0, 60)
    rows = [{"controller": "gpi", "events[0].time": t, "events[0].factor": f,
             "events[0].parameter": "m" if k % 2 else "l", "status": "ok",
             "max_abs_error": 0.01 * f * (1 + t)}
            for k, (t, f) in enumerate(zip(times, factors, strict=True))]
    store = make_store(rows, ["events[0].time", "events[0].factor", "events[0].parameter"])
    fig = heatmap_figure(store)
    (image,) = meshes(fig)
    values = np.asarray(image.get_array()).reshape(10, 10)
    t_edges = np.quantile(times, np.linspace(0, 1, 11))
    f_edges = np.quantile(factors, np.linspace(0, 1, 11))
    i = np.clip(np.searchsorted(f_edges, factors, side="left") - 1, 0, 9)  # y: factor
    j = np.clip(np.searchsorted(t_edges, times, side="left") - 1, 0, 9)    # x: time
    for row in range(10):
        for col in range(10):
            inside = (i == row) & (j == col)
            expected = np.median([r["max_abs_error"] for r, keep in zip(rows, inside,
                                                                           strict=True)
                                  if keep]) if inside.any() else np.nan
            assert values[row, col] == pytest.approx(expected, nan_ok=True), (row, col)
    panel = next(ax for ax in fig.axes if ax not in colorbars(fig))
    assert panel.get_xlabel().endswith("decile bins (midpoints)")
    assert panel.get_ylabel().endswith("decile bins (midpoints)")
    assert "each cell holds every value of events[0].parameter" in \
        " ".join(fig._suptitle.get_text().split())
