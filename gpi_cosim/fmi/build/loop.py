"""The ``[loop]`` table of a plant's ``model.toml``: the parts its variables play in the loop.

A built-in plant's ``[loop]`` table gives a scenario's defaults (input, output, velocity,
disturbance, recorded outputs, the nominal model and its parameters).
:func:`read_loop_roles` checks it into a frozen :class:`LoopRoles` for
:func:`gpi_cosim.fmi.build.spec.load_plant`.

Imports: errors (through the caller's ``fail``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

#: Keys a ``[loop]`` table may hold.
LOOP_KEYS = frozenset({"input", "output", "velocity", "derivatives", "disturbance", "record",
                       "nominal_model", "nominal_parameters"})


@dataclass(frozen=True)
class LoopRoles:
    """The ``[loop]`` table: which variables play which part in gpi-cosim's loop.

    Attributes
    ----------
    input : str
        The control input (torque, voltage or force).
    output : str
        The measured angle [rad].
    velocity : str or None
        The measured angular velocity [rad/s], if any.
    disturbance : str or None
        The disturbance input, if any.
    record : tuple of str
        Further outputs recorded in the trace.
    nominal_model : str
        The controller's nominal model (a key of ``gpi_cosim.models.MODELS``).
    derivatives : tuple of str
        Outputs giving the angle's derivatives y', y'', … (the measured-derivatives
        baseline of a model of order above 2); empty for ``(velocity,)``.
    nominal_parameters : tuple of (str, float)
        The nominal model's parameters by default: these parameters' start values
        (their names are the model's keys); empty for the model's own defaults.
    """

    input: str
    output: str
    velocity: str | None
    disturbance: str | None
    record: tuple[str, ...]
    nominal_model: str
    derivatives: tuple[str, ...] = ()
    nominal_parameters: tuple[tuple[str, float], ...] = ()


def read_loop_roles(raw: dict | None, by_name: dict, fail: Callable) -> LoopRoles | None:
    """The checked ``[loop]`` table, or None if there is none."""
    if raw is None:
        return None
    unknown = set(raw) - LOOP_KEYS
    if unknown:
        raise fail("loop", f"unknown keys {sorted(unknown)}; allowed: {sorted(LOOP_KEYS)}")
    for key in ("input", "output", "nominal_model"):
        if not isinstance(raw.get(key), str):
            raise fail(f"loop.{key}", f"give a name (got {raw.get(key)!r})")
    lists = {key: raw.get(key, []) for key in ("record", "derivatives", "nominal_parameters")}
    named = [(key, raw.get(key)) for key in ("input", "output", "velocity", "disturbance")]
    for key, names in lists.items():
        if not isinstance(names, list):
            raise fail(f"loop.{key}", f"give a list of variable names (got {names!r})")
        named += [(f"{key}[{i}]", name) for i, name in enumerate(names)]
    for key, name in named:
        if name is not None and (not isinstance(name, str) or name not in by_name):
            raise fail(f"loop.{key}", f"{name!r} is not declared in [[variables]]")
    for i, name in enumerate(lists["nominal_parameters"]):
        if by_name[name].causality != "parameter" or by_name[name].start is None:
            raise fail(f"loop.nominal_parameters[{i}]", f"{name!r} is not a parameter with "
                       "a start value")
    return LoopRoles(input=raw["input"], output=raw["output"], velocity=raw.get("velocity"),
                     disturbance=raw.get("disturbance"), record=tuple(lists["record"]),
                     nominal_model=raw["nominal_model"],
                     derivatives=tuple(lists["derivatives"]),
                     nominal_parameters=tuple((name, float(by_name[name].start))
                                              for name in lists["nominal_parameters"]))
