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
  wall time of ``gpi-cosim --help`` (the start-up that every command pays);
- sizes before work (issue 19.3): counting a 10⁷-run plan ÷ making its runs (timed on
  10⁵, extrapolated); the ``--yes`` refusal of 10⁷ runs and a 10⁹-run ``--dry-run``
  (count and first runs, then refused above ``RUN_LIMIT``) as subprocesses, against
  the start-up (goal: each under a second);
- swept designs: the stacked Hurwitz check ÷ ``hurwitz_roots`` one by one on the same
  10⁵ polynomials; the plan's batched design check ÷ building each design alone
  (``scenario_for``, timed on 300 and extrapolated) on the same 10⁶ designs; and a
  10⁶-design ``--dry-run`` (two design keys, 1000 values each; goal < 10 s).

Run: ``python bench/plan_large.py``.
"""

from __future__ import annotations

import itertools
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


def design_data(size: int) -> dict:
    data = paper_data("single_link")
    data["sweep"] = {"grid": {
        "controller.design.wn": [1.0 + 0.001 * i for i in range(size)],
        "controller.design.chi": [0.5 + 0.0004 * i for i in range(size)]}}
    return data


def refusal(arguments: list[str]) -> tuple[float, float, int]:
    """(seconds until the first stdout line or exit, until exit, exit status)."""
    started = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-m", "gpi_cosim.cli", *arguments],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    process.stdout.readline()
    first = time.perf_counter() - started
    process.communicate()
    return first, time.perf_counter() - started, process.returncode


def sizes_before_work(folder: Path, base: float) -> None:
    """Counting against making runs; the refusals of 10⁷ and 10⁹ runs as commands."""
    data = sweep_data((200, 250, 200))  # 10⁷ runs
    scenario = load_scenario(data, name="counted")
    started = time.perf_counter()
    count = plan_sweep(scenario, validate=False).count
    counted = time.perf_counter() - started
    plan = plan_sweep(scenario, validate=False)
    started = time.perf_counter()
    for _ in itertools.islice(plan.runs, 10 ** 5):
        pass
    made = (time.perf_counter() - started) * count / 10 ** 5
    print(f"count {count} runs: {counted * 1e3:.1f} ms; making them: {made:.0f} s "
          f"(extrapolated); count ÷ make = {counted / made:.1e}")
    path = write_scenario(folder, data, name="ten_million.toml")
    started = time.perf_counter()
    assert plan_sweep(path, validate=False).count == count
    print(f"planned and counted from its file: {time.perf_counter() - started:.2f} s (the "
          "refusal's own work, in this process)")
    _, refused, status = refusal(["sweep", str(path), "--out", str(folder / "out")])
    print(f"--yes refusal of {count} runs: {refused:.2f} s (exit {status}; goal < 1 s); "
          f"{refused / base:.1f}x the start-up")
    data = sweep_data((1000, 1000, 1000))  # 10⁹ runs
    path = write_scenario(folder, data, name="billion.toml")
    first, total, status = refusal(["sweep", str(path), "--dry-run"])
    print(f"dry run of 10⁹ runs: count after {first:.2f} s, refused above RUN_LIMIT after "
          f"{total:.2f} s (exit {status}); {total / base:.1f}x the start-up")


def batched_designs(folder: Path) -> None:
    """The batched design checks against the per-design path, on the same designs."""
    import numpy as np

    from gpi_cosim.batch.designs import DesignBatch
    from gpi_cosim.control.design import damped_coefficients, hurwitz_refusals, hurwitz_roots

    rng = np.random.default_rng(0)
    polynomials = damped_coefficients(rng.uniform(-0.2, 1.5, 10 ** 5),
                                      rng.uniform(0.5, 5, 10 ** 5), 2.0)
    started = time.perf_counter()
    hurwitz_refusals(polynomials)
    stacked = time.perf_counter() - started
    started = time.perf_counter()
    for row in polynomials:
        hurwitz_roots(row)
    alone = time.perf_counter() - started
    print(f"Hurwitz check of 10⁵ polynomials: stacked {stacked:.2f} s, one by one "
          f"{alone:.2f} s; stacked ÷ one by one = {stacked / alone:.3f}")
    scenario = load_scenario(design_data(1000), name="designs")
    plan = plan_sweep(scenario, validate=False)
    batch = DesignBatch.of(plan.runs, plan.memo)
    levels = plan.runs.levels(0)
    started = time.perf_counter()
    batch.check(0, levels, plan.memo.scenario(levels)[0].controller)
    batched = time.perf_counter() - started
    started = time.perf_counter()
    for run in plan.runs[1:301]:
        scenario_for(scenario, run.values)
    built = (time.perf_counter() - started) * plan.count / 300
    print(f"design check of {plan.count} designs: batched {batched:.2f} s, each built "
          f"{built:.0f} s (extrapolated); batched ÷ built = {batched / built:.4f}")
    path = write_scenario(folder, design_data(1000), name="designs.toml")
    line, counted, total = dry_run(path)
    print(f"dry run, {line.split(': ')[1]} designs: count after {counted:.2f} s, done in "
          f"{total:.2f} s (goal < 10 s)")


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
    with tempfile.TemporaryDirectory() as folder:
        sizes_before_work(Path(folder), base)
        batched_designs(Path(folder))


if __name__ == "__main__":
    main()
