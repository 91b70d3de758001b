"""``python -m gpi_cosim.cli``: the same as the ``gpi-cosim`` command.

Imports: cli.app.
"""

import sys

from gpi_cosim.cli.app import main

sys.exit(main())
