"""Typed values out of a scenario table, each error naming the file and the dotted key.

:class:`Reader` is what every part of the scenario schema (config, the perturbation
kinds, the controller kinds) uses to read its keys, so that every bad value gives the
same kind of one-line :class:`~gpi_cosim.errors.ScenarioError`: ``FILE: KEY: problem;
fix``. Every number and integer is bounded in magnitude by its key's limit
(:func:`gpi_cosim.config.schema.key_limit`), so that 1e308, a 70-bit integer or inf is
refused at its key, with the range it accepts, before arithmetic overflows on it. A
number that is not a number says "must be a number", with the key's unit when it is
known (``[s]``); only angle keys (``angle=True``) and FMU parameters, whose unit the
scenario does not know (``pi=True``), accept multiples of pi (``"-pi/2"``). A scenario
given as a dict may hold numpy scalars: :func:`plain_numbers` makes each the Python
number it is, once, before any reader sees it.
:class:`KeyDoc` says what one key is, for the scenario reference
(:mod:`gpi_cosim.config.keys`); the tables that declare keys with it are also the sets
of keys their readers accept.

Imports: errors.
"""

from __future__ import annotations

import difflib
import math
import re
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from gpi_cosim.errors import ScenarioError

#: How a scenario's label lists the ``--set`` overrides applied to its file, e.g.
#: ``paper.toml (with --set simulation.stop_time=0.3)``: errors say them, commands
#: suggested to the user name the file alone (:func:`file_of`).
WITH_OVERRIDES = " (with --set "


def overridden(path, texts: list[str]) -> str:
    """The label of the scenario file ``path`` with the overrides ``texts`` applied."""
    return f"{path}{WITH_OVERRIDES}{' '.join(texts)})"


def file_of(label) -> str:
    """The file of a scenario's label (:func:`overridden`), as a command would name it."""
    return str(label).split(WITH_OVERRIDES, 1)[0]


_PI_EXPRESSION = re.compile(
    r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)?)\s*\*?\s*pi\s*(?:/\s*(\d+\.?\d*|\.\d+))?\s*$")


def pi_multiple(text: str) -> float | None:
    """The value of a multiple of pi written as a scenario writes it (``"-pi/2"``,
    ``"2*pi"``), or None if ``text`` is not one.

    Examples
    --------
    >>> pi_multiple("-pi/2") == -math.pi / 2, pi_multiple("0.5")
    (True, None)
    """
    match = _PI_EXPRESSION.match(text)
    if not match or (match.group(2) and float(match.group(2)) == 0):
        return None
    factor = {"": 1.0, "+": 1.0, "-": -1.0}.get(match.group(1)) or float(match.group(1))
    return factor * math.pi / (float(match.group(2)) if match.group(2) else 1.0)


#: The numpy dtype kinds :func:`plain_numbers` converts: bool, signed and unsigned
#: integers, floats.
_NUMPY_KINDS = "biuf"


def plain_numbers(data: Any) -> Any:
    """``data`` (a scenario given as a dict) with every numpy scalar replaced by the
    Python number it is, in place in its dicts and lists: ``np.int64(3)`` by ``3``,
    ``np.float32(0.5)`` by ``0.5``, ``np.bool_(True)`` by ``True``.

    The readers then take it as TOML's own value of that kind, and nothing more: an
    integer where an integer is required, a float where a number is, a bool neither
    (but where a table of numbers reads true as 1, as ``plant.parameters`` does); an
    integer-valued float is no integer, and a float of more than 64 bits
    (``np.longdouble``) or another numpy scalar is left as it is, and refused.

    Examples
    --------
    >>> import numpy as np
    >>> plain_numbers({"simulation": {"substeps": np.int64(3), "stop_time": np.float32(2)}})
    {'simulation': {'substeps': 3, 'stop_time': 2.0}}
    """
    numpy = sys.modules.get("numpy")  # a numpy scalar exists only once numpy is imported
    if numpy is None:
        return data
    if isinstance(data, numpy.generic):
        plain = data.item() if data.dtype.kind in _NUMPY_KINDS else data
        return plain if isinstance(plain, (bool, int, float)) else data
    items = data.items() if isinstance(data, dict) else \
        enumerate(data) if isinstance(data, list) else ()
    for key, value in list(items):
        data[key] = plain_numbers(value)
    if isinstance(data, tuple):
        return tuple(plain_numbers(value) for value in data)
    return data


#: :attr:`KeyDoc.default` of a key that must be given.
REQUIRED = "required"


@dataclass(frozen=True)
class KeyDoc:
    """One scenario key, as the scenario reference documents it.

    A unit the schema fixes is not here: :data:`gpi_cosim.config.schema.KEY_UNITS` (or
    the kind's ``key_units``) holds it, as errors and reports quote it.

    Parameters
    ----------
    meaning : str
        One sentence: what the key sets.
    type : str
        What it takes: ``"number"``, ``"integer"``, ``"angle"`` (a number in rad or a
        multiple of pi), ``"string"``, ``"path"``, ``"table"``, ``"list of ..."``, or
        the allowed words as ``"a | b | c"``.
    default : object
        The value when the key is absent; :data:`REQUIRED` when it must be given, or
        a sentence when it is derived (``"n − 1"``).
    unit : str
        The unit of a key whose unit the schema cannot fix (``"the FMU's"``); ``""``
        otherwise.
    """

    meaning: str
    type: str = "number"
    default: Any = REQUIRED
    unit: str = ""


def names(keys: Mapping[str, KeyDoc]) -> tuple[str, ...]:
    """The last part of each dotted key of ``keys``, in order: the keys a table accepts
    (``{"plant.model": ..., "plant.fmu": ...}`` gives ``("model", "fmu")``)."""
    return tuple(key.rsplit(".", 1)[-1] for key in keys)


def parameter_doc(cls: type, name: str) -> tuple[str | None, str]:
    """The unit and description of ``cls``'s parameter ``name`` in its numpydoc
    docstring: ``m : float`` / ``Link mass [kg].`` gives ``("kg", "Link mass")``; a
    shared entry (``m1, m2 : float``) serves each of its names. ``(None, "")`` when the
    docstring does not describe it."""
    try:
        doc = cls.__doc__ or ""
    except Exception:  # noqa: BLE001 - a user's class may do anything
        return None, ""
    entry = re.search(rf"^([ \t]*)(?:\w+, )*{re.escape(name)}(?:, \w+)* : [^\n]*\n"
                      rf"((?:\1[ \t]+\S[^\n]*\n?)+)", doc, re.M)
    if not entry:
        return None, ""
    text = " ".join(entry.group(2).split())
    unit = re.search(r"\[([^\]]+)\]", text)
    return (unit.group(1) if unit else None,
            re.sub(r"\s*\[[^\]]*\]", "", text).rstrip("."))


def parameter_unit(cls: type, name: str) -> str | None:
    """The unit of ``cls``'s parameter ``name``: the first ``[...]`` of its numpydoc
    description (``m : float`` / ``Link mass [kg].`` gives ``"kg"``), or None."""
    return parameter_doc(cls, name)[0]


class Reader:
    """Takes typed values out of a scenario table, naming the dotted key on error.

    Parameters
    ----------
    source : str
        The file (or ``"<dict>"``) errors name.
    units : callable, optional
        ``units(dotted_key) -> str or None``, the unit errors quote
        (:func:`gpi_cosim.config.schema.key_unit`).
    limits : callable, optional
        ``limits(dotted_key) -> float``, the largest magnitude a number at that key may
        have (:func:`gpi_cosim.config.schema.key_limit`); no bound but finiteness if None.
    """

    def __init__(self, source: str, units: Callable[[str], str | None] | None = None,
                 limits: Callable[[str], float] | None = None):
        self.source = source
        self.units = units
        self.limits = limits

    def limit(self, dotted: str) -> float:
        """The largest magnitude accepted at ``dotted`` (inf without ``limits``)."""
        return self.limits(dotted) if self.limits is not None else math.inf

    def _range_error(self, dotted: str, value, positive: bool, minimum=None,
                     unit: str | None = None) -> ScenarioError:
        """"must be in [low, high] unit, got value", the range of the key's limit."""
        limit = self.limit(dotted)
        unit = unit or (self.units(dotted) if self.units is not None else None)
        unit = f" {unit}" if unit and unit not in ("-", "count") else ""
        low = "(0" if positive else f"[{minimum}" if minimum is not None else f"[{-limit:g}"
        shown = f"{value:g}" if isinstance(value, float) else f"{value}" \
            if abs(value) < 10 ** 15 else f"an integer of {len(str(abs(value)))} digits"
        return self.error(dotted, f"must be in {low}, {limit:g}]{unit}, got {shown}")

    def error(self, key: str, problem: str, fix: str | None = None) -> ScenarioError:
        """A :class:`ScenarioError` of this reader's file at the dotted ``key``.

        Parameters
        ----------
        key : str
            The dotted key (``"controller.design.wn"``).
        problem : str
            What is wrong (``"must be > 0, got -1"``).
        fix : str, optional
            What to do, if the problem does not say it.
        """
        return ScenarioError(problem, source=self.source, key=key, fix=fix)

    def table(self, data: Any, key: str, allowed: tuple[str, ...] | None) -> dict:
        """``data`` as a table; ``allowed`` None takes any key."""
        if data is None:
            return {}
        if not isinstance(data, dict):
            raise self.error(key or "scenario", f"must be a table, got {data!r}")
        for name in data if allowed is not None else ():
            if name not in allowed:
                close = difflib.get_close_matches(name, allowed, n=1)
                hint = f"did you mean '{close[0]}'?" if close else \
                    f"allowed keys: {', '.join(allowed)}"
                raise self.error(f"{key}.{name}" if key else name, "unknown key", hint)
        return data

    def number(self, table: dict, key: str, path: str, default: Any = ..., *,
               positive: bool = False, angle: bool = False, pi: bool = False,
               unit: str | None = None) -> float:
        """The number at ``table[key]`` (dotted ``path.key``), or ``default``.

        Parameters
        ----------
        positive : bool
            Require > 0.
        angle : bool
            An angle [rad]: a multiple of pi such as ``"-pi/2"`` is read too.
        pi : bool
            A number in a unit the scenario does not know (an FMU parameter): a multiple
            of pi is read too, in case it is an angle.
        unit : str, optional
            The unit errors quote; by default the ``units`` of the reader, if any.
        """
        dotted = f"{path}.{key}"
        if key not in table:
            if default is ...:
                unit = unit or (self.units(dotted) if self.units else None)
                raise self.error(dotted, "is required", fix=f"give {dotted} a number"
                                 + (f" [{unit}]" if unit else ""))
            return default
        value = table[key]
        if (angle or pi) and isinstance(value, str):
            value = self._pi(value, dotted, angle)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(dotted, f"must be {self._kind(dotted, angle, pi, unit)}, got "
                             f"{value!r}")
        try:
            value = float(value)
        except OverflowError:
            raise self._range_error(dotted, value, positive, unit=unit) from None
        if not math.isfinite(value):
            raise self.error(dotted, f"must be finite, got {value}")
        if positive and value <= 0:
            raise self.error(dotted, f"must be > 0, got {value}")
        if abs(value) > self.limit(dotted):
            raise self._range_error(dotted, value, positive, unit=unit)
        return value

    def _kind(self, dotted: str, angle: bool, pi: bool, unit: str | None) -> str:
        """What the key takes, for messages: "a number [s]", "an angle ..."."""
        if angle:
            return "an angle: a number in rad or a multiple of pi such as \"-pi/2\""
        if pi:
            return ("a number in the FMU's unit (an angle may be a multiple of pi such as "
                    "\"-pi/2\")")
        unit = unit or (self.units(dotted) if self.units is not None else None)
        return f"a number [{unit}]" if unit and unit != "-" else "a number"

    def _pi(self, text: str, key: str, angle: bool = True) -> float:
        match = _PI_EXPRESSION.match(text)
        if not match:
            raise self.error(key, f"cannot read {text!r} as "
                             f"{self._kind(key, angle, not angle, None)}")
        factor = match.group(1)
        factor = {"": 1.0, "+": 1.0, "-": -1.0}.get(factor) or float(factor)
        divisor = float(match.group(2)) if match.group(2) else 1.0
        if divisor == 0:
            raise self.error(key, f"{text!r} divides by zero")
        return factor * math.pi / divisor

    def integer(self, table: dict, key: str, path: str, default: int, choices=None,
                minimum: int | None = None) -> int:
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f"{path}.{key}", f"must be an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(f"{path}.{key}", f"must be >= {minimum}, got {value}")
        if choices is not None and value not in choices:
            raise self.error(f"{path}.{key}", f"must be one of {list(choices)}, got {value}")
        if abs(value) > self.limit(f"{path}.{key}"):
            raise self._range_error(f"{path}.{key}", value, False, minimum)
        return value

    def choice(self, table: dict, key: str, path: str, default: Any, choices) -> str:
        value = table.get(key, default)
        if value not in choices:
            raise self.error(f"{path}.{key}", f"must be one of {list(choices)}, got {value!r}")
        return value

    def numbers(self, table: dict, key: str, path: str) -> dict[str, float]:
        """A table of numbers (``plant.parameters``); ``true`` and ``false`` read as 1 and
        0, as a Boolean FMU parameter is set (how Modelica users write them)."""
        values = self.table(table.get(key), f"{path}.{key}", None)
        return {name: float(values[name]) if isinstance(values[name], bool) else
                self.number(values, name, f"{path}.{key}", pi=True) for name in values}
