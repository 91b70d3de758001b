"""Open-loop drives of a plant (one FMU or a system): the loop's input held constant."""

from __future__ import annotations

import numpy as np


def drive(plant, h, names, start, voltage=2.0, stop=0.5) -> np.ndarray:
    """The output every h [s] with the input held at ``voltage``, from ``start``.

    Parameters
    ----------
    plant : Plant or SystemPlant
        Opened, not started; closed on return.
    h, stop : float
        Communication step and stop time [s].
    names : (str, str)
        The input and the output.
    start : dict
        Start values.
    voltage : float
        The held input, in its unit.
    """
    try:
        plant.start(start, 0.0, stop)
        write, values = plant.writer([names[0]])
        values[0] = voltage
        assert write() == 0
        read, out = plant.reader([names[1]])
        step, outputs = plant.stepper(), []
        for k in range(round(stop / h)):
            assert step(k * h, h) == 0 and read() == 0
            outputs.append(out[0])
    finally:
        plant.close()
    return np.array(outputs)
