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

import cmath
import math
from collections.abc import Sequence

import numpy as np

from gpi_cosim.control.base import ControllerOptions, ScenarioOption
from gpi_cosim.control.linearizing import LinearizingController, _as_list
from gpi_cosim.control.structural import Chain, derivatives, state_from
from gpi_cosim.errors import ScenarioError
from gpi_cosim.models import NominalModel


def chain_matrix(order: int, h: float) -> np.ndarray:
    """Φ = exp(N h) of the n-state chain: ``Φ_ij = h^(j−i)/(j−i)!`` for j ≥ i."""
    return np.array([[h ** (j - i) / math.factorial(j - i) if j >= i else 0.0
                      for j in range(order)] for i in range(order)])


def observer_gain(A: np.ndarray, poles: Sequence[complex], h: float) -> list[float]:
    """Gain L placing the eigenvalues of ``A − L C``, ``C = [1, 0, …]``, at ``exp(p h)``.

    Ackermann's formula ``L = χ(A) O⁻¹ e_n``, O the observability matrix of (A, C) and χ
    the polynomial whose roots are ``exp(p h)``. Computed in plain floats (the same bits on
    every machine, which no LAPACK promises; the exported controller compiles them in as
    literals): χ(A) by Horner, O⁻¹ e_n by Gaussian elimination with partial pivoting.

    Parameters
    ----------
    A : (n, n) ndarray
        Discrete state matrix.
    poles : n complex
        Continuous observer poles p [rad/s] (real or in conjugate pairs).
    h : float
        Sample period [s].

    Returns
    -------
    list of float
        The observer gain.
    """
    n, a = len(poles), [[float(v) for v in row] for row in A]
    poly = [complex(1.0)]
    for p in poles:
        z = cmath.exp(complex(p) * h)
        poly.append(0j)
        for j in range(len(poly) - 1, 0, -1):
            poly[j] = poly[j] - z * poly[j - 1]
    chi = [[0.0] * n for _ in range(n)]
    for coefficient in poly:
        chi = [[sum_products(chi[i], [a[k][j] for k in range(n)]) +
                (coefficient.real if i == j else 0.0) for j in range(n)] for i in range(n)]
    power = [[1.0 if j == 0 else 0.0 for j in range(n)]]
    for _ in range(n - 1):
        power.append([sum_products(power[-1], [a[i][j] for i in range(n)]) for j in range(n)])
    return [sum_products(row, _solve(power, n)) for row in chi]


def sum_products(left: Sequence[float], right: Sequence[float]) -> float:
    """``Σ left[k] right[k]``, summed from 0.0 in order (the C's loop)."""
    total = 0.0
    for x, y in zip(left, right, strict=True):
        total += x * y
    return total


def _solve(rows: list[list[float]], n: int) -> list[float]:
    """x with ``rows x = e_n``: elimination with partial pivoting, then back-substitution."""
    m = [[*row, 1.0 if k == n - 1 else 0.0] for k, row in enumerate(rows)]
    for k in range(n):
        pivot = k
        for i in range(k + 1, n):
            if abs(m[i][k]) > abs(m[pivot][k]):
                pivot = i
        m[k], m[pivot] = m[pivot], m[k]
        for i in range(k + 1, n):
            factor = m[i][k] / m[k][k]
            for j in range(k, n + 1):
                m[i][j] -= factor * m[k][j]
    x = [0.0] * n
    for k in range(n - 1, -1, -1):
        total = m[k][n]
        for j in range(k + 1, n):
            total -= m[k][j] * x[j]
        x[k] = total / m[k][k]
    return x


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

    @classmethod
    def gain_checks(cls, order: int, bandwidth: float | None) -> tuple:
        """Without a design bandwidth, the leading ``order`` gains must be Hurwitz
        (:func:`observer_poles`, no margin)."""
        return () if bandwidth else ((order, 0.0),)

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions,
                 speed: float = 5.0, initial_velocity: float = 0.0):
        super().__init__(model, gains, options)
        h = options.sample_period
        self.A = chain_matrix(self.order, h)
        poles = np.full(self.order, -speed * options.bandwidth) if options.bandwidth else \
            observer_poles(self.gains, self.order, speed)
        #: The continuous observer poles [rad/s].
        self.observer_poles = tuple(complex(p) for p in poles)
        self.L = observer_gain(self.A, self.observer_poles, h)
        self.constants = tuple(self.L)
        self.chain = Chain(self.order, h, observer_rule(self.order), first=0)
        self.initial_velocity = initial_velocity

    #: Sample 0 starts the observer, sample 1 has no sample before the last one.
    phases = 3

    def estimator_layout(self) -> list[tuple[str, int]]:
        """The observer's chain ``zeta`` and the forcing at the last two samples."""
        n = self.order
        return [("zeta", n), ("phi_before", n), ("phi_older", n)]

    def derivative_estimates(self, memory, inputs, phase):
        jets, phi = inputs.jets, [jet[0] for jet in inputs.jets]
        if phase:
            zeta = _as_list(memory.zeta)
            innovation = memory.y_previous - zeta[0]
            zeta = self.chain.step(zeta, _as_list(memory.phi_before), phi,
                                   inputs.b * memory.applied,
                                   _as_list(memory.phi_older) if phase >= 2 else None)
            zeta = [z + gain * innovation for z, gain in
                    zip(zeta, inputs.constants, strict=True)]
            memory.phi_older = memory.phi_before
        else:
            start = [self.initial_velocity] + [0.0] * (self.order - 2)
            zeta = state_from(inputs.y, start[:self.order - 1], jets)
        memory.zeta, memory.phi_before = zeta, phi
        return derivatives(zeta, jets)
