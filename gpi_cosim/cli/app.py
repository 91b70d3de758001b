"""The ``gpi-cosim`` command: its parser and the one place errors become exit codes.

Each command family lives in its own module, which adds its subparser and its handler
(:data:`COMMANDS`). Every command loads a user's plug-in model first in a process of its
own, under the command's ``--timeout`` (:func:`~gpi_cosim.preflight.plugin_load.isolated_models`).
The library raises; :func:`main` maps every
:class:`~gpi_cosim.errors.GpiCosimError` to one line on stderr and exit status 2, never
a traceback, and Ctrl-C to 130 and SIGTERM to 143, after the same orderly cleanup
(:mod:`gpi_cosim.cli.shutdown`).

``--version`` prints :data:`gpi_cosim.__version__`; with argcomplete's ``_ARGCOMPLETE``
in the environment (the shell asking for completions), the parser answers it and exits
(argcomplete is imported only then).

Imports: version, errors (and its ``STRICT``, which ``--strict`` sets), batch.isolation,
cli.shutdown, cli.help, the command modules of cli; preflight.plugin_load once the
arguments are parsed. Building the parser imports no numpy, pandas, matplotlib, Dask or
FMPy (each command imports what it needs in its handler), so that ``--help``, a bad
flag and the shell's completions answer at once.
"""

from __future__ import annotations

import argparse
import os
import sys

from gpi_cosim.batch.isolation import check_timeout
from gpi_cosim.cli import analyze, export, identify, listing, preflight, run, sweep, tools, tune
from gpi_cosim.cli.help import COMPLETION, examples
from gpi_cosim.cli.shutdown import run_command
from gpi_cosim.errors import STRICT, GpiCosimError
from gpi_cosim.version import __version__

#: The modules whose ``add_parser``/``add_parsers`` register the subcommands, in the
#: order ``--help`` lists them.
COMMANDS = (run.add_parser, sweep.add_parser, tune.add_parser, export.add_parser,
            identify.add_parser, analyze.add_parser, tools.add_parsers, preflight.add_parsers,
            listing.add_parser)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, as every other error is, naming the
    (sub)command and its ``--help``."""

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but an argument no parser knows is refused by the subcommand's
        words (argparse refuses it at the top, whose help does not list it)."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = getattr(parsed, "command", None)
            words = [command, getattr(parsed, f"{command}_command", None)]
            where = " ".join([self.prog, *(w for w in words if w)])
            self.exit(2, f"gpi-cosim: error: {_named(where)}: unrecognized arguments: "
                         f"{' '.join(extras)} (see {where} --help)\n")
        return parsed

    def error(self, message: str):
        message = " ".join(message.split())
        commands = [a for a in self._actions if isinstance(a, argparse._SubParsersAction)]
        if commands and message.startswith("the following arguments are required: "):
            message = f"name a command: {', '.join(commands[0].choices)}"
        self.exit(2, f"gpi-cosim: error: {_named(self.prog)}: {message} (see {self.prog} "
                     "--help)\n")


def _named(prog: str) -> str:
    """How an error names the command ``prog``: ``fmus build``, or ``gpi-cosim`` itself."""
    return prog.removeprefix("gpi-cosim").strip() or "gpi-cosim"


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand; each sets ``handler`` on its namespace."""
    parser = _Parser(
        prog="gpi-cosim",
        description="Co-simulate plant FMUs in closed loop with discrete GPI controllers.",
        **examples(("gpi-cosim run scenarios/paper_single_link.toml --out out/single_link",
                    "the paper's single-link maneuver: trace.csv, metrics.json, response.png"),
                   ("gpi-cosim sweep scenarios/sweep_gains.toml --out out/gains --report",
                    "a sweep, then its report.html"),
                   ("gpi-cosim list controllers", "what controller.kind may be"),
                   note=COMPLETION + "\n\n`gpi-cosim COMMAND --help` shows each command's "
                   "examples."))
    parser.add_argument("--version", action="version", version=f"gpi-cosim {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``gpi-cosim`` command; returns the exit status.

    The console script is :func:`gpi_cosim.cli.main`, which handles the signals before
    this module is imported and then calls this (whose own handling is then a no-op);
    ``python -m gpi_cosim.cli.app`` calls it directly.

    Parameters
    ----------
    argv : list of str, optional
        The arguments; None reads ``sys.argv`` as the ``gpi-cosim`` process, whose
        signal handlers then stay in place until it exits.
    """
    return run_command(lambda: _handle(argv), keep_handlers=argv is None)


def _warner(seen: set[str]):
    """``warnings.showwarning`` for one command: each warning as one line on stderr, as
    errors are, and each distinct line once (a sweep's runs repeat their plant's)."""
    def warn(message, category, filename, lineno, file=None, line=None) -> None:
        text = f"gpi-cosim: warning: {' '.join(str(message).split())}"
        if text not in seen:
            seen.add(text)
            print(text, file=sys.stderr)
    return warn


def _timeout(args) -> float | None:
    """The command's ``--timeout`` [s] if it has a valid one (its handler refuses a bad
    one), which a user model's loading may take too; None for the default."""
    timeout = getattr(args, "timeout", None)
    try:
        check_timeout(timeout)
    except GpiCosimError:
        return None
    return timeout


def _handle(argv: list[str] | None) -> int:
    import warnings

    parser = build_parser()
    if "_ARGCOMPLETE" in os.environ:  # the shell asks for completions: answer and exit
        import argcomplete

        argcomplete.autocomplete(parser, exit_method=sys.exit)  # so the cleanup runs
    args = parser.parse_args(argv)
    from gpi_cosim.preflight.plugin_load import isolated_models

    shown, warnings.showwarning = warnings.showwarning, _warner(set())
    strict = STRICT.set(True) if getattr(args, "strict", False) else None
    try:
        with isolated_models(_timeout(args)):
            return args.handler(args)
    except GpiCosimError as error:
        print(f"gpi-cosim: error: {error.line()}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away, e.g. `gpi-cosim inspect X | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:  # as it was, for a caller that runs more than one command
        warnings.showwarning = shown
        if strict is not None:
            STRICT.reset(strict)


if __name__ == "__main__":
    sys.exit(main())
