"""The sensor model (``[sensor]``): noise and quantization of the angle the controller sees.

Imports: config.reader (the keys' documentation), perturbations.base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpi_cosim.config.reader import KeyDoc, names
from gpi_cosim.perturbations.base import LoopEffects, LoopGrid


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


class Reading:
    """The measurement of one run: ``reading(y, sample)`` is the angle the controller
    sees at controller sample ``sample`` when the plant's is ``y`` [rad], the sample's
    noise added, then quantized.

    Its data are public so that the loop in C (:mod:`gpi_cosim.sim.native`) applies
    the same operations to the same numbers.

    Attributes
    ----------
    noise : list of float
        The noise of each sample [rad].
    resolution : float
        The quantization step [rad]; 0 for none.
    """

    __slots__ = ("noise", "resolution")

    def __init__(self, noise: list[float], resolution: float):
        self.noise, self.resolution = noise, resolution

    def __call__(self, y: float, sample: int) -> float:
        y = y + self.noise[sample]
        if self.resolution:
            y = quantize(y, self.resolution)
        return y


class SensorModel:
    """The ``[sensor]`` kind: a :class:`Sensor`, or None."""

    key = "sensor"
    key_units = {"sensor.noise_std": "rad", "sensor.counts_per_revolution": "counts/rev"}
    key_docs = {
        "sensor.noise_std": KeyDoc("standard deviation σ of Gaussian noise added to the "
                                   "measured angle", default=0.0),
        "sensor.seed": KeyDoc("seed of the noise, so that runs are reproducible", "integer",
                              0, unit="-"),
        "sensor.counts_per_revolution": KeyDoc(
            "encoder resolution: the measured angle is rounded to multiples of 2π / counts",
            "integer", "none"),
    }

    def parse(self, read, data: dict, simulation) -> Sensor | None:
        """The ``[sensor]`` table; None without it."""
        if "sensor" not in data:
            return None
        table = read.table(data["sensor"], "sensor", names(self.key_docs))
        noise = read.number(table, "noise_std", "sensor", 0.0)
        if noise < 0:
            raise read.error("sensor.noise_std", f"must be >= 0 rad, got {noise}")
        counts = table.get("counts_per_revolution")
        most = read.limit("sensor.counts_per_revolution")
        if counts is not None and (isinstance(counts, bool) or not isinstance(counts, int)
                                   or not 1 <= counts <= most):
            raise read.error("sensor.counts_per_revolution", f"must be a positive integer "
                             f"<= {most:.0f} (e.g. 4096), got {counts!r}")
        return Sensor(noise_std=noise, seed=read.integer(table, "seed", "sensor", 0, minimum=0),
                      counts_per_revolution=counts)

    def check(self, sensor: Sensor | None, plant, scenario) -> None:
        """Nothing to check: the sensor acts on the measured angle only."""

    def effects(self, sensor: Sensor | None, plant, roles,
                grid: LoopGrid) -> LoopEffects | None:
        """The measurement: the angle plus the seeded noise of the sample, quantized."""
        if sensor is None:
            return None
        return LoopEffects(measure=Reading(sensor.noise(grid.sample_count).tolist(),
                                           sensor.resolution))
