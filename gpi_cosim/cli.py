"""The ``gpi-cosim`` command line: one function per subcommand.

Every :class:`~gpi_cosim.exceptions.GpiCosimError` reaches the user as one line on
stderr and exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

from .exceptions import GpiCosimError


def _scenario(args):
    from .scenario import load_scenario, parse_override, set_dotted

    scenario = load_scenario(args.scenario)
    if not getattr(args, "set", None):
        return scenario
    data = scenario.data
    label = f"{args.scenario} (with --set {' '.join(args.set)})"
    for text in args.set:
        key, value = parse_override(text)
        set_dotted(data, key, value, label)
    return load_scenario(data, name=scenario.name, folder=scenario.folder, label=label)


def _output_folder(path: str) -> Path:
    """``--out`` as a folder that exists or can be made; checked before any work.

    Raises
    ------
    GpiCosimError
        If it is a file, or lies below one.
    """
    out = Path(path)
    for part in (out, *out.parents):
        if part.exists() and not part.is_dir():
            raise GpiCosimError(f"--out {path}: {part} is a file, not a folder; name a folder")
    return out


def _metrics_table(metrics: dict) -> str:
    from .metrics import METRIC_UNITS

    rows = [("status", metrics["status"])]
    for key, unit in METRIC_UNITS.items():
        value = metrics.get(key)
        rows.append((key, "n/a" if value is None or math.isnan(value) else f"{value:.4g} {unit}"))
    if metrics.get("diverged_at") is not None:
        rows.append(("diverged_at", f"{metrics['diverged_at']:.6g} s"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def _publish(staging: Path, out: Path) -> None:
    """Move finished files from ``staging`` into ``out``, so failures leave nothing."""
    out.mkdir(parents=True, exist_ok=True)
    for item in staging.iterdir():
        shutil.move(str(item), out / item.name)


def cmd_run(args) -> int:
    """Run one scenario and write trace.csv, metrics.json and response.png."""
    from .master import simulate

    out = _output_folder(args.out)
    scenario = _scenario(args)
    result = simulate(scenario)
    with tempfile.TemporaryDirectory(prefix=".gpi-cosim-", dir=out.parent if
                                     out.parent.exists() else None) as tmp:
        staging = Path(tmp)
        result.trace.to_csv(staging / "trace.csv", index=False)
        metrics = {k: None if isinstance(v, float) and math.isnan(v) else v
                   for k, v in result.metrics.items()}  # strict JSON has no NaN
        (staging / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        result.plot(staging / "response.png")
        _publish(staging, out)
    print(f"{scenario.name}: {len(result.trace)} rows, h = {scenario.controller.sample_period:g}"
          f" s -> {out}/")
    print(_metrics_table(result.metrics))
    return 0 if result.metrics["status"] == "ok" else 1


def cmd_fmus_build(args) -> int:
    """Build the built-in plant FMUs into a folder."""
    from .fmu_build import build_fmus

    for path in build_fmus(_output_folder(args.out) if args.out else None):
        print(path)
    return 0


def cmd_sweep(args) -> int:
    """Run a scenario's [sweep] into a resumable result store (see gpi_cosim.sweep)."""
    from .sweep import run_sweep_command

    return run_sweep_command(args)


def cmd_report(args) -> int:
    """Build DIR/report.html from a sweep's result store."""
    from .report import build_report

    print(build_report(args.dir))
    return 0


def cmd_inspect(args) -> int:
    """Print what an FMU offers: interfaces, variables with units, capabilities."""
    from .preflight import inspect_command

    return inspect_command(args)


def cmd_check(args) -> int:
    """Preflight-check an FMU or a scenario's FMU for use in the loop and in sweeps."""
    from .preflight import check_command

    return check_command(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gpi-cosim",
        description="Co-simulate plant FMUs in closed loop with discrete GPI controllers.")
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="run one scenario")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a dotted scenario key, e.g. controller.sample_period=0.02")
    run.set_defaults(handler=cmd_run)

    # --- sweep: owned by gpi_cosim.sweep ---
    sweep = commands.add_parser("sweep", help="run a scenario's [sweep] in batch")
    sweep.add_argument("scenario", help="scenario TOML file with a [sweep] table")
    sweep.add_argument("--out", help="result folder (runs.parquet, manifest.json)")
    sweep.add_argument("--dry-run", action="store_true",
                       help="print the number of runs and the first few, run nothing")
    sweep.add_argument("--workers", type=int, help="local worker processes (default: cores)")
    sweep.add_argument("--serial", action="store_true",
                       help="run in this process, one by one, without isolation (for "
                       "debugging): a crashing FMU ends the sweep and --timeout is not "
                       "enforced; the finished runs are kept, and a rerun without --serial "
                       "resumes")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="a Dask scheduler, e.g. tcp://HOST:8786")
    sweep.add_argument("--dask-local", type=int, metavar="N",
                       help="start a Dask LocalCluster with N workers")
    sweep.add_argument("--timeout", type=float, default=None,
                       help="seconds one run may take before it is recorded as timeout "
                       "(finite, > 0 and <= 1e6; default 60)")
    sweep.add_argument("--save-traces", action="store_true", help="keep every run's trace")
    sweep.add_argument("--report", action="store_true", help="build DIR/report.html after")
    sweep.set_defaults(handler=cmd_sweep)

    report = commands.add_parser("report", help="build DIR/report.html from a sweep")
    report.add_argument("dir", help="a sweep's result folder (holding runs.parquet)")
    report.set_defaults(handler=cmd_report)

    # --- inspect and check: owned by gpi_cosim.preflight ---
    inspect = commands.add_parser("inspect", help="describe an FMU")
    inspect.add_argument("fmu", help=".fmu file")
    inspect.add_argument("--json", action="store_true", help="machine-readable output")
    inspect.set_defaults(handler=cmd_inspect)
    check = commands.add_parser("check", help="preflight-check an FMU or a scenario")
    check.add_argument("target", help=".fmu file or scenario TOML file")
    check.add_argument("--json", action="store_true", help="machine-readable output")
    check.add_argument("--timeout", type=float, default=60.0, metavar="SECONDS",
                       help="time one check may take before the FMU counts as hung (60)")
    check.set_defaults(handler=cmd_check)

    fmus = commands.add_parser("fmus", help="the built-in plant FMUs")
    fmus_commands = fmus.add_subparsers(dest="fmus_command", required=True)
    build = fmus_commands.add_parser("build", help="compile the plant FMUs from C")
    build.add_argument("--out", help="folder for the .fmu files (default: the cache)")
    build.set_defaults(handler=cmd_fmus_build)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``gpi-cosim`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except GpiCosimError as error:
        print(f"gpi-cosim: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gpi-cosim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away, e.g. `gpi-cosim inspect X | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
