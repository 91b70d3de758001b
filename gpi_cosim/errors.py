"""The errors gpi-cosim raises.

Every error a user can cause is one of these, and its message is one line that names
the file or key at fault and says how to fix it::

    GpiCosimError            base class; the CLI prints it as one line and exits 2
    ├── ScenarioError        a bad scenario key or value (file, dotted key, the fix)
    ├── FmuError             an FMU that is missing, corrupt, for another platform,
    │                        lacks a variable, or returned an FMI error status
    └── BuildError           the plant FMUs could not be built from their C sources

FMI status codes become :class:`FmuError` at the FMI adapter in :mod:`gpi_cosim.fmi.adapters`,
never deeper.

Imports: nothing of gpi_cosim.
"""


class GpiCosimError(Exception):
    """Base class of every error gpi-cosim raises on purpose."""


class ScenarioError(GpiCosimError):
    """A scenario key or value is invalid; the message names the file, key and fix."""


class FmuError(GpiCosimError):
    """An FMU cannot be used; the message names the FMU file and the fix."""


class BuildError(GpiCosimError):
    """The plant FMUs could not be built from their C sources."""
