"""``gpi-cosim analyze SCENARIO [--json] [--out DIR]``: the sampled loop, linearized.

The scenario's plant linearized at rest at the reference's initial and final values,
closed with the scenario's controller (its law linearized there too,
:mod:`gpi_cosim.analysis`): the closed-loop poles, the spectral radius, the margins, the
delay margin and the largest stable sample period. ``--json`` prints the analysis as
JSON; ``--out DIR`` writes ``analysis.json``, ``bode.png`` and ``poles.png``. The exit
status is 0 when the loop is stable at every point, 1 when it is not.

The plant is linearized in a process of its own when it runs code not ours (an FMU
file, a system with one, a user's model): a crash there is one line naming the FMU.

Imports: folders, cli.help, cli.run (the scenario with its overrides); analysis and
batch.child_calls on use.
"""

from __future__ import annotations

import argparse

from gpi_cosim.cli.help import examples
from gpi_cosim.cli.run import scenario_with_overrides
from gpi_cosim.folders import output_folder


def add_parser(commands) -> None:
    """Add ``analyze`` to the subcommands."""
    parser = commands.add_parser(
        "analyze", help="the sampled loop on the linearized plant: poles, margins, "
        "largest stable h",
        **examples(("gpi-cosim analyze scenarios/paper_single_link.toml",
                    "the table at θ = π and θ = −π/2"),
                   ("gpi-cosim analyze scenarios/paper_single_link.toml --set "
                    "controller.kind=observer --out out/analysis",
                    "another controller kind; analysis.json, bode.png, poles.png")))
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--json", action="store_true", help="print the analysis as JSON")
    parser.add_argument("--out", metavar="DIR",
                        help="write DIR/analysis.json, DIR/bode.png and DIR/poles.png")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a dotted scenario key, e.g. controller.kind=observer")
    parser.set_defaults(handler=analyze_command)


def analyze_command(args: argparse.Namespace) -> int:
    """Analyze, print, write; 0 when stable at every operating point, else 1."""
    import json
    from pathlib import Path

    from gpi_cosim.analysis.table import analysis_text
    from gpi_cosim.batch.child_calls import Isolated

    if args.out is not None:  # checked first: nothing is computed that cannot be written
        output_folder(args.out)
    scenario = scenario_with_overrides(args)
    with Isolated(scenario, "the analysis's process") as isolated:
        analysis = isolated("gpi_cosim.analysis.analyze:analyze_scenario", scenario,
                            during="while the plant was linearized and the loop analyzed")
    data = analysis.to_dict()
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print(analysis_text(analysis), end="")
    if args.out is not None:
        from gpi_cosim.analysis.figures import write_figures

        folder = Path(args.out)
        paths = write_figures(analysis, folder)
        (folder / "analysis.json").write_text(json.dumps(data, indent=2) + "\n")
        if not args.json:
            print(f"wrote {folder / 'analysis.json'}, {', '.join(str(p) for p in paths)}")
    return 0 if all(point.stable for point in analysis.points) else 1
