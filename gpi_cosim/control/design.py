"""Gain design: the closed-loop characteristic polynomial and its Hurwitz check.

A GPI loop on a plant of order n with ``m`` iterated error integrals has the error
dynamics

    e^(n+m) + k_{n+m−1} e^(n+m−1) + … + k_1 e' + k_0 e = 0,

so its gains are the coefficients of ``p(s) = s^(n+m) + k_{n+m−1} s^(n+m−1) + … + k_0``.
For the paper's n = 2, ``m = 1`` is its law (k2, k1, k0) and ``m = 0`` the law without
integral action (2.9). Gains are stored highest power first, ``(k_{n+m−1}, …, k_0)``, in
physical time [1/s, 1/s², …]. The damped design ``(χ, ωn, β)`` is the quadratic factor
times ``(s + β)^(n+m−2)``: exactly the paper's polynomial for n = 2.

The Hurwitz test has a margin: every root must lie left of the imaginary axis by more
than :data:`HURWITZ_TOLERANCE` times the largest root's modulus, ``max Re(root) <
-1e-6 · max|root|``. Roots on the axis (``(s+3)(s² + 1)``) would otherwise pass or fail
as rounding decides, and scaling to physical time rounds differently; the margin is
relative, so it is the same in normalized and physical time. It refuses only designs
with a damping ratio below about 1e-6, which no loop could use anyway.

Imports: errors.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gpi_cosim.errors import ScenarioError

#: Relative margin of the Hurwitz test [-]: each root's real part must be below
#: ``-HURWITZ_TOLERANCE · max|root|``. Far above the rounding of the roots (~1e-15 for
#: simple roots), far below any usable damping.
HURWITZ_TOLERANCE = 1e-6


def damped_coefficients(chi, wn, beta, integrals: int = 1, order: int = 2) -> np.ndarray:
    """Coefficients of ``(s² + 2 χ ωn s + ωn²)(s + β)^(n+m−2)``, one row per design.

    Each design's arithmetic is elementwise products and sums in a fixed order, so a
    batch of designs gives the same bits, row by row, as each design alone
    (:func:`damped_design`).

    Parameters
    ----------
    chi, wn, beta : float or array_like
        Damping ratio χ [-], natural frequency ωn and real pole β [rad per time unit];
        arrays broadcast together (N designs).
    integrals, order : int
        m and n, as for :func:`damped_design`.

    Returns
    -------
    numpy.ndarray
        Shape ``(..., max(n + m, 2))``: ``(k_{n+m−1}, …, k_0)`` of each design.
    """
    if all(type(v) is float for v in (chi, wn, beta)):  # one design: Python floats are
        return np.array(_damped(1.0, chi, wn, beta, order + integrals))  # doubles too
    chi, wn, beta = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (chi, wn, beta)))
    with np.errstate(over="ignore", invalid="ignore"):
        poly = _damped(np.ones_like(wn), chi, wn, beta, order + integrals)
    return np.stack(poly, axis=-1)


def _damped(one, chi, wn, beta, degree: int) -> list:
    """``(k_{d−1}, …, k_0)`` of :func:`damped_coefficients`, on floats or arrays alike: the
    same operations in the same order, so the same bits (a float's product overflows to
    inf as an array's does, with no error)."""
    poly = [one, 2 * chi * wn, wn * wn]
    for _ in range(degree - 2):  # times (s + β): c_i += β c_(i−1)
        poly = [poly[0]] + [poly[i] + beta * poly[i - 1] for i in range(1, len(poly))] + \
            [beta * poly[-1]]
    return poly[1:]


def damped_design(chi: float, wn: float, beta: float, integrals: int = 1,
                  order: int = 2) -> tuple[float, ...]:
    """Coefficients of ``(s² + 2 χ ωn s + ωn²)(s + β)^(n+m−2)``.

    Parameters
    ----------
    chi : float
        Damping ratio χ of the dominant pair [-].
    wn : float
        Natural frequency ωn of the dominant pair [rad per time unit].
    beta : float
        The real pole's distance β, repeated n + m − 2 times [rad per time unit].
    integrals : int
        Number m of iterated error integrals (0, 1, 2, …).
    order : int
        The plant's order n (2 for the paper's plants).

    Returns
    -------
    tuple of float
        ``(k_{n+m−1}, …, k_0)``, in the time unit of ``wn`` and ``beta`` (inf or nan
        where they overflow).

    Examples
    --------
    >>> [round(k, 6) for k in damped_design(0.85, 2.0, 2.0)]
    [5.4, 10.8, 8.0]
    """
    return tuple(float(k) for k in damped_coefficients(chi, wn, beta, integrals, order))


def repeated_pole_coefficients(bandwidth, degree: int) -> np.ndarray:
    """Coefficients of ``(s + bandwidth)^degree``, one row per bandwidth, computed as
    :func:`damped_coefficients` is (the same bits for a batch as for one).

    Parameters
    ----------
    bandwidth : float or array_like
        The repeated pole's distance [rad per time unit], N values.
    degree : int
        The polynomial's degree (>= 1).

    Returns
    -------
    numpy.ndarray
        Shape ``(..., degree)``.
    """
    bandwidth = np.asarray(bandwidth, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        poly = [np.ones_like(bandwidth)]
        for _ in range(degree):
            poly = [poly[0]] + [poly[i] + bandwidth * poly[i - 1] for i in range(1, len(poly))] \
                + [bandwidth * poly[-1]]
    return np.stack(poly[1:], axis=-1)


def poles_design(poles: Sequence[complex]) -> tuple[float, ...]:
    """Coefficients of the monic polynomial with the given roots.

    Parameters
    ----------
    poles : sequence of complex
        Closed-loop poles; complex ones must come in conjugate pairs.

    Returns
    -------
    tuple of float
        ``(k_{n-1}, …, k_0)`` for ``n = len(poles)``.

    Raises
    ------
    ValueError
        If the poles do not give real coefficients.
    """
    poly = np.poly(np.asarray(poles, dtype=complex))
    if np.max(np.abs(poly.imag)) > 1e-9 * np.max(np.abs(poly)):
        raise ValueError("complex poles must come in conjugate pairs")
    return tuple(float(k) for k in poly.real[1:])


def to_physical_time(gains: Sequence[float], natural_frequency: float) -> tuple[float, ...]:
    """Scale gains designed in normalized time τ = ω0 t to physical time.

    The coefficient of ``s^(n-j)`` scales by ``ω0^j``: ``k2 ω0``, ``k1 ω0²``, ``k0 ω0³``.

    Parameters
    ----------
    gains : sequence of float
        ``(k_{n-1}, …, k_0)`` in normalized time.
    natural_frequency : float
        ω0 [rad/s].
    """
    return tuple(k * natural_frequency ** (j + 1) for j, k in enumerate(gains))


def in_both_times(coefficients, time: str, natural_frequency: float) -> dict:
    """A design's coefficients in its own time and in the other one.

    Parameters
    ----------
    coefficients : array_like
        Shape ``(..., d)``: ``(k_{d−1}, …, k_0)`` in ``time``, one row per design.
    time : str
        ``"normalized"`` (τ = ω0 t) or ``"physical"``.
    natural_frequency : float
        ω0 [rad/s] of the nominal model.

    Returns
    -------
    dict of str to numpy.ndarray
        ``{time: coefficients, other time: scaled}``, the design's own time first; the
        coefficient of ``s^(d−j)`` scales by ``ω0^(±j)`` as :func:`to_physical_time`
        does, with the same factors for every row (so the same bits as one design alone).

    Raises
    ------
    OverflowError
        If a factor ``ω0^(±j)`` overflows.
    """
    coefficients = np.asarray(coefficients, dtype=float)
    base = natural_frequency ** (1 if time == "normalized" else -1)
    factors = np.array([base ** (j + 1) for j in range(coefficients.shape[-1])])
    with np.errstate(over="ignore", invalid="ignore"):
        other = coefficients * factors
    return {time: coefficients, "physical" if time == "normalized" else "normalized": other}


def hurwitz_roots(gains: Sequence[float],
                  tolerance: float = HURWITZ_TOLERANCE) -> np.ndarray | None:
    """The roots of ``p(s)`` when it is not Hurwitz with the margin, else ``None``.

    Parameters
    ----------
    gains : sequence of float
        ``(k_{n-1}, …, k_0)``.
    tolerance : float
        Relative margin [-]: ``p`` is Hurwitz when ``max Re(root) < -tolerance ·
        max|root|``.

    Examples
    --------
    >>> hurwitz_roots((6.0, 11.0, 6.0)) is None               # (s+1)(s+2)(s+3)
    True
    >>> hurwitz_roots((3.0, 1.0, 3.0)) is None                 # (s+3)(s²+1)
    False
    """
    roots = np.roots(np.concatenate(([1.0], np.asarray(gains, dtype=float))))
    margin = tolerance * float(np.max(np.abs(roots))) if roots.size else 0.0
    return None if np.all(roots.real < -margin) else roots


def hurwitz_refusals(coefficients, tolerance: float = HURWITZ_TOLERANCE,
                     chunk: int = 1 << 15) -> np.ndarray:
    """Which of N polynomials :func:`hurwitz_roots` refuses, by stacked eigenvalue calls.

    Row i is refused exactly when ``hurwitz_roots(coefficients[i], tolerance)`` is not
    None: the roots are the eigenvalues of the same companion matrix that
    :func:`numpy.roots` builds, from one :func:`numpy.linalg.eigvals` call per
    ``chunk`` rows (memory bounded by ``chunk``·d²), and compared the same way. A
    polynomial with a zero constant term has the root 0 (which numpy.roots splits off),
    and is refused; a non-finite one is refused too (numpy.roots cannot take it).

    Parameters
    ----------
    coefficients : array_like
        Shape ``(N, d)``: ``(k_{d−1}, …, k_0)`` of each monic polynomial of degree d.
    tolerance : float
        Relative margin [-], as for :func:`hurwitz_roots`.
    chunk : int
        Rows per eigenvalue call.

    Returns
    -------
    numpy.ndarray of bool
        Shape ``(N,)``: True where the polynomial is not Hurwitz with the margin.

    Examples
    --------
    >>> hurwitz_refusals([(6.0, 11.0, 6.0), (3.0, 1.0, 3.0), (1.0, 0.0, 0.0)]).tolist()
    [False, True, True]
    """
    coefficients = np.asarray(coefficients, dtype=float)
    count, degree = coefficients.shape
    refused = ~np.all(np.isfinite(coefficients), axis=1) | (coefficients[:, -1] == 0)
    for start in range(0, count, chunk):
        rows = np.flatnonzero(~refused[start:start + chunk]) + start
        if not rows.size:
            continue
        companion = np.zeros((rows.size, degree, degree))
        companion[:, 0, :] = -coefficients[rows]
        companion[:, np.arange(1, degree), np.arange(degree - 1)] = 1.0
        roots = np.linalg.eigvals(companion)
        margin = tolerance * np.max(np.abs(roots), axis=1)
        refused[rows] = ~np.all(roots.real < -margin[:, None], axis=1)
    return refused


def format_polynomial(gains: Sequence[float]) -> str:
    """``p(s)`` as text, e.g. ``s^3 + 5.4 s^2 + 10.8 s + 8``."""
    n = len(gains)
    terms = [f"s^{n}"]
    for j, k in enumerate(gains):
        power = n - 1 - j
        s = "" if power == 0 else (" s" if power == 1 else f" s^{power}")
        terms.append(f"{'-' if k < 0 else '+'} {abs(k):.6g}{s}")
    return " ".join(terms)


def require_hurwitz(gains: Sequence[float], key: str = "controller.design",
                    time: str = "") -> None:
    """Raise :class:`ScenarioError` with the roots when ``p(s)`` is not Hurwitz with the
    margin :data:`HURWITZ_TOLERANCE`.

    Parameters
    ----------
    gains : sequence of float
        ``(k_{n-1}, …, k_0)``.
    key : str
        The scenario key the message names.
    time : str
        ``"normalized"`` or ``"physical"``: the time the gains are in, for the message.

    Raises
    ------
    ScenarioError
        Naming ``key``, the polynomial, its roots and the fix.
    """
    roots = hurwitz_roots(gains)
    if roots is not None:
        shown = ", ".join(f"{r.real:.4g}{r.imag:+.4g}j" for r in roots)
        where = f" in {time} time" if time else ""
        raise ScenarioError(
            f"p(s) = {format_polynomial(gains)}{where} is not Hurwitz (roots {shown}): "
            f"a root lies right of, on or within {HURWITZ_TOLERANCE:g}·max|root| of the "
            "imaginary axis", key=key, fix="choose gains or poles whose roots all have real "
            f"parts below -{HURWITZ_TOLERANCE:g}·max|root|")
