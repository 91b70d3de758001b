"""A link on the shaft of a voltage-driven DC motor, seen from its angle (order 3 or 2),
with its flatness-based current and voltage nominals and its ``response.png`` panel.

Imports: models.base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gpi_cosim.models.base import ParameterError, ResponseStyle, c_literal


@dataclass(frozen=True)
class DCMotor:
    """DC motor with a link on its shaft, driven by its armature voltage U (θ = 0 upright).

    ``(J + m l²) θ'' = m g l sin θ − d θ' + k i`` and ``L i' = U − R i − k θ'``. Seen from
    θ with ``Jt = J + m l²`` (``order = 3``, the full model)::

        θ''' = −(d/Jt + R/L) θ'' + d/dt[(m g l/Jt) sin θ − (R d + k²)/(L Jt) θ]
               + (R m g l/(L Jt)) sin θ + k/(L Jt) U

    and with the inductance neglected (``order = 2``, i = (U − k θ')/R)::

        θ'' = (m g l/Jt) sin θ − (d + k²/R)/Jt θ' + k/(R Jt) U

    Parameters
    ----------
    J : float
        Rotor (and gear) inertia [kg·m²]; may be 0 with a link (J + m l² > 0).
    R : float
        Armature resistance [Ω].
    k : float
        Torque constant, equal to the back-emf constant [N·m/A].
    L : float, optional
        Armature inductance [H]; required when ``order = 3``.
    damping : float
        Viscous friction d of the shaft [N·m·s/rad].
    m : float
        Mass of the link on the shaft [kg]; 0 for a bare motor.
    l : float
        Link length, pivot to mass [m].
    g : float
        Gravity [m/s²].
    order : int
        3 (the full model) or 2 (L neglected).
    """

    J: float
    R: float
    k: float
    L: float | None = None
    damping: float = 0.0
    m: float = 0.0
    l: float = 0.0
    g: float = 9.8
    order: int = 3

    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("damping", "m", "l", "J")
    #: The orders this model has, for ``controller.model.order``.
    orders = (2, 3)
    input_quantity = "voltage"

    def __post_init__(self):
        if self.order == 3 and self.L is None:
            raise ParameterError("L", "is required for order = 3 (the full model): give the "
                                 "armature inductance [H], or set order = 2 to neglect it")
        for name in ("m", "l", "J"):
            if getattr(self, name) < 0:
                raise ParameterError(name, f"must be >= 0, got {getattr(self, name)}")
        if not self.inertia > 0:
            raise ParameterError("J", "J + m l² must be > 0: give the rotor inertia J [kg·m²], "
                                 "or a link (m, l)")

    @property
    def inertia(self) -> float:
        """Jt = J + m l² [kg·m²], the inertia the shaft turns."""
        return self.J + self.m * self.l**2

    @property
    def gravity(self) -> float:
        """m g l [N·m], the link's gravity torque at the horizontal."""
        return self.m * self.g * self.l

    @property
    def b(self) -> float:
        electrical = self.L if self.order == 3 else self.R
        return self.k / (electrical * self.inertia)

    @property
    def natural_frequency(self) -> float:
        """√(m g l / Jt) with a link; else the mechanical pole (d + k²/R)/Jt [rad/s]."""
        if self.gravity > 0:
            return math.sqrt(self.gravity / self.inertia)
        return (self.damping + self.k**2 / self.R) / self.inertia

    def terms(self, y: float):
        s = math.sin(y)
        weight, minus_c, gravity3, linear1, linear2 = self._coefficients()
        if self.order == 2:
            return (weight * s,), (minus_c * y, minus_c)
        return ((gravity3 * s,),
                (linear1 * y + weight * s, linear1 + weight * math.cos(y)),
                (linear2 * y, linear2, 0.0))

    def _coefficients(self) -> tuple[float, ...]:
        """The constants of :meth:`terms`: m g l/Jt, −(d + k²/R)/Jt, (R/L) m g l/Jt,
        −(R d + k²)/(L Jt) and −(d/Jt + R/L) (the last three NaN for order 2)."""
        jt = self.inertia
        weight = self.gravity / jt
        minus_c = -((self.damping + self.k**2 / self.R) / jt)
        if self.order == 2:
            return weight, minus_c, math.nan, math.nan, math.nan
        R, L, d, k = self.R, self.L, self.damping, self.k
        return (weight, minus_c, R / L * weight, -(R * d + k * k) / (L * jt),
                -(d / jt + R / L))

    def c_terms(self) -> str:
        """:meth:`terms` in C (see :mod:`gpi_cosim.models.base`)."""
        weight, minus_c, gravity3, linear1, linear2 = map(c_literal, self._coefficients())
        if self.order == 2:
            return (f"jets[0][0] = {weight} * sin(y);\n"
                    f"jets[1][0] = {minus_c} * y;\njets[1][1] = {minus_c};\n")
        return (f"jets[0][0] = {gravity3} * sin(y);\n"
                f"jets[1][0] = {linear1} * y + {weight} * sin(y);\n"
                f"jets[1][1] = {linear1} + {weight} * cos(y);\n"
                f"jets[2][0] = {linear2} * y;\njets[2][1] = {linear2};\n")

    def nominal(self, reference, time) -> dict[str, np.ndarray]:
        """The current i* [A] and voltage U* [V] that make θ track θ* exactly (flatness).

        ``i* = (Jt θ*'' − m g l sin θ* + d θ*')/k`` and ``U* = L i*' + R i* + k θ*'``
        (``L`` = 0 for order 2).
        """
        r, dr, ddr, dddr = reference.evaluate(np.asarray(time, dtype=float), 3)
        jt, d, k = self.inertia, self.damping, self.k
        current = (jt * ddr - self.gravity * np.sin(r) + d * dr) / k
        current_rate = (jt * dddr - self.gravity * np.cos(r) * dr + d * ddr) / k
        inductance = self.L if self.order == 3 else 0.0
        return {"current_nominal": current,
                "control_nominal": inductance * current_rate + self.R * current + k * dr}

    #: The unit of each column of :meth:`derived_signals`.
    derived_units: ClassVar[dict[str, str]] = {"current_nominal": "A", "control_nominal": "V"}

    def derived_signals(self, reference, trace) -> dict[str, np.ndarray]:
        """:meth:`nominal` on the trace's time grid [s]."""
        return self.nominal(reference, trace["time"])

    def response_style(self, trace) -> ResponseStyle:
        """θ, the voltage U, and the current i [A] against its nominal in the middle."""
        return ResponseStyle(angle="θ", input_label="voltage U", middle_panel=draw_current)


def draw_current(ax, trace) -> None:
    """The armature current [A] of the plant (if recorded: ``i``, or a system's
    ``<component>.i``) and its flatness nominal."""
    recorded = [name for name in trace if name == "i" or str(name).endswith(".i")]
    if recorded:
        ax.plot(trace["time"], trace[recorded[0]], label=f"current {recorded[0]} (plant)")
    ax.plot(trace["time"], trace["current_nominal"], "--", label="flatness nominal i*")
    ax.set_ylabel("current i [A]")
    ax.legend(loc="best")
