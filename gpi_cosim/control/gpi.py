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

Imports: models, control.base, control.linearizing.
"""

from __future__ import annotations

from collections.abc import Sequence

from gpi_cosim.control.base import ControllerOptions, ScenarioOption
from gpi_cosim.control.linearizing import LinearizingController
from gpi_cosim.models import NominalModel

#: The quadratures of the reconstructor, the default first.
RECONSTRUCTORS = ("trapezoid", "euler")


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


class GPIController(LinearizingController):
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

    scenario_options = {
        "reconstructor": ScenarioOption(
            "trapezoid", "quadrature of the drift and the error integrals", "",
            choices=RECONSTRUCTORS),
    }

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions,
                 reconstructor: str = "trapezoid"):
        if reconstructor not in RECONSTRUCTORS:
            raise ValueError(f"reconstructor must be one of {RECONSTRUCTORS}")
        super().__init__(model, gains, options, trapezoid=reconstructor == "trapezoid")

    def _reset(self) -> None:
        super()._reset()
        self._w = 0.0
        self._y0 = 0.0
        self._a_previous = 0.0

    def _velocity(self, y, velocity, a_y):
        """The structural estimate ŷ' = w − c (y − y(0)), w = ∫ (a(y) + b u) dt."""
        if self.steps:
            self._w = reconstruct(self._w, self._a_previous, a_y, self._b * self.applied,
                                  self.sample_period, self.trapezoid)
        else:
            self._y0 = y
        self._a_previous = a_y
        return self._w - self._c * (y - self._y0)
