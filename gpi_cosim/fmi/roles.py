"""The role and unit checks of an FMU's variables: may they play their part in the loop?

A scenario names the variables that act as the loop's input, output, velocity,
disturbance and recorded outputs; a parameter event names tunable parameters. These
functions check them against the FMU's model description (existence, causality,
variability, unit) and raise one-line :class:`~gpi_cosim.errors.FmuError` messages
naming the scenario key and the names that would fit. The loop's signals and parameter
events are read and written by Float64 calls, so they must be scalar ``Real`` (FMI 2.0) or
``Float64`` (FMI 3.0) variables (:func:`require_float64`); a start value may also go to a
scalar Integer, Boolean, Enumeration (the value of one of its type's items) or FMI 3.0
Float32 variable, which the adapter sets by its own type's call (:func:`start_type`). A
plant has them as methods through :class:`RoleChecks` (one FMU, or a system of them). A
local variable may play an output's part (some tools expose a position only as a local
state): it is read like an output, with a one-line :class:`LocalOutput` note.

``plant`` below is a :class:`gpi_cosim.fmi.plant.Plant` or a system plant, used only through
``plant.variable(name, key, causality)``, ``plant.description`` and ``plant.path``.

Imports: errors, fmi.units.
"""

from __future__ import annotations

import contextlib
import difflib
import math
import warnings
from collections.abc import Mapping

from gpi_cosim.errors import FmuError
from gpi_cosim.fmi.units import OUTPUT_RATES, SI_UNIT, UnitError, conversion, declared_unit

#: The variable types the loop's Float64 calls read and write.
FLOAT64_TYPES = ("Real", "Float64")
#: The other types a start value may be set for, each by its own FMI call.
OTHER_START_TYPES = ("Float32", "Integer", "Enumeration", "Boolean", "Int8", "UInt8", "Int16",
                     "UInt16", "Int32", "UInt32", "Int64", "UInt64")


class LocalOutput(UserWarning):
    """A loop's output role played by a local variable (Dymola's ``mass.s``): readable, so
    accepted, with a one-line note."""


def closest_names(name: str, causalities: dict[str, str], causality: str | None = None,
                  count: int = 3) -> str:
    """The names to suggest for a missing ``name``: of the wanted causality first.

    Parameters
    ----------
    name : str
        The name asked for.
    causalities : dict of str to str
        Every variable's name and causality.
    causality : str, optional
        What the name should be (``"input"``, ``"output"``, ``"parameter"``).
    count : int
        Names suggested at most.

    Returns
    -------
    str
        ``"closest inputs: T, T_dist; other names: theta"``: the closest of that
        causality, then others up to ``count``; ``"closest: …"`` of every name when
        none is wanted.

    Examples
    --------
    >>> closest_names("tau", {"theta": "output", "theta0": "parameter", "T": "input"},
    ...               "input", count=2)
    'closest inputs: T; other names: theta'
    """
    def closest(pool: list[str], n: int) -> list[str]:
        return difflib.get_close_matches(name, pool, n=n, cutoff=0.0) if n > 0 else []

    if causality is None:
        return f"closest: {', '.join(closest(list(causalities), count))}"
    fitting = closest([n for n, c in causalities.items() if c == causality], count)
    others = closest([n for n, c in causalities.items() if c != causality],
                     count - len(fitting))
    parts = [f"closest {causality}s: {', '.join(fitting)}" if fitting else
             f"it has no {causality}s"]
    if others:
        parts.append(f"other names: {', '.join(others)}")
    return "; ".join(parts)


@contextlib.contextmanager
def _scenario(source: str):
    """Errors raised inside, at a scenario key but of no file, as errors of ``source``."""
    try:
        yield
    except FmuError as error:
        if error.source is not None:
            raise
        raise error.copy_with(source=source) from None


def check_roles(plant, roles, source: str, input_quantity: str = "torque",
                output_quantity: str = "angle") -> None:
    """Check that the loop's variables exist and have the causality their part needs.

    Parameters
    ----------
    plant : Plant
        The opened FMU.
    roles : PlantRoles
        The input, output, velocity, derivatives, disturbance and recorded variable names.
    source : str
        The scenario file, quoted in errors.
    input_quantity : {"torque", "voltage", "force"} or None
        What the nominal model's input is; the FMU's input must have its dimension (any,
        if None: ``identify`` reads it from the FMU).
    output_quantity : {"angle", "position"} or None
        What the nominal model's output is; the FMU's output must have its dimension,
        and the velocity and derivatives those of its derivatives (any, if None).

    Raises
    ------
    FmuError
        Naming the scenario key, the variable and the names that would fit.
    """
    rates = OUTPUT_RATES[output_quantity] if output_quantity is not None else \
        (None,) * len(OUTPUT_RATES["angle"])
    wanted = [("input", roles.input, "input", input_quantity),
              ("output", roles.output, "output", rates[0]),
              ("velocity", roles.velocity, "output", rates[1]),
              ("disturbance", roles.disturbance, "input", "torque")]
    wanted += [(f"derivatives[{i}]", name, "output", rates[i + 1])
               for i, name in enumerate(roles.derivatives[:len(rates) - 1])]
    wanted += [("record", name, "output", None) for name in roles.record]
    with _scenario(source):
        for key, name, causality, quantity in wanted:
            if name is not None:
                _check_role(plant, f"plant.{key}", name, causality, quantity)


def _check_role(plant, key: str, name: str, causality: str, quantity: str | None) -> None:
    variable = plant.variable(name, key, causality)
    require_float64(plant, variable, name, key)
    if causality == "output" and variable.causality == "local":
        warnings.warn(f"{key} = '{name}' is a local variable of {plant.path.name}, not an "
                      "output: read all the same", LocalOutput, stacklevel=4)
    elif variable.causality != causality:
        fitting = [v.name for v in plant.description.modelVariables if v.causality == causality]
        article = "an" if variable.causality[0] in "aeiou" else "a"
        raise FmuError(f"'{name}' is {article} {variable.causality} of {plant.path.name}, "
                       f"not an {causality}", key=key, fix=f"set {key} to one of its "
                       f"{causality}s: {', '.join(fitting) or 'none'}")
    if quantity is not None:
        si_conversion(plant, name, quantity, key)


def check_settable(plant, names, source: str, keys=None) -> None:
    """Check that each of ``names`` (a scenario's ``plant.parameters``) may be set.

    Parameters and start values may be set before a run; outputs, calculated
    parameters, constants and the independent variable may not.

    Parameters
    ----------
    plant : Plant
        The opened FMU.
    names : iterable of str
        FMU variable names.
    source : str
        The scenario file, quoted in errors.
    keys : mapping of str to str, optional
        The scenario key of each name, where it is not ``plant.parameters.NAME`` (an
        inline system's binding: ``plant.components[0].parameters.R``).

    Raises
    ------
    FmuError
        Naming ``plant.parameters.NAME``, what the variable is and the fix.
    """
    with _scenario(source):
        for name in names:
            key = (keys or {}).get(name, f"plant.parameters.{name}")
            variable = plant.variable(name, key, "parameter")
            if variable.causality in ("output", "independent", "calculatedParameter") or \
                    variable.variability == "constant":
                raise FmuError(f"'{name}' is a {variable.variability} {variable.causality} "
                               f"of {plant.path.name}", key=key,
                               fix="plant.parameters sets parameters and start values")
            if isinstance(names, Mapping):
                start_type(plant, variable, name, names[name], key)
                check_in_range(plant, name, names[name], key)


def _dimensions(variable) -> list:
    """An FMI 3.0 array's ``Dimension`` elements; empty for a scalar."""
    return list(getattr(variable, "dimensions", None) or ())


def variable_kind(variable) -> str:
    """``"an Integer variable"``, ``"an array (3 values) of Float64"``: what a variable is,
    for messages."""
    kind = getattr(variable, "type", None) or "?"
    sizes = [getattr(d, "start", None) for d in _dimensions(variable)]
    if sizes:
        shape = " x ".join(str(s) if s is not None else "?" for s in sizes)
        return f"{with_article(kind)} array ({shape} values)"
    return f"{with_article(kind)} variable"


def with_article(word: str) -> str:
    """``word`` after its indefinite article: "an Int8", "an output", "a parameter", and
    "a UInt8" (said "you-int")."""
    return f"{'an' if word[0] in 'aeiouAEIO' else 'a'} {word}"


def is_float64(variable) -> bool:
    """Whether the loop's Float64 calls read and write ``variable``: a scalar of
    :data:`FLOAT64_TYPES`."""
    return getattr(variable, "type", None) in FLOAT64_TYPES and not _dimensions(variable)


def require_float64(plant, variable, name: str, key: str) -> None:
    """Refuse a variable the loop cannot read or write by its Float64 calls: one of another
    type (an FMI 2.0 Integer or Boolean would be read as the Real of the same value
    reference, a wrong variable), or an array.

    Raises
    ------
    FmuError
        Naming ``key``, the variable, its type and the FMU's fitting variables.
    """
    if is_float64(variable):
        return
    raise FmuError(f"'{name}' is {variable_kind(variable)} of {plant.path.name}; the loop "
                   "reads and writes scalar Real (FMI 2.0) or Float64 (FMI 3.0) variables only",
                   key=key, fix=f"name a scalar Real or Float64 variable (`gpi-cosim inspect "
                   f"{plant.path}` lists each variable's type)")


def start_type(plant, variable, name: str, value: float, key: str) -> str:
    """The type of a variable a start value or parameter ``value`` is set for: a scalar of
    :data:`FLOAT64_TYPES` or :data:`OTHER_START_TYPES`, an integral ``value`` for an integer
    type, 0 or 1 for a Boolean, the value of one of its items for an Enumeration.

    Raises
    ------
    FmuError
        Naming ``key``, for a String, Binary, Clock or array variable, or a value its
        type cannot hold.
    """
    kind = getattr(variable, "type", None)
    if kind not in FLOAT64_TYPES + OTHER_START_TYPES or _dimensions(variable):
        raise FmuError(f"'{name}' is {variable_kind(variable)} of {plant.path.name}; gpi-cosim "
                       "sets scalar numbers and Booleans only", key=key,
                       fix="leave it out of the values set")
    number = float(value)
    if kind == "Boolean" and number not in (0.0, 1.0):
        raise FmuError(f"'{name}' of {plant.path.name} is a Boolean, and {value!r} is "
                       "neither 0 nor 1", key=key, fix="give 0 (false) or 1 (true)")
    if kind not in FLOAT64_TYPES + ("Float32", "Boolean") and not number.is_integer():
        raise FmuError(f"'{name}' of {plant.path.name} is {variable_kind(variable)}, and {value!r} "
                       "is not a whole number", key=key, fix="give a whole number")
    low, high = _TYPE_RANGES.get(kind, (-math.inf, math.inf))
    if not low <= number <= high or (kind in ("Int64", "UInt64") and abs(number) > 2**53):
        shown = f"[{low:g}, {high:g}]" if kind == "Float32" else f"[{low}, {high}]"
        raise FmuError(f"'{name}' of {plant.path.name} is {variable_kind(variable)}, and "
                       f"{value!r} is outside what it holds {shown}"
                       + (" exactly (a scenario's number holds ±2^53)"
                          if kind in ("Int64", "UInt64") else ""), key=key,
                       fix="give a value inside that range (the FMU's call would wrap it)")
    if kind == "Enumeration" and (items := enumeration_items(variable)) and number not in items:
        listed = ", ".join(f"{v} ({n})" for v, n in list(items.items())[:_ITEMS_SHOWN])
        more = f", ... ({len(items)} in all)" if len(items) > _ITEMS_SHOWN else ""
        raise FmuError(f"'{name}' of {plant.path.name} is an Enumeration variable of type "
                       f"'{variable.declaredType.name}', and {int(number)} is none of its items: "
                       f"{listed}{more}", key=key, fix="give the value of one of them")
    return kind


#: The most items of an Enumeration type a message lists.
_ITEMS_SHOWN = 12


def enumeration_items(variable) -> dict[int, str]:
    """``{value: name}`` of the items of an Enumeration variable's declared type, in the
    order declared; empty if it declares none (or none with an integer value)."""
    items = getattr(getattr(variable, "declaredType", None), "items", None) or ()
    out = {}
    for item in items:
        with contextlib.suppress(TypeError, ValueError):
            out.setdefault(int(item.value), item.name)
    return out


#: The values each integer type (and Float32) holds; FMI 2.0's Integer and Enumeration
#: are C ints (32 bits), as FMI 3.0's Enumeration is taken here too.
_TYPE_RANGES = {
    **{f"{sign}Int{bits}": ((0, 2**bits - 1) if sign else (-2**(bits - 1), 2**(bits - 1) - 1))
       for sign in ("", "U") for bits in (8, 16, 32, 64)},
    "Integer": (-2**31, 2**31 - 1), "Enumeration": (-2**31, 2**31 - 1),
    "Float32": (-3.4028234663852886e38, 3.4028234663852886e38),
}


def declared_range(variable) -> tuple[float, float]:
    """``(min, max)`` an FMU declares for a variable: its own attributes, else its declared
    type's; -inf and +inf where it declares none (or one that is not a number)."""
    bounds = []
    for attribute, missing in (("min", -math.inf), ("max", math.inf)):
        value = getattr(variable, attribute, None)
        if value is None:
            value = getattr(getattr(variable, "declaredType", None), attribute, None)
        try:
            bounds.append(missing if value is None else float(value))
        except (TypeError, ValueError):
            bounds.append(missing)
    return bounds[0], bounds[1]


def check_in_range(plant, name: str, value: float, key: str) -> None:
    """Refuse ``value`` for variable ``name`` outside the range its FMU declares (FMI
    forbids setting one there: a negative mass, say), naming ``key``.

    Raises
    ------
    FmuError
        Naming ``key``, the value, the declared range and its unit.
    """
    variable = plant.variable(name, key, "parameter")
    low, high = declared_range(variable)
    if not low <= value <= high:
        unit = f" {variable.unit}" if getattr(variable, "unit", None) else ""
        raise FmuError(f"{value:g}{unit} is outside [{low:g}, {high:g}]{unit}, the range "
                       f"its FMU declares for '{name}'", key=key,
                       fix="choose a value inside it (FMI forbids setting one outside)")


def require_tunable(plant, name: str, key: str) -> None:
    """Check that ``name`` is a tunable parameter, so it may change mid-run.

    Parameters
    ----------
    plant : Plant
        The opened FMU.
    name : str
        FMU variable name.
    key : str
        Scenario key quoted in errors.

    Raises
    ------
    FmuError
        Naming ``key`` and listing the FMU's tunable parameters.
    """
    variable = plant.variable(name, key, "parameter")
    if variable.causality != "parameter" or variable.variability != "tunable":
        tunable = [v.name for v in plant.description.modelVariables
                   if v.causality == "parameter" and v.variability == "tunable"]
        raise FmuError(f"'{name}' is not a tunable parameter of {plant.path.name}", key=key,
                       fix=f"tunable: {', '.join(tunable) or 'none'}")
    require_float64(plant, variable, name, key)


def si_conversion(plant, name: str, quantity: str, key: str) -> tuple[float, float]:
    """``(factor, offset)`` taking the variable's declared unit to SI.

    ``value_SI = factor * value + offset``.

    Parameters
    ----------
    plant : Plant
        The opened FMU.
    name : str
        FMU variable name.
    quantity : str
        What the loop uses it for, a key of :data:`gpi_cosim.fmi.units.QUANTITIES`.
    key : str
        Scenario key quoted in errors, e.g. ``"plant.output"``.

    Raises
    ------
    FmuError
        If the unit is unknown or of another dimension.
    """
    variable = plant.variable(name, key)
    unit = declared_unit(variable)
    definitions = {u.name: u.baseUnit for u in plant.description.unitDefinitions
                   if u.baseUnit is not None}
    try:
        return conversion(unit, definitions, quantity)
    except UnitError as error:
        if key.endswith("plant.input"):
            model = f", or a controller.model whose input is not a {quantity}"
        else:
            model = _other_output_quantity(unit, definitions, quantity)
        raise FmuError(f"'{name}' of {plant.path.name}: {error}", key=key,
                       fix=f"name a variable in {SI_UNIT[quantity]} (or a unit convertible "
                       f"to it){model}") from None


def _other_output_quantity(unit: str | None, definitions: dict, quantity: str) -> str:
    """The fix's tail when ``unit`` is the same rate of the other output quantity (an m
    where the model wants rad, an rad/s where it wants m/s): a model of that quantity."""
    for own in (rates for rates in OUTPUT_RATES.values() if quantity in rates):
        i = own.index(quantity)
        for other, rates in OUTPUT_RATES.items():
            if rates is own or i >= len(rates):
                continue
            try:
                conversion(unit, definitions, rates[i])
            except UnitError:
                continue
            return f", or a controller.model with output_quantity = \"{other}\""
    return ""


class RoleChecks:
    """The role checks as methods, for a plant that has ``variable(name, key)``,
    ``description`` and ``path``: one FMU (:class:`gpi_cosim.fmi.plant.Plant`) or a system
    of them (:class:`gpi_cosim.system.master.SystemPlant`)."""

    def check_roles(self, roles, source: str, input_quantity: str = "torque",
                    output_quantity: str = "angle") -> None:
        """Check the loop's variables; see :func:`check_roles`."""
        check_roles(self, roles, source, input_quantity, output_quantity)

    def check_settable(self, names, source: str, keys=None) -> None:
        """See :func:`check_settable`."""
        check_settable(self, names, source, keys)

    def require_tunable(self, name: str, key: str) -> None:
        """Check ``name`` is tunable; see :func:`require_tunable`."""
        require_tunable(self, name, key)

    def check_in_range(self, name: str, value: float, key: str) -> None:
        """Check ``value`` is inside ``name``'s declared range; see :func:`check_in_range`."""
        check_in_range(self, name, value, key)
