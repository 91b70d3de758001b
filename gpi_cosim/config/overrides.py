"""Dotted-key overrides of a scenario's raw data: the one place that reads and writes them.

A dotted key names any value of a scenario, ``controller.design.wn`` or
``events[0].time``. The command line's ``--set KEY=VALUE`` (:func:`parse_override`,
:func:`apply_overrides`), a sweep's axes (:func:`set_dotted`) and the report's
reproduce commands (:func:`toml_value`, the inverse of :func:`parse_override`) all
go through here; :func:`with_overrides` sets keys in a copy that shares what they do not
touch (a sweep's runs).

Imports: errors.
"""

from __future__ import annotations

import copy
import functools
import json
import re
from collections.abc import Callable, Iterable
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from gpi_cosim.errors import ScenarioError

_PATH_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")

#: Tables whose keys are FMU variable names, which may hold dots themselves (Modelica's
#: ``inertia1.J``, a system's ``motor.R``): the rest of a dotted key below one is one key.
FLAT_TABLES = ("plant.parameters.",)
#: The design forms a whole key replaces: an override (``--set``, a sweep's axes) of
#: exactly one of them drops the file's other forms, so that ``--set
#: controller.design.bandwidth=10`` replaces (chi, wn, beta). Overrides of two forms, or
#: of chi, wn or beta alone over another form, are left for the scenario's check to refuse.
WHOLE_FORMS = {"controller.design": ("gains", "poles", "bandwidth")}
#: Every design form's keys, of which a scenario gives one form.
FORM_KEYS = {"controller.design": ("chi", "wn", "beta", "gains", "poles", "bandwidth")}


def set_dotted(data: dict, path: str, value: Any, source: str = "<override>") -> None:
    """Set ``data`` at a dotted path such as ``controller.design.wn`` or ``events[0].t``.

    Missing tables along the path are created; list items must exist.

    Raises
    ------
    ScenarioError
        If the path is malformed or runs through a value that is not a table or list.
    """
    _walk(data, path, value, source, _descend)


def _descend(node: Any, key: Any) -> Any:
    """The child of ``node`` at ``key``; a missing table is created."""
    return node.setdefault(key, {}) if isinstance(node, dict) else node[key]


def _walk(root: Any, path: str, value: Any, source: str,
          descend: Callable[[Any, Any], Any]) -> None:
    """Set ``root`` at the dotted ``path``, going down with ``descend(node, key)``."""
    parts = _parts(path)
    if not parts:
        raise ScenarioError("not a dotted key such as controller.design.wn", source=source,
                            key=repr(path))
    node: Any = root
    for position, (name, index) in enumerate(parts):
        key: Any = name if name else index
        if not (isinstance(node, dict) and name or
                isinstance(node, list) and index is not None and index < len(node)):
            raise ScenarioError("no such table or list item in the scenario", source=source,
                                key=path)
        if position == len(parts) - 1:
            node[key] = value
            return
        node = descend(node, key)


def apply_overrides(data: dict, pairs: Iterable[tuple[str, Any]], source: str) -> dict:
    """Set each ``(dotted key, value)`` of ``pairs`` in ``data``, in order, in place.

    Parameters
    ----------
    data : dict
        A scenario's raw data (``Scenario.data`` or a copy of it).
    pairs : iterable of (str, object)
        Dotted keys and their new values, e.g. from :func:`parse_override`.
    source : str
        How errors name where the overrides came from.

    Returns
    -------
    dict
        ``data``, changed.

    Raises
    ------
    ScenarioError
        If a key is malformed or runs through a value that is not a table or list.

    Examples
    --------
    >>> apply_overrides({"controller": {}}, [("controller.delay", 1)], "<test>")
    {'controller': {'delay': 1}}
    """
    pairs = list(pairs)
    for table, drop in _replaced(tuple(key for key, _ in pairs)):
        node = _table_at(data, table)
        for key in drop:
            node.pop(key, None)
    for key, value in pairs:
        set_dotted(data, key, value, source)
    return data


@functools.lru_cache(maxsize=256)
def _replaced(keys: tuple[str, ...]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """``((table, keys to drop), …)``: the other design forms of each table of
    :data:`WHOLE_FORMS` whose forms ``keys`` set exactly one whole form of."""
    out = []
    for table, whole in WHOLE_FORMS.items():
        forms = {key[len(table) + 1:] for key in keys if key.startswith(table + ".")}
        forms &= set(FORM_KEYS[table])
        if len(forms) == 1 and forms <= set(whole):
            out.append((table, tuple(k for k in FORM_KEYS[table] if k not in forms)))
    return tuple(out)


def _table_at(data: dict, table: str) -> dict:
    """The table at a dotted path of plain keys, or an empty one if it is not there."""
    node: Any = data
    for part in table.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node if isinstance(node, dict) else {}


def with_overrides(data: dict, pairs: Iterable[tuple[str, Any]], source: str) -> dict:
    """``data`` with each ``(dotted key, value)`` of ``pairs`` set, leaving ``data`` as it was.

    Equal to :func:`apply_overrides` on a deep copy of ``data``, and as cheap as the keys
    are short: only the tables and lists along each key's path are copied; the rest is
    shared with ``data`` (treat the result as read-only). A value that is a table or a
    list is copied.

    Raises
    ------
    ScenarioError
        As :func:`set_dotted`.

    Examples
    --------
    >>> base = {"controller": {"delay": 0}, "plant": {"model": "X"}}
    >>> new = with_overrides(base, [("controller.delay", 1)], "<test>")
    >>> new, base["controller"], new["plant"] is base["plant"]
    ({'controller': {'delay': 1}, 'plant': {'model': 'X'}}, {'delay': 0}, True)
    """
    root = dict(data)
    copied = {id(root)}
    pairs = pairs if isinstance(pairs, (list, tuple)) else list(pairs)
    for table, drop in _replaced(tuple(key for key, _ in pairs)):
        if any(key in _table_at(root, table) for key in drop):
            node = root
            for part in table.split("."):  # copied along the path, as a key's own set is
                node[part] = node = _owned(node[part], copied)
            for key in drop:
                node.pop(key, None)
    for key, value in pairs:
        if isinstance(value, (dict, list)):
            value = copy.deepcopy(value)
        _set_copying(root, key, value, source, copied)
    return root


def _owned(node: Any, copied: set) -> Any:
    """``node`` itself if this call made it, else a shallow copy of a table or list."""
    if id(node) in copied or not isinstance(node, (dict, list)):
        return node
    node = dict(node) if isinstance(node, dict) else list(node)
    copied.add(id(node))
    return node


def _set_copying(root: dict, path: str, value: Any, source: str, copied: set) -> None:
    """:func:`set_dotted` on ``root``, copying each table and list it passes through."""
    def descend(node: Any, key: Any) -> Any:
        if isinstance(node, dict) and key not in node:
            node[key] = child = {}
            copied.add(id(child))
            return child
        child = node[key] = _owned(node[key], copied)
        return child

    _walk(root, path, value, source, descend)


@functools.lru_cache(maxsize=1024)
def _parts(path: str) -> tuple[tuple[str, int | None], ...]:
    for table in FLAT_TABLES:
        if path.startswith(table) and len(path) > len(table):
            return _parts(table[:-1]) + ((path[len(table):], None),)
    return tuple((name, int(index) if index else None)
                 for name, index in _PATH_PART.findall(path))


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``key=value`` and read the value as TOML (number, string, list, bool).

    Examples
    --------
    >>> parse_override("controller.sample_period=0.02")
    ('controller.sample_period', 0.02)
    """
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ScenarioError("write KEY=VALUE, e.g. controller.sample_period=0.02",
                            key=f"--set {text!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.strip(), value


def toml_value(value) -> str:
    """``value`` as a TOML inline value, as ``--set`` reads it (tables replace whole).

    Examples
    --------
    >>> toml_value({"theta0": "pi", "m": 0.75})
    '{theta0 = "pi", m = 0.75}'
    """
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k) if not k.isidentifier() else k} = "
                               f"{toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(float(value)) if isinstance(value, float) else repr(value)


def anchored(data: dict, folder) -> dict:
    """``data`` with its file paths made absolute against ``folder``, the scenario's, so
    that a copy of it written elsewhere (``tune``'s ``best.toml``) still finds its files.

    The paths are the plant's ``fmu`` and ``system`` and each inline component's ``fmu``;
    ``data`` is left as it was, and a scenario with no folder (a dict) is returned as is.

    Examples
    --------
    >>> anchored({"plant": {"fmu": "plants/arm.fmu"}}, "/work")
    {'plant': {'fmu': '/work/plants/arm.fmu'}}
    """
    from pathlib import Path

    if folder is None:
        return data
    plant = data.get("plant")
    if not isinstance(plant, dict):
        return data
    pairs = [(f"plant.{key}", plant[key]) for key in ("fmu", "system")
             if isinstance(plant.get(key), str)]
    components = plant.get("components")
    if isinstance(components, list):
        pairs += [(f"plant.components[{i}].fmu", c["fmu"]) for i, c in enumerate(components)
                  if isinstance(c, dict) and isinstance(c.get("fmu"), str)]
    absolute = [(key, str(Path(folder) / Path(path).expanduser())) for key, path in pairs
                if not Path(path).expanduser().is_absolute()]
    return with_overrides(data, absolute, "<anchored>") if absolute else data


def first_difference(old: Any, new: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """The first dotted key (``controller.design.chi``, ``events[0].factor``) whose value
    differs between two scenario data, with both values (``None`` for a key one lacks);
    None if they are equal."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new), key=str):
            part = f'"{key}"' if "." in str(key) else str(key)  # a swept key, as TOML quotes it
            found = first_difference(old.get(key), new.get(key),
                                     f"{path}.{part}" if path else part)
            if found:
                return found
        return None
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return next((found for i, (a, b) in enumerate(zip(old, new, strict=True))
                     if (found := first_difference(a, b, f"{path}[{i}]"))), None)
    return None if old == new else (path, old, new)
