"""Sweep throughput: runs per second with 1 and 2 worker processes, and the per-run
overhead of the sweep machinery outside stepping, measured side by side in one process.

A 200-run sweep (ωn × β, 20 × 10) of the paper's single-link loop with h = 1 ms over 2 s,
so 2000 controller steps per run. Printed:

- the bare loop: ``simulate(scenario, plant)`` on one reused plant, in this process;
- the process pool with 1 and 2 workers: runs/s end to end (worker start-up included)
  and in steady state (start-up, measured by a 1-run sweep, subtracted), and their ratio
  (goal: >= 1.8 on 2 cores);
- the per-run overhead outside stepping: (sweep time per run − bare time per run) / bare
  time per run, with 1 worker and with the serial executor (goal: < 5 %).

Each figure is the best of ``--repeat`` measurements (default 3), interleaved. Beside
them, the machine's own parallel capacity: the throughput ratio of 2 to 1 processes of a
pure CPU loop, which bounds what any 2-worker sweep can reach here.

Run: ``python bench/sweep_throughput.py`` (``--runs N`` to change the count).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gpi_cosim import load_scenario  # noqa: E402
from gpi_cosim.batch.plan import plan_sweep  # noqa: E402
from gpi_cosim.batch.sweep import SweepOptions, run_sweep  # noqa: E402
from gpi_cosim.sim.loop import open_plant, simulate  # noqa: E402

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


def scenario(runs: int):
    data = tomllib.loads((ROOT / "scenarios" / "paper_single_link.toml").read_text())
    betas = 10 if runs >= 10 else runs
    wns = max(1, runs // betas)
    data["sweep"] = {"grid": {
        "controller.design.wn": [1.0 + 0.1 * i for i in range(wns)],
        "controller.design.beta": [1.0 + 0.25 * i for i in range(betas)]}}
    data["name"] = "bench_sweep"
    return load_scenario(data)


def bare(plan) -> float:
    """Seconds per run of simulate() alone, on one reused plant."""
    plant = open_plant(plan.scenarios[0])
    try:
        simulate(plan.scenarios[0], plant)  # warm up
        started = time.perf_counter()
        for s in plan.scenarios:
            simulate(s, plant)
        return (time.perf_counter() - started) / len(plan.scenarios)
    finally:
        plant.close()


def sweep(plan, out: Path, **options) -> float:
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    plan = plan_sweep(scenario(args.runs))
    one = plan_sweep(scenario(1))
    n = len(plan.runs)
    steps = round(plan.scenarios[0].simulation.stop_time
                  / plan.scenarios[0].controller.sample_period)
    best: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for repeat in range(args.repeat):
            times = {
                "bare": bare(plan),
                "serial": sweep(plan, tmp / f"serial{repeat}", executor="serial"),
                "startup": sweep(one, tmp / f"startup{repeat}", workers=1),
                "w1": sweep(plan, tmp / f"w1-{repeat}", workers=1),
                "w2": sweep(plan, tmp / f"w2-{repeat}", workers=2),
            }
            best = {k: min(v, best.get(k, v)) for k, v in times.items()}
    capacity = max(parallel_capacity() for _ in range(args.repeat))
    t_bare, t_serial, t_1, t_2 = best["bare"], best["serial"], best["w1"], best["w2"]
    startup = best["startup"] - t_bare
    rate_1, rate_2 = n / t_1, n / t_2
    steady_1, steady_2 = n / (t_1 - startup), n / (t_2 - startup)
    print(f"{n} runs of {steps} steps each; worker start-up {startup:.2f} s")
    print(f"bare simulate()      {t_bare * 1e3:8.2f} ms/run  {1 / t_bare:7.1f} runs/s")
    print(f"serial executor      {t_serial / n * 1e3:8.2f} ms/run  {n / t_serial:7.1f} runs/s")
    print(f"1 worker process     {t_1 / n * 1e3:8.2f} ms/run  {rate_1:7.1f} runs/s "
          f"(steady {steady_1:.1f})")
    print(f"2 worker processes   {t_2 / n * 1e3:8.2f} ms/run  {rate_2:7.1f} runs/s "
          f"(steady {steady_2:.1f})")
    print(f"ratio 2/1 workers    end to end {rate_2 / rate_1:.2f}, steady state "
          f"{steady_2 / steady_1:.2f}   (goal >= 1.8 on 2 cores)")
    print(f"machine              2 CPU-bound processes give {capacity:.2f}x the throughput "
          "of 1 (the ceiling of the ratio above)")
    print(f"overhead per run     1 worker {((t_1 - startup) / n - t_bare) / t_bare:6.1%} "
          f"(end to end {(t_1 / n - t_bare) / t_bare:.1%}), serial "
          f"{(t_serial / n - t_bare) / t_bare:.1%} of a {steps}-step run   (goal < 5%)")


if __name__ == "__main__":
    main()
