"""Dask at scale: the client's and the scheduler's memory at 10⁴ and 10⁵ runs.

For each size a fresh real cluster is started (``dask scheduler`` and two single-thread
``dask worker`` processes without a nanny, the CLIs of ``distributed``, each in its own
folder of a temporary directory), and the sweep runs from a client process of its own:

- the client's peak RSS (``ru_maxrss`` of the client process) [MB], goal < 500 MB at 10⁵,
  beside the peak RSS of the same sweep's ``--serial`` process (the store's share: it
  keeps every row until it compacts runs.parquet, whatever the executor);
- the scheduler's peak RSS (``VmHWM`` of ``/proc/PID/status``, read before it stops) [MB];
- the sweep's wall time [s] and runs per second;
- whether ``runs.parquet`` has the same bytes as the same sweep run with ``--serial``
  (in a process of its own, after the cluster is gone).

Then the ratio of each memory between the two sizes (goal: about 1, flat memory).

The loop is the paper's single link with a mass jump, cut to ``--stop-time`` (0.01 s by
default: 10 samples, so that 10⁵ runs take minutes), its jump factor drawn by Monte Carlo.

Run: ``python bench/dask_scale.py`` (``--runs 10000 100000``, ``--stop-time 0.01``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from paper import paper_data  # noqa: E402


def plan(runs: int, stop_time: float):
    from gpi_cosim import load_scenario
    from gpi_cosim.batch.plan import plan_sweep

    data = paper_data("single_link", simulation__stop_time=stop_time)
    data["events"] = [{"time": stop_time / 2, "parameter": "m", "factor": 1.0}]
    data["sweep"] = {"random": {"n": runs, "seed": 5, "draws": {
        "events[0].factor": {"uniform": [0.5, 2.0]}}}}
    return plan_sweep(load_scenario(data, name=f"scale_{runs}"))


def sweep(runs: int, stop_time: float, out: str, scheduler: str | None) -> None:
    """The client process: run the sweep, print its peak RSS and wall time as JSON."""
    from gpi_cosim.batch.sweep import SweepOptions, run_sweep

    options = SweepOptions(executor="serial", progress=False) if scheduler is None else \
        SweepOptions(executor="dask", scheduler=scheduler, progress=False)
    started = time.perf_counter()
    summary = run_sweep(plan(runs, stop_time), out, options)
    print(json.dumps({"wall": time.perf_counter() - started, "counts": summary.counts,
                      "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def _child(arguments: list[str]) -> dict:
    result = subprocess.run([sys.executable, __file__, *arguments], capture_output=True,
                            text=True, check=False)
    if result.returncode != 0:
        raise SystemExit(f"the client failed:\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def _peak_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _dask(folder: Path, name: str, arguments: list[str]) -> subprocess.Popen:
    (folder / name).mkdir()
    log = open(folder / f"{name}.log", "wb")
    return subprocess.Popen([sys.executable, "-m", "dask", *arguments], cwd=folder / name,
                            stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


def on_cluster(runs: int, stop_time: float, folder: Path) -> dict:
    """Start a scheduler and two workers, sweep from a client process, stop them."""
    address_file = folder / "scheduler.json"
    processes = [_dask(folder, "scheduler", ["scheduler", "--host", "127.0.0.1", "--port",
                                             "0", "--no-dashboard", "--scheduler-file",
                                             str(address_file)])]
    try:
        while not address_file.exists():
            time.sleep(0.2)
        address = json.loads(address_file.read_text())["address"]
        for index in range(2):
            processes.append(_dask(folder, f"worker-{index}", [
                "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                "--local-directory", str(folder / f"worker-{index}")]))
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        result = _child(["--client", str(runs), str(stop_time), str(folder / "dask"), address])
        result["scheduler_mb"] = _peak_mb(processes[0].pid)
        return result
    finally:
        for process in processes:
            process.kill()
            process.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--stop-time", type=float, default=0.01)
    parser.add_argument("--client", nargs=4, help=argparse.SUPPRESS)
    parser.add_argument("--serial", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.client:
        runs, stop_time, out, address = args.client
        return sweep(int(runs), float(stop_time), out, address)
    if args.serial:
        runs, stop_time, out = args.serial
        return sweep(int(runs), float(stop_time), out, None)
    results = {}
    for runs in args.runs:
        folder = Path(tempfile.mkdtemp(prefix="gpi-cosim-dask-scale-"))
        try:
            result = on_cluster(runs, args.stop_time, folder)
            serial = _child(["--serial", str(runs), str(args.stop_time),
                             str(folder / "serial")])
            result["same_bytes"] = (folder / "dask" / "runs.parquet").read_bytes() == \
                (folder / "serial" / "runs.parquet").read_bytes()
            result["serial_wall"] = serial["wall"]
            result["serial_mb"] = serial["rss_mb"]
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        results[runs] = result
        print(f"{runs:>7} runs: client {result['rss_mb']:6.0f} MB (a --serial sweep's process: "
              f"{result['serial_mb']:.0f} MB), scheduler "
              f"{result['scheduler_mb']:6.0f} MB, dask {result['wall']:7.1f} s "
              f"({runs / result['wall']:.0f} runs/s), serial {result['serial_wall']:7.1f} s, "
              f"runs.parquet same bytes as serial: {result['same_bytes']}", flush=True)
    if len(results) >= 2:
        (small, a), (large, b) = sorted(results.items())[0], sorted(results.items())[-1]
        print(f"memory at {large} ÷ at {small} runs: client {b['rss_mb'] / a['rss_mb']:.2f}, "
              f"scheduler {b['scheduler_mb'] / a['scheduler_mb']:.2f} "
              f"(goal: client < 500 MB at 10⁵; about 1: flat)")


if __name__ == "__main__":
    main()
