"""A link on the shaft of a voltage-driven DC motor, seen from its angle (order 3 or 2),
with its flatness-based current and voltage nominals and its ``response.png`` panel.

Imports: models.base, models.expression.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gpi_cosim.models.base import ParameterError, ResponseStyle
from gpi_cosim.models.expression import ExpressionModel


@dataclass(frozen=True)
class DCMotor(ExpressionModel):
    """DC motor with a link on its shaft, driven by its armature voltage U (θ = 0 upright).

    ``(J + m l²) θ'' = m g l sin θ − d θ' + k i`` and ``L i' = U − R i − k θ'``. Seen from
    θ with ``Jt = J + m l²`` (``order = 3``, the full model)::

        θ''' = −(d/Jt + R/L) θ'' + d/dt[(m g l/Jt) sin θ − (R d + k²)/(L Jt) θ]
               + (R m g l/(L Jt)) sin θ + k/(L Jt) U

    and with the inductance neglected (``order = 2``, i = (U − k θ')/R)::

        θ'' = (m g l/Jt) sin θ − (d + k²/R)/Jt θ' + k/(R Jt) U

    J may be 0 with a link (J + m l² > 0); m is 0 for a bare motor. The parameters are
    the plant's (``fmus/DCMotorLink/model.toml``; d is its ``damping``), under its names.

    Parameters
    ----------
    order : int
        3 (the full model) or 2 (L neglected).
    """

    plant = "DCMotorLink"
    parameters = ("J", "damping", "R", "L", "k", "m", "l", "g")
    order: int = 3

    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("damping", "m", "l", "J")
    #: The orders this model has, for ``controller.model.order``.
    orders = (2, 3)
    input_quantity = "voltage"

    #: Both orders' derived quantities: Jt [kg·m²], m g l [N·m] and m g l/Jt [1/s²].
    shared = {"inertia": "J + m * l**2", "gravity": "m * g * l", "weight": "gravity / inertia"}
    #: ``order = 3``: R/L [1/s], (R d + k²)/(L Jt) [1/s²] and d/Jt + R/L [1/s].
    full = {"electrical_rate": "R / L",
            "velocity_rate": "(R * damping + k * k) / (L * inertia)",
            "acceleration_rate": "damping / inertia + R / L"}
    #: ``order = 2``: (d + k²/R)/Jt [1/s].
    reduced = {"damping_rate": "(damping + k**2 / R) / inertia"}

    def expressions(self):
        """The full model's (``order = 3``) or the reduced one's (``order = 2``)."""
        if self.order == 2:
            return (self.shared | self.reduced, "k / (R * inertia)",
                    ("weight * sin(y)", "-damping_rate * y"))
        return (self.shared | self.full, "k / (L * inertia)",
                ("electrical_rate * weight * sin(y)", "-velocity_rate * y + weight * sin(y)",
                 "-acceleration_rate * y"))

    def check(self) -> None:
        """m, l and J are >= 0."""
        for name in ("m", "l", "J"):
            if getattr(self, name) < 0:
                raise ParameterError(name, f"must be >= 0, got {getattr(self, name)}")

    def degenerate(self, error: ArithmeticError) -> None:
        """J + m l² is 0."""
        raise ParameterError("J", "J + m l² must be > 0: give the rotor inertia J [kg·m²], "
                             "or a link (m, l)")

    @property
    def natural_frequency(self) -> float:
        """√(m g l / Jt) with a link; else the mechanical pole (d + k²/R)/Jt [rad/s]."""
        if self.gravity > 0:
            return math.sqrt(self.gravity / self.inertia)
        return (self.damping + self.k**2 / self.R) / self.inertia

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
