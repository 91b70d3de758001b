"""The ``gpi-cosim`` command line.

Imports: anything of gpi_cosim; nothing imports it.
"""

from gpi_cosim.cli.app import main

__all__ = ["main"]
