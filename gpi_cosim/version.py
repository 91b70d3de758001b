"""The version of gpi-cosim: the one source (pyproject reads it; ``--version`` and every
manifest.json print it).

Imports: nothing.
"""

__version__ = "0.8.2"
