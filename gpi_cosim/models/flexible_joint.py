"""Spong's flexible-joint arm, seen from its link angle (order 4), with its
flatness-based motor-angle and torque nominals and its ``response.png`` panel.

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
class FlexibleJoint(ExpressionModel):
    """A link driven through an elastic joint by a torque on the motor (q1 = 0 upright).

    ``I q1'' − m g l sin q1 + K (q1 − q2) = 0`` and ``J q2'' − K (q1 − q2) = u``. Seen from
    the link angle q1 alone::

        q1'''' = d²/dt²[(m g l/I) sin q1 − K (1/I + 1/J) q1] + (K m g l/(I J)) sin q1
                 + K/(I J) u

    m is 0 for no gravity. The parameters are the plant's
    (``fmus/FlexibleJointManipulator/model.toml``), under its names.
    """

    plant = "FlexibleJointManipulator"
    parameters = ("I", "J", "K", "m", "l", "g")
    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("m", "l")

    derived = {"gravity": "m * g * l",               # m g l [N·m]
               "weight": "gravity / I",              # m g l/I [1/s²]
               "spring": "K * (1 / I + 1 / J)"}      # K (1/I + 1/J) [1/s²]
    input_gain = "K / (I * J)"
    phi = ("K / J * weight * sin(y)", "0", "weight * sin(y) - spring * y", "0")

    def check(self) -> None:
        """m and l are >= 0."""
        for name in ("m", "l"):
            if getattr(self, name) < 0:
                raise ParameterError(name, f"must be >= 0, got {getattr(self, name)}")

    @property
    def natural_frequency(self) -> float:
        """√(m g l / I), the link's own; √(K (1/I + 1/J)), the joint's, without gravity."""
        if self.gravity > 0:
            return math.sqrt(self.gravity / self.I)
        return math.sqrt(self.spring)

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
