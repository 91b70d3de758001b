"""``gpi-cosim sweep SCENARIO``: its flags and its handler.

The executor flags come from :data:`gpi_cosim.batch.executors.EXECUTORS`: each executor
adds its own and turns them into its fields of
:class:`~gpi_cosim.batch.sweep.SweepOptions`; at most one executor's flags may be given
(none: the default executor). Every flag is checked before anything is written.

Imports: errors, folders, batch.executors and batch.isolation (the flags); batch.plan,
batch.run, batch.child_calls, batch.store, batch.sweep in the handler; cli.help, cli.run
(its warnings), report (for --report).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from gpi_cosim.batch.executors import DEFAULT_EXECUTOR, EXECUTORS
from gpi_cosim.batch.isolation import TIMEOUT_HELP, check_timeout
from gpi_cosim.cli.help import examples
from gpi_cosim.cli.run import add_engine_argument, scenario_warnings, scenario_with_overrides, warn
from gpi_cosim.errors import STRICT_HELP, GpiCosimError
from gpi_cosim.folders import output_folder

if TYPE_CHECKING:
    from gpi_cosim.batch.plan import SweepPlan
    from gpi_cosim.batch.sweep import SweepOptions

#: Runs listed by ``--dry-run``.
DRY_RUN_SHOWN = 10
#: Sweeps of more runs need ``--yes``.
CONFIRM_RUNS = 100_000


def add_parser(commands) -> None:
    """Add ``sweep`` to the subcommands."""
    parser = commands.add_parser("sweep", help="run a scenario's [sweep] in batch", **examples(
        ("gpi-cosim sweep scenarios/sweep_gains.toml --dry-run",
         "count and check the runs, run nothing"),
        ("gpi-cosim sweep scenarios/sweep_gains.toml --out out/gains --workers 2 --report",
         "run them on 2 processes (resumes if interrupted), then write report.html"),
        ("gpi-cosim sweep scenarios/sweep_mass_jump.toml --out out/jump "
         "--scheduler tcp://127.0.0.1:8786", "run them on a Dask cluster")))
    add_sweep_arguments(parser)
    parser.set_defaults(handler=run_sweep_command)


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gpi-cosim sweep`` to its subparser."""
    parser.add_argument("scenario", help="scenario TOML file with a [sweep] table")
    parser.add_argument("--strict", action="store_true", help=STRICT_HELP)
    parser.add_argument("--out", help="result folder (runs.parquet, manifest.json); default "
                        "results/NAME, NAME the scenario's name")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the number of runs and the first few, check every run, "
                        "run nothing")
    parser.add_argument("--yes", action="store_true",
                        help=f"run a sweep of more than {CONFIRM_RUNS} runs")
    for executor in EXECUTORS.values():
        executor.add_arguments(parser)
    parser.add_argument("--timeout", type=float, default=None, help=TIMEOUT_HELP)
    parser.add_argument("--save-traces", action="store_true", help="keep every run's trace")
    parser.add_argument("--retry-failed", action="store_true",
                        help="on resume, also run again the runs stored as failed (timeout "
                        "and killed runs always are)")
    parser.add_argument("--oversubscribe", action="store_true",
                        help="start --workers, --threads or --dask-local beyond the usable "
                        "cores (capped there otherwise, with a warning)")
    parser.add_argument("--report", action="store_true", help="build DIR/report.html after")
    add_engine_argument(parser)


def sweep_options(args: argparse.Namespace) -> SweepOptions:
    """The options the flags give, checked.

    Raises
    ------
    GpiCosimError
        One line naming the bad flag, or the flags of two executors.
    """
    from gpi_cosim.batch.run import DEFAULT_TIMEOUT
    from gpi_cosim.batch.sweep import SweepOptions

    chosen = {name: executor.chosen(args) for name, executor in EXECUTORS.items()}
    flags = [flag for given in chosen.values() for flag in given]
    if len(flags) > 1:
        raise GpiCosimError(f"choose one executor: {' and '.join(flags)} exclude each other")
    name = next((name for name, given in chosen.items() if given), DEFAULT_EXECUTOR)
    fields = {}
    for executor in EXECUTORS.values():
        fields.update(executor.options_from_arguments(args))
    check_timeout(args.timeout, "--timeout")
    if args.timeout is not None and getattr(EXECUTORS[name], "in_process", False):
        print(f"gpi-cosim: warning: --timeout bounds the checks, but a run only in a "
              f"worker process: with {flags[0]} the runs are in this process, where a run "
              "that hangs is stopped by Ctrl-C alone", file=sys.stderr)
    return SweepOptions(executor=name, **fields,
                        timeout=args.timeout if args.timeout is not None else DEFAULT_TIMEOUT,
                        save_traces=args.save_traces, retry_failed=args.retry_failed,
                        oversubscribe=args.oversubscribe)


def _format_values(values: dict) -> str:
    from gpi_cosim.batch.store import canonical_json

    return ", ".join(f"{k} = {canonical_json(v)}" for k, v in values.items())


def _dry_run(plan: SweepPlan) -> int:
    """The count and the first runs at once (made from their levels alone), then every
    run validated in flat memory (up to :data:`~gpi_cosim.batch.plan.RUN_LIMIT` runs;
    more are refused) and checked against its FMU."""
    from gpi_cosim.batch.child_calls import checked_plan

    print(f"{plan.scenario.name}: {plan.count} runs ({plan.shape})", flush=True)
    for run in plan.runs[:DRY_RUN_SHOWN]:
        print(f"  {run.run_id}  {_format_values(run.values)}")
    if plan.count > DRY_RUN_SHOWN:
        print(f"  … and {plan.count - DRY_RUN_SHOWN} more", flush=True)
    plan.validate(keep_ids=False)
    checked_plan(plan)
    return 0


def _confirm(plan: SweepPlan, yes: bool) -> None:
    """Refuse a sweep of more than :data:`CONFIRM_RUNS` runs without ``--yes``, from its
    count alone (no run made)."""
    if plan.count > CONFIRM_RUNS and not yes:
        raise GpiCosimError(f"the sweep has {plan.count} runs, more than {CONFIRM_RUNS}",
                            source=plan.scenario.source, fix="pass --yes to run them all (or "
                            "--dry-run to list and check them)")


def run_sweep_command(args: argparse.Namespace) -> int:
    """``gpi-cosim sweep SCENARIO``: plan, check and run the sweep; 0 when it ran."""
    from gpi_cosim.batch.plan import plan_sweep
    from gpi_cosim.batch.sweep import run_sweep

    options = sweep_options(args)
    if args.out is not None:
        output_folder(args.out)  # also refuses what check_out would (a file in the way)
    scenario = scenario_with_overrides(args) if args.engine else args.scenario
    plan = plan_sweep(scenario, validate=False)  # counted at once, validated below
    if args.dry_run:
        return _dry_run(plan)
    _confirm(plan, args.yes)
    plan.validate()
    out = Path(args.out) if args.out is not None else Path("results") / plan.scenario.name
    summary = run_sweep(plan, out, options)
    counts = ", ".join(f"{n} {status}" for status, n in summary.counts.items() if n)
    resumed = f", {summary.resumed} resumed from the store" if summary.resumed else ""
    print(f"{plan.scenario.name}: {summary.total} runs ({counts}); ran {summary.ran} in "
          f"{summary.wall_time:.1f} s{resumed} -> {out}/runs.parquet")
    warn(scenario_warnings(plan.scenario, "sweep"))  # after the runs: an error stays one line
    if args.report:
        from gpi_cosim.report import build_report

        print(f"report: {build_report(out)}")
    return 0
