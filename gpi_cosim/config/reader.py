"""Typed values out of a scenario table, each error naming the file and the dotted key.

:class:`Reader` is what every part of the scenario schema (config, the perturbation
kinds, the controller kinds) uses to read its keys, so that every bad value gives the
same kind of one-line :class:`~gpi_cosim.errors.ScenarioError`: ``FILE: KEY: problem;
fix``. Angles may be written as multiples of pi (``"-pi/2"``).

Imports: errors.
"""

from __future__ import annotations

import difflib
import math
import re
from typing import Any

from gpi_cosim.errors import ScenarioError

_PI_EXPRESSION = re.compile(
    r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)?)\s*\*?\s*pi\s*(?:/\s*(\d+\.?\d*|\.\d+))?\s*$")


class Reader:
    """Takes typed values out of a scenario table, naming the dotted key on error."""

    def __init__(self, source: str):
        self.source = source

    def error(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {key}: {message}")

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
                raise self.error(f"{key}.{name}" if key else name, f"unknown key; {hint}")
        return data

    def number(self, table: dict, key: str, path: str, default: Any = ..., *,
               positive: bool = False, angle: bool = False) -> float:
        if key not in table:
            if default is ...:
                raise self.error(f"{path}.{key}", "is required")
            return default
        value = table[key]
        if angle and isinstance(value, str):
            value = self._pi(value, f"{path}.{key}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            kind = "a number or a multiple of pi such as \"-pi/2\"" if angle else "a number"
            raise self.error(f"{path}.{key}", f"must be {kind}, got {value!r}")
        try:
            value = float(value)
        except OverflowError:
            raise self.error(f"{path}.{key}", "is too large for a float") from None
        if not math.isfinite(value):
            raise self.error(f"{path}.{key}", f"must be finite, got {value}")
        if positive and value <= 0:
            raise self.error(f"{path}.{key}", f"must be > 0, got {value}")
        return value

    def _pi(self, text: str, key: str) -> float:
        match = _PI_EXPRESSION.match(text)
        if not match:
            raise self.error(key, f"cannot read {text!r} as an angle; write a number in rad "
                             "or a multiple of pi such as \"-pi/2\"")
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
        return value

    def choice(self, table: dict, key: str, path: str, default: Any, choices) -> str:
        value = table.get(key, default)
        if value not in choices:
            raise self.error(f"{path}.{key}", f"must be one of {list(choices)}, got {value!r}")
        return value

    def numbers(self, table: dict, key: str, path: str) -> dict[str, float]:
        values = self.table(table.get(key), f"{path}.{key}", None)
        return {name: self.number(values, name, f"{path}.{key}", angle=True) for name in values}
