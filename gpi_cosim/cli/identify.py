"""``gpi-cosim identify TARGET``: a plant's relative degree, gain and nominal models.

TARGET is an FMU, an SSP/SSD system or a scenario (its plant, input, output and
parameters). The work is :mod:`gpi_cosim.analysis.identify`; this module parses the
arguments, prints the table (or ``--json``) and writes ``--write FILE``.

Imports: errors, folders, cli.help, config.reader (multiples of pi); analysis, batch.child_calls,
config.load (in the handler).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from gpi_cosim.cli.help import examples
from gpi_cosim.errors import STRICT_HELP, ScenarioError
from gpi_cosim.folders import output_file, write_file

#: The model kinds ``--model`` may choose (:data:`gpi_cosim.analysis.identify.KINDS`).
KINDS = ("tabulated", "linear", "chain")


def add_parser(commands) -> None:
    """Add ``identify`` to the subcommands."""
    parser = commands.add_parser(
        "identify", help="the plant's relative degree n, gain b, poles, zeros and nominal "
        "models, from its Model Exchange interface",
        **examples(("gpi-cosim identify SpringMass_fmi2.fmu --input F --output mass.s "
                    "--write model.toml", "a linear plant whose position is a local state; "
                    "its best model as a [controller.model] table"),
                   ("gpi-cosim identify scenarios/paper_single_link.toml --model tabulated "
                    "--range=-pi:pi --json", "the scenario's plant: a(y) sampled over [-π, π]"),
                   ("gpi-cosim identify scenarios/motor_arm.ssd --input U --output theta",
                    "a system: its Model Exchange components linearized as one")))
    parser.add_argument("target", help="an FMU, an .ssp/.ssd system or a scenario TOML file")
    parser.add_argument("--input", help="the loop's input (a scenario's plant.input by "
                        "default)")
    parser.add_argument("--output", help="the loop's output, any real variable, a local one "
                        "too (a scenario's plant.output by default)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE", default=[],
                        help="a parameter or start value of the plant, by its FMU name "
                        "(dotted in a system), in the FMU's unit")
    parser.add_argument("--at", metavar="VALUE", help="the output's value at the operating "
                        "point [rad or m], e.g. 0.5 or pi/4 (default: the start values)")
    parser.add_argument("--range", metavar="LOW:HIGH", help="where a(y) of the tabulated "
                        "model is sampled [rad or m], e.g. --range=-pi:pi (default: a "
                        "scenario's reference span widened, else the output's min:max)")
    parser.add_argument("--model", choices=KINDS, help="the model --write writes (default: "
                        "the best proposed)")
    parser.add_argument("--json", action="store_true", help="print everything as JSON")
    parser.add_argument("--write", metavar="FILE", help="write the model as a TOML file "
                        "with a [controller.model] table")
    parser.add_argument("--strict", action="store_true", help=STRICT_HELP)
    parser.set_defaults(handler=identify_command)


#: The largest |value| of ``--at`` and ``--range`` [rad or m]: beyond it the operating
#: point is no plant's (and the linearization's steps lose every digit).
OUTPUT_LIMIT = 1e6


def _output_value(text: str, option: str) -> float:
    """:func:`_number` of an output's value, within :data:`OUTPUT_LIMIT`."""
    value = _number(text, option)
    if abs(value) > OUTPUT_LIMIT:
        raise ScenarioError(f"{text} is beyond ±{OUTPUT_LIMIT:g} (rad or m)", key=option,
                            fix="give the output's value at the operating point")
    return value


def _number(text: str, option: str) -> float:
    """A float or a multiple of pi (``-pi/2``), or a one-line error naming ``option``."""
    from gpi_cosim.config.reader import pi_multiple

    try:
        value = float(text)
    except ValueError:
        value = pi_multiple(text)
    if value is None or not math.isfinite(value):
        raise ScenarioError(f"cannot read {text!r} as a number", key=option,
                            fix="give a number such as 0.5, or a multiple of pi such as "
                            "-pi/2")
    return value


def _parameters(pairs: list[str]) -> dict[str, float]:
    values = {}
    for pair in pairs:
        name, sign, text = pair.partition("=")
        if not sign or not name.strip():
            raise ScenarioError(f"{pair!r} is not NAME=VALUE", key="--set",
                                fix="e.g. --set m=0.6")
        values[name.strip()] = _number(text.strip(), f"--set {name.strip()}")
    return values


def _span(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    low, sign, high = text.partition(":")
    span = (_output_value(low, "--range"), _output_value(high, "--range")) if sign else None
    if span is None or not span[0] < span[1]:
        raise ScenarioError(f"{text!r} is not LOW:HIGH with LOW < HIGH", key="--range",
                            fix="e.g. --range=-pi:pi (rad) or --range=-0.1:0.1 (m)")
    return span


def _found(args):
    """The :class:`~gpi_cosim.analysis.identify.Identification` the arguments ask for,
    found in a process of its own for code not ours (a crash there is one line)."""
    from gpi_cosim.batch.child_calls import Isolated

    parameters, span = _parameters(args.set), _span(args.range)
    at = None if args.at is None else _output_value(args.at, "--at")
    target = Path(args.target)
    during = "while the plant was identified"
    if target.suffix.lower() == ".toml":
        from gpi_cosim.config.load import load_scenario

        scenario = load_scenario(target)
        if args.input or args.output:
            raise ScenarioError("a scenario names its plant's input and output", key="--input",
                                source=target, fix="drop --input/--output, or set "
                                "plant.input/plant.output in the scenario")
        with Isolated(scenario, "the identification's process") as isolated:
            return isolated("gpi_cosim.analysis.identify:identify_scenario", scenario,
                            during=during, at=at, span=span, parameters=parameters)
    if not (args.input and args.output):
        raise ScenarioError("an FMU or a system needs --input and --output", source=target,
                            key="--input", fix="name the loop's input and output (`gpi-cosim "
                            f"inspect {target}` lists the variables)")
    with Isolated(target, "the identification's process") as isolated:
        return isolated("gpi_cosim.analysis.identify:identify", target, args.input,
                        args.output, during=during, at=at, parameters=parameters, span=span)


def identify_command(args: argparse.Namespace) -> int:
    """Identify the target; print the table or ``--json``; ``--write`` the chosen model."""
    from gpi_cosim.analysis.report_identify import (
        identify_json,
        identify_text,
        model_toml,
        units_of,
    )

    if args.write is not None:  # checked before any work: nothing found is lost
        output_file(args.write, "--write", "model.toml")
    found = _found(args)
    chosen = found.model(args.model) if (args.write is not None or args.model) else None
    if args.json:
        out = identify_json(found)
        if chosen is not None:
            out["chosen"] = chosen["kind"]
        print(json.dumps(out, indent=2))
    else:
        print(identify_text(found))
    if args.write is not None:
        lin = found.linearization
        how = lin.method if lin else "estimated from input steps"
        point = f" at {lin.output} = {lin.operating_point.get(lin.output, 'start')}" \
            if lin else ""
        origin = (f"gpi-cosim identify {args.target}: {chosen['kind']} model, n = "
                  f"{found.order}{point}, {how}")
        path = Path(args.write)
        write_file(path, model_toml(chosen, origin, *units_of(found)), "--write")
        if not args.json:
            print(f"wrote the {chosen['kind']} model to {path}")
    return 0
