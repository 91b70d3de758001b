"""Tune overhead: the wall time of a tune ÷ the wall time of its runs done alone in one
process (issue 23, "Tune overhead", goal <= 1.3).

The tune: the paper's single-link loop (2 s, h = 1 ms), its default parameters (χ, ωn,
β), 20 designs (``max_evaluations``) over a set of 4 runs (the tip mass jump factor
0.5, 0.8, 1.2, 1.5), with the default executor, and with ``--serial`` beside it. The
baseline: the same 80 runs (each design's values and each set value written into the
scenario) simulated one after the other in this process on one reused plant, with
nothing else: no plan, no check, no store, no optimizer, no outputs. The host's speed
drifts by a third from one minute to the next on a shared machine, so each tune is
divided by the runs alone measured just before and just after it (their mean), and the
ratios of ``--repeat`` rounds (default 5) are summarized by their median and range; the
tune's time is given whole and without its output files (best.toml, designs.csv and the
convergence figure).

It measures the Python loop (``simulation.engine = "python"``: issue 23's measure and
goal), then the loop in C, whose runs are 5 times shorter, so that the tune's own costs
(per design, and the output files once: the convergence figure alone is 50–100 ms) are
a larger part. The default executor runs the loop in C's runs in 2 threads (the
``auto`` rule's choice, printed), the runs alone stay one after the other.

Run: ``python bench/tune_overhead.py [--designs N] [--repeat N] [--engine E]``.
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gpi_cosim.batch.tune as tune_module  # noqa: E402
from gpi_cosim import load_scenario  # noqa: E402
from gpi_cosim.batch.sweep import SweepOptions  # noqa: E402
from gpi_cosim.batch.tune import TuneOptions, tune  # noqa: E402
from gpi_cosim.config.overrides import with_overrides  # noqa: E402
from gpi_cosim.sim.loop import open_plant, simulate  # noqa: E402

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

SET = ("events[0].factor", [0.5, 0.8, 1.2, 1.5])


def base():
    """The paper single link with a tip mass jump at 0.8 s (the set's key)."""
    data = tomllib.loads((ROOT / "scenarios" / "paper_single_link.toml").read_text())
    data["events"] = [{"time": 0.8, "parameter": "m", "factor": 1.0}]
    data["name"] = "bench_tune"
    data.pop("sweep", None)
    return data


def timed_tune(data: dict, out: Path, designs: int, executor: str) -> tuple[float, float]:
    """Wall time [s] of the tune, and of its output files."""
    spent = [0.0]
    real = tune_module._write_outputs

    def outputs(*args, **kwargs):
        started = time.perf_counter()
        try:
            return real(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - started

    tune_module._write_outputs = outputs
    try:
        started = time.perf_counter()
        tune(load_scenario(data), out, TuneOptions(
            max_evaluations=designs, over=(SET,), progress=False,
            sweep=SweepOptions(executor=executor, progress=False)))
        return time.perf_counter() - started, spent[0]
    finally:
        tune_module._write_outputs = real


def alone(data: dict, out: Path) -> tuple[float, int]:
    """Wall time [s] of the tune's runs done alone in this process, and their count."""
    designs = [json.loads(line)["values"] for line in
               (out / "tune.jsonl").read_text().splitlines()]
    scenarios = [load_scenario(with_overrides(data, [*values.items(), (SET[0], factor)],
                                              "bench"))
                 for values in designs for factor in SET[1]]
    plant = open_plant(scenarios[0])
    try:
        started = time.perf_counter()
        for scenario in scenarios:
            simulate(scenario, plant)
        return time.perf_counter() - started, len(scenarios)
    finally:
        plant.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--engine", choices=("python", "native"), action="append")
    args = parser.parse_args()
    for engine in args.engine or ("python", "native"):
        measure(engine, args)


def measure(engine: str, args) -> None:
    """The rounds of one engine, printed."""
    data = base()
    data["simulation"]["engine"] = engine
    ratios: dict[str, list[float]] = {"auto": [], "auto_runs": [], "serial": [],
                                      "serial_runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        timed_tune(data, tmp / "warm", 2, "serial")  # imports, the FMU built or found
        timed_tune(data, tmp / "designs", args.designs, "serial")  # the designs it tries
        gc.collect()
        before, runs = alone(data, tmp / "designs")
        for r in range(args.repeat):
            for executor in ("auto", "serial") if r % 2 == 0 else ("serial", "auto"):
                gc.collect()  # the last measurement's garbage is not collected in this one
                whole, outputs = timed_tune(data, tmp / f"{executor}{r}", args.designs,
                                            executor)
                gc.collect()
                after, _ = alone(data, tmp / "designs")
                runs_alone = (before + after) / 2
                ratios[executor].append(whole / runs_alone)
                ratios[executor + "_runs"].append((whole - outputs) / runs_alone)
                before = after
    print(f"{engine} loop: tune of {args.designs} designs x {len(SET[1])} runs ({runs} runs, "
          f"paper single link 2 s), each ÷ its {runs} runs alone in one process (measured "
          f"just before and after it, {after:.2f} s last); median [range] of {args.repeat} "
          "rounds")
    goal = "   (goal <= 1.3)"
    for label, key in (("default executor", "auto"), ("--serial", "serial")):
        whole, bare = sorted(ratios[key]), sorted(ratios[key + "_runs"])
        print(f"  {label:<17} {statistics.median(whole):.2f}x [{whole[0]:.2f}-{whole[-1]:.2f}]"
              f"; without its output files {statistics.median(bare):.2f}x "
              f"[{bare[0]:.2f}-{bare[-1]:.2f}]{goal}")


if __name__ == "__main__":
    main()
