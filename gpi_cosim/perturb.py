"""Perturbations of a run: parameter jumps, disturbance torque, sensor noise, quantization.

Each is declared in the scenario (``[[events]]``, ``[disturbance]``, ``[sensor]``) and
evaluated before the loop starts wherever possible, so the master's hot path only
indexes precomputed arrays. A fifth perturbation needs no code here: the controller's
nominal model (``controller.model``) may differ from the plant's parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DISTURBANCE_KINDS = ("step", "ramp", "sine")


@dataclass(frozen=True)
class ParameterJump:
    """At ``time``, set a tunable FMU parameter to ``value`` or to ``factor`` × nominal.

    Parameters
    ----------
    time : float
        When the jump happens [s]; it takes effect from the first communication point
        at or after it.
    parameter : str
        The FMU parameter's name (it must be tunable).
    value : float, optional
        The new value, in the unit the FMU declares for the parameter.
    factor : float, optional
        The new value as a multiple of the value at the start of the run.
    """

    time: float
    parameter: str
    value: float | None = None
    factor: float | None = None

    def new_value(self, nominal: float) -> float:
        """The value after the jump, given the parameter's value at the start."""
        return self.value if self.value is not None else self.factor * nominal


@dataclass(frozen=True)
class Disturbance:
    """An external disturbance torque on the plant's disturbance input.

    Parameters
    ----------
    kind : {"step", "ramp", "sine"}
        ``step``: ``amplitude`` from ``start``; ``ramp``: ``amplitude`` N·m/s times
        (t − start); ``sine``: ``amplitude`` sin(2π ``frequency`` (t − start)).
    amplitude : float
        [N·m], or [N·m/s] for a ramp.
    start : float
        Onset [s].
    stop : float
        End [s]; the torque is zero after it.
    frequency : float
        [Hz], for a sine.
    """

    kind: str
    amplitude: float
    start: float = 0.0
    stop: float = math.inf
    frequency: float = 1.0

    def evaluate(self, t) -> np.ndarray:
        """The disturbance torque [N·m] at times ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        since = t - self.start
        if self.kind == "step":
            torque = np.full_like(t, self.amplitude)
        elif self.kind == "ramp":
            torque = self.amplitude * since
        else:
            torque = self.amplitude * np.sin(2 * np.pi * self.frequency * since)
        return np.where((t >= self.start) & (t <= self.stop), torque, 0.0)


@dataclass(frozen=True)
class Sensor:
    """The angle measurement the controller sees.

    Parameters
    ----------
    noise_std : float
        Standard deviation σ of additive Gaussian noise [rad].
    seed : int
        Seed of the noise, so that runs are reproducible.
    counts_per_revolution : int, optional
        Encoder resolution; the measured angle is rounded to multiples of
        2π / counts [rad] after the noise is added.
    """

    noise_std: float = 0.0
    seed: int = 0
    counts_per_revolution: int | None = None

    def noise(self, samples: int) -> np.ndarray:
        """Noise [rad] for ``samples`` consecutive samples, from ``seed``."""
        if self.noise_std == 0:
            return np.zeros(samples)
        return np.random.default_rng(self.seed).normal(0.0, self.noise_std, samples)

    @property
    def resolution(self) -> float:
        """Quantization step [rad]; 0 for none."""
        if not self.counts_per_revolution:
            return 0.0
        return 2 * math.pi / self.counts_per_revolution


def quantize(y: float, resolution: float) -> float:
    """``y`` [rad] rounded to the nearest multiple of ``resolution`` [rad] (half up)."""
    return resolution * math.floor(y / resolution + 0.5)
