"""Sweep throughput: the per-run fixed cost of a processes sweep, the default executor
against ``--serial`` on the shipped sweeps, and its speed-up on a 2000-run sweep.

Every figure is measured in this run, beside its baseline (the machine is shared and
noisy): each is the best of ``--repeat`` measurements (default 3), interleaved.

``fixed`` (issue 23, "Per-run fixed cost", goal <= 5 %)
    A 200-run sweep (ωn × β, 20 × 10) of the paper's single-link loop with h = 1 ms over
    2 s, so 2000 controller steps per run, with ``--serial`` and in a 1-worker processes
    sweep. The fixed cost is the CPU time a run costs beyond its loop
    (:func:`gpi_cosim.sim.loop.run_loop`), both measured in the same runs, so that the
    machine's speed, which drifts on a shared host, cancels: from the end of the first
    run to the end of the last (start-up and wind-down left out), the CPU time of this
    process (planning each run's scenario, the pipe, the store) and of the worker (its
    own CPU clock, noted by a ``sitecustomize`` hook when each run ends), less the
    loops' thread CPU time. Measured for the Python loop (``simulation.engine =
    "python"``, issue 23's measure), then for the loop in C, which is about 5 times
    shorter, so that the same fixed cost is a larger fraction of it. Then the host's
    caches: the same Python work back to back, right after each run's loop in C, and
    after sleeping as long (on a shared host it runs several times slower after a few
    milliseconds away, whatever ran meanwhile: most of the fixed cost is that).
``shipped`` (issue 23, "Small sweeps", goal: the default never slower than ``--serial``
    by more than 10 %): first the start-up of a pool of 2 workers (until both are
    ready: the ``POOL_STARTUP`` that ``auto`` weighs), then the wall time of each
    ``scenarios/sweep_*.toml`` and ``scenarios/robustness_paper.toml`` with the default
    executor (``auto``: processes, threads or serial, its choice printed) ÷ with
    ``serial``.
``large`` (goal >= 1.8 on 2 cores): a 2000-run sweep of the same loop (200 × 10),
    ``serial`` wall time ÷ the default executor's, ÷ ``--workers 2``'s (the pool
    forced, whatever the load) and ÷ ``--threads 2``'s (which a pool's start-up does not
    burden, but the GIL-held part of each run does), for the loop in C and for the
    Python loop (which gains nothing in threads); then the runs
    per second of the loop in C ÷ the Python loop's in each executor (issue 24, "Sweep
    throughput", goal >= 2). Beside it, the machine's own parallel
    capacity now: the throughput ratio of 2 to 1 processes of a pure CPU loop, which
    bounds what any 2-worker sweep can reach (other work on the machine lowers it).

Run: ``python bench/sweep_throughput.py [--only fixed|shipped|large] [--repeat N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gpi_cosim.batch.run as run_module  # noqa: E402
import gpi_cosim.sim.loop as loop  # noqa: E402
from gpi_cosim import load_scenario  # noqa: E402
from gpi_cosim.batch.plan import plan_sweep  # noqa: E402
from gpi_cosim.batch.store import ResultStore  # noqa: E402
from gpi_cosim.batch.sweep import SweepOptions, run_sweep  # noqa: E402

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

SHIPPED = sorted((ROOT / "scenarios").glob("sweep_*.toml")) + \
    [ROOT / "scenarios" / "robustness_paper.toml"]


def scenario(runs: int, engine: str = "auto"):
    """The paper single link's 2 s loop, swept over ``runs`` designs (ωn × β), its loop
    run by ``engine`` (``simulation.engine``)."""
    data = tomllib.loads((ROOT / "scenarios" / "paper_single_link.toml").read_text())
    data["simulation"]["engine"] = engine
    betas = 10 if runs >= 10 else runs
    wns = max(1, runs // betas)
    data["sweep"] = {"grid": {
        "controller.design.wn": [1.0 + 0.01 * i for i in range(wns)],
        "controller.design.beta": [1.0 + 0.25 * i for i in range(betas)]}}
    data["name"] = "bench_sweep"
    return load_scenario(data)


def sweep(plan, out: Path, **options) -> float:
    """Wall time [s] of the sweep (start-up included)."""
    summary = run_sweep(plan, out, SweepOptions(progress=False, **options))
    assert summary.ran == len(plan.runs), summary
    return summary.wall_time


_SPIN = "import time; t = time.perf_counter(); sum(range(30_000_000)); " \
        "print(time.perf_counter() - t)"


def parallel_capacity() -> float:
    """Throughput of 2 concurrent CPU-bound processes relative to 1."""
    def spin(count: int) -> float:
        processes = [subprocess.Popen([sys.executable, "-c", _SPIN], stdout=subprocess.PIPE,
                                      text=True) for _ in range(count)]
        return max(float(p.communicate()[0]) for p in processes)

    return 2 * spin(1) / spin(2)


#: Installed as ``sitecustomize`` in the worker processes of :func:`fixed` (the folder is
#: on the parent's ``sys.path``, which a worker's ``PYTHONPATH`` copies): it times each
#: run's loop (``run_loop``, thread CPU) and notes the worker's CPU when each run ends,
#: then writes both, at exit, as ``<pid>.json`` in ``$GPI_BENCH_MARKS``.
_MARKS_HOOK = """
import atexit, json, os, time
if os.environ.get("GPI_BENCH_MARKS"):
    import gpi_cosim.batch.run as _run
    import gpi_cosim.sim.loop as _loop
    _marks = []
    _real_loop, _real_execute = _loop.run_loop, _run.execute_run

    def _timed_loop(*args, **kwargs):
        started = time.thread_time()
        try:
            return _real_loop(*args, **kwargs)
        finally:
            _marks.append([time.thread_time() - started])

    def _timed_execute(*args, **kwargs):
        try:
            return _real_execute(*args, **kwargs)
        finally:
            _marks[-1].append(time.process_time())

    def _write():
        path = os.path.join(os.environ["GPI_BENCH_MARKS"], f"{os.getpid()}.json")
        with open(path, "w") as file:
            json.dump(_marks, file)

    _loop.run_loop, _run.execute_run = _timed_loop, _timed_execute
    atexit.register(_write)
"""


class Marks:
    """The same hooks in this process (``serial``), and the CPU time [s] of this process
    when each row reaches the store."""

    def __init__(self):
        self.runs: list[list[float]] = []
        self.rows: list[float] = []

    def __enter__(self):
        self.saved = loop.run_loop, run_module.execute_run, ResultStore.append
        real_loop, real_execute, real_append = self.saved

        def timed_loop(*args, **kwargs):
            started = time.thread_time()
            try:
                return real_loop(*args, **kwargs)
            finally:
                self.runs.append([time.thread_time() - started])

        def timed_execute(*args, **kwargs):
            try:
                return real_execute(*args, **kwargs)
            finally:
                self.runs[-1].append(time.process_time())

        def timed_append(store, row):
            try:
                return real_append(store, row)
            finally:
                self.rows.append(time.process_time())

        loop.run_loop, run_module.execute_run, ResultStore.append = \
            timed_loop, timed_execute, timed_append
        return self

    def __exit__(self, *exc_info):
        loop.run_loop, run_module.execute_run, ResultStore.append = self.saved


def steady(rows: list[float], runs: list[list[float]],
           parent_runs: bool) -> tuple[float, float, float]:
    """(CPU per run, loop per run, this process's share of the CPU) [s] in steady state:
    from the end of the first run to the end of the last, in the worker (``runs``:
    [loop, CPU at the run's end]) and, for a pool, in this process (``rows``: its CPU when
    each row is stored)."""
    n = len(runs) - 1
    loop_time = sum(r[0] for r in runs[1:]) / n
    parent = (rows[-1] - rows[0]) / (len(rows) - 1)
    if parent_runs:  # serial: the runs are in this process, between its rows
        return parent, loop_time, parent
    return (runs[-1][1] - runs[0][1]) / n + parent, loop_time, parent


def fixed(tmp: Path, repeat: int, runs: int, engine: str = "python") -> None:
    plan = plan_sweep(scenario(runs, engine))
    n = len(plan.runs)
    steps = round(plan.scenarios[0].simulation.stop_time
                  / plan.scenarios[0].controller.sample_period)
    hook = tmp / "hook"
    if not hook.is_dir():
        hook.mkdir()
        (hook / "sitecustomize.py").write_text(_MARKS_HOOK)
        sys.path.append(str(hook))
    best: dict[str, tuple[float, float, float]] = {}  # (fraction, loop, this process)
    for r in range(repeat):
        with Marks() as serial:
            sweep(plan, tmp / f"serial{engine}{r}", executor="serial")
        marks = tmp / f"marks{engine}{r}"
        marks.mkdir()
        os.environ["GPI_BENCH_MARKS"] = str(marks)
        try:
            with Marks() as parent:
                sweep(plan, tmp / f"w1-{engine}{r}", workers=1)
        finally:
            del os.environ["GPI_BENCH_MARKS"]
        (worker,) = [json.loads(f.read_text()) for f in marks.glob("*.json")]
        assert len(worker) == n and len(parent.rows) == n, (len(worker), len(parent.rows))
        for name, (cpu, loop_time, mine) in (
                ("serial", steady(serial.rows, serial.runs, True)),
                ("processes", steady(parent.rows, worker, False))):
            measured = ((cpu - loop_time) / loop_time, loop_time, mine)
            best[name] = min(measured, best.get(name, measured))
    print(f"fixed cost, {engine} loop: {n} runs of {steps} steps (paper single link, 2 s, "
          "h = 1 ms), CPU time per run in steady state (first run to last), beyond the loop "
          f"(run_loop) measured in the same runs; best of {repeat}")
    for name, label in (("serial", "serial executor"),
                        ("processes", "1-worker processes sweep (this process + worker)")):
        fraction, loop_time, _ = best[name]
        print(f"  {label:<50} loop {loop_time * 1e3:6.2f} ms/run   fixed cost "
              f"{fraction:6.1%} of the loop")
    fraction, loop_time, mine = best["processes"]
    print(f"    of which this process {mine * 1e6:.0f} us/run, the worker beyond its loop "
          f"{(fraction * loop_time - mine) * 1e6:.0f} us/run")
    print("  goal (issue 23): the processes sweep's fixed cost <= 5% of the loop")


def cold_caches(repeat: int, runs: int = 200) -> None:
    """The same Python work (building a run's scenario from its plan, as a worker does
    between runs) back to back, right after each run, and after sleeping as long: on a
    shared host the caches are cold again after a few milliseconds, whatever this process
    did meanwhile, and the fixed cost above is mostly that."""
    plan = plan_sweep(scenario(runs, "native"))
    first = plan.scenario_of(0)
    plant = loop.open_plant(first)

    def built(index: int) -> tuple[float, object]:
        started = time.perf_counter()
        scenario_ = plan.scenario_of(index)
        return time.perf_counter() - started, scenario_

    try:
        loop.simulate(first, plant)
        hot = after_run = after_sleep = pause = float("inf")
        for _ in range(repeat):
            hot = min(hot, sum(built(i)[0] for i in range(runs)) / runs)
            spent, ran = 0.0, 0.0
            for index in range(runs):
                seconds, scenario_ = built(index)
                spent += seconds
                started = time.perf_counter()
                loop.simulate(scenario_, plant)
                ran += time.perf_counter() - started
            after_run, pause = min(after_run, spent / runs), min(pause, ran / runs)
            spent = 0.0
            for index in range(runs):
                time.sleep(pause)
                spent += built(index)[0]
            after_sleep = min(after_sleep, spent / runs)
    finally:
        plant.close()
    print(f"host caches: a run's scenario built from the plan in {hot * 1e6:.0f} us back to "
          f"back, {after_run * 1e6:.0f} us right after a run ({pause * 1e3:.1f} ms, its loop "
          f"in C), {after_sleep * 1e6:.0f} us after sleeping as long: {after_run / hot:.1f}x "
          f"and {after_sleep / hot:.1f}x")


def pool_start(tmp: Path, repeat: int) -> None:
    """The wall time from starting a pool of 2 workers until both are ready (imports,
    plant opened), and their CPU time: what ``auto`` weighs as ``POOL_STARTUP``."""
    import resource

    from gpi_cosim.batch.auto import POOL_STARTUP
    from gpi_cosim.batch.pool import WorkerPool
    from gpi_cosim.batch.sweep import _context

    plan = plan_sweep(scenario(40, "native"))
    context = _context(plan, tmp / "pool", SweepOptions(progress=False))
    walls, cpus = [], []
    for _ in range(max(3, repeat)):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        pool = WorkerPool(2)
        started = time.perf_counter()
        busy = pool.launch(context, 2)
        for child in busy:
            child.ensure_started()
        walls.append(time.perf_counter() - started)
        pool.close(finished=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append((after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime) / 2)
    print(f"pool start: 2 workers ready in {min(walls):.2f}-{max(walls):.2f} s of wall time, "
          f"{min(cpus):.2f}-{max(cpus):.2f} s of CPU each (auto weighs POOL_STARTUP = "
          f"{POOL_STARTUP} s)")


def shipped(tmp: Path, repeat: int) -> None:
    pool_start(tmp, repeat)
    print("shipped sweeps: the default executor (auto) vs --serial (goal: ratio <= 1.10)")
    for path in SHIPPED:
        plan = plan_sweep(path, progress=False)
        best: dict[str, float] = {}
        for r in range(repeat):
            order = ("serial", "auto") if r % 2 else ("auto", "serial")  # neither first always
            times = {name: sweep(plan, tmp / f"{path.stem}-{name}{r}",
                                 **({"executor": "serial"} if name == "serial" else {}))
                     for name in order}
            best = {k: min(v, best.get(k, v)) for k, v in times.items()}
        print(f"  {path.name:<28} {len(plan.runs):4d} runs  serial {best['serial']:6.2f} s  "
              f"auto {best['auto']:6.2f} s  auto/serial {best['auto'] / best['serial']:.2f}")


def large(tmp: Path, repeat: int, runs: int) -> None:
    best: dict[str, float] = {}
    for engine in ("native", "python"):
        plan = plan_sweep(scenario(runs, engine))
        for r in range(repeat):
            times = {f"serial {engine}": sweep(plan, tmp / f"large-s{engine}{r}",
                                               executor="serial"),
                     f"auto {engine}": sweep(plan, tmp / f"large-a{engine}{r}"),
                     f"w2 {engine}": sweep(plan, tmp / f"large-w{engine}{r}", workers=2),
                     f"t2 {engine}": sweep(plan, tmp / f"large-t{engine}{r}", threads=2)}
            best = {k: min(v, best.get(k, v)) for k, v in {**best, **times}.items()}
    capacity = max(parallel_capacity() for _ in range(repeat))
    for engine in ("native", "python"):
        serial, auto, w2, t2 = (best[f"{name} {engine}"]
                                for name in ("serial", "auto", "w2", "t2"))
        print(f"large sweep, {engine} loop: {runs} runs  serial {serial:.1f} s  auto "
              f"{auto:.1f} s  speed-up {serial / auto:.2f} (goal >= 1.8); --workers 2 "
              f"{w2:.1f} s, {serial / w2:.2f}; --threads 2 {t2:.1f} s, {serial / t2:.2f}")
    print("  runs per second, native loop ÷ Python loop, same executor: "
          + ", ".join(f"{name} {best[f'{name} python'] / best[f'{name} native']:.2f}"
                      for name in ("serial", "auto", "w2")) + " (issue 24's goal: >= 2)")
    print(f"  machine: 2 CPU-bound processes give {capacity:.2f}x the throughput of 1 "
          "(the ceiling of the speed-up)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("fixed", "shipped", "large"))
    parser.add_argument("--runs", type=int, default=200, help="runs of the fixed-cost sweep")
    parser.add_argument("--large", type=int, default=2000, help="runs of the large sweep")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only in (None, "fixed"):
            fixed(tmp, args.repeat, args.runs, "python")
            fixed(tmp, args.repeat, args.runs, "native")
            cold_caches(args.repeat)
        if args.only in (None, "shipped"):
            shipped(tmp, args.repeat)
        if args.only in (None, "large"):
            large(tmp, max(1, args.repeat - 2), args.large)


if __name__ == "__main__":
    main()
