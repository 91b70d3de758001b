"""The relative degree n and the gain b of a Co-Simulation-only FMU, estimated from steps.

Without Model Exchange the FMU's equations cannot be asked, only run. From rest, a step
Δu of the input held for a short time T moves the output by

    Δy(T) = b Δu T^n / n!  (1 + O(T / τ)),

τ the plant's fastest time constant. Each step is run up and down (+Δu and −Δu), and half
the difference is Δy: the zero-input drift (a pendulum falling from an unstable rest, a
gravity load) cancels, and with it every even-order nonlinearity in Δu. n is the rounded
slope of log |Δy| against log T; b = n! Δy / (Δu T^n) at each step, whose spread over the
durations and amplitudes says how good the estimate is; the estimate itself is b(T)
extrapolated to T = 0 from the two shortest steps (b(T) = b (1 + αT + …)). It is an estimate: the
FMU's own integration and its higher-order terms are in it.

Owns :class:`StepEstimate`, :func:`estimate_from_steps`, :data:`DURATIONS` and
:data:`AMPLITUDES`.

Imports: errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpi_cosim.errors import FmuError

#: The steps' durations T [s], doubling, and their communication steps (T / SUBSTEPS).
DURATIONS = (1e-3, 2e-3, 4e-3, 8e-3)
SUBSTEPS = 16
#: The steps' amplitudes Δu, in the input's SI unit (N·m, N or V).
AMPLITUDES = (0.01, 0.1)
#: The highest relative degree looked for.
MAX_ORDER = 6


@dataclass(frozen=True)
class StepEstimate:
    """n and b from input steps.

    Attributes
    ----------
    order : int
        The estimated relative degree n.
    b : float
        The estimate of b, extrapolated to T = 0 [output unit/s^n per input unit].
    spread : tuple of float
        ``(smallest, largest)`` estimate of b over the durations and amplitudes.
    slopes : tuple of float
        The log-log slopes between successive durations (n before rounding).
    durations, amplitudes : tuple of float
        The steps run [s], [input unit].
    """

    order: int
    b: float
    spread: tuple[float, float]
    slopes: tuple[float, ...]
    durations: tuple[float, ...] = DURATIONS
    amplitudes: tuple[float, ...] = AMPLITUDES

    @property
    def relative_spread(self) -> float:
        """(largest − smallest) / |b|."""
        return (self.spread[1] - self.spread[0]) / abs(self.b)


def _response(plant, input: str, output: str, parameters: dict, u: float,
              duration: float) -> float:
    """y(duration) [FMU unit] after holding the input at ``u`` (FMU unit) from rest."""
    plant.start(dict(parameters), start_time=0.0, stop_time=duration)
    write, inputs = plant.writer([input])
    read, outputs = plant.reader([output])
    step = plant.stepper()
    h = duration / SUBSTEPS
    inputs[0] = u
    for k in range(SUBSTEPS):
        if write() >= 2 or step(k * h, h) >= 2:
            raise plant.fail(f"a step of the input at t = {k * h:g} s", 2)
    if read() >= 2:
        raise plant.fail("reading the output", 2)
    return outputs[0]


def estimate_from_steps(plant, input: str, output: str, parameters: dict | None,
                        input_scale: tuple[float, float], output_scale: tuple[float, float]
                        ) -> StepEstimate:
    """Estimate n and b of an opened (Co-Simulation) plant from short input steps.

    Parameters
    ----------
    plant : Plant or SystemPlant
        Opened, not started.
    input, output : str
        The loop's input and output.
    parameters : dict, optional
        Parameters and start values (the FMU's units).
    input_scale, output_scale : (float, float)
        ``(factor, offset)`` to SI of the input and the output.

    Raises
    ------
    FmuError
        If the output does not move with the input (infinite relative degree).
    """
    parameters = parameters or {}
    u0 = plant.get([input])[0]
    (u_factor, _), (y_factor, _) = input_scale, output_scale
    moves = {}
    for amplitude in AMPLITUDES:
        for duration in DURATIONS:
            up = _response(plant, input, output, parameters, u0 + amplitude / u_factor,
                           duration)
            down = _response(plant, input, output, parameters, u0 - amplitude / u_factor,
                             duration)
            moves[amplitude, duration] = y_factor * (up - down) / 2.0
    return _fit(moves, plant, output, input)


def _fit(moves: dict, plant, output: str, input: str) -> StepEstimate:
    """n and b from ``{(Δu, T): Δy}``."""
    slopes = []
    for amplitude in AMPLITUDES:
        sizes = [abs(moves[amplitude, t]) for t in DURATIONS]
        if min(sizes) <= 1e-14 * max(max(sizes), 1e-300) or max(sizes) == 0.0:
            raise FmuError(f"'{output}' does not move with '{input}' in input steps of up "
                           f"to {max(DURATIONS):g} s (infinite relative degree)",
                           source=str(plant.path), key="--output",
                           fix="name an output that the input drives")
        slopes += [math.log2(sizes[i + 1] / sizes[i]) for i in range(len(sizes) - 1)]
    order = int(round(slopes[0]))  # the shortest steps: the least higher-order terms
    if not 1 <= order <= MAX_ORDER:
        raise FmuError(f"the input steps give no relative degree in 1 … {MAX_ORDER} "
                       f"(log-log slope {slopes[0]:.3g})", source=str(plant.path),
                       key="--output", fix="use an FMU with Model Exchange, which is "
                       "linearized exactly")
    estimates = {key: math.factorial(order) * dy / (key[0] * key[1] ** order)
                 for key, dy in moves.items()}
    first, second = DURATIONS[:2]  # b(T) = b (1 + αT + …): extrapolated to T = 0
    extrapolated = [2.0 * estimates[du, first] - estimates[du, second] for du in AMPLITUDES]
    values = list(estimates.values())
    return StepEstimate(order=order, b=float(np.mean(extrapolated)),
                        spread=(min(values), max(values)), slopes=tuple(slopes))
