"""``python -m gpi_cosim.cli``: the same as the ``gpi-cosim`` command.

Imports: cli.
"""

import sys

from gpi_cosim.cli import main

sys.exit(main())
