"""Building the built-in plant FMUs from their C sources.

- :mod:`~gpi_cosim.fmi.build.spec`: the typed ``model.toml`` (variables, model facts,
  the ``[loop]`` table) and :func:`load_plant`;
- :mod:`~gpi_cosim.fmi.build.codegen`: the C header and tables, both
  ``modelDescription.xml`` and ``buildDescription.xml``;
- :mod:`~gpi_cosim.fmi.build.cache`: locations, source hash, lock, the build and
  :func:`fmu_path`.

This package re-exports their public names, so callers write
``from gpi_cosim.fmi.build import fmu_path``.

Imports: errors, fmi.units and fmpy (through its modules).
"""

from gpi_cosim.fmi.build.cache import (
    build_fmus,
    build_plant,
    cache_root,
    fmu_path,
    loop_roles,
    plant_names,
    source_root,
)
from gpi_cosim.fmi.build.spec import LoopRoles, PlantDeclaration, Variable, load_plant

__all__ = ["build_fmus", "build_plant", "cache_root", "fmu_path", "load_plant", "loop_roles",
           "plant_names", "source_root", "LoopRoles", "PlantDeclaration", "Variable"]
