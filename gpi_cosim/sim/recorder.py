"""The recorder of one run: preallocated arrays, filled row by row, assembled into columns.

Imports: control.law.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gpi_cosim.control.law import affine


class Recorder:
    """Preallocated trace arrays of one run and their assembly into trace columns.

    Parameters
    ----------
    times : ndarray
        The communication grid [s], rows 0 … n.
    reference : tuple of ndarray
        ``(y*, y*', y*'')`` on ``times`` [rad, rad/s, rad/s²].
    names : list of str
        The plant variables read at every row; the first is the measured angle.
    output_conversion : tuple of float
        ``(scale, offset)`` from the FMU's unit of ``names[0]`` to rad.
    measured : bool
        Whether to record the angle the controller saw (``measured``).
    columns : dict of str to ndarray
        Extra columns on the whole grid (e.g. the disturbance [N·m]).
    """

    def __init__(self, times: np.ndarray, reference: tuple[np.ndarray, ...], names: list[str],
                 output_conversion: tuple[float, float], measured: bool,
                 columns: dict[str, np.ndarray]):
        rows = len(times)
        self.times, self.reference, self.names = times, reference, names
        self.output_conversion = output_conversion
        self.extra = columns
        self.recorded = np.empty((rows, len(names)))
        self.control = np.empty(rows)
        self.estimate = np.empty(rows)
        self.measured = np.empty(rows) if measured else None

    def row_writer(self, outputs: np.ndarray) -> Callable[[int, float, float, float], None]:
        """``record(j, u, estimate, y_measured)``: store row j.

        ``outputs`` is the array the plant's reader fills, copied in whole; ``u`` is
        the held control [N·m], ``estimate`` the controller's velocity estimate [rad/s]
        and ``y_measured`` the angle it saw [rad] (ignored unless recorded).
        """
        recorded, control, estimate, measured = (self.recorded, self.control, self.estimate,
                                                 self.measured)
        if measured is None:
            def record(j: int, u: float, velocity: float, y_measured: float) -> None:
                recorded[j] = outputs
                control[j] = u
                estimate[j] = velocity
        else:
            def record(j: int, u: float, velocity: float, y_measured: float) -> None:
                recorded[j] = outputs
                control[j] = u
                estimate[j] = velocity
                measured[j] = y_measured
        return record

    def columns(self, last: int) -> dict[str, np.ndarray]:
        """The trace columns of rows 0 … last − 1, in SI units.

        ``time``, ``reference``, ``output``, ``error`` = output − reference,
        ``control``, ``velocity_estimate``, then ``measured`` if recorded, the extra
        columns, and every other plant variable read, in the FMU's units.
        """
        rows = slice(0, last)
        scale, offset = self.output_conversion
        reference = self.reference[0]
        output = affine(self.recorded[rows, 0], scale, offset)
        columns = {
            "time": self.times[rows],
            "reference": reference[rows],
            "output": output,
            "error": output - reference[rows],
            "control": self.control[rows],
            "velocity_estimate": self.estimate[rows],
        }
        if self.measured is not None:
            columns["measured"] = self.measured[rows]
        for name, column in self.extra.items():
            columns[name] = column[rows]
        for index, name in enumerate(self.names[1:], start=1):
            columns[name] = self.recorded[rows, index]
        return columns
