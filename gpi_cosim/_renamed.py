"""The module paths of release 0.1, kept importable for one release.

``import gpi_cosim.scenario`` (0.1) still works and gives :mod:`gpi_cosim.config.load`,
with a :class:`DeprecationWarning` naming the new path. Nothing inside the package uses
the old paths. Remove this module, and its one line in ``gpi_cosim/__init__.py``, in 0.3.

Imports: nothing of gpi_cosim at import time; the new module on first use of an old name.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: Old module (0.1) -> its new home (0.2).
RENAMED = {
    "gpi_cosim.exceptions": "gpi_cosim.errors",
    "gpi_cosim.scenario": "gpi_cosim.config.load",
    "gpi_cosim.plant": "gpi_cosim.fmi.plant",
    "gpi_cosim.units": "gpi_cosim.fmi.units",
    "gpi_cosim.fmu_build": "gpi_cosim.fmi.build",
    "gpi_cosim.master": "gpi_cosim.sim.loop",
    "gpi_cosim.result": "gpi_cosim.sim.result",
    "gpi_cosim.metrics": "gpi_cosim.sim.metrics",
    "gpi_cosim.perturb": "gpi_cosim.perturbations",
    "gpi_cosim.sweep": "gpi_cosim.batch.sweep",
    "gpi_cosim.store": "gpi_cosim.batch.store",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old name and loads it as the module at its new path."""

    def find_spec(self, name, path=None, target=None):
        if name not in RENAMED:
            return None
        return importlib.util.spec_from_loader(name, self)

    def create_module(self, spec):
        new = RENAMED[spec.name]
        warnings.warn(f"{spec.name} is now {new}; the old path goes in gpi-cosim 0.3",
                      DeprecationWarning, stacklevel=3)
        return importlib.import_module(new)

    def exec_module(self, module):
        """Nothing to run: the new module is already executed."""


def install() -> None:
    """Let the 0.1 module paths import (once per process)."""
    if not any(isinstance(finder, _Alias) for finder in sys.meta_path):
        sys.meta_path.append(_Alias())
