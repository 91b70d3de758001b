"""Structural estimates of order n: the chain of integrators that GPI and the observer share.

A nominal model of order n (:mod:`gpi_cosim.models.base`) is
``y^(n) = Σ_{k<n} D^k φ_k(y) + b u``, ``D = d/dt``. In the observer canonical form,
with ``ζ_0 = y``,

    ζ_i' = ζ_{i+1} + φ_{n−1−i}(y)   (i < n − 1),     ζ_{n−1}' = φ_0(y) + b u,

and the derivatives of y follow from the chain as

    y^(i) = ζ_i + Σ_{r=1}^{i} D^{i−r} φ_{n−r}(y)                  (i = 1 … n − 1),

each ``D^l φ(y(t))`` by Faà di Bruno from φ's y-derivatives and the lower derivatives
of y (:func:`time_derivative`). The chain's input is known: the applied input ``u`` and
functions of the measured ``y``. So the chain integrated from its value at rest is
GPI's structural estimate (paper 2.11 for n = 2: ``ŷ' = ∫(a(y) + b u) − c (y − y(0))``),
wrong only by a polynomial in t when the initial conditions are not those of rest;
with an output injection it is an observer whose error obeys linear dynamics.

Sampled, the chain advances over one sample by its exact solution for inputs that are
polynomials on the sample (:class:`Chain`): the held input exactly (it is piecewise
constant), and each φ_k(y) by its ``rule``:

- ``"trapezoid"``: the linear interpolant of its samples at both ends of the sample;
  for n = 2 this is the trapezoid rule;
- ``"quadratic"``: the quadratic through its last three samples (the first sample of a
  run takes the linear one); for the first integral, the Adams–Moulton rule
  ``h (5 φ_k+1 + 8 φ_k − φ_k−1) / 12``;
- ``"hold"``: held at its value at the start of the sample, as the input is;
- ``"euler"``: every integrator of the chain by forward Euler, the input too.

Forward Euler is the weak choice at high order: the chain's integrators feed each other,
and large coefficients (a stiff joint's K/J) multiply every local error.

Every function here is plain arithmetic on its arguments, so the controllers trace it
into their generated Python and C (:mod:`gpi_cosim.codegen`); sums are left folds from
0.0 (:func:`~gpi_cosim.codegen.expr.total`), as a C loop adds, never the built-in ``sum``.

Imports: codegen.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from gpi_cosim.codegen import total

#: The sampled integration rules of the chain.
RULES = ("trapezoid", "quadratic", "hold", "euler")

#: A model's ``terms(y)``: for each k, ``(φ_k(y), φ_k'(y), …, φ_k^(k)(y))``.
Jets = Sequence[Sequence[float]]


def interpolant_weights(q: int, rule: str) -> tuple[float, float, float]:
    """Weights of ``(φ_k−1, φ_k, φ_k+1)`` in the q-fold integral over one sample, in units of
    ``h^q/q!``, of the rule's interpolant of φ.

    The q-fold integral of f over [0, h] from zero is ``∫_0^h (h − s)^(q−1)/(q−1)! f(s) ds``.

    Examples
    --------
    >>> [round(w * 12, 12) for w in interpolant_weights(1, "quadratic")]
    [-1.0, 8.0, 5.0]
    """
    if rule == "trapezoid":
        return 0.0, q / (q + 1), 1 / (q + 1)
    if rule != "quadratic":
        return 0.0, 1.0, 0.0
    # ∫_0^1 (1−x)^(q−1) x^j dx = (q−1)! j! / (q+j)!, so in units of 1/q!:
    moment = [math.factorial(q) * math.factorial(j) / math.factorial(q + j) for j in range(3)]
    # Lagrange basis on x = −1, 0, 1: x(x−1)/2, 1 − x², x(x+1)/2
    return ((moment[2] - moment[1]) / 2, moment[0] - moment[2], (moment[2] + moment[1]) / 2)


def time_derivative(jet: Sequence[float], rates: Sequence[float], order: int) -> float:
    """``D^order φ(y(t))`` by Faà di Bruno.

    Parameters
    ----------
    jet : sequence of float
        ``(φ(y), φ'(y), …)``, at least ``order + 1`` entries (y-derivatives).
    rates : sequence of float
        ``(y', y'', …)``, at least ``order`` entries [rad/s, rad/s², …].
    order : int
        l ≥ 0.

    Returns
    -------
    float
        ``Σ_{r=1}^{l} φ^(r)(y) B_{l,r}(y', …, y^(l−r+1))``, B the partial Bell polynomials;
        ``φ(y)`` for l = 0.

    Examples
    --------
    >>> time_derivative((0.0, 2.0, 3.0), (5.0, 7.0), 2)   # φ'' y'² + φ' y''
    89.0
    """
    if order == 0:
        return jet[0]
    if order == 1:
        return jet[1] * rates[0]
    bell = [[1.0]]  # bell[a][r] = B_{a,r}
    for a in range(1, order + 1):
        row = [0.0] * (a + 1)
        for r in range(1, a + 1):
            row[r] = total((math.comb(a - 1, i - 1) * rates[i - 1] * bell[a - i][r - 1]
                            for i in range(1, a - r + 2)), start=0.0)
        bell.append(row)
    return total((jet[r] * bell[order][r] for r in range(1, order + 1)), start=0.0)


def derivatives(zeta: Sequence[float], jets: Sequence[Sequence[float]]) -> list[float]:
    """``(y', …, y^(n−1))`` from the chain: ``y^(i) = ζ_i + Σ_r D^{i−r} φ_{n−r}(y)``.

    Parameters
    ----------
    zeta : sequence of float
        ``(ζ_0, …, ζ_{n−1})``; ζ_0 is not used (y is measured).
    jets : sequence of sequence of float
        The model's ``terms(y)``: for each k, ``(φ_k(y), …, φ_k^(k)(y))``.
    """
    n = len(jets)
    rates: list[float] = []
    for i in range(1, n):
        value = zeta[i] + jets[n - i][0]  # r = i: D^0 φ_{n−i}, the value
        for r in range(1, i):
            value += time_derivative(jets[n - r], rates, i - r)
        rates.append(value)
    return rates


def rest_state(y: float, jets: Sequence[Sequence[float]]) -> list[float]:
    """The chain at rest at angle y: ``ζ_0 = y``, ``ζ_i = −φ_{n−i}(y)`` (all y^(i) = 0)."""
    n = len(jets)
    return [y] + [-jets[n - i][0] for i in range(1, n)]


def state_from(y: float, rates: Sequence[float], jets: Sequence[Sequence[float]]) -> list[float]:
    """The chain whose derivatives are ``rates = (y', …, y^(n−1))`` at angle y."""
    n = len(jets)
    zeta = [y]
    for i in range(1, n):
        zeta.append(rates[i - 1] - total((time_derivative(jets[n - r], rates, i - r)
                                          for r in range(1, i + 1)), start=0.0))
    return zeta


class Chain:
    """The chain of :mod:`this module <gpi_cosim.control.structural>` advanced over samples.

    Parameters
    ----------
    order : int
        n ≥ 1.
    sample_period : float
        h [s].
    rule : {"trapezoid", "quadratic", "hold", "euler"}
        How the functions of y are integrated over a sample (the input is held).
    first : int
        The first state advanced: 1 when ζ_0 = y is measured and not needed (GPI),
        0 for an observer.
    """

    def __init__(self, order: int, sample_period: float, rule: str = "trapezoid",
                 first: int = 1):
        if rule not in RULES:
            raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
        self.order, self.rule, self.first, self.h = order, rule, first, sample_period
        #: ``h^q / q!`` for q = 0 … n, the weights of the held input and of ζ_{i+q}.
        self.powers = [sample_period**q / math.factorial(q) for q in range(order + 1)]

    def step(self, zeta: Sequence, before: Sequence, after: Sequence, b_input,
             older: Sequence | None = None) -> list:
        """The chain one sample later, from the forcing values ``f_k`` (not jets).

        State i advances over h by its exact solution for polynomial inputs:
        ``ζ_i + Σ_{r≥1} h^r/r! ζ_{i+r} + Σ_r h^(r+1)/(r+1)! (interpolant of f_{n−1−i−r})
        + h^(n−i)/(n−i)! b u``; forward Euler is ``ζ_i + h (f_{n−1−i} + ζ_{i+1})``.

        Parameters
        ----------
        zeta : sequence
            ``(ζ_0, …, ζ_{n−1})`` at the start of the sample.
        before, after : sequence
            ``(f_0, …, f_{n−1})`` at the start and the end of the sample; state i is
            driven by ``f_{n−1−i}`` (for a model, ``f_k = φ_k(y)``).
        b_input : float
            b times the input held over the sample [rad/s^n].
        older : sequence, optional
            The forcing one sample before ``before`` (quadratic rule); None at the first
            sample, where the quadratic rule takes the linear one.
        """
        rule = self.rule
        if older is None:
            older, rule = before, ("trapezoid" if rule == "quadratic" else rule)
        n, out = self.order, []
        for i in range(n):
            if i < self.first:
                out.append(zeta[i])
            elif rule == "euler":
                drive = zeta[i + 1] if i < n - 1 else b_input
                out.append(zeta[i] + self.h * (before[n - 1 - i] + drive))
            else:
                out.append(self._exact_row(i, rule, zeta, (older, before, after), b_input))
        return out

    def _exact_row(self, i: int, rule: str, zeta, forcing, b_input):
        n, row, last = self.order, zeta[i], self.order - 1 - i
        for r in range(last + 1):
            if r:
                row = row + self.powers[r] * zeta[i + r]
            weights = interpolant_weights(r + 1, rule)
            driven = total(w * f[n - 1 - i - r] for w, f in zip(weights, forcing, strict=True)
                           if w)
            row = row + self.powers[r + 1] * (b_input + driven if r == last else driven)
        return row

    def advance(self, zeta: list[float], before: Jets, after: Jets, b_input: float,
                older: Jets | None = None) -> list[float]:
        """:meth:`step` from the model's ``terms(y)`` (``f_k = φ_k(y) = jets[k][0]``).

        Parameters
        ----------
        zeta : list of float
            ``(ζ_0, …, ζ_{n−1})`` at the start of the sample.
        before, after : sequence of sequence of float
            The model's ``terms(y)`` at the start and the end of the sample.
        b_input : float
            b times the input held over the sample [rad/s^n].
        older : sequence of sequence of float, optional
            ``terms(y)`` one sample before ``before``; None at the first sample.

        Returns
        -------
        list of float
            The chain at the end of the sample (states below ``first`` unchanged).
        """
        values = [jet[0] for jet in before], [jet[0] for jet in after]
        return self.step(zeta, *values, b_input,
                         None if older is None else [jet[0] for jet in older])

    def rates(self, zeta: Sequence[float], jets: Jets) -> list[float]:
        """:func:`derivatives` of the chain."""
        return derivatives(zeta, jets)
