"""``gpi-cosim run SCENARIO --out DIR``: one closed loop, written as trace, metrics, figure.

Imports: errors, folders, config (load, overrides), sim.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
from pathlib import Path

from gpi_cosim.errors import STRICT_HELP, GpiCosimError
from gpi_cosim.folders import output_folder


def add_parser(commands) -> None:
    """Add ``run`` to the subcommands."""
    run = commands.add_parser("run", help="run one scenario")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a dotted scenario key, e.g. controller.sample_period=0.02")
    run.add_argument("--strict", action="store_true", help=STRICT_HELP)
    run.set_defaults(handler=run_command)


def scenario_with_overrides(args: argparse.Namespace):
    """``args.scenario`` loaded, with every ``--set KEY=VALUE`` applied and validated."""
    from gpi_cosim.config.load import load_scenario
    from gpi_cosim.config.overrides import apply_overrides, parse_override

    scenario = load_scenario(args.scenario)
    if not getattr(args, "set", None):
        return scenario
    data = scenario.data
    label = f"{args.scenario} (with --set {' '.join(args.set)})"
    apply_overrides(data, (parse_override(text) for text in args.set), label)
    return load_scenario(data, name=scenario.name, folder=scenario.folder, label=label)


def metrics_table(metrics: dict, input_unit: str = "N·m") -> str:
    """The metrics as aligned ``name  value unit`` lines, the input's in ``input_unit``."""
    from gpi_cosim.sim.metrics import METRIC_KEYS, metric_unit

    rows = [("status", metrics["status"])]
    for key in METRIC_KEYS:
        unit = metric_unit(key, input_unit)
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


def run_command(args: argparse.Namespace) -> int:
    """Run one scenario and write trace.csv, metrics.json, units.json and response.png.

    Returns
    -------
    int
        0 if the run is ``ok`` (it tracks), 1 if it is ``lost`` or ``diverged``.
    """
    from gpi_cosim.sim.loop import simulate
    from gpi_cosim.sim.result import input_unit

    out, anchor = output_folder(args.out)
    scenario = scenario_with_overrides(args)
    result = simulate(scenario)
    try:
        with tempfile.TemporaryDirectory(prefix=".gpi-cosim-", dir=anchor) as tmp:
            staging = Path(tmp)
            result.trace.to_csv(staging / "trace.csv", index=False)
            metrics = {k: None if isinstance(v, float) and math.isnan(v) else v
                       for k, v in result.metrics.items()}  # strict JSON has no NaN
            (staging / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
            result.write_units(staging)  # units.json: the unit of every column and metric
            result.plot(staging / "response.png")
            _publish(staging, out)
    except OSError as error:  # e.g. the disk filled up after the check
        raise GpiCosimError(f"--out {args.out}: cannot write the results "
                            f"({error.strerror or error}); free space or name another "
                            "folder") from None
    print(f"{scenario.name}: {len(result.trace)} rows, h = {scenario.controller.sample_period:g}"
          f" s -> {out}/")
    print(metrics_table(result.metrics, input_unit(result.scenario)))
    if result.verdict is not None and result.verdict.reason:
        print(f"  {result.metrics['status']}: {result.verdict.reason}")
    return 0 if result.metrics["status"] == "ok" else 1
