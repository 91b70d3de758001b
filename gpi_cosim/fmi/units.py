"""Units: the SI base-unit table and conversion of FMU values to the loop's SI units.

The loop works in SI: its output an angle in rad (rad/s, rad/s², rad/s³ for measured
derivatives) or, for a nominal model whose ``output_quantity`` is ``"position"``, a
position in m (m/s, m/s², m/s³), and the input's N·m, V or N. A third-party FMU may
declare its angle in deg, its speed in rpm, its position in mm or its input in mN·m or
mV; its ``UnitDefinitions`` (or, for a unit it names but does not define, :data:`UNITS`)
give the factor to SI, and a unit of another dimension is refused. The same table writes
the UnitDefinitions of our own FMUs.

Owns :data:`UNITS`, :data:`DISPLAY_UNITS`, :data:`QUANTITIES`, :data:`SI_UNIT`,
:data:`OUTPUT_RATES`, :data:`DERIVATIVE_QUANTITIES`, :class:`UnitError`,
:func:`unit_scale`, :func:`conversion`, :func:`label_unit` and :func:`output_unit`.

Imports: nothing from gpi_cosim (a leaf, layer 0).
"""

from __future__ import annotations

import math

#: SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) and the factor to SI of the
#: units gpi-cosim knows by name: ``value_SI = factor * value``.
UNITS: dict[str, tuple[dict[str, int], float]] = {
    "rad": ({"rad": 1}, 1.0),
    "deg": ({"rad": 1}, math.pi / 180.0),
    "rad/s": ({"rad": 1, "s": -1}, 1.0),
    "deg/s": ({"rad": 1, "s": -1}, math.pi / 180.0),
    "rpm": ({"rad": 1, "s": -1}, 2.0 * math.pi / 60.0),
    "rev/min": ({"rad": 1, "s": -1}, 2.0 * math.pi / 60.0),
    "rad/s2": ({"rad": 1, "s": -2}, 1.0),
    "deg/s2": ({"rad": 1, "s": -2}, math.pi / 180.0),
    "rpm/s": ({"rad": 1, "s": -2}, 2.0 * math.pi / 60.0),
    "rad/s3": ({"rad": 1, "s": -3}, 1.0),
    "rad/s4": ({"rad": 1, "s": -4}, 1.0),
    "kg": ({"kg": 1}, 1.0),
    "m": ({"m": 1}, 1.0),
    "mm": ({"m": 1}, 1e-3),
    "cm": ({"m": 1}, 1e-2),
    "m/s": ({"m": 1, "s": -1}, 1.0),
    "mm/s": ({"m": 1, "s": -1}, 1e-3),
    "cm/s": ({"m": 1, "s": -1}, 1e-2),
    "m/s2": ({"m": 1, "s": -2}, 1.0),
    "mm/s2": ({"m": 1, "s": -2}, 1e-3),
    "m/s3": ({"m": 1, "s": -3}, 1.0),
    "m/s4": ({"m": 1, "s": -4}, 1.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0),
    "N/m": ({"kg": 1, "s": -2}, 1.0),
    "N.s/m": ({"kg": 1, "s": -1}, 1.0),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "Nm": ({"kg": 1, "m": 2, "s": -2}, 1.0),  # how several exporters spell N.m
    "N*m": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "mN.m": ({"kg": 1, "m": 2, "s": -2}, 1e-3),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, 1.0),
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, 1.0),
    "kg.m2": ({"kg": 1, "m": 2}, 1.0),
    "s": ({"s": 1}, 1.0),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0),
    "mV": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1e-3),
    "A": ({"A": 1}, 1.0),
    "mA": ({"A": 1}, 1e-3),
    "A/s": ({"s": -1, "A": 1}, 1.0),
    "Ohm": ({"kg": 1, "m": 2, "s": -3, "A": -2}, 1.0),
    "H": ({"kg": 1, "m": 2, "s": -2, "A": -2}, 1.0),
    "mH": ({"kg": 1, "m": 2, "s": -2, "A": -2}, 1e-3),
    "N.m/A": ({"kg": 1, "m": 2, "s": -2, "A": -1}, 1.0),
    "V.s/rad": ({"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}, 1.0),
}

#: Display units offered for a unit: name -> factor (display value = factor * value).
DISPLAY_UNITS: dict[str, dict[str, float]] = {
    "rad": {"deg": 180.0 / math.pi},
    "rad/s": {"rpm": 60.0 / (2.0 * math.pi)},
}

BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

#: The dimensions the loop's signals may have. An angle may also be declared
#: dimensionless, as some tools drop the radian.
QUANTITIES: dict[str, tuple[dict[str, int], ...]] = {
    "angle": ({"rad": 1}, {}),
    "angular velocity": ({"rad": 1, "s": -1}, {"s": -1}),
    "angular acceleration": ({"rad": 1, "s": -2}, {"s": -2}),
    "angular jerk": ({"rad": 1, "s": -3}, {"s": -3}),
    "position": ({"m": 1},),
    "velocity": ({"m": 1, "s": -1},),
    "acceleration": ({"m": 1, "s": -2},),
    "jerk": ({"m": 1, "s": -3},),
    "torque": ({"kg": 1, "m": 2, "s": -2},),
    "voltage": ({"kg": 1, "m": 2, "s": -3, "A": -1},),
    "force": ({"kg": 1, "m": 1, "s": -2},),
}

#: The SI unit of each quantity, for messages.
SI_UNIT = {"angle": "rad", "angular velocity": "rad/s", "angular acceleration": "rad/s2",
           "angular jerk": "rad/s3", "position": "m", "velocity": "m/s",
           "acceleration": "m/s2", "jerk": "m/s3", "torque": "N.m", "voltage": "V",
           "force": "N"}

#: The quantity of the loop's output y (index 0) and of its i-th derivative (index i),
#: by the nominal model's ``output_quantity``.
OUTPUT_RATES = {"angle": ("angle", "angular velocity", "angular acceleration",
                          "angular jerk"),
                "position": ("position", "velocity", "acceleration", "jerk")}
#: The quantity of the i-th derivative of the angle, i = 1, 2, 3 (index i − 1).
DERIVATIVE_QUANTITIES = OUTPUT_RATES["angle"][1:]


def label_unit(quantity: str) -> str:
    """The SI unit of ``quantity`` as figures and reports write it: ``N·m``, ``V``, ``rad/s²``.

    Examples
    --------
    >>> label_unit("torque"), label_unit("angular acceleration")
    ('N·m', 'rad/s²')
    """
    return SI_UNIT[quantity].replace(".", "·").replace("s2", "s²").replace("s3", "s³")


def output_unit(output_quantity: str, i: int = 0) -> str:
    """The SI unit of the loop's output (``i = 0``) or of its i-th derivative, as labels
    write it, for a model whose output is ``output_quantity`` (``"angle"`` or
    ``"position"``); past the named rates, ``rad/s^i`` or ``m/s^i``.

    Examples
    --------
    >>> output_unit("angle"), output_unit("position", 1), output_unit("position", 2)
    ('rad', 'm/s', 'm/s²')
    >>> output_unit("angle", 5)
    'rad/s^5'
    """
    rates = OUTPUT_RATES[output_quantity]
    if i < len(rates):
        return label_unit(rates[i])
    return f"{SI_UNIT[rates[0]]}/s^{i}"


class UnitError(ValueError):
    """A unit that is unknown, or of the wrong dimension for its part in the loop."""


def declared_unit(variable) -> str | None:
    """The unit a model variable declares (fmpy's ``ScalarVariable``): its own, else its
    declared type's; None where neither gives one."""
    declared = getattr(variable, "declaredType", None)
    return variable.unit or (declared.unit if declared is not None else None)


def unit_scale(unit: str, definitions: dict) -> tuple[dict[str, int], float, float]:
    """``(SI base exponents, factor, offset)`` of a unit: ``value_SI = factor * value +
    offset``, from the FMU's UnitDefinitions, else from :data:`UNITS`.

    Raises
    ------
    UnitError
        If the unit is neither defined by the FMU nor known here.

    Examples
    --------
    >>> unit_scale("rpm", {})[0], round(unit_scale("rpm", {})[1], 6)
    ({'rad': 1, 's': -1}, 0.10472)
    """
    base = definitions.get(unit)
    if base is not None:
        exponents = {name: getattr(base, name) for name in BASE_UNITS if getattr(base, name)}
        return exponents, base.factor, base.offset
    if unit in UNITS:
        exponents, factor = UNITS[unit]
        return exponents, factor, 0.0
    raise UnitError(f"unit {unit!r} is neither defined in the FMU's UnitDefinitions nor "
                    f"known to gpi-cosim ({', '.join(UNITS)})")


def conversion(unit: str | None, definitions: dict, quantity: str) -> tuple[float, float]:
    """``(factor, offset)`` with ``value_SI = factor * value + offset``.

    Parameters
    ----------
    unit : str or None
        The unit the FMU declares for the variable; None means SI.
    definitions : dict of str to fmpy BaseUnit
        The FMU's UnitDefinitions by name.
    quantity : str
        One of :data:`QUANTITIES`.

    Raises
    ------
    UnitError
        If the unit is neither defined by the FMU nor known here, or has the wrong
        dimension.

    Examples
    --------
    >>> round(conversion("deg", {}, "angle")[0], 9)
    0.017453293
    """
    if not unit:
        return 1.0, 0.0
    exponents, factor, offset = unit_scale(unit, definitions)
    if exponents not in QUANTITIES[quantity]:
        shown = ".".join(f"{k}^{v}" for k, v in exponents.items()) or "1"
        article = "an" if quantity[0] in "aeiou" else "a"
        raise UnitError(f"unit {unit!r} ({shown}) is not {article} {quantity} unit like "
                        f"{SI_UNIT[quantity]}")
    return factor, offset
