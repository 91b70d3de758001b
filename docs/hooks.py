"""MkDocs hook: the generated references, rendered from the code at every build.

``mkdocs.yml`` names this module under ``hooks:``. On each build, :func:`on_files`
adds pages that exist in no file, so they cannot drift from what they describe:

- ``reference/scenario.md``: every scenario key, from :func:`gpi_cosim.config.keys.scenario_keys`
  (the same tables the loader accepts keys from), with its type, unit, default and meaning;
- ``reference/cli.md``: every command and option of ``gpi-cosim``, walked from its argparse
  parser (:func:`gpi_cosim.cli.app.build_parser`), with help, defaults and examples;
- ``reference/api/registries.md``: the entries of each registry, each linked to its
  class's API section.

The rest of ``reference/api/`` is written by hand: mkdocstrings renders it from the
numpydoc docstrings. The page functions (:func:`scenario_page`, :func:`cli_page`,
:func:`registries_page`) return Markdown and can be called without MkDocs.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The pages this hook generates, by their path under docs/.
GENERATED = {
    "reference/scenario.md": "scenario_page",
    "reference/cli.md": "cli_page",
    "reference/api/registries.md": "registries_page",
}


def on_files(files, config):
    """Add the generated pages to the build (replacing any file of the same path)."""
    from mkdocs.structure.files import File

    if str(ROOT) not in sys.path:  # this checkout's package, not another one installed
        sys.path.insert(0, str(ROOT))  # (MkDocs restores sys.path after loading hooks)
    for path, page in GENERATED.items():
        existing = files.get_file_from_path(path)
        if existing is not None:
            files.remove(existing)
        files.append(File.generated(config, path, content=globals()[page]()))
    return files


#: A Sphinx role left in a rendered docstring: ``:func:<code>~pkg.mod.name</code>``.
_SPHINX_ROLE = re.compile(r":(?:func|class|mod|meth|attr|data|exc|obj|const):"
                          r"(<code>)(~?)([^<]*)(</code>)")


def on_page_content(html, page, config, files):
    """The docstrings' Sphinx roles (``:func:`name```) shown as the code they name
    (``~pkg.mod.name`` as ``name``), since mkdocstrings renders Markdown, not reST."""
    def plain(match):
        name = match.group(3).rsplit(".", 1)[-1] if match.group(2) else match.group(3)
        return f"{match.group(1)}{name}{match.group(4)}"

    return _SPHINX_ROLE.sub(plain, html)


# --- helpers -----------------------------------------------------------------------------

def cell(text: object) -> str:
    """``text`` fit for one Markdown table cell: one line, read as text (pipes, HTML
    and emphasis marks escaped)."""
    text = " ".join(str(text).split()).replace("&", "&amp;").replace("<", "&lt;")
    return text.replace("|", "\\|").replace("*", "\\*")


def code(text: object) -> str:
    """``text`` as inline code in a table cell (pipes escaped)."""
    return f"`{' '.join(str(text).split()).replace('|', chr(92) + '|')}`"


# --- the scenario reference --------------------------------------------------------------

def _default(doc) -> str:
    """A key's default as a table cell: values as code, sentences as text."""
    from gpi_cosim.config.reader import REQUIRED

    value = doc.default
    if value is REQUIRED or value == REQUIRED:
        return "**required**"
    if isinstance(value, float) and math.isinf(value):
        return "none (∞)"
    if isinstance(value, bool | int | float):
        return code(f"{value:g}" if isinstance(value, float) else value)
    if isinstance(value, list | tuple):
        return code(list(value))
    choices = [c.strip() for c in doc.type.split("|")]
    if value in choices and len(choices) > 1 or doc.type == value:
        return code(f'"{value}"')
    return cell(value) if value else code('""')


def _heading(section: str) -> str:
    """A section's title: ``[plant]``, ``[[events]]``, ``[controller.model] (…)``."""
    if not section:
        return "Top level"
    table, _, rest = section.partition(" ")
    title = f"[[{table[:-2]}]]" if table.endswith("[]") else f"[{table}]"
    return f"{title} {rest}".strip()


def scenario_page() -> str:
    """The scenario reference: one table per scenario table, every key in it."""
    from gpi_cosim.config.keys import scenario_keys

    lines = [
        "# Scenario reference",
        "",
        "Every key a scenario file may hold, generated from the tables the loader reads its "
        "keys from (`gpi_cosim.config.keys`), so it lists exactly the keys "
        "`gpi_cosim.load_scenario` accepts. Any other key is an error naming the file, the "
        "dotted key and the closest allowed one.",
        "",
        "- Keys are dotted: `controller.design.chi` is `chi` in `[controller.design]`; "
        "`events[].time` is `time` in each `[[events]]` table (`events[0].time` on the "
        "command line and in sweeps).",
        "- **Unit** `-` is a pure number; a blank unit is a word, a name, a path or a table. "
        "\"The FMU's\" is the unit the FMU declares for the variable.",
        "- An *angle* is a number in rad or a multiple of pi: `\"pi\"`, `\"-pi/2\"`, "
        "`\"3*pi/4\"`.",
        "- Any key can be overridden from the command line: "
        "`--set controller.sample_period=0.02`.",
    ]
    section = None
    for row in scenario_keys():
        if row.section != section:
            section = row.section
            lines += ["", f"## {_heading(section)}", "",
                      "| Key | Type | Unit | Default | Meaning |",
                      "| --- | --- | --- | --- | --- |"]
        lines.append(f"| {code(row.key)} | {cell(row.doc.type)} | {cell(row.unit)} | "
                     f"{_default(row.doc)} | {cell(row.doc.meaning)} |")
    return "\n".join(lines) + "\n"


# --- the CLI reference -------------------------------------------------------------------

def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """``(name, one-line help, parser)`` of each subcommand of ``parser``, in order."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, sub in action.choices.items():
                out.append((name, helps.get(name, ""), sub))
    return out


def _argument(action: argparse.Action) -> str:
    """How an argument is written: ``--out DIR``, ``scenario``, ``--kind {a,b}``."""
    formatter = argparse.HelpFormatter("gpi-cosim")
    if not action.option_strings:
        return formatter._metavar_formatter(action, action.dest)(1)[0]  # as usage writes it
    if action.nargs == 0:
        return ", ".join(action.option_strings)
    metavar = formatter._format_args(action, action.dest.upper())
    return ", ".join(f"{option} {metavar}" for option in action.option_strings)


def _option_default(action: argparse.Action) -> str:
    if action.required:
        return "**required**"
    if action.nargs == 0 or action.default in (None, argparse.SUPPRESS, [], ()):
        return ""
    return code(action.default)


def _command_section(path: str, summary: str, parser: argparse.ArgumentParser) -> list[str]:
    formatter = parser._get_formatter()
    lines = [f"## `{path}`", ""]
    if parser.description or summary:
        lines += [parser.description or summary, ""]
    lines += ["```text", parser.format_usage().strip(), "```", ""]
    rows = [a for a in parser._actions if a.help != argparse.SUPPRESS
            and not isinstance(a, argparse._SubParsersAction | argparse._HelpAction)]
    if rows:
        lines += ["| Argument | Help | Default |", "| --- | --- | --- |"]
        for action in rows:
            help_text = formatter._expand_help(action) if action.help else ""
            if action.choices and not isinstance(action.choices, dict):
                help_text += f" (one of: {', '.join(map(str, action.choices))})"
            lines.append(f"| {code(_argument(action))} | {cell(help_text)} | "
                         f"{_option_default(action)} |")
        lines.append("")
    if parser.epilog:
        lines += ["Examples:" if "example" not in parser.epilog.lower()[:40] else "",
                  "", "```text", parser.epilog.strip("\n"), "```", ""]
    return lines


def cli_page() -> str:
    """The CLI reference: each command (and sub-subcommand), its usage and options."""
    from gpi_cosim.cli.app import build_parser

    parser = build_parser()
    lines = ["# Command-line reference", "",
             "Generated from the `gpi-cosim` argument parser: every command, its options, "
             "their help and their defaults (as `gpi-cosim COMMAND --help` prints them). "
             "Bad input is one line on stderr, `gpi-cosim: error: ...`, and exit status 2.",
             "", "| Command | What it does |", "| --- | --- |"]
    commands = []

    def walk(prefix: str, parent: argparse.ArgumentParser) -> None:
        for name, summary, sub in _subcommands(parent):
            commands.append((f"{prefix} {name}", summary, sub))
            walk(f"{prefix} {name}", sub)

    walk("gpi-cosim", parser)
    commands.insert(0, ("gpi-cosim", "the options before any command", parser))
    for path, summary, _ in commands:
        anchor = path.replace(" ", "-")
        lines.append(f"| [`{path}`](#{anchor}) | {cell(summary)} |")
    lines.append("")
    for path, summary, sub in commands:
        lines += _command_section(path, summary, sub)
    return "\n".join(lines)


# --- the registries ----------------------------------------------------------------------

#: Each registry the API documents: (title, module, name, what a new entry is).
REGISTRIES = (
    ("Controllers", "gpi_cosim.control", "CONTROLLERS",
     "`controller.kind` → class: a subclass of `Controller` in its own module and one line"),
    ("Nominal models", "gpi_cosim.models", "MODELS",
     "`controller.model.kind` → class (a frozen dataclass following `NominalModel`)"),
    ("Perturbations", "gpi_cosim.perturbations", "PERTURBATIONS",
     "one `PerturbationKind` per top-level scenario key"),
    ("Metrics", "gpi_cosim.sim.metrics", "METRICS",
     "`SimulationResult.metrics` key → `Metric` (function, trace columns, unit, label)"),
    ("Executors", "gpi_cosim.batch.executors", "EXECUTORS",
     "how a sweep's runs are executed (`gpi-cosim sweep --executor`)"),
)


def _entry(value: object) -> tuple[str, str]:
    """``(object path, first docstring line)`` of a registry entry (a class, or an
    instance of one)."""
    cls = value if isinstance(value, type) else type(value)
    if not isinstance(value, type) and getattr(value, "function", None) is not None:
        cls = value.function  # a Metric: document its function
    doc = (cls.__doc__ or "").strip().splitlines()
    return f"{cls.__module__}.{cls.__qualname__}", doc[0] if doc else ""


def registries_page() -> str:
    """The registries: each entry, the object it names and its docstring's first line."""
    from importlib import import_module

    lines = ["# Registries", "",
             "Every kind that a scenario or a command names by a word comes from one of "
             "these registries, the only list of its kinds. Adding one is its own module "
             "and one registry line; it then appears here and in the "
             "[scenario reference](../scenario.md).", ""]
    for title, module, name, what in REGISTRIES:
        registry = getattr(import_module(module), name)
        items = registry.items() if isinstance(registry, dict) else \
            ((getattr(entry, "key", getattr(entry, "name", "")), entry) for entry in registry)
        lines += [f"## {title}", "", f"`{module}.{name}`: {what}.", "",
                  "| Name | Object | Summary |", "| --- | --- | --- |"]
        paths = []
        for key, value in items:
            path, summary = _entry(value)
            paths.append(path)
            lines.append(f"| {code(key)} | [`{path.rsplit('.', 1)[-1]}`][{path}] | "
                         f"{cell(summary)} |")
        lines.append("")
        for path in dict.fromkeys(paths):  # each entry's docstring, which the table links to
            lines += [f"::: {path}", "    options:", "      heading_level: 3",
                      "      members: false", ""]
    return "\n".join(lines)
