"""``gpi-cosim tune SCENARIO --out DIR``: robust gain tuning over a perturbation set.

Its flags: ``--set`` as ``run`` and ``sweep`` read it, the set (``--over``), the
objective (``--objective``, ``--worst`` or ``--quantile``), the search (``--param``,
``--max-evaluations``, ``--seed``) and the executors' own flags, as ``sweep`` has them.
Every flag is checked before anything runs; a bad one is one line and exit status 2.

Imports: errors, folders, batch.executors (the flags), batch.isolation (the timeout's help),
cli.help, cli.run, cli.sweep; batch.tune
and sim in the handler.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import TYPE_CHECKING

from gpi_cosim.batch.executors import EXECUTORS
from gpi_cosim.batch.isolation import TIMEOUT_HELP
from gpi_cosim.cli.help import examples
from gpi_cosim.cli.run import add_engine_argument, scenario_with_overrides
from gpi_cosim.cli.sweep import sweep_options
from gpi_cosim.errors import STRICT_HELP
from gpi_cosim.folders import output_folder

if TYPE_CHECKING:
    from gpi_cosim.batch.tune import TuneOptions


def add_parser(commands) -> None:
    """Add ``tune`` to the subcommands."""
    parser = commands.add_parser("tune", help="tune a controller's design for the best worst "
                                 "case over a set of perturbed runs", **examples(
        ("gpi-cosim tune scenarios/tune_single_link.toml --out out/tune",
         "tune chi, wn, beta over the scenario's [sweep]"),
        ("gpi-cosim tune scenarios/paper_single_link.toml --out out/tune_m "
         "--over plant.parameters.m=0.4:0.6:5 --quantile 0.9",
         "over 5 masses, minimizing the 90 % quantile of max |e|")))
    parser.add_argument("scenario", help="scenario TOML file (its [sweep] is the set)")
    parser.add_argument("--out", required=True, help="tune folder (best.toml, designs.csv, "
                        "convergence.png, tune.jsonl, evaluations/)")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a dotted scenario key, e.g. controller.sample_period=0.02")
    parser.add_argument("--over", action="append", metavar="KEY=LOW:HIGH:N",
                        help="the set: N values of KEY from LOW to HIGH (again for a grid); "
                        "replaces the scenario's [sweep]")
    parser.add_argument("--param", action="append", metavar="KEY=LOW:HIGH",
                        help="search KEY within [LOW, HIGH] (again for more); replaces the "
                        "default chi, wn, beta, observer_bandwidth")
    parser.add_argument("--objective", default="max_abs_error", metavar="METRIC",
                        help="the metric minimized (default max_abs_error)")
    reduction = parser.add_mutually_exclusive_group()
    reduction.add_argument("--worst", action="store_true",
                           help="minimize the worst run's metric (the default)")
    reduction.add_argument("--quantile", type=float, metavar="Q",
                           help="minimize the Q-quantile of the runs' metric, 0 < Q <= 1")
    parser.add_argument("--max-evaluations", type=int, default=30, metavar="N",
                        help="designs tried at most, the scenario's own first (default 30)")
    parser.add_argument("--seed", type=int, default=0, help="the optimizer's seed (default 0)")
    for executor in EXECUTORS.values():
        executor.add_arguments(parser)
    parser.add_argument("--timeout", type=float, default=None, help=TIMEOUT_HELP)
    parser.add_argument("--oversubscribe", action="store_true",
                        help="start --workers, --threads or --dask-local beyond the usable cores")
    parser.add_argument("--strict", action="store_true", help=STRICT_HELP)
    add_engine_argument(parser)
    parser.set_defaults(handler=tune_command, save_traces=False, retry_failed=False)


def tune_options(args: argparse.Namespace) -> TuneOptions:
    """The options the flags give, checked by :func:`gpi_cosim.batch.tune.tune`."""
    from gpi_cosim.batch.tune import TuneOptions, parse_over, parse_param

    parameters = tuple(parse_param(text) for text in args.param) if args.param else None
    return TuneOptions(objective=args.objective, quantile=args.quantile,
                       max_evaluations=args.max_evaluations, seed=args.seed,
                       parameters=parameters,
                       over=tuple(parse_over(text) for text in args.over or ()),
                       sweep=dataclasses.replace(sweep_options(args), progress=False))


def _design(values: dict) -> str:
    return ", ".join(f"{key.rpartition('.')[2]} = {value:g}" for key, value in values.items())


def tune_command(args: argparse.Namespace) -> int:
    """``gpi-cosim tune``: tune, write the outputs, print the best design against the
    scenario's own; 0 when the best design's runs are all ok, 1 otherwise."""
    from gpi_cosim.batch.tune import tune
    from gpi_cosim.sim.metrics import metric_unit
    from gpi_cosim.sim.result import input_unit, loop_output_unit

    options = tune_options(args)
    output_folder(args.out)
    scenario = scenario_with_overrides(args)
    result = tune(scenario, args.out, options)
    unit = metric_unit(options.objective, input_unit(scenario),
                       loop_output_unit(scenario))
    reduction = "worst" if options.quantile is None else f"{options.quantile:g}-quantile"
    initial, best = result.initial, result.best
    print(f"{scenario.name}: {len(result.evaluations)} designs, {reduction} "
          f"{options.objective} over the set")
    print(f"  scenario's design: {_design(initial.values)}: {initial.objective:.4g} {unit}")
    print(f"  best (design {best.index}): {_design(best.values)}: {best.objective:.4g} {unit}")
    print(f"-> {result.out}/best.toml, designs.csv, convergence.png")
    if best.objective != float("inf"):
        return 0
    print(f"gpi-cosim: no design of the {len(result.evaluations)} tried has every run of the "
          f"set ok ({_why(result.evaluations)}); see {result.out}/designs.csv, widen the "
          "search (--param KEY=LOW:HIGH) or set simulation.settle_tolerance", file=sys.stderr)
    return 1


def _why(evaluations) -> str:
    """What the designs' runs ended as, all together (``312 lost, 8 diverged``), and the
    first refusal's reason."""
    totals: dict[str, int] = {}
    for evaluation in evaluations:
        for status, count in evaluation.counts.items():
            if status != "ok" and count:
                totals[status] = totals.get(status, 0) + count
    refused = next((e.error for e in evaluations if e.error), None)
    parts = ", ".join(f"{count} {status}" for status, count in sorted(totals.items()))
    text = f"their runs: {parts}" if parts else "no run ended"
    return text + (f"; a design refused: {refused}" if refused else "")
