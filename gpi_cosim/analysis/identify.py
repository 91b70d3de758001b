"""Identify a plant's nominal model: relative degree n, gain b, poles, zeros, proposed models.

From the :class:`~gpi_cosim.analysis.linearize.Linearization` (Model Exchange):

- the relative degree n is the first k with ``|C A^(k−1) B| > SCALE_TOLERANCE ·
  ‖C‖ ‖A‖^(k−1) ‖B‖`` (:func:`relative_degree`); none up to the state dimension is an
  output that does not depend on the input (refused); ``D ≠ 0`` is direct feedthrough;
- b = C A^(n−1) B in the loop's units; the poles are A's eigenvalues, the zeros the
  finite invariant zeros (the generalized eigenvalues of the Rosenbrock pencil);
- the models, best first (:func:`propose`): ``tabulated`` (n = 2: a(y) sampled over the
  range, :mod:`~gpi_cosim.analysis.tabulate`; c and b from the linearization) when a(y) is
  not affine, ``linear`` (no finite zeros and n the state dimension: a_k from the relative-degree
  normal form, i.e. A's characteristic polynomial), then the model-free
  ``chain``. When a(y) is affine over the range, ``linear`` comes first.

A Co-Simulation-only FMU gives n and b estimated from input steps
(:mod:`~gpi_cosim.analysis.steps`), and ``chain`` alone.

Owns :class:`Identification`, :func:`identify`, :func:`identify_scenario`,
:func:`relative_degree`, :func:`invariant_zeros`, :func:`propose` and
:data:`SCALE_TOLERANCE`; the reports (text, JSON, the TOML table) are in
:mod:`gpi_cosim.analysis.report_identify`.

Imports: errors, fmi.units, fmi.plant, fmi.build, system.ssp, system.master, sim.loop,
analysis.linearize, analysis.tabulate, analysis.steps.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg

from gpi_cosim.analysis.linearize import (
    INPUT_QUANTITIES,
    OUTPUT_QUANTITIES,
    Linearization,
    linearize_plant,
    plant_rhs,
    quantity_of,
)
from gpi_cosim.analysis.steps import StepEstimate, estimate_from_steps
from gpi_cosim.analysis.tabulate import TOLERANCE, Table, acceleration_at_rest, sample_a
from gpi_cosim.errors import FmuError
from gpi_cosim.fmi.units import UnitError, conversion

#: A Markov parameter C A^(k−1) B counts as zero below this, relative to ‖C‖‖A‖^(k−1)‖B‖.
SCALE_TOLERANCE = 1e-8
#: The model kinds identify proposes.
KINDS = ("tabulated", "linear", "chain")
#: How far the scenario's reference span is widened on each side for a(y), relative.
WIDENING = 0.25


@dataclass(frozen=True)
class Identification:
    """What ``gpi-cosim identify`` finds.

    Attributes
    ----------
    order : int
        The relative degree n from the input to the output.
    b : float
        The high-frequency gain C A^(n−1) B [output unit/s^n per input unit].
    linearization : Linearization or None
        None for a Co-Simulation-only FMU.
    poles, zeros : numpy.ndarray
        Complex [1/s]; empty without a linearization.
    models : tuple of dict
        The proposed ``[controller.model]`` tables, best first.
    table : Table or None
        The samples of a(y), when ``tabulated`` was sampled.
    estimate : StepEstimate or None
        The step estimate of a Co-Simulation-only FMU.
    notes : tuple of str
        Why a kind is not proposed, how a(y) was sampled.
    source : str
        The FMU, system or scenario identified.
    input, output : str
        The loop's input and output.
    """

    order: int
    b: float
    linearization: Linearization | None
    poles: np.ndarray
    zeros: np.ndarray
    models: tuple[dict, ...]
    table: Table | None = None
    estimate: StepEstimate | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)
    source: str = ""
    input: str = ""
    output: str = ""

    def model(self, kind: str | None = None) -> dict:
        """The proposed model of ``kind`` (the best one for None).

        Raises
        ------
        FmuError
            If that kind is not proposed, saying why (e.g. a CS-only FMU and tabulated).
        """
        for model in self.models:
            if kind is None or model["kind"] == kind:
                return model
        why = [note for note in self.notes if note.startswith(f"{kind}:")]
        raise FmuError(f"no {kind} model: {why[0].partition(': ')[2] if why else 'not proposed'}",
                       source=self.source, key="--model",
                       fix=f"choose one of {', '.join(m['kind'] for m in self.models)}")


def relative_degree(lin: Linearization) -> int:
    """The first k with ``C A^(k−1) B`` nonzero relative to ‖C‖ ‖A‖^(k−1) ‖B‖.

    The norms are those of the balanced realization (``scipy.linalg.matrix_balance``: a
    diagonal change of state units, which leaves every C A^k B as it is). Unbalanced, a
    stiff plant's ‖A‖ is far above its rates (a flexible joint's 5000 against 80 rad/s),
    and ‖A‖^(n−1) makes its real C A^(n−1) B look like rounding.

    Raises
    ------
    FmuError
        If the output has direct feedthrough (D ≠ 0: degree 0) or does not depend on the
        input (no such k up to the state dimension: infinite relative degree).
    """
    balanced, scaling = scipy.linalg.matrix_balance(lin.A, permute=False, separate=True)
    units = scaling[0]
    norm_a, norm_b, norm_c = (np.linalg.norm(m, 2) for m in (balanced, lin.B / units[:, None],
                                                            lin.C * units[None, :]))
    if abs(lin.D[0, 0]) > SCALE_TOLERANCE * max(norm_c * norm_b, abs(lin.D[0, 0]) * 1e-3):
        raise FmuError(f"'{lin.output}' depends on '{lin.input}' directly (D = "
                       f"{lin.D[0, 0]:.6g}): relative degree 0", source=lin.source,
                       key="--output", fix="name an output with dynamics between it and "
                       "the input (a position or an angle)")
    for k in range(1, len(lin.states) + 1):
        scale = norm_c * norm_a ** (k - 1) * norm_b
        if scale > 0 and abs(lin.markov(k - 1)) > SCALE_TOLERANCE * scale:
            return k
    raise FmuError(f"'{lin.output}' does not depend on '{lin.input}' (C A^k B = 0 for every "
                   f"k < {len(lin.states)}, to {SCALE_TOLERANCE:g} of its scale: infinite "
                   "relative degree)", source=lin.source,
                   key="--output", fix="name an output that the input drives")


def invariant_zeros(lin: Linearization, order: int | None = None) -> np.ndarray:
    """The finite invariant zeros: s where [[sI − A, −B], [C, D]] loses rank [1/s].

    A SISO plant of relative degree n (``order``, found when None) has exactly
    ``len(states) − n`` of them: the pencil's other n eigenvalues are infinite, and in
    floating point they come out as a cluster of huge finite ones (about ‖A‖/ε^(1/n)), so
    the zeros are the ``len(states) − n`` generalized eigenvalues of least magnitude.
    """
    n = len(lin.states)
    order = relative_degree(lin) if order is None else order
    pencil = np.block([[lin.A, lin.B], [lin.C, lin.D]])
    identity = np.zeros_like(pencil)
    identity[:n, :n] = np.eye(n)
    values = scipy.linalg.eigvals(pencil, identity)
    finite = values[np.isfinite(values)]
    return finite[np.argsort(np.abs(finite))][:n - order]


def minimal_realization(lin: Linearization, tolerance: float = 1e-9) -> Linearization:
    """``lin`` without the modes the input cannot move or the output cannot see.

    The controllable subspace (the span of B, A B, …) and then, within it, the observable
    one (of C, C A, …), each from the singular values of its normalized Krylov matrix
    above ``tolerance`` times the largest; ``lin`` itself when it is minimal. A mode left
    out is an invariant zero that cancels a pole (a carriage's position measured while
    the shaft angle drifts unseen); the rest has the same transfer function.

    Returns
    -------
    Linearization
        With states ``z0, z1, …`` (combinations of the FMU's) when any mode is left out.
    """
    def basis(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        vectors = [b[:, 0] / np.linalg.norm(b)]
        for _ in range(a.shape[0] - 1):
            v = a @ vectors[-1]
            size = np.linalg.norm(v)
            vectors.append(v / size if size > 0 else v)
        u, sv, _ = np.linalg.svd(np.column_stack(vectors))
        return u[:, :int(np.sum(sv > tolerance * sv[0]))]

    reach = basis(lin.A, lin.B)
    a, b, c = reach.T @ lin.A @ reach, reach.T @ lin.B, lin.C @ reach
    seen = basis(a.T, c.T)
    if seen.shape[1] == len(lin.states):
        return lin
    a, b, c = seen.T @ a @ seen, seen.T @ b, c @ seen
    return dataclasses.replace(lin, A=a, B=b, C=c, rates=None,  # x' is of the FMU's states
                               states=tuple(f"z{i}" for i in range(a.shape[0])))


def _frame(lin: Linearization) -> dict:
    return {"input_quantity": lin.input_quantity, "output_quantity": lin.output_quantity}


def _with_frequency(model: dict) -> dict:
    """``model`` with the natural frequency its kind's class gives it by default (one
    rule, :mod:`gpi_cosim.models`), written out so the table states it."""
    from gpi_cosim.models import MODELS

    fields = {key: value for key, value in model.items() if key != "kind"}
    return {**model, "natural_frequency": MODELS[model["kind"]](**fields).natural_frequency}


def chain_model(order: int, b: float, quantities: dict) -> dict:
    """The ``chain`` table: y^(n) = b u (+ the total disturbance)."""
    return _with_frequency({"kind": "chain", "order": order, "b": b, **quantities})


def linear_model(lin: Linearization, order: int, b: float,
                 full: Linearization | None = None) -> dict:
    """The ``linear`` table, y^(n) = Σ a_k y^(k) + b u, from the relative-degree normal form
    with n the state dimension: y^(k) = C A^k x for k < n, so C A^n = Σ a_k C A^k gives
    the a_k (the characteristic polynomial's coefficients, negated: Cayley–Hamilton);
    about the operating point (y0, u0) of ``full``, the linearization ``lin`` is the
    minimal realization of (``lin`` itself by default)."""
    rows = [lin.C]
    for _ in range(order):
        rows.append(rows[-1] @ lin.A)
    observability = np.vstack(rows[:order])
    solution = np.linalg.solve(observability.T, rows[order].ravel())
    # a_k has the units of rate^(n−k): below SCALE_TOLERANCE · ρ^(n−k) (ρ the fastest
    # pole) it is rounding, not a term (a free integrator's a_0 = 0, not 1e-17)
    rate = max(float(np.max(np.abs(np.linalg.eigvals(lin.A)))), 1e-300)
    a = [0.0 if abs(value) <= SCALE_TOLERANCE * rate ** (order - k) else float(value)
         for k, value in enumerate(solution)]
    point = {"y0": lin.output_value + 0.0, "u0": rest_input(full or lin, order, b) + 0.0}
    return _with_frequency({"kind": "linear", "a": a, "b": b, **_frame(lin),
                            **{key: value for key, value in point.items() if value}})


def output_rates(lin: Linearization, order: int) -> list[float]:
    """y', …, y^(n) at the operating point, ``C A^k f(x0, u0)`` for k < n (the output's
    unit per s^(k+1)): all 0 at an equilibrium; y^(n) alone when only the input is off
    the one that holds it (a link held at an angle by no torque)."""
    if lin.rates is None:
        return [0.0] * order
    rows, rates = lin.C, lin.rates.reshape(-1, 1)
    out = []
    for _ in range(order):
        out.append(float((rows @ rates).item()))
        rows = rows @ lin.A
    return out


def rest_input(lin: Linearization, order: int, b: float) -> float:
    """The input that holds the output at rest at the operating point (to first order):
    the input there less y^(n)/b (:func:`output_rates`); a y^(n) below SCALE_TOLERANCE ·
    ρ^n · max(|y0|, 1) (ρ the fastest pole) is rounding (sin π is 1.2e-16, not 0)."""
    rate = max(float(np.max(np.abs(np.linalg.eigvals(lin.A)))), 1e-300) if lin.A.size else 0.0
    y_n = output_rates(lin, order)[-1]
    if abs(y_n) <= SCALE_TOLERANCE * rate ** order * max(abs(lin.output_value), 1.0):
        y_n = 0.0
    return lin.operating_point.get(lin.input, 0.0) - y_n / b


def tabulated_model(lin: Linearization, table: Table, b: float) -> tuple[dict, str]:
    """The ``tabulated`` table: y'' = a(y) − c y' + b u, c from ∂y''/∂y' at the operating
    point (C A² in the basis C, C A); and a note on how a(y) was sampled."""
    rows = np.vstack([lin.C, lin.C @ lin.A])
    target = (lin.C @ lin.A @ lin.A).ravel()
    weights, *_ = np.linalg.lstsq(rows.T, target, rcond=None)
    c = float(-weights[1]) + 0.0  # no "-0.0" in the table
    model = _with_frequency({"kind": "tabulated", "y": [float(v) for v in table.y],
                             "a": [float(v) for v in table.a], "c": c, "b": b,
                             **_frame(lin)})
    reached = "" if table.converged else f", short of {TOLERANCE:g}"
    return model, (f"tabulated: a(y) at {len(table.y)} Chebyshev points on "
                   f"[{table.y[0]:.6g}, {table.y[-1]:.6g}] {lin.output_unit}, interpolant "
                   f"accurate to {table.accuracy:.1e} relative{reached}")


def _affine(table: Table) -> bool:
    """Whether a(y) is a straight line over the range (to 1e-8 of max |a|)."""
    line = np.polynomial.Polynomial.fit(table.y, table.a, 1)
    scale = max(float(np.max(np.abs(table.a))), 1e-300)
    return float(np.max(np.abs(line(table.y) - table.a))) <= 1e-8 * scale


def propose(lin: Linearization, order: int, b: float, zeros: np.ndarray,
            table: Table | None) -> tuple[list[dict], list[str]]:
    """The models best first, and a note for each kind left out.

    ``linear`` is read from the minimal realization (:func:`minimal_realization`), so a
    mode the output cannot see (a zero on a pole) does not hide it.
    """
    notes, linear, tabulated, full = [], None, None, lin
    reduced = minimal_realization(lin)
    if reduced is not lin:
        zeros = invariant_zeros(reduced, order)
        notes.append(f"minimal realization: {len(reduced.states)} of {len(lin.states)} "
                     f"states (the others the input cannot move or the output cannot "
                     f"see: a zero on a pole)")
        lin = reduced
    if len(zeros):
        notes.append(f"linear: the linearization has finite zeros ({_complex_list(zeros)})")
    elif order != len(lin.states):
        notes.append(f"linear: n = {order} is below the state dimension {len(lin.states)}")
    else:
        linear = linear_model(lin, order, b, full)
    if table is not None:
        tabulated, note = tabulated_model(lin, table, b)
        notes.append(note)
    models = [m for m in (tabulated, linear) if m is not None]
    if table is not None and linear is not None and _affine(table):
        models = [linear, tabulated]
    return models + [chain_model(order, b, _frame(lin))], notes


def _complex_list(values) -> str:
    return ", ".join(f"{v.real:.6g}" if abs(v.imag) < 1e-12 * max(1, abs(v)) else
                     f"{v.real:.6g}{v.imag:+.6g}j" for v in values)


def identify_plant(open_plant, input: str, output: str, *, at: float | None = None,
                   parameters: dict | None = None, span: tuple[float, float] | None = None,
                   start_time: float = 0.0, label: str = "") -> Identification:
    """Identify the plant ``open_plant(interface)`` opens (``"me"``, else ``"cs"``).

    Parameters
    ----------
    open_plant : callable
        ``open_plant(interface) -> Plant or SystemPlant``, not started; ``None`` when the
        plant offers no Model Exchange.
    input, output : str
        The loop's input and output.
    at : float, optional
        The output's value at the operating point [rad or m].
    parameters : dict, optional
        Parameters and start values (the FMU's units).
    span : (float, float), optional
        The range a(y) is sampled over [rad or m]; None: no ``tabulated`` model.
    start_time : float
        [s].
    label : str
        The target, for notes and errors.
    """
    plant = open_plant("me")
    if plant is None:
        plant = open_plant("cs")
        try:
            _check_settable(plant, parameters, label)
        except FmuError:
            plant.close()
            raise
        return _identify_by_steps(plant, input, output, parameters, label)
    try:
        _check_settable(plant, parameters, label)
        lin = linearize_plant(plant, input, output, at=at, parameters=parameters,
                              start_time=start_time)
        order = relative_degree(lin)
        b = lin.markov(order - 1)
        table, notes = None, []
        if order == 2 and span is not None:
            table = _sample(plant, lin, input, output, span)
        elif order == 2:
            notes.append("tabulated: no range for a(y): give --range LOW:HIGH")
        else:
            notes.append(f"tabulated: n = {order}, not 2")
    finally:
        plant.close()
    zeros = invariant_zeros(lin, order)
    models, more = propose(lin, order, b, zeros, table)
    return Identification(order=order, b=b, linearization=lin, poles=np.linalg.eigvals(lin.A),
                          zeros=zeros, models=tuple(models), table=table,
                          notes=tuple(notes + more), source=label or lin.source,
                          input=input, output=output)


def _check_settable(plant, parameters: dict | None, label: str) -> None:
    """Refuse, in one line, a parameter that is no parameter or start value (an output,
    say) before any is set: the FMU's own refusal names no variable's role."""
    try:
        plant.check_settable(parameters or {}, label)
    except FmuError as error:
        raise error.copy_with(key=error.key.replace("plant.parameters.", "--set ", 1),
                              fix="--set gives parameters and start values") from None


def _require_me(system, label: str) -> None:
    """Refuse, in one line, a system with a component lacking Model Exchange."""
    from gpi_cosim.fmi.plant import read_description
    from gpi_cosim.system.master import component_fmu

    lacking = [c.path for c in system.components
               if read_description(component_fmu(c)).modelExchange is None]
    if lacking:
        raise FmuError(f"linearizing a system needs Model Exchange in every component; "
                       f"{', '.join(repr(p) for p in lacking)} offer(s) only Co-Simulation",
                       source=label, fix="use components exported with Model Exchange too "
                       "(the step estimate is for one Co-Simulation FMU)")


def _sample(plant, lin: Linearization, input: str, output: str, span) -> Table:
    rhs = plant_rhs(plant, input, output)
    index = rhs.output_state()
    if index is None:
        raise FmuError(f"'{output}' is not a state, so a(y) cannot be sampled at rest",
                       source=lin.source, key="--model",
                       fix="choose the chain or linear model, or a state as --output")
    _, factor, offset = quantity_of(plant, output, OUTPUT_QUANTITIES, "--output")
    _, in_factor, in_offset = quantity_of(plant, input, INPUT_QUANTITIES, "--input")
    x_rest = np.array([lin.operating_point[name] for name in lin.states])
    u0 = (lin.operating_point[input] - in_offset) / in_factor
    evaluate = acceleration_at_rest(rhs, x_rest, u0, index, factor, offset)
    return sample_a(evaluate, *span)


def _identify_by_steps(plant, input, output, parameters, label) -> Identification:
    """A Co-Simulation-only FMU: n and b from input steps; ``chain`` alone."""
    try:
        output_quantity, *output_scale = quantity_of(plant, output, OUTPUT_QUANTITIES,
                                                     "--output")
        input_quantity, *input_scale = quantity_of(plant, input, INPUT_QUANTITIES, "--input")
        plant.start(dict(parameters or {}))
        estimate = estimate_from_steps(plant, input, output, parameters, tuple(input_scale),
                                       tuple(output_scale))
    finally:
        plant.close()
    quantities = {"input_quantity": input_quantity, "output_quantity": output_quantity}
    empty = np.zeros(0, dtype=complex)
    note = "Model Exchange is not offered"
    return Identification(
        order=estimate.order, b=estimate.b, linearization=None, poles=empty, zeros=empty,
        models=(chain_model(estimate.order, estimate.b, quantities),), estimate=estimate,
        notes=(f"estimate: n and b from input steps (no Model Exchange): b spread "
               f"{estimate.spread[0]:.6g} … {estimate.spread[1]:.6g}",
               f"tabulated: {note} (a Co-Simulation-only FMU)",
               f"linear: {note} (a Co-Simulation-only FMU)"), source=label, input=input,
        output=output)


def identify(target, input: str, output: str, *, at: float | None = None,
             parameters: dict | None = None, span: tuple[float, float] | None = None,
             strict: bool | None = None) -> Identification:
    """Identify an FMU (``.fmu``) or a system (``.ssp`` / ``.ssd``).

    ``span`` None samples a(y) over the output's declared min … max, if it has them.
    See :func:`identify_plant` for the other parameters.
    """
    path = Path(target)
    if path.suffix.lower() in (".ssp", ".ssd"):
        from gpi_cosim.system.master import SystemPlant
        from gpi_cosim.system.ssp import read_system

        system = read_system(path, strict)
        _require_me(system, str(path))
        return identify_plant(lambda interface: SystemPlant(system, interface=interface),
                              input, output, at=at, parameters=parameters, span=span,
                              label=str(path))
    from gpi_cosim.fmi.plant import Plant, read_description

    description = read_description(path)

    def open_plant(interface: str):
        if interface == "me" and description.modelExchange is None:
            return None
        return Plant(path, interface=interface)
    if span is None:
        span = declared_span(description, output)
    return identify_plant(open_plant, input, output, at=at, parameters=parameters, span=span,
                          label=str(path))


def declared_span(description, output: str) -> tuple[float, float] | None:
    """The output's declared ``min`` … ``max`` in SI, if it declares both (else None)."""
    for variable in description.modelVariables:
        if variable.name == output and variable.min is not None and variable.max is not None:
            low, high = float(variable.min), float(variable.max)
            unit = variable.unit or (variable.declaredType.unit if variable.declaredType
                                     else None)
            definitions = {u.name: u.baseUnit for u in description.unitDefinitions
                           if u.baseUnit is not None}
            for quantity in OUTPUT_QUANTITIES:
                try:
                    factor, offset = conversion(unit, definitions, quantity)
                except UnitError:
                    continue
                return (factor * low + offset, factor * high + offset) if high > low else None
    return None


def identify_scenario(scenario, *, at: float | None = None,
                      span: tuple[float, float] | None = None,
                      parameters: dict | None = None) -> Identification:
    """Identify a loaded scenario's plant, input and output, with its parameters (and
    ``parameters`` over them); a(y) over ``span``, else the reference's span widened by
    :data:`WIDENING` on each side."""
    from gpi_cosim.sim.loop import check_perturbations
    from gpi_cosim.sim.loop import open_plant as open_scenario_plant

    spec = scenario.plant
    values = {**spec.parameters, **(parameters or {})}
    if span is None:
        low, high = sorted((float(scenario.reference.initial), float(scenario.reference.final)))
        width = max(high - low, 1e-3 * max(abs(low), abs(high), 1.0))
        span = (low - WIDENING * width, high + WIDENING * width)

    if spec.system is not None:
        _require_me(spec.system, str(scenario.source))
    me_offered = spec.system is not None or \
        _description(spec, scenario.source).modelExchange is not None

    def open_plant(interface: str):
        if interface == "me" and not me_offered:
            return None
        plant = open_scenario_plant(dataclasses.replace(
            scenario, plant=dataclasses.replace(spec, interface=interface)))
        try:  # the scenario's keys (plant.input, plant.parameters.m) named as a run names them
            check_perturbations(plant, scenario, quantities=False)  # not the model's
            # quantities: identify proposes models, the scenario's may not fit the plant
        except BaseException:
            plant.close()
            raise
        return plant
    found = identify_plant(open_plant, spec.roles.input, spec.roles.output,
                           at=at, parameters=values, span=span,
                           start_time=scenario.simulation.start_time,
                           label=str(scenario.source))
    return _keeping_time_scale(found, scenario.controller.model)


def _keeping_time_scale(found: Identification, model) -> Identification:
    """``found`` with its models' ω0 (``natural_frequency``) the scenario's nominal
    model's, so that a design in normalized time keeps its physical gains when the
    identified model replaces that model; and a note saying so."""
    frequency = getattr(model, "natural_frequency", None)
    if not frequency:
        return found
    models = tuple({**m, "natural_frequency": float(frequency)} for m in found.models)
    note = (f"natural_frequency: {float(frequency):.6g} rad/s, the scenario's model's "
            "(a design in normalized time keeps its physical gains)")
    return dataclasses.replace(found, models=models, notes=(*found.notes, note))


def _description(spec, source):
    """The model description of a scenario's one FMU (a built-in plant's, built on use);
    an FMU file at fault is named as the scenario's ``plant.fmu``, as a run names it."""
    from gpi_cosim.fmi.build import fmu_path
    from gpi_cosim.fmi.plant import read_description

    if spec.fmu is None:
        return read_description(fmu_path(spec.model, spec.fmi_version))
    try:
        return read_description(spec.fmu)
    except FmuError as error:
        raise error.within(source, "plant.fmu") from error
