"""A system declared in the scenario itself: ``[[plant.components]]`` and
``[[plant.connections]]``, for systems without SSP tooling.

::

    [[plant.components]]
    name = "motor"
    model = "DCMotorElectrics"        # a built-in plant, or fmu = "plants/motor.fmu"
    implementation = "any"            # "cs", "me" or "any" (the default)
    parameters = { R = 1.5 }          # bindings, in the FMU's units

    [[plant.connections]]
    from = "arm.omega"                # component.variable
    to = "motor.w"
    factor = 1.0                      # to = factor · from + offset (defaults 1, 0)
    offset = 0.0

:func:`read_inline` gives the same :class:`~gpi_cosim.system.model.System` as an SSD
would; whether the variables exist is checked when the system is opened.

Imports: config.reader, errors, fmi.build (the built-in plants' names), system.model.
"""

from __future__ import annotations

import re
from pathlib import Path

from gpi_cosim.config.reader import KeyDoc, Reader, names
from gpi_cosim.fmi.build.cache import plant_names
from gpi_cosim.system.model import IMPLEMENTATIONS, Component, Connection, System

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

#: The keys of each ``[[plant.components]]`` table: what it accepts, and its reference.
COMPONENT_KEYS = {
    "plant.components[].name": KeyDoc("the component's name, which dotted variables start "
                                      "with (letters, digits, _)", "string"),
    "plant.components[].fmu": KeyDoc("its FMU file, relative to the scenario (give fmu or "
                                     "model)", "path", "none"),
    "plant.components[].model": KeyDoc("a built-in plant (a folder of fmus/) instead of a "
                                       "file", "string", "none"),
    "plant.components[].implementation": KeyDoc(
        "which interface of the FMU to step", " | ".join(IMPLEMENTATIONS), "any"),
    "plant.components[].parameters": KeyDoc("parameter bindings by FMU name",
                                            "table of numbers", "none", unit="the FMU's"),
}
#: The keys of each ``[[plant.connections]]`` table.
CONNECTION_KEYS = {
    "plant.connections[].from": KeyDoc("the source, component.variable", "string"),
    "plant.connections[].to": KeyDoc("the target, component.variable: to = factor · from "
                                     "+ offset", "string"),
    "plant.connections[].factor": KeyDoc("the linear map's gain", default=1.0,
                                         unit="target unit per source unit"),
    "plant.connections[].offset": KeyDoc("the linear map's offset", default=0.0,
                                         unit="the target's"),
}


def _component(read: Reader, raw, index: int, folder: Path | None) -> Component:
    key = f"plant.components[{index}]"
    table = read.table(raw, key, names(COMPONENT_KEYS))
    name = table.get("name")
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise read.error(f"{key}.name", f"must be a plain name (letters, digits, _), got "
                         f"{name!r}")
    if ("fmu" in table) == ("model" in table):
        raise read.error(key, "give either model (a built-in plant) or fmu (a file)")
    fmu = None
    if "fmu" in table:
        if not isinstance(table["fmu"], str):
            raise read.error(f"{key}.fmu", f"must be a path to an .fmu file, got "
                             f"{table['fmu']!r}")
        fmu = Path(table["fmu"]).expanduser()
        if not fmu.is_absolute() and folder is not None:
            fmu = folder / fmu
    elif not isinstance(table["model"], str):
        raise read.error(f"{key}.model", f"must be a built-in plant's name, got "
                         f"{table['model']!r}")
    elif table["model"] not in (known := plant_names()):
        raise read.error(f"{key}.model", f"unknown plant {table['model']!r}",
                         f"built-in plants: {', '.join(known)}, or set {key}.fmu to a file")
    return Component(path=name, fmu=fmu, model=table.get("model"),
                     implementation=read.choice(table, "implementation", key, "any",
                                                IMPLEMENTATIONS),
                     parameters=read.numbers(table, "parameters", key), key=key)


def _connection(read: Reader, raw, index: int, components: set[str]) -> Connection:
    key = f"plant.connections[{index}]"
    table = read.table(raw, key, names(CONNECTION_KEYS))
    ends = []
    for end in ("from", "to"):
        value = table.get(end)
        head = value.split(".", 1)[0] if isinstance(value, str) else None
        if not isinstance(value, str) or "." not in value or head not in components:
            raise read.error(f"{key}.{end}", f"must be \"component.variable\" of a component "
                             f"of plant.components ({', '.join(sorted(components))}), got "
                             f"{value!r}")
        ends.append(value)
    return Connection(ends[0], ends[1], read.number(table, "factor", key, 1.0),
                      read.number(table, "offset", key, 0.0), origin=f"{read.source}: {key}")


def read_inline(read: Reader, table: dict, folder: Path | None) -> System:
    """The system of ``plant.components`` and ``plant.connections``.

    Raises
    ------
    ScenarioError
        Naming the dotted key: a component without a plain name or with neither (or both)
        of ``fmu`` and ``model``, two components of one name, or a connection end that
        is not ``component.variable`` of a declared component.
    """
    raws = table.get("components")
    if not isinstance(raws, list) or not raws:
        raise read.error("plant.components", "must be a list of tables ([[plant.components]])")
    components = [_component(read, raw, i, folder) for i, raw in enumerate(raws)]
    names = [c.path for c in components]
    for name in names:
        if names.count(name) > 1:
            raise read.error("plant.components", f"two components are named {name!r}")
    raw_connections = table.get("connections", [])
    if not isinstance(raw_connections, list):
        raise read.error("plant.connections", "must be a list of tables "
                         "([[plant.connections]])")
    connections = [_connection(read, raw, i, set(names))
                   for i, raw in enumerate(raw_connections)]
    return System(name="plant", components=tuple(components), connections=tuple(connections),
                  source=f"{read.source}: plant.components", scenario=str(read.source))
