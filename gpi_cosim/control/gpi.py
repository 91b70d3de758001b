"""The Generalized PI controller with an integral velocity reconstructor.

For a nominal model ``y'' = a(y) - c y' + b u`` the GPI law (paper 2.11, 3.13 and
NOTES.md) is

    ŷ'  = ∫ (a(y) + b u) dt − c (y − y(0))          (structural velocity estimate)
    v   = y*'' − k_{m+1} (ŷ' − y*') − k_m e + ξ,     e = y − y*
    ξ   = −k_{m−1} ∫e − k_{m−2} ∫∫e − … − k_0 ∫…∫e   (m iterated integrals)
    u   = (v − a(y) + c ŷ') / b

``ŷ'`` is wrong by the unknown initial velocity; the integral action removes the offset
this causes. ``m = 0`` is the paper's law (2.9), whose error settles at
``k2 y'(0) / k1``.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..models import NominalModel
from .base import Controller, ControllerOptions

RECONSTRUCTORS = ("euler", "trapezoid")


def reconstruct(w: float, a_previous: float, a_now: float, b_applied: float, h: float,
                trapezoid: bool) -> float:
    """Advance the reconstructor ``w = ∫ (a(y) + b u) dt`` over one sample.

    The torque is held over the sample, so its part ``h b u`` is exact; ``a(y)`` is
    integrated by forward Euler or by the trapezoid rule.

    Parameters
    ----------
    w : float
        Integral at the previous sample [rad/s].
    a_previous, a_now : float
        a(y) at the previous and current samples [rad/s²].
    b_applied : float
        b times the torque applied over the sample [rad/s²].
    h : float
        Sample period [s].
    trapezoid : bool
        Trapezoid rule if true, forward Euler otherwise.

    Returns
    -------
    float
        The integral at the current sample [rad/s].
    """
    drift = 0.5 * (a_previous + a_now) if trapezoid else a_previous
    return w + h * (b_applied + drift)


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


def gpi_torque(e: float, velocity_error: float, ddr: float, xi: float, a_y: float,
               velocity: float, k_velocity: float, k_position: float, b: float,
               c: float) -> float:
    """The exactly linearizing torque of the GPI law.

    Parameters
    ----------
    e : float
        Tracking error y − y* [rad].
    velocity_error : float
        ŷ' − y*' [rad/s].
    ddr : float
        Reference acceleration y*'' [rad/s²].
    xi : float
        Integral action ξ [rad/s²].
    a_y : float
        Drift a(y) [rad/s²].
    velocity : float
        Velocity estimate ŷ' [rad/s], for the friction term.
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


class GPIController(Controller):
    """GPI control of ``y'' = a(y) - c y' + b u`` from the angle and the applied torque.

    Parameters
    ----------
    model : NominalModel
        The controller's nominal model.
    gains : sequence of float
        ``(k_{m+1}, …, k_0)`` in physical time; ``m = len(gains) − 2`` integrals.
    options : ControllerOptions
        Sample period, torque limits and delay.
    reconstructor : {"trapezoid", "euler"}
        Quadrature of the drift in the reconstructor and of the error integrals.
    """

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions,
                 reconstructor: str = "trapezoid"):
        if reconstructor not in RECONSTRUCTORS:
            raise ValueError(f"reconstructor must be one of {RECONSTRUCTORS}")
        self.model = model
        self.gains = tuple(gains)
        self.integrals = len(self.gains) - 2
        self.trapezoid = reconstructor == "trapezoid"
        self._b, self._c = model.b, model.c  # read once: models may compute them
        super().__init__(options)

    def _reset(self) -> None:
        self._w = 0.0
        self._y0 = 0.0
        self._a_previous = 0.0
        self._e_previous = 0.0
        self._error_integrals = (0.0,) * self.integrals

    def _command(self, y, velocity, r, dr, ddr):
        b, c = self._b, self._c
        h = self.sample_period
        a_y = self.model.a(y)
        e = y - r
        if self.steps:
            self._w = reconstruct(self._w, self._a_previous, a_y, b * self.applied, h,
                                  self.trapezoid)
            if not self.saturated:
                self._error_integrals = integrate_errors(self._error_integrals,
                                                         self._e_previous, e, h, self.trapezoid)
        else:
            self._y0 = y
        self._a_previous, self._e_previous = a_y, e
        estimate = self._w - c * (y - self._y0)
        self.velocity_estimate = estimate
        gains = self.gains
        xi = 0.0
        for gain, value in zip(gains[2:], self._error_integrals, strict=True):
            xi -= gain * value
        return gpi_torque(e, estimate - dr, ddr, xi, a_y, estimate, gains[0], gains[1], b, c)
