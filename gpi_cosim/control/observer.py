"""Observer-based exact linearization: the paper's alternative to GPI.

A Luenberger observer of (angle, velocity) on the nominal model
``y'' = a(y) - c y' + b u`` uses the measured angle in the drift (a nonlinear output
injection), so its error obeys linear dynamics. Discretized at the sample period with
the drift and torque held over each sample, it is

    x̂_{k+1} = A x̂_k + B (a(y_k) + b u_k) + L (y_k − x̂1_k),

with ``A = exp(F h)``, ``F = [[0, 1], [0, −c]]`` and ``B = ∫₀ʰ exp(F s) ds [0, 1]ᵀ``.
``L`` places the eigenvalues of ``A − L C`` at ``exp(p h)``, where the continuous
observer poles ``p`` are ``speed`` times the roots of ``s² + k_{m+1} s + k_m`` (the
controller's velocity and position gains). The control law is the exact
linearization with x̂2 for the velocity and the same gains and integral action as
the GPI controller it is compared with.

Imports: models, control.base, control.linearizing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gpi_cosim.control.base import ControllerOptions, ScenarioOption
from gpi_cosim.control.linearizing import LinearizingController
from gpi_cosim.models import NominalModel


def discretize(c: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``x1' = x2, x2' = −c x2 + w`` with w held over a sample h [s]."""
    from scipy.linalg import expm  # imported here: scipy.linalg costs 0.15 s at start-up

    augmented = np.array([[0.0, 1.0, 0.0], [0.0, -c, 1.0], [0.0, 0.0, 0.0]]) * h
    exponential = expm(augmented)
    return exponential[:2, :2], exponential[:2, 2]


def observer_gain(A: np.ndarray, poles_z: Sequence[complex]) -> np.ndarray:
    """Gain L placing the eigenvalues of ``A − L [1, 0]`` at ``poles_z`` (Ackermann).

    Parameters
    ----------
    A : (2, 2) ndarray
        Discrete state matrix.
    poles_z : two complex
        Desired discrete-time observer eigenvalues (a conjugate pair or two reals).

    Returns
    -------
    (2,) ndarray
        The observer gain.
    """
    z1, z2 = poles_z
    char = A @ A - (z1 + z2).real * A + (z1 * z2).real * np.eye(2)
    observability = np.array([[1.0, 0.0], A[0]])
    return char @ np.linalg.solve(observability, np.array([0.0, 1.0]))


def observer_step(x1: float, x2: float, y: float, drive: float, A: np.ndarray, B: np.ndarray,
                  L: np.ndarray) -> tuple[float, float]:
    """Advance the observer estimate over one sample.

    Parameters
    ----------
    x1, x2 : float
        Estimate of angle [rad] and velocity [rad/s] at sample k.
    y : float
        Measured angle at sample k [rad].
    drive : float
        ``a(y_k) + b u_k`` [rad/s²], held over the sample.
    A, B, L : ndarray
        From :func:`discretize` and :func:`observer_gain`.

    Returns
    -------
    tuple of float
        The estimate at sample k + 1.
    """
    innovation = y - x1
    return (A[0, 0] * x1 + A[0, 1] * x2 + B[0] * drive + L[0] * innovation,
            A[1, 0] * x1 + A[1, 1] * x2 + B[1] * drive + L[1] * innovation)


class ObserverController(LinearizingController):
    """Exact linearization on the velocity of a discrete Luenberger observer.

    Parameters
    ----------
    model : NominalModel
        The nominal model of both the observer and the control law.
    gains : sequence of float
        ``(k_{m+1}, …, k_0)`` in physical time, as for the GPI controller.
    options : ControllerOptions
        Sample period, torque limits and delay.
    speed : float
        How many times faster than the controller's velocity/position poles the
        observer poles are.
    initial_velocity : float
        The observer's initial velocity estimate [rad/s]; its initial angle is the
        first measurement.
    """

    scenario_options = {
        "observer_speed": ScenarioOption(
            5.0, "observer poles this many times faster than the controller's",
            "× controller poles", positive=True, argument="speed"),
        "observer_initial_velocity": ScenarioOption(
            0.0, "the observer's initial velocity estimate", "rad/s",
            argument="initial_velocity"),
    }

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions,
                 speed: float = 5.0, initial_velocity: float = 0.0):
        h = options.sample_period
        self.A, self.B = discretize(model.c, h)
        poles = speed * np.roots([1.0, gains[0], gains[1]])
        self.L = observer_gain(self.A, np.exp(poles * h))
        self.initial_velocity = initial_velocity
        super().__init__(model, gains, options)

    def _reset(self) -> None:
        super()._reset()
        self._x1 = self._x2 = 0.0
        self._drive = 0.0

    def _velocity(self, y, velocity, a_y):
        if self.steps:
            self._x1, self._x2 = observer_step(self._x1, self._x2, self._y_previous,
                                               self._drive + self._b * self.applied,
                                               self.A, self.B, self.L)
        else:
            self._x1, self._x2 = y, self.initial_velocity
        self._drive = a_y
        return self._x2
