"""``gpi-cosim export SCENARIO --out controller.fmu``: the controller as an FMU.

The FMU is built from generated C (:mod:`gpi_cosim.export`), then, unless
``--no-verify``, closed on the scenario's plant in place of the Python controller: the
command prints the largest difference of the two loops, and fails (exit 1) if the angle
differs by more than :data:`VERIFY_TOLERANCE`.

Imports: errors, cli.help, cli.run, fmi.versions (the ``--fmi-version`` choices);
batch.child_calls, export and sim.result in the handler.
"""

from __future__ import annotations

import argparse

from gpi_cosim.cli.help import examples
from gpi_cosim.cli.run import scenario_warnings, scenario_with_overrides, warn
from gpi_cosim.errors import STRICT_HELP
from gpi_cosim.fmi.versions import NUMBERS

#: The largest difference [rad] of the angle between the Python and the FMU loop that
#: ``export`` accepts; both compute the same operations, so it is round-off at most.
VERIFY_TOLERANCE = 1e-12


def add_parser(commands) -> None:
    """Add ``export`` to the subcommands."""
    parser = commands.add_parser(
        "export", help="write the scenario's controller as a Co-Simulation FMU (generated C)",
        **examples(("gpi-cosim export scenarios/paper_single_link.toml --out controller.fmu",
                    "an FMI 2.0 controller FMU, verified on the scenario's plant"),
                   ("gpi-cosim export scenarios/paper_single_link.toml --out controller3.fmu "
                    "--fmi-version 3 --external-reference",
                    "FMI 3.0, the reference y*, y*', y*'' taken as inputs")))
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--out", required=True, help="the FMU file to write, e.g. "
                        "controller.fmu")
    parser.add_argument("--fmi-version", type=int, choices=NUMBERS, default=2,
                        help="FMI standard of the FMU (default 2)")
    parser.add_argument("--external-reference", action="store_true",
                        help="take y*, y*', …, y*^(n) as inputs instead of the scenario's "
                        "smooth step")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a dotted scenario key, e.g. controller.sample_period=0.002")
    parser.add_argument("--no-verify", action="store_true",
                        help="skip closing the scenario's loop with the FMU to compare it "
                        "with the Python controller")
    parser.add_argument("--strict", action="store_true", help=STRICT_HELP)
    parser.set_defaults(handler=export_command)


def export_command(args: argparse.Namespace) -> int:
    """Export, then verify; 0 when the loops agree, 1 when they do not. The plant is
    opened in a process of its own when it runs code not ours (a crash is one line)."""
    from gpi_cosim.batch.child_calls import Isolated

    scenario = scenario_with_overrides(args)
    with Isolated(scenario, "the export's process") as isolated:
        path = isolated("gpi_cosim.export:export_controller", scenario, args.out,
                        args.fmi_version, args.external_reference,
                        during="while the plant's signals were read for the export")
        print(f"{scenario.name}: {scenario.controller.kind} controller -> {path} (FMI "
              f"{args.fmi_version}.0 Co-Simulation, step {scenario.controller.sample_period:g} s)")
        agree = args.no_verify or _verified(scenario, path, args.external_reference, isolated)
    warn(scenario_warnings(scenario, "export"))  # after the work: an error stays one line
    return 0 if agree else 1


def _verified(scenario, path, external_reference: bool, isolated) -> bool:
    """Print the largest difference of the exported controller's loop from the Python
    controller's, on the scenario's plant; whether they agree."""
    from gpi_cosim.sim.result import input_unit, loop_output_unit

    difference = isolated("gpi_cosim.export.fmu_controller:compare_loops", scenario, path,
                          external_reference,
                          during="while the exported controller was verified on the plant")
    agree = difference["output"] <= VERIFY_TOLERANCE
    print(f"  verified on the scenario's plant over {difference['rows']} rows: max |Δy| = "
          f"{difference['output']:.3g} {loop_output_unit(scenario)}, max |Δu| = "
          f"{difference['control']:.3g} {input_unit(scenario)} "
          f"({'same loop' if agree else 'DIFFERENT from the Python controller'})")
    return agree
