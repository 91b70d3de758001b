"""What every command's ``--help`` ends with: two or three examples that parse.

:func:`examples` gives a subparser's ``epilog`` and a formatter that keeps its lines; a
test runs every example's arguments through the parser. :data:`COMPLETION` is the shell
completion note of ``gpi-cosim --help``.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

import argparse

#: How to turn on tab completion (argcomplete), as ``gpi-cosim --help`` ends.
COMPLETION = ("shell completion (bash, zsh): eval \"$(register-python-argcomplete "
              "gpi-cosim)\"\n  (add that line to ~/.bashrc or ~/.zshrc; "
              "`activate-global-python-argcomplete` turns it on for every such command)")


def examples(*pairs: tuple[str, str], note: str = "") -> dict:
    """The ``add_parser`` keywords of a command's examples.

    Parameters
    ----------
    *pairs : tuple of str
        ``(command line, what it does)``; each command line starts with ``gpi-cosim``.
    note : str
        A paragraph after the examples.

    Returns
    -------
    dict
        ``epilog`` and ``formatter_class`` (which keeps the lines as written).
    """
    lines = ["examples:"]
    for command, doc in pairs:
        lines += [f"  {command}", f"      {doc}"]
    if note:
        lines += ["", note]
    return {"epilog": "\n".join(lines),
            "formatter_class": argparse.RawDescriptionHelpFormatter}


def example_commands(epilog: str | None) -> list[str]:
    """The command lines of an epilog made by :func:`examples`, without ``gpi-cosim``."""
    return [line.strip()[len("gpi-cosim "):] for line in (epilog or "").splitlines()
            if line.startswith("  gpi-cosim ")]
