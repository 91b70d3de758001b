"""``gpi-cosim list [WHAT]``: each registry with a one-line description, units and options.

Everything printed is read from the registries (:data:`~gpi_cosim.control.CONTROLLERS`,
:data:`~gpi_cosim.models.MODELS`, :data:`~gpi_cosim.sim.metrics.METRICS`,
:data:`~gpi_cosim.perturbations.PERTURBATIONS`,
:data:`~gpi_cosim.batch.executors.EXECUTORS` and the plants of ``fmus/``) and from the
numpydoc docstrings of their classes, so it cannot drift from them.

Imports: cli.help; control, models, sim.metrics, perturbations, batch.executors,
fmi.build (on use).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re

from gpi_cosim.cli.help import examples

#: What ``gpi-cosim list`` lists, in order.
REGISTRIES = ("controllers", "models", "metrics", "perturbations", "executors", "plants")


def add_parser(commands) -> None:
    """Add ``list`` to the subcommands."""
    parser = commands.add_parser(
        "list", help="list the controllers, models, metrics, perturbations, executors or "
        "plants", **examples(
            ("gpi-cosim list controllers", "the controller kinds and their [controller] keys"),
            ("gpi-cosim list metrics", "the metrics and their units"),
            ("gpi-cosim list", "every registry")))
    parser.add_argument("what", nargs="?", choices=REGISTRIES,
                        help="the registry (default: all)")
    parser.set_defaults(handler=list_command)


def summary(thing) -> str:
    """The first line of a docstring (a class's or a function's), as plain text: a
    cross-reference (:class:`~pkg.Name`) as its name."""
    doc = inspect.getdoc(thing) or ""
    first = doc.split("\n\n")[0].replace("\n", " ").replace("``", "").strip()
    return re.sub(r":\w+:`~?(?:[\w.]+\.)?([\w]+)`", r"\1", first)


def parameter_units(cls) -> dict[str, str]:
    """``{name: unit}`` of the numpydoc Parameters of ``cls``: the ``[unit]`` of each
    entry's description ("" where it gives none)."""
    doc = inspect.getdoc(cls) or ""
    section = re.search(r"Parameters\n-+\n(.*?)(?:\n\n[A-Z]\w*\n-+|\Z)", doc, re.S)
    units: dict[str, str] = {}
    name = None
    for line in (section.group(1) if section else "").splitlines():
        head = re.match(r"(\w+(?:, \w+)*) :", line)
        if head:
            names = head.group(1).split(", ")
            for name in names:
                units[name] = ""
            current = names
        elif name is not None and line.startswith(" "):
            unit = re.search(r"\[([^\]]+)\]", line)
            for each in current:
                if unit and not units[each]:
                    units[each] = unit.group(1)
    return units


def _controllers() -> list[tuple[str, str, list[str]]]:
    from gpi_cosim.control import CONTROLLERS

    rows = []
    for name, cls in CONTROLLERS.items():
        options = []
        for key, option in cls.scenario_options.items():
            unit = f" [{option.unit}]" if option.unit else ""
            choices = f" (one of {', '.join(option.choices)})" if option.choices else ""
            options.append(f"controller.{key} = {option.default!r}{unit}: {option.doc}{choices}")
        rows.append((name, summary(cls), options))
    return rows


def _models() -> list[tuple[str, str, list[str]]]:
    from gpi_cosim.models import MODELS

    rows = []
    for name, cls in MODELS.items():
        units = parameter_units(cls)
        fields = []
        for field in dataclasses.fields(cls):
            default = "" if field.default is dataclasses.MISSING else f" = {field.default!r}"
            unit = f" [{units[field.name]}]" if units.get(field.name) else ""
            fields.append(f"{field.name}{default}{unit}")
        rows.append((name, summary(cls), [f"controller.model: {', '.join(fields)}"]))
    return rows


def _metrics() -> list[tuple[str, str, list[str]]]:
    from gpi_cosim.sim.metrics import METRICS, metric_unit

    return [(name, f"{metric.label} [{metric_unit(name, 'input unit')}]: "
             f"{summary(metric.function)}", []) for name, metric in METRICS.items()]


def _perturbations() -> list[tuple[str, str, list[str]]]:
    from gpi_cosim.perturbations import PERTURBATIONS

    rows = []
    for kind in PERTURBATIONS:
        table = f"[[{kind.key}]]" if any("[]" in key for key in kind.key_docs) \
            else f"[{kind.key}]"
        keys = []
        for key, doc in kind.key_docs.items():
            unit = kind.key_units.get(key) or doc.unit
            keys.append(f"{key}{f' [{unit}]' if unit else ''}: {doc.meaning}")
        rows.append((table, summary(type(kind)), keys))
    return rows


def _executors() -> list[tuple[str, str, list[str]]]:
    from gpi_cosim.batch.executors import DEFAULT_EXECUTOR, EXECUTORS

    rows = []
    for name, cls in EXECUTORS.items():
        parser = argparse.ArgumentParser(add_help=False)
        cls.add_arguments(parser)
        flags = [f"{' '.join(a.option_strings)}"
                 f"{' ' + a.metavar if a.metavar else ''}: {' '.join(a.help.split())}"
                 for a in parser._actions]
        line = summary(cls)
        default = " (the default)" if name == DEFAULT_EXECUTOR and "default" not in line else ""
        rows.append((name, line + default, flags))
    return rows


def _plants() -> list[tuple[str, str, list[str]]]:
    from gpi_cosim.fmi.build import load_plant, plant_names, source_root

    rows = []
    for name in plant_names():
        plant = load_plant(source_root() / name)
        units = {v.name: v.unit or "-" for v in plant.variables}
        details = [f"FMI {', '.join(map(str, plant.fmi_versions))}; "
                   f"{', '.join(i.upper() for i in plant.interfaces)}"]
        if plant.loop is None:
            details.append("a component of a system (no [loop] table)")
        else:
            details.append(f"input {plant.loop.input} [{units[plant.loop.input]}], output "
                           f"{plant.loop.output} [{units[plant.loop.output]}], nominal model "
                           f"{plant.loop.nominal_model}")
        parameters = [f"{v.name} [{v.unit or '-'}]" for v in plant.variables
                      if v.causality == "parameter" and not v.name.startswith("solver_")]
        if parameters:
            details.append(f"parameters: {', '.join(parameters)}")
        rows.append((name, plant.description, details))
    return rows


#: Each registry's rows: ``(name, one line, detail lines)``, and its scenario key.
LISTERS = {"controllers": (_controllers, "controller.kind"),
           "models": (_models, "controller.model.kind"),
           "metrics": (_metrics, "the columns of metrics.json and runs.parquet"),
           "perturbations": (_perturbations, "top-level scenario tables"),
           "executors": (_executors, "gpi-cosim sweep and tune flags"),
           "plants": (_plants, "plant.model")}


def format_registry(what: str) -> str:
    """One registry as text: a heading, then a line per entry and its details indented."""
    lister, key = LISTERS[what]
    rows = lister()
    width = max(len(name) for name, _, _ in rows)
    lines = [f"{what} ({key}):"]
    for name, line, details in rows:
        lines.append(f"  {name:<{width}}  {line}")
        lines += [f"  {'':<{width}}    {detail}" for detail in details]
    return "\n".join(lines)


def list_command(args: argparse.Namespace) -> int:
    """Print one registry (or all); 0."""
    print("\n\n".join(format_registry(what) for what in
                      ((args.what,) if args.what else REGISTRIES)))
    return 0
