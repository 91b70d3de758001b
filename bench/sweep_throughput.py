"""Sweep throughput: the per-run fixed cost of a processes sweep, the default executor
against ``--serial`` on the shipped sweeps, and its speed-up on a 2000-run sweep.

Every figure is measured in this run, beside its baseline (the machine is shared and
noisy): each is the best of ``--repeat`` measurements (default 3), interleaved.

``fixed`` (issue 23, "Per-run fixed cost", goal <= 5 %)
    A 200-run sweep (ωn × β, 20 × 10) of the paper's single-link loop with h = 1 ms over
    2 s, so 2000 controller steps per run. The loop is :func:`gpi_cosim.sim.loop.run_loop`
    alone, timed inside ``simulate()`` on one reused plant in this process; the fixed cost
    is what a run costs beyond it: in ``simulate()`` (start, checks, metrics, verdict), in
    the serial executor, and in a 1-worker processes sweep in steady state (its
    start-up, a 1-run sweep's cost minus one run, subtracted), and inside that worker
    (the journal's ``_wall_time`` of each run, which leaves out the pipe). Costs are CPU
    time (this process's threads and, for the sweeps, the worker processes' too, as
    ``getrusage`` counts them once reaped), which another load on the machine disturbs
    less than wall time.
``shipped`` (issue 23, "Small sweeps", goal: the default never slower than ``--serial``
    by more than 10 %): the wall time of each ``scenarios/sweep_*.toml`` and
    ``scenarios/robustness_paper.toml`` with the default executor (``auto``) ÷ with
    ``serial``.
``large`` (goal >= 1.8 on 2 cores): a 2000-run sweep of the same loop (200 × 10),
    ``serial`` wall time ÷ the default executor's, and ÷ ``--workers 2``'s (the pool
    forced, whatever the load). Beside it, the machine's own parallel
    capacity now: the throughput ratio of 2 to 1 processes of a pure CPU loop, which
    bounds what any 2-worker sweep can reach (other work on the machine lowers it).

Run: ``python bench/sweep_throughput.py [--only fixed|shipped|large] [--repeat N]``.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gpi_cosim.sim.loop as loop  # noqa: E402
from gpi_cosim import load_scenario  # noqa: E402
from gpi_cosim.batch.plan import plan_sweep  # noqa: E402
from gpi_cosim.batch.sweep import SweepOptions, run_sweep  # noqa: E402

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

SHIPPED = sorted((ROOT / "scenarios").glob("sweep_*.toml")) + \
    [ROOT / "scenarios" / "robustness_paper.toml"]


def scenario(runs: int):
    """The paper single link's 2 s loop, swept over ``runs`` designs (ωn × β)."""
    data = tomllib.loads((ROOT / "scenarios" / "paper_single_link.toml").read_text())
    betas = 10 if runs >= 10 else runs
    wns = max(1, runs // betas)
    data["sweep"] = {"grid": {
        "controller.design.wn": [1.0 + 0.01 * i for i in range(wns)],
        "controller.design.beta": [1.0 + 0.25 * i for i in range(betas)]}}
    data["name"] = "bench_sweep"
    return load_scenario(data)


def in_process(plan) -> tuple[float, float]:
    """CPU seconds per run of ``run_loop`` alone and of ``simulate()``, on one reused
    plant, in this process."""
    spent = [0.0]
    real = loop.run_loop

    def timed(*args, **kwargs):
        started = time.thread_time()
        try:
            return real(*args, **kwargs)
        finally:
            spent[0] += time.thread_time() - started

    scenarios = list(plan.scenarios)
    plant = loop.open_plant(scenarios[0])
    loop.run_loop = timed
    try:
        loop.simulate(scenarios[0], plant)  # warm up
        spent[0] = 0.0
        started = time.thread_time()
        for s in scenarios:
            loop.simulate(s, plant)
        whole = time.thread_time() - started
    finally:
        loop.run_loop = real
        plant.close()
    return spent[0] / len(scenarios), whole / len(scenarios)


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def sweep(plan, out: Path, **options) -> float:
    """Wall time [s] of the sweep (start-up included)."""
    return sweep_cpu(plan, out, **options)[0]


def sweep_cpu(plan, out: Path, **options) -> tuple[float, float]:
    """Wall time and CPU time [s] of the sweep: this process's and its worker
    processes' (reaped when the sweep ends), start-up included."""
    children, mine = _children_cpu(), time.process_time()
    summary = run_sweep(plan, out, SweepOptions(progress=False, **options))
    assert summary.ran == len(plan.runs), summary
    return summary.wall_time, time.process_time() - mine + _children_cpu() - children


def worker_time(out: Path) -> float:
    """Mean ``_wall_time`` [s] of the runs in a store's journal (measured in the worker)."""
    times = [json.loads(line)["_wall_time"] for line in
             (out / "journal.jsonl").read_text().splitlines()]
    return sum(times) / len(times)


_SPIN = "import time; t = time.perf_counter(); sum(range(30_000_000)); " \
        "print(time.perf_counter() - t)"


def parallel_capacity() -> float:
    """Throughput of 2 concurrent CPU-bound processes relative to 1."""
    def spin(count: int) -> float:
        processes = [subprocess.Popen([sys.executable, "-c", _SPIN], stdout=subprocess.PIPE,
                                      text=True) for _ in range(count)]
        return max(float(p.communicate()[0]) for p in processes)

    return 2 * spin(1) / spin(2)


def fixed(tmp: Path, repeat: int, runs: int) -> None:
    plan = plan_sweep(scenario(runs))
    one = plan_sweep(scenario(1))
    n = len(plan.runs)
    steps = round(plan.scenarios[0].simulation.stop_time
                  / plan.scenarios[0].controller.sample_period)
    best: dict[str, float] = {}
    for r in range(repeat):
        t_loop, t_simulate = in_process(plan)
        serial_wall, serial_cpu = sweep_cpu(plan, tmp / f"serial{r}", executor="serial")
        start_wall, start_cpu = sweep_cpu(one, tmp / f"startup{r}", workers=1)
        wall, cpu = sweep_cpu(plan, tmp / f"w1-{r}", workers=1)
        times = {"loop": t_loop, "simulate": t_simulate, "serial": serial_cpu / n,
                 "startup": start_cpu - t_simulate, "startup_wall": start_wall - t_simulate,
                 "steady": (cpu - (start_cpu - t_simulate)) / n,
                 "worker": worker_time(tmp / f"w1-{r}")}
        best = {k: min(v, best.get(k, v)) for k, v in times.items()}
    t_loop = best["loop"]
    print(f"fixed cost: {n} runs of {steps} steps (paper single link, 2 s, h = 1 ms), CPU "
          f"time; pool start-up {best['startup']:.2f} s of CPU, {best['startup_wall']:.2f} s "
          "of wall time")
    print(f"  the loop (run_loop)                {t_loop * 1e3:7.2f} ms/run")
    for label, key in (("simulate() on a reused plant", "simulate"),
                       ("serial executor", "serial"),
                       ("1-worker processes sweep", "steady"),
                       ("  inside the worker (wall time)", "worker")):
        print(f"  {label:<34} {best[key] * 1e3:7.2f} ms/run   fixed cost "
              f"{(best[key] - t_loop) / t_loop:6.1%} of the loop")
    print("  goal: the processes sweep's fixed cost <= 5% of the loop (its CPU per run, "
          "this process's and the worker's, start-up subtracted)")


def shipped(tmp: Path, repeat: int) -> None:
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
    plan = plan_sweep(scenario(runs))
    best: dict[str, float] = {}
    for r in range(repeat):
        times = {"serial": sweep(plan, tmp / f"large-s{r}", executor="serial"),
                 "auto": sweep(plan, tmp / f"large-a{r}"),
                 "w2": sweep(plan, tmp / f"large-w{r}", workers=2)}
        best = {k: min(v, best.get(k, v)) for k, v in times.items()}
    capacity = max(parallel_capacity() for _ in range(repeat))
    print(f"large sweep: {len(plan.runs)} runs  serial {best['serial']:.1f} s  auto "
          f"{best['auto']:.1f} s  speed-up {best['serial'] / best['auto']:.2f} (goal >= 1.8); "
          f"--workers 2 {best['w2']:.1f} s, {best['serial'] / best['w2']:.2f}")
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
            fixed(tmp, args.repeat, args.runs)
        if args.only in (None, "shipped"):
            shipped(tmp, args.repeat)
        if args.only in (None, "large"):
            large(tmp, max(1, args.repeat - 2), args.large)


if __name__ == "__main__":
    main()
