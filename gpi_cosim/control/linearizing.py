"""Exact linearization with integral action: the law GPI and its baselines share.

For the nominal model ``y'' = a(y) - c y' + b u`` and a velocity estimate ω̂,

    v = y*'' − k_{m+1} (ω̂ − y*') − k_m e + ξ,   ξ = −k_{m−1} ∫e − … − k_0 ∫…∫e,
    u = (v − a(y) + c ω̂) / b,

so that with a perfect ω̂ the error obeys ``p(s) = s^(m+2) + k_{m+1} s^(m+1) + … + k_0``.
The controllers differ only in where ω̂ comes from: the GPI reconstructor, the
plant's measured velocity, a backward difference or an observer. The error integrals
freeze while the torque saturates (anti-windup).

Imports: models, control.base.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

from gpi_cosim.control.base import Controller, ControllerOptions
from gpi_cosim.models import NominalModel


def integrate_errors(integrals: tuple[float, ...], e_previous: float, e_now: float, h: float,
                     trapezoid: bool) -> tuple[float, ...]:
    """Advance the iterated error integrals ``(∫e, ∫∫e, …)`` over one sample.

    Parameters
    ----------
    integrals : tuple of float
        ``(I1, I2, …, Im)`` at the previous sample, ``I1 = ∫e`` [rad·s], ``I2 = ∫I1``.
    e_previous, e_now : float
        Tracking error at the previous and current samples [rad].
    h : float
        Sample period [s].
    trapezoid : bool
        Trapezoid rule if true, forward Euler otherwise.
    """
    advanced = []
    lower_previous, lower_now = e_previous, e_now
    for value in integrals:
        if trapezoid:
            new = value + 0.5 * h * (lower_previous + lower_now)
        else:
            new = value + h * lower_previous
        advanced.append(new)
        lower_previous, lower_now = value, new
    return tuple(advanced)


def linearizing_torque(e: float, velocity_error: float, ddr: float, xi: float, a_y: float,
                       velocity: float, k_velocity: float, k_position: float, b: float,
                       c: float) -> float:
    """The exactly linearizing torque.

    Parameters
    ----------
    e : float
        Tracking error y − y* [rad].
    velocity_error : float
        ω̂ − y*' [rad/s].
    ddr : float
        Reference acceleration y*'' [rad/s²].
    xi : float
        Integral action ξ [rad/s²].
    a_y : float
        Drift a(y) [rad/s²].
    velocity : float
        Velocity estimate ω̂ [rad/s], for the friction term.
    k_velocity, k_position : float
        k_{m+1} [1/s] and k_m [1/s²].
    b : float
        Input gain [rad/s² per N·m].
    c : float
        Viscous friction [1/s].

    Returns
    -------
    float
        Torque u [N·m] before saturation.
    """
    v = ddr - k_velocity * velocity_error - k_position * e + xi
    return (v - a_y + c * velocity) / b


class LinearizingController(Controller):
    """Exact linearization with integral action; a subclass supplies the velocity.

    Parameters
    ----------
    model : NominalModel
        The controller's nominal model.
    gains : sequence of float
        ``(k_{m+1}, …, k_0)`` in physical time; ``m = len(gains) − 2`` integrals.
    options : ControllerOptions
        Sample period, torque limits and delay.
    trapezoid : bool
        Integrate the error by the trapezoid rule (else forward Euler).
    """

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions,
                 trapezoid: bool = True):
        self.model = model
        self.gains = tuple(gains)
        self.integrals = len(self.gains) - 2
        self.trapezoid = trapezoid
        self._b, self._c = model.b, model.c  # read once: models may compute them
        self._integral_gains = self.gains[2:]
        super().__init__(options)

    def _reset(self) -> None:
        self._y_previous = 0.0
        self._e_previous = 0.0
        self._error_integrals = (0.0,) * self.integrals

    @abc.abstractmethod
    def _velocity(self, y: float, velocity: float, a_y: float) -> float:
        """The velocity estimate ω̂ [rad/s] at this sample, given a(y) [rad/s²]."""

    def _command(self, y, velocity, r, dr, ddr):
        a_y = self.model.a(y)
        e = y - r
        estimate = self._velocity(y, velocity, a_y)
        if self.steps and not self.saturated:
            self._error_integrals = integrate_errors(self._error_integrals, self._e_previous, e,
                                                     self.sample_period, self.trapezoid)
        self._y_previous, self._e_previous = y, e
        self.velocity_estimate = estimate
        xi = 0.0
        for gain, value in zip(self._integral_gains, self._error_integrals, strict=True):
            xi -= gain * value
        gains = self.gains
        return linearizing_torque(e, estimate - dr, ddr, xi, a_y, estimate, gains[0], gains[1],
                                  self._b, self._c)
