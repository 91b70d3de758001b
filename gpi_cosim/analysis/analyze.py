"""The analysis of one scenario's sampled loop: poles, margins and the largest stable h.

:func:`analyze_scenario` linearizes the scenario's plant at rest at the reference's
initial value and, when it differs, at its final one (the plant is nonlinear; the
controller's law is linearized there too), closes the sampled loop
(:mod:`gpi_cosim.analysis.sampled`) and reports, at each point, what
:class:`PointAnalysis` lists. The margins are those of ``L(z) = −K(z) P(z)``, the loop
broken at the plant input, from its exact frequency response
(:mod:`gpi_cosim.analysis.margins`). The largest stable sample period rebuilds the
controller at each h (its law depends on h) and the plant's hold: a geometric scan
from :data:`SCAN_START` [s] (or h/10) by the ratio :data:`SCAN_RATIO` brackets the first
h whose spectral radius reaches 1, then bisection narrows it to
:data:`PERIOD_TOLERANCE` relative.

Imports: errors, analysis.sampled, analysis.margins; analysis.linearize (the plant's
linearization) on first use.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from gpi_cosim.analysis.margins import margins
from gpi_cosim.analysis.sampled import (
    CONTROLLER_METHOD,
    SampledLoop,
    controller_at,
    linearize_controller,
    sampled_loop,
)
from gpi_cosim.errors import FmuError, ScenarioError

#: The first sample period of the scan [s] (or a tenth of the scenario's, if smaller),
#: and the scan's ratio between periods.
SCAN_START, SCAN_RATIO = 1e-4, 1.1
#: The scan's last period, in multiples of the scenario's (and at least 10 s).
SCAN_SPAN = 1000.0
#: The relative width of the bisection's final bracket on the largest stable h.
PERIOD_TOLERANCE = 1e-6


@dataclass(frozen=True)
class PointAnalysis:
    """The sampled loop at one operating point.

    Attributes
    ----------
    label : str
        ``"initial"`` or ``"final"`` (of the reference).
    y : float
        The output there, y = r [rad or m]; ``input`` the input holding the plant at rest there by
        the nominal model (its unit), ``−φ_0(y)/b``.
    plant_poles : list of complex
        The linearized plant's continuous poles [rad/s].
    poles : list of complex
        The closed-loop poles (z-plane), by decreasing modulus.
    spectral_radius : float
        Largest modulus, the equilibrium modes (poles at z = 1 that leave the plant at
        rest, :class:`~gpi_cosim.analysis.sampled.SampledLoop`) left out.
    stable : bool
    equilibrium_modes : int
    gain_margin : float
        The factor by which the loop gain may grow before instability (> 1; inf when no
        phase crossover allows it), at ``phase_crossover`` [rad/s].
    lower_gain_margin : float
        The factor it may shrink to (< 1; 0.0 when none): a loop around an unstable or
        integrating plant is unstable below it too, at ``lower_phase_crossover`` [rad/s].
    phase_margin : float
        [deg]: the smallest phase change, lag or lead, that puts L on −1 at one of its
        gain crossovers (``gain_crossover`` [rad/s]).
    delay_margin : float
        [s] (inf with no gain crossover); ``delay_margin_samples`` = delay_margin / h.
    largest_stable_period : float or None
        [s]; None when the loop is stable at every h of the scan (``scan_stop``).
    controller_states, removed_states : list of str
        The controller memory kept in the loop, and the slots nothing reads.
    saturated : bool
        The input at rest there is at a limit (the linearization then opens the loop).
    """

    label: str
    y: float
    input: float
    plant_poles: list
    poles: list
    spectral_radius: float
    stable: bool
    equilibrium_modes: int
    gain_margin: float
    phase_crossover: float
    lower_gain_margin: float
    lower_phase_crossover: float
    phase_margin: float
    gain_crossover: float
    delay_margin: float
    delay_margin_samples: float
    largest_stable_period: float | None
    scan_stop: float
    controller_states: list
    removed_states: list
    saturated: bool


@dataclass(frozen=True)
class Analysis:
    """The analysis of one scenario (one controller kind), at each operating point.

    Attributes
    ----------
    scenario, kind : str
        The scenario's file (or name) and the controller kind.
    sample_period : float
        h [s].
    delay : int
        The controller's computation delay [samples].
    torque_limits : tuple of float
        The input's limits (its unit); the linearization assumes them inactive.
    input, output, input_unit, output_unit : str
        The plant's loop variables and their SI units.
    plant_method, controller_method, model_method : str
        How the plant, the controller's law and the model's φ_k were differentiated.
    points : tuple of PointAnalysis
    loops : tuple of SampledLoop
        The loop at each point (for the figures; not in :meth:`to_dict`).
    """

    scenario: str
    kind: str
    sample_period: float
    delay: int
    torque_limits: tuple
    input: str
    output: str
    input_unit: str
    output_unit: str
    plant_method: str
    controller_method: str
    model_method: str
    points: tuple
    loops: tuple = field(default=(), repr=False, compare=False)

    def to_dict(self) -> dict:
        """Plain JSON types: complex numbers as ``[re, im]``, inf as ``"inf"``."""
        data = asdict(self)
        del data["loops"]
        return _plain(data)


def _plain(value):
    if isinstance(value, dict):
        return {key: _plain(v) for key, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, complex | np.complexfloating):
        return [float(value.real), float(value.imag)]
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else str(float(value))
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    return value


def operating_points(scenario) -> list[tuple[str, float]]:
    """``[("initial", y*(0)), ("final", y*_end)]``, one point when both are equal."""
    reference = scenario.reference
    initial = float(getattr(reference, "initial", 0.0))
    final = float(getattr(reference, "final", initial))
    points = [("initial", initial)]
    if final != initial:
        points.append(("final", final))
    return points


def loop_margins(loop: SampledLoop) -> dict:
    """The margins of the loop's ``L(z)`` (:func:`gpi_cosim.analysis.margins.margins`), and
    the delay margin in samples too."""
    found = asdict(margins(loop.open_loop, loop.sample_period))
    del found["gain_crossovers"]  # a point keeps the one that sets the phase margin
    return found | {"delay_margin_samples": found["delay_margin"] / loop.sample_period}


def spectral_radius_at(spec, plant, angle: float, input_value: float, h: float,
                       equilibrium: int | None = None) -> float:
    """The loop's spectral radius with the controller rebuilt at period h [s], without
    ``equilibrium`` modes (:func:`~gpi_cosim.analysis.sampled.sampled_loop`); inf when
    the controller cannot be built there (its observer gain undefined)."""
    try:
        law = linearize_controller(controller_at(spec, h), angle, input_value)
        return sampled_loop(plant.A, plant.B, plant.C, plant.D, law, h,
                            equilibrium).spectral_radius
    except (ArithmeticError, ValueError, np.linalg.LinAlgError, ScenarioError):
        return math.inf


def largest_stable_period(radius: Callable[[float], float], stop: float,
                          start: float = SCAN_START, ratio: float = SCAN_RATIO,
                          tolerance: float = PERIOD_TOLERANCE) -> float | None:
    """The first h where ``radius(h)`` reaches 1: scan, then bisect (see the module).

    Parameters
    ----------
    radius : callable
        ``radius(h) -> spectral radius`` for h [s].
    stop : float
        The scan's last period [s].
    start, ratio, tolerance : float
        The scan's first period [s] and ratio, the bisection's relative width.

    Returns
    -------
    float or None
        The largest stable h found [s] (the bracket's stable end); None if every period
        of the scan is stable. When the loop is unstable already at ``start``, ``0.0``.

    Examples
    --------
    >>> round(largest_stable_period(lambda h: h / 0.05, 1.0), 4)
    0.05
    """
    if not radius(start) < 1.0:
        return 0.0
    stable, h = start, start * ratio
    while h <= stop:
        if not radius(h) < 1.0:
            break
        stable, h = h, h * ratio
    else:
        return None
    unstable = h
    while unstable - stable > tolerance * stable:
        middle = 0.5 * (stable + unstable)
        if radius(middle) < 1.0:
            stable = middle
        else:
            unstable = middle
    return stable


def analyze_point(spec, plant, label: str, angle: float, scan: bool = True
                  ) -> tuple[PointAnalysis, SampledLoop, str]:
    """The loop at one operating point: ``(PointAnalysis, the loop, the model's method)``;
    without ``scan``, no largest stable period (None)."""
    h = spec.sample_period
    law = linearize_controller(controller_at(spec, h), angle)
    input_value = law.input
    loop = sampled_loop(plant.A, plant.B, plant.C, plant.D, law, h)
    stop = max(SCAN_SPAN * h, 10.0)
    limit = largest_stable_period(
        lambda period: spectral_radius_at(spec, plant, angle, input_value, period,
                                          loop.equilibrium_modes),
        stop, start=min(SCAN_START, h / 10)) if scan else None
    plant_poles = list(np.linalg.eigvals(np.atleast_2d(plant.A)).astype(complex))  # [re, im]
    point = PointAnalysis(
        label=label, y=angle, input=law.input, plant_poles=plant_poles,
        poles=list(loop.poles), spectral_radius=loop.spectral_radius, stable=loop.stable,
        equilibrium_modes=loop.equilibrium_modes, **loop_margins(loop),
        largest_stable_period=limit, scan_stop=stop,
        controller_states=list(law.states), removed_states=[name for name, _ in law.removed],
        saturated=law.saturated)
    return point, loop, law.model_method


#: The fix of a plant without Model Exchange, for this command.
MODEL_EXCHANGE_FIX = ("analyze linearizes the plant through its Model Exchange interface: "
                      "use an FMU that offers ME too (`gpi-cosim inspect` lists its "
                      "interfaces)")


#: The fix of a linearization that fails at an operating point, for this command.
OPERATING_POINT_FIX = ("analyze linearizes the plant at rest at the reference's initial "
                       "and final values: choose them where the plant is defined, or "
                       "change plant.parameters")


def _linearized(linearize: Callable, scenario, label: str, angle: float):
    """``linearize(scenario, angle)``, its errors in this command's terms: a plant without
    Model Exchange says what analyze needs (not the loop's ``plant.interface`` fix), and
    one whose derivatives fail there names the scenario key of the operating point."""
    try:
        return linearize(scenario, angle)
    except FmuError as error:
        causes = [error, error.__cause__]
        if any(getattr(c, "key", None) == "plant.interface" for c in causes):
            raise error.copy_with(fix=MODEL_EXCHANGE_FIX) from error
        if error.key is None:  # the operating point itself
            raise error.copy_with(fix=OPERATING_POINT_FIX).within(
                scenario.source, f"reference.{label}") from error
        raise


def _linearizer():
    from gpi_cosim.analysis.linearize import linearize_scenario

    return linearize_scenario


def analyze_scenario(scenario, linearize: Callable | None = None,
                     scan: bool = True) -> Analysis:
    """Analyze a loaded scenario's sampled loop at the reference's initial and final values.

    Parameters
    ----------
    scenario : Scenario
        From :func:`gpi_cosim.load_scenario`.
    linearize : callable, optional
        ``linearize(scenario, at) -> Linearization`` of the plant at rest with its output
        at ``at`` (:func:`gpi_cosim.analysis.linearize.linearize_scenario` by default):
        ``A, B, C, D`` in the loop's SI units, ``input``, ``output``, their units,
        ``operating_point`` (with the input's value) and ``method``.
    scan : bool
        Search the largest stable sample period (the slow part: the loop is rebuilt at
        about a hundred periods); False leaves it None.

    Returns
    -------
    Analysis

    Raises
    ------
    GpiCosimError
        From the plant's linearization (an FMU it cannot linearize) or the controller.
    """
    linearize = linearize or _linearizer()
    spec, points, loops, plant, model_method = scenario.controller, [], [], None, ""
    for label, angle in operating_points(scenario):
        plant = _linearized(linearize, scenario, label, angle)
        point, loop, model_method = analyze_point(spec, plant, label, angle, scan)
        points.append(point)
        loops.append(loop)
    return Analysis(
        scenario=str(scenario.source), kind=spec.kind, sample_period=spec.sample_period,
        delay=spec.delay, torque_limits=tuple(spec.torque_limits), input=plant.input,
        output=plant.output, input_unit=plant.input_unit, output_unit=plant.output_unit,
        plant_method=plant.method, controller_method=CONTROLLER_METHOD,
        model_method=model_method, points=tuple(points), loops=tuple(loops))
