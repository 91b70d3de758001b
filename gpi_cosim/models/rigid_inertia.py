"""A linear drive: an inertia with a viscous damper, for third-party FMUs without gravity.

Imports: models.base.
"""

from __future__ import annotations

from dataclasses import dataclass

from gpi_cosim.models.base import SecondOrder


@dataclass(frozen=True)
class RigidInertia(SecondOrder):
    """A linear drive ``J y'' = -c_v y' + k u``: an inertia with a viscous damper.

    It has no gravity and so no natural time scale: ``natural_frequency`` is 1 rad/s,
    which makes normalized-time gains equal physical-time gains.

    Parameters
    ----------
    J : float
        Inertia [kg·m²].
    damping : float
        Viscous damping c_v [N·m·s/rad].
    k : float
        Input gain: torque per unit of the FMU's input [N·m per input unit].
    """

    J: float = 0.01
    damping: float = 0.0
    k: float = 1.0

    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("damping", "k")

    @property
    def b(self) -> float:
        return self.k / self.J

    @property
    def c(self) -> float:
        return self.damping / self.J

    natural_frequency = 1.0

    def a(self, y: float) -> float:
        return 0.0

    def c_a(self) -> str:
        """:meth:`a` in C."""
        return "0.0"
