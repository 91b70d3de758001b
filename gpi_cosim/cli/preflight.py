"""The ``gpi-cosim inspect`` and ``gpi-cosim check`` handlers.

Each takes the parsed arguments, prints text (or JSON with ``--json``) and returns the
exit status; a :class:`~gpi_cosim.errors.GpiCosimError` goes up to
:func:`gpi_cosim.cli.app.main`, which prints it as one line and exits 2.

Imports: batch.isolation (check_timeout), cli.help; preflight.inspect, preflight.target,
preflight.results, config, fmi.build, system (a scenario's FMU or system to inspect) in
the handlers.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from gpi_cosim.batch.isolation import check_timeout
from gpi_cosim.cli.help import examples
from gpi_cosim.errors import STRICT_HELP, GpiCosimError


def add_parsers(commands) -> None:
    """Add ``inspect`` and ``check`` to the subcommands."""
    inspect = commands.add_parser("inspect", help="describe an FMU or a system of FMUs",
                                  **examples(
        ("gpi-cosim inspect plant.fmu", "its variables, units, causalities and capabilities"),
        ("gpi-cosim inspect scenarios/motor_arm.ssd", "an SSP system: components, connections"),
        ("gpi-cosim inspect scenarios/paper_single_link.toml --json",
         "the FMU a scenario uses, as JSON")))
    inspect.add_argument("fmu", help=".fmu file, .ssp/.ssd file, or a scenario with a system")
    inspect.add_argument("--json", action="store_true", help="machine-readable output")
    inspect.set_defaults(handler=inspect_command)
    check = commands.add_parser("check", help="preflight-check an FMU or a scenario", **examples(
        ("gpi-cosim check plant.fmu", "is this FMU usable in the loop?"),
        ("gpi-cosim check scenarios/paper_single_link.toml --timeout 10",
         "a scenario's FMU, each check given 10 s"),
        ("gpi-cosim check scenarios/motor_arm.ssd", "every FMU of an SSP system")))
    check.add_argument("target", help=".fmu file, .ssp/.ssd file, or scenario TOML file")
    check.add_argument("--json", action="store_true", help="machine-readable output")
    check.add_argument("--timeout", type=float, default=60.0, metavar="SECONDS",
                       help="time one check may take before the FMU counts as hung (60)")
    for parser in (inspect, check):
        parser.add_argument("--strict", action="store_true", help=STRICT_HELP)
    check.set_defaults(handler=check_command)


def inspect_command(args) -> int:
    """``gpi-cosim inspect FMU [--json]``: print the FMU's description (a scenario's FMU,
    named on stderr, for a scenario whose plant is one FMU; a system's, for an ``.ssp``,
    ``.ssd`` or a scenario whose plant is a system).

    Parameters
    ----------
    args : argparse.Namespace
        ``fmu`` (path) and ``json`` (bool).

    Returns
    -------
    int
        0.

    Raises
    ------
    FmuError
        If the file is not a readable FMU.
    """
    from gpi_cosim.preflight.inspect import describe_fmu, format_description

    path, scenario = Path(args.fmu), None
    if path.suffix.lower() == ".toml":
        scenario, path = path, _scenario_fmu(path)
        if path is None:
            print(_describe_system(scenario))
            return 0
    elif path.suffix.lower() in (".ssp", ".ssd"):
        print(_describe_system(path))
        return 0
    try:
        description = describe_fmu(path)
    except GpiCosimError as error:  # a scenario's FMU at fault: one line naming its key
        if scenario is None:
            raise
        raise error.within(str(scenario), "plant.fmu") from error
    if scenario is not None:  # after the FMU is read: an error stays the one line
        print(f"gpi-cosim: {scenario}: its plant is one FMU, {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(description.to_dict(), indent=2))
    else:
        print(format_description(description))
    return 0


def _scenario_fmu(path: Path) -> Path | None:
    """The one FMU file of a scenario's plant (a built-in plant's is built on first use),
    or None if its plant is a system."""
    from gpi_cosim.config.load import load_scenario

    spec = load_scenario(path).plant
    if spec.system is not None:
        return None
    if spec.fmu is not None:
        return Path(spec.fmu)
    from gpi_cosim.fmi.build import fmu_path

    return fmu_path(spec.model, spec.fmi_version)


def _describe_system(path: Path) -> str:
    """An ``.ssp``/``.ssd`` file's system, or a scenario's plant system, as text."""
    from gpi_cosim.system.describe import describe_system

    if path.suffix.lower() == ".toml":
        from gpi_cosim.config.load import load_scenario

        spec = load_scenario(path).plant
        return describe_system(spec.system, spec.fmi_version)
    from gpi_cosim.system.ssp import read_system

    return describe_system(read_system(path))


def check_command(args) -> int:
    """``gpi-cosim check SCENARIO_OR_FMU [--json] [--timeout SECONDS]``.

    Parameters
    ----------
    args : argparse.Namespace
        ``target`` (path), ``json`` (bool) and ``timeout`` [s] (float or None).

    Returns
    -------
    int
        0 if the FMU is usable, 1 if a check that makes it unusable failed.

    Raises
    ------
    GpiCosimError
        If the target cannot be checked at all (missing file, not an FMU, bad scenario),
        or ``--timeout`` is not a finite number of seconds in (0, 1e6].
    """
    from gpi_cosim.preflight.results import format_report
    from gpi_cosim.preflight.target import check_target

    timeout = getattr(args, "timeout", None)
    check_timeout(timeout, "--timeout")
    report = check_target(args.target, timeout=timeout)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(format_report(report))
    return 0 if report.usable else 1
