"""The design table of a report: every controller's design, from one of its runs' scenario.

:func:`design_table` builds each controller of a sweep once (per design key's value) and
gives its gains, tracking poles and observer poles; :func:`format_poles` writes poles as
text.

Imports: control (a run's controller, for its observer's poles), report.data.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from gpi_cosim.control import Controller
from gpi_cosim.report.data import CONTROLLER_KEYS, Store, plain

#: The swept keys that do not change a controller's design (its label's, and h: the
#: design table lists a controller's sample periods in one row).
_NOT_DESIGN = (*CONTROLLER_KEYS, "controller.sample_period")


@dataclass(frozen=True)
class Design:
    """One controller's design, as one of its runs built it.

    Attributes
    ----------
    controller : str
        The report's label (``gpi m=1``).
    kind : str
    integrals : int
    sample_periods : tuple of float
        Every h [s] the controller ran at in the sweep (the design's gains do not
        depend on h).
    gains : tuple of float
        ``(k_{n+m−1}, …, k_0)`` in physical time.
    tracking_poles : ndarray of complex
        The roots of ``p(s) = s^(n+m) + k_{n+m−1} s^(n+m−1) + … + k_0`` [rad/s].
    observer_poles : ndarray of complex or None
        The observer's error poles [rad/s] (None for a controller without one): the
        eigenvalues z of the built controller's ``A − L C`` at the run's h, as
        ``s = ln(z) / h``.
    observer_bandwidth : float or None
        The GPI observer's ``observer_bandwidth`` [rad/s] (all its poles at −it).
    torque_limits : tuple of float
        ``(low, high)`` in the input's unit; ``(-inf, inf)`` for none.
    """

    controller: str
    kind: str
    integrals: int
    sample_periods: tuple[float, ...]
    gains: tuple[float, ...]
    tracking_poles: np.ndarray
    observer_poles: np.ndarray | None
    observer_bandwidth: float | None
    torque_limits: tuple[float, float]


def observer_error_poles(controller: Controller) -> np.ndarray | None:
    """The continuous poles [rad/s] of a built controller's observer error, or None.

    Both observers correct their prediction by ``L (y − x̂_0)``, so their error obeys
    ``e_{k+1} = (A − L C) e_k`` with ``C = [1, 0, …]``; its eigenvalues z map to
    ``s = ln(z) / h``.
    """
    A, L = getattr(controller, "A", None), getattr(controller, "L", None)
    if A is None or L is None:
        return None
    C = np.eye(len(L))[:1]
    z = np.linalg.eigvals(np.asarray(A) - np.asarray(L, dtype=float)[:, None] @ C)
    return np.log(z.astype(complex)) / controller.sample_period


def design_table(store: Store) -> list[Design]:
    """Every controller's design: one per controller (and per value of any other swept
    controller key, a design key), built from the scenario of its first run.

    Raises
    ------
    Exception
        What loading the sweep's scenario or building a controller raised.
    """
    keys = [k for k in store.keys if k.startswith("controller.") and k not in _NOT_DESIGN]
    runs = store.runs
    label = runs["controller"]
    if keys:
        label = label + runs[keys].apply(
            lambda row: json.dumps([plain(v) for v in row], default=str), axis=1)
    designs = []
    for _, group in runs.groupby(label, sort=True):
        row = group.iloc[0]
        scenario = store.scenario_for(row)
        spec = scenario.controller
        controller = Controller.from_spec(spec)
        periods = (sorted({float(v) for v in group["controller.sample_period"]})
                   if "controller.sample_period" in group else [spec.sample_period])
        designs.append(Design(
            controller=str(row["controller"]), kind=spec.kind, integrals=spec.integrals,
            sample_periods=tuple(periods), gains=tuple(spec.gains),
            tracking_poles=np.roots([1.0, *spec.gains]),
            observer_poles=observer_error_poles(controller),
            observer_bandwidth=getattr(controller, "observer_bandwidth", None),
            torque_limits=tuple(spec.torque_limits)))
    return designs


def format_poles(roots) -> str:
    """Poles as text: conjugate pairs as ``a ± bj``, repeated ones (equal to 0.1 %, as a
    computed multiple eigenvalue is) once with their multiplicity, e.g. ``−49.5 (×3)``."""
    groups: list[list[complex]] = []  # each pole as a + |b|j: a pair's two poles together
    for r in sorted(np.asarray(roots, dtype=complex), key=lambda r: (-r.real, abs(r.imag))):
        r = complex(r.real, abs(r.imag))
        for group in groups:
            if abs(group[0] - r) <= 1e-3 * max(abs(r), 1e-12):
                group.append(r)
                break
        else:
            groups.append([r])
    parts = []
    for group in groups:
        mean = complex(np.mean(group))
        if mean.imag > 1e-3 * abs(mean):
            text, count = f"{mean.real:.4g} ± {mean.imag:.4g}j", len(group) // 2
        else:  # a real pole, computed with a tiny imaginary part or none
            text, count = f"{abs(mean) * np.sign(mean.real):.4g}", len(group)
        parts.append(text + (f" (×{count})" if count > 1 else ""))
    return ", ".join(parts).replace("-", "−")
