"""Spong's flexible-joint arm, seen from its link angle (order 4), with its
flatness-based motor-angle and torque nominals and its ``response.png`` panel.

Imports: models.base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gpi_cosim.models.base import ParameterError, ResponseStyle, c_literal


@dataclass(frozen=True)
class FlexibleJoint:
    """A link driven through an elastic joint by a torque on the motor (q1 = 0 upright).

    ``I q1'' − m g l sin q1 + K (q1 − q2) = 0`` and ``J q2'' − K (q1 − q2) = u``. Seen from
    the link angle q1 alone::

        q1'''' = d²/dt²[(m g l/I) sin q1 − K (1/I + 1/J) q1] + (K m g l/(I J)) sin q1
                 + K/(I J) u

    Parameters
    ----------
    I : float
        Inertia of the link about the joint [kg·m²].
    J : float
        Inertia of the motor rotor [kg·m²].
    K : float
        Joint stiffness [N·m/rad].
    m : float
        Link mass [kg]; 0 for no gravity.
    l : float
        Distance from the joint to the link's centre of mass [m].
    g : float
        Gravity [m/s²].
    """

    I: float  # noqa: E741 - Spong's name for the link inertia
    J: float
    K: float
    m: float = 0.0
    l: float = 0.0
    g: float = 9.8

    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("m", "l")
    order = 4
    input_quantity = "torque"

    def __post_init__(self):
        for name in ("m", "l"):
            if getattr(self, name) < 0:
                raise ParameterError(name, f"must be >= 0, got {getattr(self, name)}")

    @property
    def gravity(self) -> float:
        """m g l [N·m]."""
        return self.m * self.g * self.l

    @property
    def b(self) -> float:
        return self.K / (self.I * self.J)

    @property
    def natural_frequency(self) -> float:
        """√(m g l / I), the link's own; √(K (1/I + 1/J)), the joint's, without gravity."""
        if self.gravity > 0:
            return math.sqrt(self.gravity / self.I)
        return math.sqrt(self.K * (1 / self.I + 1 / self.J))

    def terms(self, y: float):
        s, c = math.sin(y), math.cos(y)
        weight, spring, gravity4 = self._coefficients()
        return ((gravity4 * s,),
                (0.0, 0.0),
                (weight * s - spring * y, weight * c - spring, -weight * s),
                (0.0, 0.0, 0.0, 0.0))

    def _coefficients(self) -> tuple[float, float, float]:
        """The constants of :meth:`terms`: m g l/I, K (1/I + 1/J) and (K/J) m g l/I."""
        weight = self.gravity / self.I
        return weight, self.K * (1 / self.I + 1 / self.J), self.K / self.J * weight

    def c_terms(self) -> str:
        """:meth:`terms` in C (see :mod:`gpi_cosim.models.base`)."""
        weight, spring, gravity4 = map(c_literal, self._coefficients())
        return (f"jets[0][0] = {gravity4} * sin(y);\n"
                f"jets[2][0] = {weight} * sin(y) - {spring} * y;\n"
                f"jets[2][1] = {weight} * cos(y) - {spring};\n"
                f"jets[2][2] = -{weight} * sin(y);\n")

    def nominal(self, reference, time) -> dict[str, np.ndarray]:
        """Motor angle q2* [rad] and torque u* [N·m] that make q1 track q1* (flatness).

        ``q2* = q1* + (I q1*'' − m g l sin q1*)/K`` and ``u* = J q2*'' + I q1*'' −
        m g l sin q1*``.
        """
        q, dq, ddq, d3q, d4q = reference.evaluate(np.asarray(time, dtype=float), 4)
        weight, s, c = self.gravity, np.sin(q), np.cos(q)
        motor = q + (self.I * ddq - weight * s) / self.K
        sine_rate2 = c * ddq - s * dq**2  # d²/dt² sin q1*
        motor_acceleration = ddq + (self.I * d4q - weight * sine_rate2) / self.K
        return {"motor_angle_nominal": motor,
                "control_nominal": self.J * motor_acceleration + self.I * ddq - weight * s}

    #: The unit of each column of :meth:`derived_signals`.
    derived_units: ClassVar[dict[str, str]] = {"motor_angle_nominal": "rad",
                                               "control_nominal": "N·m"}

    def derived_signals(self, reference, trace) -> dict[str, np.ndarray]:
        """:meth:`nominal` on the trace's time grid [s]."""
        return self.nominal(reference, trace["time"])

    def response_style(self, trace) -> ResponseStyle:
        """q1, the motor torque, and the motor angle q2 against its nominal (as the
        joint's deflection q2 − q1 [rad])."""
        return ResponseStyle(angle="q1", input_label="motor torque u",
                             middle_panel=draw_motor_angle)


def draw_motor_angle(ax, trace) -> None:
    """The motor angle q2 of the plant (if recorded) against its flatness nominal q2*, as
    the joint's deflection from the link, q2 − q1 and q2* − q1* [rad]: q2 itself is
    drawn over q1 at this scale."""
    if "q2" in trace:
        ax.plot(trace["time"], trace["q2"] - trace["output"], label="q2 − q1 (plant)")
    ax.plot(trace["time"], trace["motor_angle_nominal"] - trace["reference"], "--",
            label="q2* − q1* (flatness nominal)")
    ax.set_ylabel("joint deflection q2 − q1 [rad]")
    ax.legend(loc="best")
