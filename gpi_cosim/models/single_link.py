"""The single-link manipulator, seen from its link angle.

Imports: models.base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpi_cosim.models.base import SecondOrder, c_literal


@dataclass(frozen=True)
class SingleLink(SecondOrder):
    """Single-link manipulator ``m l² θ'' = m g l sin θ - c_v θ' + T`` (θ = 0 upright).

    Parameters
    ----------
    m : float
        Link mass [kg].
    l : float
        Link length [m].
    g : float
        Gravity [m/s²].
    friction : float
        Viscous joint friction c_v [N·m·s/rad].
    """

    m: float = 0.5
    l: float = 0.4
    g: float = 9.8
    friction: float = 0.0

    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("friction",)

    @property
    def inertia(self) -> float:
        """Link inertia m l² [kg·m²]."""
        return self.m * self.l**2

    @property
    def b(self) -> float:
        return 1.0 / self.inertia

    @property
    def c(self) -> float:
        return self.friction / self.inertia

    @property
    def natural_frequency(self) -> float:
        return math.sqrt(self.g / self.l)

    def a(self, y: float) -> float:
        return self.g / self.l * math.sin(y)

    def c_a(self) -> str:
        """:meth:`a` in C."""
        return f"{c_literal(self.g)} / {c_literal(self.l)} * sin(y)"
