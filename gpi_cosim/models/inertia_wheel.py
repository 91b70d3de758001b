"""The inertia-wheel pendulum (Spong), seen from its pendulum angle, its
flatness-based wheel nominal (paper 3.5–3.7), and its model hooks: the wheel nominal
as derived trace columns, and the wheel-speed panel of ``response.png``.

Imports: models.base, models.expression.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gpi_cosim.models.base import ResponseStyle
from gpi_cosim.models.expression import ExpressionModel


@dataclass(frozen=True)
class InertiaWheelPendulum(ExpressionModel):
    """Inertia-wheel pendulum (Spong), seen from the pendulum angle θ1 (0 upright).

    ``d11 q1'' + I2 q2'' = m̄ g sin q1 − c1 q1'`` and ``I2 (q1'' + q2'') = τ`` give
    ``q1'' = (m̄ g sin q1 − c1 q1' − τ) / (d11 − I2)``, with ``d11 = m1 lc1² + m2 l1² +
    I1 + I2`` and ``m̄ = m1 lc1 + m2 l1``. The parameters are the plant's
    (``fmus/InertiaWheelPendulum/model.toml``), under its names; the wheel bearing's
    friction c2 acts on the wheel speed, which is no function of θ1, so the model has
    none.
    """

    plant = "InertiaWheelPendulum"
    parameters = ("m1", "m2", "l1", "lc1", "I1", "I2", "g", "c1")
    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("c1",)

    derived = {"d11": "m1 * lc1**2 + m2 * l1**2 + I1 + I2",   # inertia about the pivot [kg·m²]
               "mass_moment": "m1 * lc1 + m2 * l1",           # m̄ [kg·m]
               "epsilon": "I2 / d11",                         # the paper's ε [-]
               "damping_rate": "c1 / (d11 - I2)"}             # [1/s]
    input_gain = "-1 / (d11 - I2)"
    phi = ("mass_moment * g * sin(y) / (d11 - I2)", "-damping_rate * y")

    @property
    def natural_frequency(self) -> float:
        """√(m̄ g / d11) [rad/s]."""
        return math.sqrt(self.mass_moment * self.g / self.d11)

    #: The unit of each column of :meth:`derived_signals` (:func:`wheel_nominal`'s).
    derived_units: ClassVar[dict[str, str]] = {"flat_output": "rad", "wheel_angle_nominal": "rad",
                                               "wheel_speed_nominal": "rad/s"}

    def derived_signals(self, reference, trace) -> dict[str, np.ndarray]:
        """The flatness-based wheel nominal on the trace's time grid, from its wheel angle.

        Parameters
        ----------
        reference : SmoothStep
            The pendulum-angle maneuver q1*(t) [rad].
        trace : mapping of str to array_like
            The run's columns: ``time`` [s] and the plant's wheel angle ``theta2`` [rad].

        Returns
        -------
        dict of ndarray
            :func:`wheel_nominal`'s columns, or none if the trace has no ``theta2`` or
            fewer than two rows.
        """
        time = np.asarray(trace["time"])
        if "theta2" not in trace or len(time) <= 1:
            return {}
        return wheel_nominal(reference, self, time,
                             wheel_angle_start=float(np.asarray(trace["theta2"])[0]))

    def response_style(self, trace) -> ResponseStyle | None:
        """θ1, the motor torque τ, and the wheel speed ω2 [rad/s] in the middle panel.

        None (the generic style) if the trace has no wheel speed ``omega2``.
        """
        if "omega2" not in trace:
            return None
        return ResponseStyle(angle="θ1", input_label="motor torque τ",
                             middle_panel=draw_wheel_speed)


def draw_wheel_speed(ax, trace) -> None:
    """The wheel speed ω2 [rad/s] of the plant, with its flatness nominal if recorded."""
    ax.plot(trace["time"], trace["omega2"], label="wheel speed (plant)")
    if "wheel_speed_nominal" in trace:
        ax.plot(trace["time"], trace["wheel_speed_nominal"], "--", label="flatness nominal")
    ax.set_ylabel("wheel speed ω2 [rad/s]")
    ax.legend(loc="best")


def wheel_nominal(reference, model: InertiaWheelPendulum, t,
                  wheel_angle_start: float = 0.0, refine: int = 8):
    """Flatness-based nominal wheel motion for a pendulum maneuver (paper 3.5–3.7).

    The flat output F = q1 + ε q2 obeys F'' = ω0² sin q1 in physical time. With the
    wheel at rest before the maneuver, F' = 0 there and F is constant, so
    q2* = (F* − q1*)/ε and the wheel speed is ω2* = (F*' − q1*')/ε. The paper takes
    F*(t1) = 0, i.e. q2*(t1) = −π/ε; here the constant is chosen so that q2* starts at
    ``wheel_angle_start``, the plant's own initial wheel angle, to compare with it. The
    double integral is taken by Simpson quadrature on ``t`` refined ``refine`` times.

    Parameters
    ----------
    reference : SmoothStep
        The pendulum-angle maneuver q1*(t).
    model : InertiaWheelPendulum
        Nominal pendulum parameters (ε, ω0).
    t : array_like
        Increasing time grid [s] starting at or before ``reference.t_start``.
    wheel_angle_start : float
        q2*(t[0]) [rad].
    refine : int
        Quadrature points per grid interval.

    Returns
    -------
    dict of ndarray
        ``flat_output`` F* [rad], ``wheel_angle_nominal`` q2* [rad] and
        ``wheel_speed_nominal`` ω2* [rad/s] on ``t``.
    """
    t = np.asarray(t, dtype=float)
    fine = np.linspace(t[0], t[-1], (len(t) - 1) * refine + 1)
    q1, dq1, _ = reference.evaluate(fine)
    ddf = model.natural_frequency**2 * np.sin(q1) * (fine >= reference.t_start)
    eps = model.epsilon
    from scipy.integrate import cumulative_simpson  # 0.4 s to import: only here

    df = cumulative_simpson(ddf, x=fine, initial=0.0)
    flat = q1[0] + eps * wheel_angle_start + cumulative_simpson(df, x=fine, initial=0.0)
    pick = slice(None, None, refine)
    return {
        "flat_output": flat[pick],
        "wheel_angle_nominal": (flat - q1)[pick] / eps,
        "wheel_speed_nominal": (df - dq1)[pick] / eps,
    }
