"""Observer-based exact linearization: the paper's alternative to GPI, of any order n.

A Luenberger observer of the chain of :mod:`gpi_cosim.control.structural`, the
nominal model ``y^(n) = Σ_k D^k φ_k(y) + b u`` in observer canonical form. The chain's
nonlinear terms are functions of the measured angle (a nonlinear output injection), so
the observer's error obeys linear dynamics. Discretized at the sample period with the
input held over each sample, it is

    ζ̂_{k+1} = Φ ζ̂_k + Γ(φ(y), b u_k) + L (y_k − ζ̂_0,k),

``Φ = exp(N h)`` for the shift matrix N (``Φ_ij = h^(j−i)/(j−i)!``) and Γ the inputs'
exact integrals over the sample (:class:`~gpi_cosim.control.structural.Chain`): the
functions of y held at y_k for n ≤ 2 (the observer of gpi-cosim 0.2), through their last
three samples above (:func:`~gpi_cosim.control.gpi.default_rule`'s reason: the model's
large coefficients multiply every integration error). ``L`` places the eigenvalues of
``Φ − L C`` at ``exp(p h)``, where the continuous observer poles ``p`` are ``speed``
times the roots of ``s^n + k_{n+m−1} s^(n−1) + … + k_m`` (the controller's gains on
``ŷ^(n−1), …, e``; for n = 2 its velocity and position gains). The control law is the
exact linearization on the observer's derivatives, with the same gains and integral
action as the GPI controller it is compared with. For n = 2 without friction the chain
is (angle, velocity) and this is the observer of gpi-cosim 0.2.

Imports: models, errors, control.base, control.linearizing, control.structural.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gpi_cosim.control.base import ControllerOptions, ScenarioOption
from gpi_cosim.control.linearizing import LinearizingController
from gpi_cosim.control.structural import Chain, state_from
from gpi_cosim.errors import ScenarioError
from gpi_cosim.models import NominalModel


def chain_matrix(order: int, h: float) -> np.ndarray:
    """Φ = exp(N h) of the n-state chain: ``Φ_ij = h^(j−i)/(j−i)!`` for j ≥ i."""
    return np.array([[h ** (j - i) / math.factorial(j - i) if j >= i else 0.0
                      for j in range(order)] for i in range(order)])


def observer_gain(A: np.ndarray, poles_z: Sequence[complex]) -> np.ndarray:
    """Gain L placing the eigenvalues of ``A − L C``, ``C = [1, 0, …]``, at ``poles_z``.

    Ackermann's formula ``L = χ(A) O⁻¹ e_n``, O the observability matrix of (A, C).

    Parameters
    ----------
    A : (n, n) ndarray
        Discrete state matrix.
    poles_z : n complex
        Desired discrete-time observer eigenvalues (real or in conjugate pairs).

    Returns
    -------
    (n,) ndarray
        The observer gain.
    """
    n = A.shape[0]
    char = np.poly(np.asarray(poles_z, dtype=complex)).real
    chi = sum(c * np.linalg.matrix_power(A, n - j) for j, c in enumerate(char))
    rows = [np.eye(n)[0]]
    for _ in range(n - 1):
        rows.append(rows[-1] @ A)
    unit = np.zeros(n)
    unit[-1] = 1.0
    return chi @ np.linalg.solve(np.array(rows), unit)


def observer_rule(order: int) -> str:
    """How the observer integrates the functions of y over a sample (see the module)."""
    return "hold" if order <= 2 else "quadratic"


def observer_poles(gains: Sequence[float], order: int, speed: float) -> np.ndarray:
    """``speed`` times the roots of ``s^n + k_{n+m−1} s^(n−1) + … + k_m`` [rad/s].

    Raises
    ------
    ScenarioError
        If that polynomial is not Hurwitz (possible for n ≥ 3: its coefficients are
        the leading part of p(s), not a design of their own).
    """
    roots = np.roots([1.0, *gains[:order]])
    if not np.all(roots.real < 0):
        shown = ", ".join(f"{r.real:.4g}{r.imag:+.4g}j" for r in roots)
        raise ScenarioError(
            f"controller.kind: the observer's poles are observer_speed times the roots of "
            f"s^{order} + k_{len(gains) - 1} s^{order - 1} + … + k_{len(gains) - order}, the "
            f"leading part of p(s); here those roots ({shown}) are not all stable: choose "
            "a design whose leading part is Hurwitz (a larger beta or chi)")
    return speed * roots


class ObserverController(LinearizingController):
    """Exact linearization on the derivatives of a discrete Luenberger observer.

    Parameters
    ----------
    model : NominalModel
        The nominal model of both the observer and the control law.
    gains : sequence of float
        ``(k_{n+m−1}, …, k_0)`` in physical time, as for the GPI controller.
    options : ControllerOptions
        Sample period, input limits and delay.
    speed : float
        How many times faster than the controller's leading poles the observer poles
        are.
    initial_velocity : float
        The observer's initial velocity estimate [rad/s]; its initial angle is the
        first measurement and its higher derivatives start at zero.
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
        super().__init__(model, gains, options)
        h = options.sample_period
        self.A = chain_matrix(self.order, h)
        poles = np.full(self.order, -speed * options.bandwidth) if options.bandwidth else \
            observer_poles(self.gains, self.order, speed)
        #: The continuous observer poles [rad/s].
        self.observer_poles = tuple(complex(p) for p in poles)
        self.L = [float(v) for v in observer_gain(self.A, np.exp(poles * h))]
        self.chain = Chain(self.order, h, observer_rule(self.order), first=0)
        self.initial_velocity = initial_velocity

    def _reset(self) -> None:
        super()._reset()
        self._zeta: list[float] = []
        self._before = self._older = None

    def _rates(self, y, measured, jets):
        if self.steps:
            innovation = self._y_previous - self._zeta[0]
            zeta = self.chain.advance(self._zeta, self._before, jets, self._b * self.applied,
                                      self._older)
            self._zeta = [z + gain * innovation for z, gain in zip(zeta, self.L, strict=True)]
            self._older = self._before
        else:
            start = [self.initial_velocity] + [0.0] * (self.order - 2)
            self._zeta = state_from(y, start[:self.order - 1], jets)
        self._before = jets
        return self.chain.rates(self._zeta, jets)
