"""The metrics in C (``trace_metrics.c``) give NumPy's bits, and are used only where they do.

A run whose loop ran in C is judged by its library's ``trace_metrics``: the metrics of
:data:`~gpi_cosim.sim.metrics.METRICS` and the verdict's window peaks. Each value is
compared with :func:`~gpi_cosim.sim.metrics.trace_metrics` and
:func:`~gpi_cosim.sim.verdict.tail_peaks` as 64-bit patterns, on traces of every length
the pairwise sum splits differently (1 to 300 samples, then long ones), on uneven grids,
with values over twenty decades, exact zeros and NaN. Where the C would not give the same
bits (another metric list, another summation), NumPy computes them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from c_library import evict_at_first_load
from paper import paper_scenario

from gpi_cosim import simulate
from gpi_cosim.sim import metrics as metrics_module
from gpi_cosim.sim import native_metrics
from gpi_cosim.sim.loop import build_controller, judge, open_plant
from gpi_cosim.sim.metrics import METRIC_KEYS, trace_metrics
from gpi_cosim.sim.native_library import compiled_loop
from gpi_cosim.sim.verdict import tail_peaks


@pytest.fixture(scope="module")
def library():
    return compiled_loop(build_controller(paper_scenario("single_link")))


@pytest.fixture(scope="module")
def kernel(library):
    found = native_metrics.metrics_kernel(library)
    assert found is not None, "the C metrics disagree with this NumPy's on the probe traces"
    return found


def bits(values) -> list[int]:
    """Each value's 64-bit pattern; every NaN as one pattern (their payloads may differ)."""
    values = np.array(values, dtype=float)
    values[np.isnan(values)] = np.nan
    return values.view(np.int64).tolist()


def numpy_values(t, e, u, window=0.1):
    return [*trace_metrics(t, e, u).values(), *tail_peaks(t, e, window)]


def c_values(kernel, t, e, u, window=0.1):
    metrics, peaks = kernel(t, e, u, window)
    assert tuple(metrics) == METRIC_KEYS
    return [*metrics.values(), *peaks]


def trace(rng, n: int, zeros: bool = False, nan: bool = False):
    t = np.cumsum(rng.uniform(0.2e-3, 1.8e-3, n)) - 0.5
    e = rng.standard_normal(n) * 10.0 ** rng.uniform(-12.0, 8.0, n)
    u = rng.standard_normal(n) * 10.0 ** rng.uniform(-6.0, 4.0, n)
    if zeros:
        e[rng.random(n) < 0.3] = 0.0
        u[: n // 2] = -0.0
    if nan:
        e[rng.integers(n)] = np.nan
    return t, e, u


@pytest.mark.parametrize("lengths", [range(1, 151), range(151, 301),
                                     [511, 1000, 2001, 4097, 8193, 20001, 100001]],
                         ids=["1-150", "151-300", "long"])
def test_the_c_metrics_are_numpys_bits_at_every_length(kernel, lengths):
    rng = np.random.default_rng(len(lengths))
    for n in lengths:
        for zeros in (False, True):
            t, e, u = trace(rng, n, zeros)
            assert bits(c_values(kernel, t, e, u)) == bits(numpy_values(t, e, u)), (n, zeros)


def test_a_nan_and_other_windows_give_numpys_values(kernel):
    rng = np.random.default_rng(5)
    for n in (2, 9, 130, 3000):
        t, e, u = trace(rng, n, nan=True)
        for window in (0.0, 0.05, 0.1, 0.5, 0.6):
            assert bits(c_values(kernel, t, e, u, window)) == \
                bits(numpy_values(t, e, u, window)), (n, window)


def test_a_single_sample_has_zero_integrals_and_no_windows(kernel):
    values = c_values(kernel, np.array([0.25]), np.array([-0.5]), np.array([3.0]))
    assert values[:7] == [0.0, 0.0, 0.0, 0.5, 0.5, 3.0, 3.0]
    assert np.isnan(values[7:]).all()


@pytest.mark.parametrize("factor", [1.1, 1.5], ids=["ok", "lost"])
def test_a_run_in_c_is_judged_by_its_library_with_the_python_runs_verdict(factor,
                                                                           monkeypatch):
    calls = []
    real = native_metrics.MetricsKernel.__call__

    def counted(kernel, t, *args):
        if len(t) == 2001:  # a run's, not a probe trace's
            calls.append(1)
        return real(kernel, t, *args)

    monkeypatch.setattr(native_metrics.MetricsKernel, "__call__", counted)
    python, c = (paper_scenario("single_link", **{"simulation.engine": engine,
                                                  "events": [{"time": 0.9, "parameter": "m",
                                                              "factor": factor}]})
                 for engine in ("python", "native"))
    with open_plant(python) as plant:
        by_python = simulate(python, plant)
        assert calls == [1]  # the C alone, for the loop in Python
        by_c = simulate(c, plant)
    assert by_c.engine == "native" and calls == [1, 1]
    columns = {k: by_python.columns[k] for k in ("time", "error", "control")}
    assert bits([by_python.metrics[k] for k in METRIC_KEYS]) == \
        bits([judge(python, columns, "ok", None)[0][k] for k in METRIC_KEYS])  # NumPy's
    assert bits([by_c.metrics[k] for k in METRIC_KEYS]) == \
        bits([by_python.metrics[k] for k in METRIC_KEYS])
    assert by_c.verdict == by_python.verdict
    assert by_c.verdict.status == ("ok" if factor < 1.2 else "lost")


def test_judge_with_the_kernel_gives_numpys_metrics_and_verdict(kernel):
    scenario = paper_scenario("single_link")
    t = np.linspace(0.0, 2.0, 2001)
    for e in (0.3 * np.exp(-3.0 * t), 1e-4 * np.exp(2.0 * t), 0.02 + 0.0 * t):
        columns = {"time": t, "error": e, "control": np.cos(t)}
        assert judge(scenario, columns, "ok", None, kernel) == \
            judge(scenario, columns, "ok", None)
    columns["error"] = np.where(t < 1.0, 0.1, np.nan)  # a diverged run: up to its last finite row
    assert judge(scenario, columns, "diverged", 1.0, kernel) == \
        judge(scenario, columns, "diverged", 1.0)


def test_numpy_computes_them_where_the_c_has_other_metrics(library, monkeypatch):
    monkeypatch.setattr(native_metrics, "_KERNELS", native_metrics.weakref.WeakKeyDictionary())
    monkeypatch.setattr(native_metrics, "METRIC_KEYS", (*METRIC_KEYS, "overshoot"))
    assert native_metrics.metrics_kernel(library) is None


def test_numpy_computes_them_where_the_c_sums_otherwise(library, monkeypatch):
    def other_sum(t, e, u):  # a NumPy that sums in another order: the last bit differs
        metrics = trace_metrics(t, e, u)
        metrics["iae"] = np.nextafter(metrics["iae"], np.inf)
        return metrics

    monkeypatch.setattr(native_metrics, "_KERNELS", native_metrics.weakref.WeakKeyDictionary())
    monkeypatch.setattr(native_metrics, "trace_metrics", other_sum)
    assert native_metrics.metrics_kernel(library) is None


def test_numpy_computes_them_for_a_library_without_them(monkeypatch):
    class Stale:  # a library built before trace_metrics.c
        def __getattr__(self, name):
            raise AttributeError(name)

    monkeypatch.setattr(native_metrics, "_KERNELS", native_metrics.weakref.WeakKeyDictionary())
    assert native_metrics.metrics_kernel(Stale()) is None


def test_the_c_sums_as_this_numpy_does(kernel):
    """NumPy 2.3 on sums an array pairwise whole; before, 8192 terms at a time."""
    major, minor = (int(part) for part in np.__version__.split(".")[:2])
    assert kernel.block == (0 if (major, minor) >= (2, 3) else 8192)


def test_the_c_sums_in_blocks_where_numpy_does(library, monkeypatch):
    """NumPy before 2.3 summed a long array 8192 terms at a time (its buffer), each block
    pairwise, the blocks one after the other: the probe sees a trace that long, and the
    C then sums so."""
    def blocked(y, t, dt=None):
        y = np.asarray(y, dtype=float)
        dt = np.diff(np.asarray(t, dtype=float)) if dt is None else dt
        terms, total = dt * (y[1:] + y[:-1]) / 2.0, 0.0
        for start in range(0, len(terms), 8192):
            total += terms[start:start + 8192].sum()
        return float(total)

    monkeypatch.setattr(native_metrics, "_KERNELS", native_metrics.weakref.WeakKeyDictionary())
    monkeypatch.setattr(metrics_module, "trapezoid", blocked)
    kernel = native_metrics.metrics_kernel(library)
    assert kernel is not None and kernel.block == 8192
    rng = np.random.default_rng(8)
    for n in (8193, 16385, 30000):
        t, e, u = trace(rng, n)
        assert bits(c_values(kernel, t, e, u)) == bits(numpy_values(t, e, u)), n


def buffered(y, t, dt=None):
    """metrics.trapezoid as NumPy before 2.3 summed: each np.getbufsize() terms in turn."""
    y = np.asarray(y, dtype=float)
    dt = np.diff(np.asarray(t, dtype=float)) if dt is None else dt
    terms, total, block = dt * (y[1:] + y[:-1]) / 2.0, 0.0, np.getbufsize()
    for start in range(0, len(terms), block):
        total += terms[start:start + block].sum()
    return float(total)


@pytest.fixture
def default_buffer():
    previous = np.setbufsize(8192)
    yield
    np.setbufsize(previous)


@pytest.mark.parametrize("probed, used", [(8192, 4096), (1 << 20, 8192)])
def test_the_c_sums_by_the_buffer_numpy_has_when_it_is_called(library, monkeypatch,
                                                              default_buffer, probed, used):
    """np.setbufsize changes the blocks NumPy before 2.3 sums: the C sums by the buffer
    of its call, whatever the buffer was when the probe ran (a large one holds every
    probe trace whole)."""
    monkeypatch.setattr(native_metrics, "_KERNELS", native_metrics.weakref.WeakKeyDictionary())
    monkeypatch.setattr(metrics_module, "trapezoid", buffered)
    np.setbufsize(probed)
    kernel = native_metrics.metrics_kernel(library)
    assert kernel is not None and np.getbufsize() == probed  # the caller's buffer, kept
    np.setbufsize(used)
    assert kernel.block == used
    rng = np.random.default_rng(9)
    for n in (12289, 30000, 50001):
        t, e, u = trace(rng, n)
        assert bits(c_values(kernel, t, e, u)) == bits(numpy_values(t, e, u)), n


def test_a_time_that_is_not_increasing_gives_numpys_values(kernel):
    """Outside the loop's grid: -0.0 terms (dt < 0) sum to NumPy's +0.0, and the windows
    are searchsorted's own (its second search starts from the first one's answer)."""
    t = np.linspace(1.0, 0.0, 20)
    zero = np.zeros(20)
    assert bits(c_values(kernel, t, zero, zero)) == bits(numpy_values(t, zero, zero))
    rng = np.random.default_rng(3)
    t, e, u = rng.uniform(0.0, 1.0, 30), rng.standard_normal(30), rng.standard_normal(30)
    assert bits(c_values(kernel, t, e, u)) == bits(numpy_values(t, e, u))


def test_arrays_of_other_lengths_are_refused_as_numpy_refuses_them(kernel):
    """Not read past their ends by the C: NumPy's error, as without the kernel."""
    t = np.linspace(0.0, 1.0, 10)
    with pytest.raises(ValueError, match="broadcast"):
        kernel(t, t[:5], t)
    with pytest.raises(IndexError):
        kernel(t[:0], t[:0], t[:0])


def test_a_python_loop_without_a_compiler_is_judged_by_numpy(monkeypatch):
    """Where trace_metrics.c cannot be built, the Python loop's metrics are NumPy's: the
    same values."""
    from gpi_cosim.fmi.build import cache
    from gpi_cosim.sim import native_library

    scenario = paper_scenario("single_link", **{"simulation.engine": "python"})
    with_c = simulate(scenario)
    monkeypatch.setattr(native_library, "_METRICS", [])
    monkeypatch.setattr(native_library, "library_folder", lambda: Path("/nonexistent/x"))
    monkeypatch.setattr(cache, "c_compiler", lambda: None)
    assert native_metrics.python_loop_kernel() is None
    assert simulate(scenario).metrics == with_c.metrics


def test_a_python_loop_needs_no_cache_for_its_metrics(monkeypatch, tmp_path):
    """A cache that cannot hold the C (a file) leaves the Python loop's metrics to NumPy:
    a run of a plant already open, which needs no cache, still runs."""
    from gpi_cosim.sim import native_library

    scenario = paper_scenario("single_link", **{"simulation.engine": "python",
                                                "simulation.stop_time": 0.2})
    with open_plant(scenario) as plant:
        expected = simulate(scenario, plant).metrics
        monkeypatch.setattr(native_library, "_METRICS", [])
        (tmp_path / "file").write_text("")
        monkeypatch.setenv("GPI_COSIM_CACHE", str(tmp_path / "file"))
        assert simulate(scenario, plant).metrics == expected
    assert native_library._METRICS == [None]


def test_the_metrics_library_evicted_before_its_load_is_built_again(monkeypatch, tmp_path):
    """Another process's eviction between the check and the load: built again, not NumPy's
    for the rest of the process."""
    from gpi_cosim.sim import native_library

    monkeypatch.setattr(native_library, "library_folder", lambda: tmp_path)
    monkeypatch.setattr(native_library, "_METRICS", [])
    assert native_library.metrics_library() is not None  # built into tmp_path
    monkeypatch.setattr(native_library, "_METRICS", [])
    calls = evict_at_first_load(monkeypatch, native_library)
    assert native_library.metrics_library() is not None
    assert len(calls) == 2 and Path(calls[1]).is_file()


def test_a_sweeps_check_builds_the_python_loops_metrics_before_any_run(monkeypatch,
                                                                        tmp_path):
    """The C of a Python loop's metrics is built by the check, in the command's process,
    not by a worker's first run (whose timeout, and the auto executor's timing, it would
    count against)."""
    from gpi_cosim.batch.plan import plan_sweep
    from gpi_cosim.batch.run import check_plan
    from gpi_cosim.sim import native_library

    monkeypatch.setattr(native_library, "library_folder", lambda: tmp_path)
    monkeypatch.setattr(native_library, "_METRICS", [])
    scenario = paper_scenario("single_link", **{"simulation.engine": "python", "sweep": {
        "grid": {"controller.sample_period": [1e-3, 2e-3]}}})
    check_plan(plan_sweep(scenario, progress=False))
    assert [p.name.startswith("metrics-") for p in tmp_path.glob("*.so")] == [True]
    assert native_library._METRICS[0] is not None
