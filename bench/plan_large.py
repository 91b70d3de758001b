"""Planning large sweeps: a 10⁶-run ``--dry-run`` and the validation of 10⁵ runs, against
validating one scenario the plain way (``scenario_for``), measured in the same run.

The sweep is the paper's single-link loop with a mass jump, a grid of three axes that
touch three parts of the scenario (``plant.parameters.m``, ``events[0].factor``,
``controller.sample_period``), each with ``n`` values. Printed:

- the plain path: one run validated by :func:`gpi_cosim.batch.plan.scenario_for`
  (deep copy, set the keys, ``load_scenario``), per run, and extrapolated to 10⁵ and 10⁶;
- planning 10⁵ runs (46 × 47 × 47 ≈ 10⁵: ``plan_sweep`` with validation, then
  ``check_plan``, the FMU checks); goal < 10 s; and its speed-up over the plain path;
- ``gpi-cosim sweep --dry-run`` of 10⁶ runs (100³) as a subprocess: the time until the
  count line appears on stdout (goal: at once) and until it exits (goal < 5 s), with the
  wall time of a 10⁴-run dry-run (the same axes, 100 × 10 × 10) beside it, and the
  wall time of ``gpi-cosim --help`` (the start-up that every command pays).

Run: ``python bench/plan_large.py``.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from paper import paper_data, write_scenario  # noqa: E402

from gpi_cosim import load_scenario  # noqa: E402
from gpi_cosim.batch.plan import plan_sweep, scenario_for  # noqa: E402
from gpi_cosim.batch.run import check_plan  # noqa: E402


def sweep_data(sizes: tuple[int, int, int]) -> dict:
    data = paper_data("single_link")
    data["events"] = [{"time": 0.3, "parameter": "m", "factor": 1.0}]
    data["sweep"] = {"grid": {
        "plant.parameters.m": [0.3 + 0.001 * i for i in range(sizes[0])],
        "events[0].factor": [0.5 + 0.01 * i for i in range(sizes[1])],
        "controller.sample_period": [1e-3 + 1e-5 * i for i in range(sizes[2])]}}
    return data


def plain_per_run(data: dict, repeat: int = 200) -> float:
    """Seconds to validate one run the plain way (best of 3 batches)."""
    scenario = load_scenario(data, name="plain")
    values = plan_sweep(scenario, validate=False).runs[1].values
    best = float("inf")
    for _ in range(3):
        started = time.perf_counter()
        for _ in range(repeat):
            scenario_for(scenario, values)
        best = min(best, (time.perf_counter() - started) / repeat)
    return best


def planned(data: dict) -> tuple[int, float]:
    started = time.perf_counter()
    plan = plan_sweep(load_scenario(data, name="planned"), progress=False)
    check_plan(plan)
    return len(plan.runs), time.perf_counter() - started


def dry_run(path: Path) -> tuple[str, float, float]:
    """(count line, seconds until it appears, seconds until the command exits)."""
    started = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-m", "gpi_cosim.cli", "sweep", str(path),
                                "--dry-run"], stdout=subprocess.PIPE, text=True)
    first = process.stdout.readline().strip()
    counted = time.perf_counter() - started
    process.communicate()
    if process.returncode != 0:
        raise SystemExit(f"dry run of {path} failed ({process.returncode})")
    return first, counted, time.perf_counter() - started


def startup() -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "gpi_cosim.cli", "--help"], check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def main() -> None:
    plain = plain_per_run(sweep_data((2, 2, 2)))
    print(f"plain path: {plain * 1e3:.2f} ms per run validated -> 1e5 runs "
          f"{plain * 1e5:.0f} s, 1e6 runs {plain * 1e6:.0f} s")
    runs, seconds = planned(sweep_data((46, 47, 47)))
    print(f"plan + check {runs} runs: {seconds:.2f} s (goal < 10 s); "
          f"{plain * runs / seconds:.0f}x faster than the plain path")
    with tempfile.TemporaryDirectory() as folder:
        small = write_scenario(Path(folder), sweep_data((100, 10, 10)), name="small.toml")
        large = write_scenario(Path(folder), sweep_data((100, 100, 100)), name="large.toml")
        base = startup()
        line_small, _, small_total = dry_run(small)
        line, counted, total = dry_run(large)
    print(f"start-up (gpi-cosim --help): {base:.2f} s")
    print(f"dry run, {line_small.split(': ')[1]}: {small_total:.2f} s")
    print(f"dry run, {line.split(': ')[1]}: count after {counted:.2f} s, done in "
          f"{total:.2f} s (goal < 5 s); {total / small_total:.1f}x the 10⁴-run dry run for "
          f"100x the runs; plain path {plain * 1e6 / total:.0f}x slower")


if __name__ == "__main__":
    main()
