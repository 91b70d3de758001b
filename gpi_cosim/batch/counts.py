"""How many worker processes a sweep may start: the usable cores, the cap, the checks.

Light on purpose (no NumPy, no FMI): the CLI's parser reads the executors' flags, and
every executor counts its workers with these.

Imports: errors.
"""

from __future__ import annotations

import os
import sys

from gpi_cosim.errors import GpiCosimError

#: The most worker processes one sweep may start, --oversubscribe or not.
MAX_PROCESSES = 4096


def usable_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def capped_workers(requested: int | None, oversubscribe: bool, flag: str) -> int | None:
    """``requested`` workers, capped at :func:`usable_cores` unless ``oversubscribe``.

    A capped count prints one warning line on stderr naming ``flag``.
    """
    cores = usable_cores()
    if requested is None or requested <= cores or oversubscribe:
        return requested
    print(f"gpi-cosim: warning: {flag} {requested} is more than the {cores} usable cores; "
          f"starting {cores} (add --oversubscribe to start {requested})", file=sys.stderr)
    return cores


def check_count(value, name: str) -> None:
    """Refuse a worker count (an option field) that is not an integer in 1 … MAX."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                              or not 1 <= value <= MAX_PROCESSES):
        raise GpiCosimError(f"{name} must be an integer from 1 to {MAX_PROCESSES}, got "
                            f"{value!r}")


def check_flag_count(value, flag: str) -> None:
    """Refuse a worker count given on the command line outside 1 … MAX."""
    if value is not None and not 1 <= value <= MAX_PROCESSES:
        raise GpiCosimError(f"{flag} must be from 1 to {MAX_PROCESSES}, got {value}")
