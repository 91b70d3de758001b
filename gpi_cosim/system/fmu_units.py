"""The units a component's FMU declares for its variables: what SSV bindings convert to;
and their causalities, which an SSD's connectors of the component must state.

:func:`declared_units` reads them from a built-in plant's declaration (``model.toml``,
no build) or from an FMU file's model description
(:func:`gpi_cosim.fmi.description.read_description`, which checks the archive first). A
variable's unit is its own ``unit``, else its declared type's; its definition is the
FMU's ``UnitDefinitions``, else :data:`gpi_cosim.fmi.units.UNITS`.

Imports: errors, fmi.build and fmi.description (on use), fmi.units, system.ssp_xml.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from gpi_cosim.errors import FmuError, ScenarioError
from gpi_cosim.fmi.units import UnitError, unit_scale
from gpi_cosim.system.ssp_xml import UnitScale


@dataclass(frozen=True)
class DeclaredUnits:
    """A component's variables, their units and causalities.

    Attributes
    ----------
    units : dict of str to (str or None)
        Each variable's unit name (None: it declares none).
    definitions : dict of str to UnitScale
        The FMU's unit definitions, ``(exponents, factor, offset)`` to SI by name.
    source : str
        The FMU file or built-in plant, for messages.
    causalities : dict of str to str
        Each variable's causality (``"input"``, ``"output"``, ``"parameter"``, …).
    """

    units: dict[str, str | None]
    definitions: dict[str, UnitScale]
    source: str
    causalities: dict[str, str] = field(default_factory=dict)


def declared_units(fmu: Path | None, model: str | None,
                   max_unpacked_size: int | None = None,
                   named: str | None = None) -> DeclaredUnits:
    """The variables and units of the FMU file ``fmu``, or of the built-in plant ``model``;
    ``named`` is how errors name ``fmu`` (an .ssp's member: as the archive's).

    Raises
    ------
    ScenarioError
        If the FMU cannot be read (missing, not an FMU, beyond the size limit, invalid
        model description, a unit definition it cannot convert).
    """
    if fmu is None:
        from gpi_cosim.fmi.build import load_plant, source_root

        plant = load_plant(source_root() / model)
        return DeclaredUnits({v.name: v.unit for v in plant.variables}, {},
                             f"built-in plant {model}",
                             {v.name: v.causality for v in plant.variables})
    from gpi_cosim.fmi.description import read_description

    try:
        description = read_description(Path(fmu), max_unpacked_size)
    except FmuError as error:
        if named and str(error.source) == str(fmu):
            error = error.copy_with(source=named)
        raise ScenarioError(f"{error} (needed for the units of its parameter bindings)") \
            from None
    units = {v.name: v.unit or (v.declaredType.unit if v.declaredType else None)
             for v in description.modelVariables}
    bases = {u.name: u.baseUnit for u in description.unitDefinitions
             if u.baseUnit is not None}
    try:
        definitions = {name: unit_scale(name, bases) for name in bases}
    except UnitError as error:
        raise ScenarioError(f"{fmu}: {error}") from None
    return DeclaredUnits(units, definitions, str(fmu),
                         {v.name: v.causality for v in description.modelVariables})
