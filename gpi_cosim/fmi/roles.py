"""The role and unit checks of an FMU's variables: may they play their part in the loop?

A scenario names the variables that act as the loop's input, output, velocity,
disturbance and recorded outputs; a parameter event names tunable parameters. These
functions check them against the FMU's model description (existence, causality,
variability, unit) and raise one-line :class:`~gpi_cosim.errors.FmuError` messages
naming the scenario key and the names that would fit. A plant has them as methods through
:class:`RoleChecks` (one FMU, or a system of them).

``plant`` below is a :class:`gpi_cosim.fmi.plant.Plant` or a system plant, used only through
``plant.variable(name, key)``, ``plant.description`` and ``plant.path``.

Imports: errors, fmi.units.
"""

from __future__ import annotations

from gpi_cosim.errors import FmuError
from gpi_cosim.fmi.units import DERIVATIVE_QUANTITIES, SI_UNIT, UnitError, conversion


def check_roles(plant, roles, source: str, input_quantity: str = "torque") -> None:
    """Check that the loop's variables exist and have the causality their part needs.

    Parameters
    ----------
    plant : Plant
        The opened FMU.
    roles : PlantRoles
        The input, output, velocity, derivatives, disturbance and recorded variable names.
    source : str
        The scenario file, quoted in errors.
    input_quantity : {"torque", "voltage", "force"}
        What the nominal model's input is; the FMU's input must have its dimension.

    Raises
    ------
    FmuError
        Naming the scenario key, the variable and the names that would fit.
    """
    wanted = [("input", roles.input, "input", input_quantity),
              ("output", roles.output, "output", "angle"),
              ("velocity", roles.velocity, "output", "angular velocity"),
              ("disturbance", roles.disturbance, "input", "torque")]
    wanted += [(f"derivatives[{i}]", name, "output", DERIVATIVE_QUANTITIES[i])
               for i, name in enumerate(roles.derivatives[:len(DERIVATIVE_QUANTITIES)])]
    wanted += [("record", name, "output", None) for name in roles.record]
    for key, name, causality, quantity in wanted:
        if name is None:
            continue
        variable = plant.variable(name, f"{source}: plant.{key}")
        if variable.causality != causality:
            fitting = [v.name for v in plant.description.modelVariables
                       if v.causality == causality]
            article = "an" if variable.causality[0] in "aeiou" else "a"
            raise FmuError(f"{source}: plant.{key}: '{name}' is {article} "
                           f"{variable.causality} of {plant.path.name}, not an {causality}; "
                           f"set plant.{key} to one of its {causality}s: "
                           f"{', '.join(fitting) or 'none'}")
        if quantity is not None:
            si_conversion(plant, name, quantity, f"{source}: plant.{key}")


def check_settable(plant, names, source: str) -> None:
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

    Raises
    ------
    FmuError
        Naming ``plant.parameters.NAME``, what the variable is and the fix.
    """
    for name in names:
        key = f"{source}: plant.parameters.{name}"
        variable = plant.variable(name, key)
        if variable.causality in ("output", "independent", "calculatedParameter") or \
                variable.variability == "constant":
            raise FmuError(f"{key}: '{name}' is a {variable.variability} "
                           f"{variable.causality} of {plant.path.name}; plant.parameters sets "
                           "parameters and start values")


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
    variable = plant.variable(name, key)
    if variable.causality != "parameter" or variable.variability != "tunable":
        tunable = [v.name for v in plant.description.modelVariables
                   if v.causality == "parameter" and v.variability == "tunable"]
        raise FmuError(f"{key}: '{name}' is not a tunable parameter of {plant.path.name}; "
                       f"tunable: {', '.join(tunable) or 'none'}")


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
        Scenario key quoted in errors, e.g. ``"x.toml: plant.output"``.

    Raises
    ------
    FmuError
        If the unit is unknown or of another dimension.
    """
    variable = plant.variable(name, key)
    unit = variable.unit or (variable.declaredType.unit if variable.declaredType else None)
    definitions = {u.name: u.baseUnit for u in plant.description.unitDefinitions
                   if u.baseUnit is not None}
    try:
        return conversion(unit, definitions, quantity)
    except UnitError as error:
        model = (f", or a controller.model whose input is not a {quantity}"
                 if key.endswith("plant.input") else "")
        raise FmuError(f"{key}: '{name}' of {plant.path.name}: {error}; name a variable "
                       f"in {SI_UNIT[quantity]} (or a unit convertible to it){model}") from None


class RoleChecks:
    """The role checks as methods, for a plant that has ``variable(name, key)``,
    ``description`` and ``path``: one FMU (:class:`gpi_cosim.fmi.plant.Plant`) or a system
    of them (:class:`gpi_cosim.system.master.SystemPlant`)."""

    def check_roles(self, roles, source: str, input_quantity: str = "torque") -> None:
        """Check the loop's variables; see :func:`check_roles`."""
        check_roles(self, roles, source, input_quantity)

    def check_settable(self, names, source: str) -> None:
        """See :func:`check_settable`."""
        check_settable(self, names, source)

    def require_tunable(self, name: str, key: str) -> None:
        """Check ``name`` is tunable; see :func:`require_tunable`."""
        require_tunable(self, name, key)
