"""A built-in plant's parameters as its ``fmus/<Plant>/model.toml`` declares them.

The model.toml is the one source of a plant's parameter names, units, start values and
descriptions; a built-in nominal model names the plant and the parameters it takes
(:class:`gpi_cosim.models.expression.ExpressionModel`), and its defaults, units and
docstring entries are read from here. Each file is read once per process.

Imports: fmi.build (the model.toml reader).

Examples
--------
>>> plant_parameters("SingleLinkManipulator")["m"].default
0.5
"""

from __future__ import annotations

import functools
from dataclasses import dataclass


@dataclass(frozen=True)
class PlantParameter:
    """One parameter of a plant's model.toml.

    Attributes
    ----------
    name : str
        The FMU's name of the parameter, also the nominal model's.
    default : float
        Its start value, in ``unit``.
    unit : str or None
        Its unit as the model.toml writes it (``"kg.m2"``), or None.
    description : str
        The model.toml's one-line description.
    """

    name: str
    default: float
    unit: str | None
    description: str


@functools.cache
def plant_parameters(plant: str) -> dict[str, PlantParameter]:
    """Every parameter with a start value of the built-in plant ``plant``, by name.

    Parameters
    ----------
    plant : str
        A folder of ``fmus/``, e.g. ``"SingleLinkManipulator"``.

    Returns
    -------
    dict of str to PlantParameter
        In the model.toml's order.

    Raises
    ------
    BuildError
        If the plant's model.toml is missing or invalid (naming the file and the key).
    """
    from gpi_cosim.fmi.build import load_plant, source_root

    declaration = load_plant(source_root() / plant)
    return {v.name: PlantParameter(v.name, float(v.start), v.unit, v.description)
            for v in declaration.variables
            if v.causality == "parameter" and v.start is not None}
