"""Linearize a plant at an operating point from its Model Exchange interface.

``x' = f(x, u)``, ``y = g(x, u)`` at the operating point ``(x0, u0)`` give
``A = ∂f/∂x``, ``B = ∂f/∂u``, ``C = ∂g/∂x``, ``D = ∂g/∂u``: from the FMU's directional
derivatives where it provides them, otherwise by central differences with the step
:data:`RELATIVE_STEP` · max(|v|, 1). The operating point: every state at its start value
(at rest), the inputs at their starts, and, with ``at``, the output's state at that value.

B, C and D are converted to the loop's SI units (the output in rad or m, the input in N·m,
N or V, by the FMU's declared units); the states keep the FMU's own units, which A, and the
poles, the zeros, the relative degree and ``C A^k B`` do not depend on.

Owns :class:`Linearization`, :func:`linearize`, :func:`linearize_scenario`,
:func:`linearize_plant`, :func:`plant_rhs`, :func:`quantity_of` and
:data:`RELATIVE_STEP`.

Imports: errors, fmi.plant, fmi.units, models.base (the quantities), system.ssp,
system.master, sim.loop (open_plant), analysis.rhs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpi_cosim.analysis.rhs import FmuRhs, SystemRhs
from gpi_cosim.errors import FmuError, GpiCosimError
from gpi_cosim.fmi.units import SI_UNIT, declared_unit
from gpi_cosim.models.base import INPUT_QUANTITIES, OUTPUT_QUANTITIES  # the default first

#: The central differences' step, relative to max(|value|, 1) of each state and the input.
RELATIVE_STEP = 1e-5


@dataclass(frozen=True)
class Linearization:
    """``x' = A x + B u``, ``y = C x + D u`` about an operating point.

    Attributes
    ----------
    A, B, C, D : numpy.ndarray
        Shapes (n, n), (n, 1), (1, n), (1, 1). B, C, D in the loop's SI units (the input
        in :attr:`input_unit`, the output in :attr:`output_unit`); the states in the FMU's.
    states : tuple of str
        The state names, in the FMU's order (dotted ``component.state`` for a system).
    input, output : str
        The input and output variables.
    input_unit, output_unit : str
        ``"N.m"``, ``"N"`` or ``"V"``; ``"rad"`` or ``"m"``.
    operating_point : dict of str to float
        Each state's value (the FMU's units) and the input's (its SI unit).
    output_value : float
        The output at the operating point, in :attr:`output_unit` (y0).
    point_units : dict of str to str
        The unit of each value of :attr:`operating_point` (the FMU's for a state, "" where
        it declares none; the SI unit for the input).
    rates : numpy.ndarray
        The states' derivatives there, x' = f(x0, u0) (the FMU's units per second): zero
        at an equilibrium.
    method : str
        ``"directional derivatives"`` or ``"central differences, relative step 1e-05"``.
    input_quantity, output_quantity : str
        ``"torque"``, ``"voltage"`` or ``"force"``; ``"angle"`` or ``"position"``.
    source : str
        The FMU or system file.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    input: str
    output: str
    input_unit: str
    output_unit: str
    operating_point: dict[str, float]
    method: str
    input_quantity: str = "torque"
    output_quantity: str = "angle"
    source: str = ""
    output_value: float = 0.0
    point_units: dict[str, str] = dataclasses.field(default_factory=dict)
    rates: np.ndarray | None = None

    def markov(self, k: int) -> float:
        """``C A^k B`` [output unit / s^(k+1) per input unit]."""
        return float((self.C @ np.linalg.matrix_power(self.A, k) @ self.B)[0, 0])


def quantity_of(plant, name: str, candidates: tuple[str, ...], key: str
                ) -> tuple[str, float, float]:
    """``(quantity, factor, offset)`` of a variable: the first of ``candidates`` its unit
    has the dimension of, with the conversion to SI (``SI = factor · value + offset``).

    Raises
    ------
    FmuError
        If there is no such variable (the closest names) or its unit is of none of
        them, naming ``key``.
    """
    plant.variable(name, key, "output" if candidates == OUTPUT_QUANTITIES else "input")
    last = None
    for quantity in candidates:
        try:
            return (quantity, *plant.si_conversion(name, quantity, key))
        except FmuError as error:
            last = error
    raise FmuError(f"'{name}': its unit is no {' / '.join(candidates)} unit", key=key,
                   source=getattr(last, "source", None),
                   fix=f"name a variable in {', '.join(SI_UNIT[q] for q in candidates)}")


def _open(target, strict: bool | None):
    """The plant at ``target`` (an .fmu, .ssp or .ssd path) opened for Model Exchange."""
    path = Path(target)
    if path.suffix.lower() in (".ssp", ".ssd"):
        from gpi_cosim.system.master import SystemPlant
        from gpi_cosim.system.ssp import read_system

        return SystemPlant(read_system(path, strict), interface="me")
    from gpi_cosim.fmi.plant import Plant

    return Plant(path, interface="me")


def plant_rhs(plant, input: str, output: str):
    """The right-hand side view of a started plant: :class:`FmuRhs` or :class:`SystemRhs`."""
    return SystemRhs(plant, input, output) if hasattr(plant, "plants") else \
        FmuRhs(plant, input, output)


def linearize(target, input: str, output: str, *, at: float | None = None,
              parameters: dict | None = None, strict: bool | None = None,
              start_time: float = 0.0, method: str = "auto") -> Linearization:
    """Linearize an FMU or a system of FMUs at an operating point.

    Parameters
    ----------
    target : path-like
        An ``.fmu`` (with Model Exchange), or an ``.ssp`` / ``.ssd`` whose components all
        offer Model Exchange.
    input, output : str
        The loop's input and output (any real variable the FMU lets a host read, a local
        one too; dotted names in a system).
    at : float, optional
        The output's value at the operating point, in the loop's unit (rad or m); the
        output must then be a state or an alias of one. None: the states' start values.
    parameters : dict of str to float, optional
        Parameters and start values by FMU variable name, in the FMU's units.
    strict : bool, optional
        Refuse a system file that breaks its schema (``--strict``).
    start_time : float
        The time the plant is initialized at [s].
    method : {"auto", "central"}
        ``"auto"``: the FMU's directional derivatives where it provides them, else central
        differences; ``"central"``: central differences always.

    Returns
    -------
    Linearization

    Raises
    ------
    FmuError
        For a missing FMU or variable (the closest names), an FMU without Model
        Exchange, units of another quantity, ``at`` on an output that is no state, or
        derivatives that fail at the operating point.
    """
    plant = _open(target, strict)
    try:
        return linearize_plant(plant, input, output, at=at, parameters=parameters,
                               start_time=start_time, method=method)
    finally:
        plant.close()


def linearize_scenario(scenario, at: float | None = None) -> Linearization:
    """:func:`linearize` on a loaded scenario's plant, input, output and parameters.

    Parameters
    ----------
    scenario : Scenario
        From :func:`gpi_cosim.load_scenario`; its plant is opened for Model Exchange.
    at : float, optional
        The output's value [rad or m]; None for the plant's start.
    """
    from gpi_cosim.sim.loop import check_perturbations, open_plant

    spec = scenario.plant
    me = dataclasses.replace(scenario, plant=dataclasses.replace(spec, interface="me"))
    plant = open_plant(me)
    try:
        check_perturbations(plant, scenario)  # a key at fault named as a run names it
        return linearize_plant(plant, spec.roles.input, spec.roles.output, at=at,
                               parameters=spec.parameters,
                               start_time=scenario.simulation.start_time)
    finally:
        plant.close()


def linearize_plant(plant, input: str, output: str, *, at: float | None = None,
                    parameters: dict | None = None, start_time: float = 0.0,
                    method: str = "auto") -> Linearization:
    """:func:`linearize` on a plant already opened for Model Exchange (not started)."""
    output_quantity, out_factor, out_offset = quantity_of(plant, output, OUTPUT_QUANTITIES,
                                                          "--output")
    input_quantity, in_factor, _ = quantity_of(plant, input, INPUT_QUANTITIES, "--input")
    plant.start(dict(parameters or {}), start_time=start_time)
    rhs = plant_rhs(plant, input, output)
    x0 = rhs.states()
    if at is not None:
        index = rhs.output_state()
        if index is None:
            raise FmuError(f"'{output}' is not a state, so --at cannot set it", key="--at",
                           source=rhs.label, fix="drop --at (the start values are the "
                           "operating point), or name a state as --output")
        x0[index] = (at - out_offset) / out_factor
    u0 = rhs.input_value()
    point = dict(zip(rhs.states_names, map(float, x0), strict=True))
    rates = np.array(_evaluate(rhs, x0, u0, point), dtype=float)
    y0 = float(rhs.output_value() * out_factor + out_offset)
    matrices = None
    if rhs.provides_directional and method == "auto":
        try:
            matrices, method = _directional(rhs, x0, u0), "directional derivatives"
        except GpiCosimError:  # lenient: a flag the FMU does not honour
            matrices = None
    if matrices is None:
        matrices = _central(rhs, x0, u0)
        method = f"central differences, relative step {RELATIVE_STEP:g}"
    a, b, c, d = matrices
    point[input] = float(u0 * in_factor)
    units = {name: _declared_unit(plant, name) for name in rhs.states_names}
    units[input] = SI_UNIT[input_quantity]
    return Linearization(
        A=a, B=b / in_factor, C=c * out_factor, D=d * out_factor / in_factor,
        states=rhs.states_names, input=input, output=output,
        input_unit=SI_UNIT[input_quantity], output_unit=SI_UNIT[output_quantity],
        operating_point=point, method=method, input_quantity=input_quantity,
        output_quantity=output_quantity, source=rhs.label, output_value=y0,
        point_units=units, rates=rates)


def _declared_unit(plant, name: str) -> str:
    """The unit ``plant`` declares for variable ``name`` (its own, else its type's), or
    "" where it declares none."""
    try:
        return declared_unit(plant.variable(name)) or ""
    except GpiCosimError:
        return ""


def _evaluate(rhs, x, u, point) -> np.ndarray:
    """``f(x, u)``, or FmuError naming the FMU, the state values and the fix."""
    try:
        rhs.set_input(u)
        rhs.set_states(x)
        dx = rhs.derivatives()
    except FmuError as error:
        values = ", ".join(f"{k} = {v:.6g}" for k, v in point.items())
        raise FmuError(f"its derivatives fail at the operating point ({values}): "
                       f"{error.problem}", source=rhs.label,
                       fix="choose another operating point (--at) or parameters (--set)") \
            from None
    if not np.all(np.isfinite(dx)):
        values = ", ".join(f"{k} = {v:.6g}" for k, v in point.items())
        raise FmuError(f"its derivatives are not finite at the operating point ({values})",
                       source=rhs.label, fix="choose another operating point (--at) or "
                       "parameters (--set)")
    return dx


def _central(rhs, x0: np.ndarray, u0: float):
    """``(A, B, C, D)`` by central differences (FMU units)."""
    n = len(x0)
    columns, outputs = [], []
    for j in range(n + 1):
        h = RELATIVE_STEP * max(abs(x0[j] if j < n else u0), 1.0)
        ends = []
        for sign in (1.0, -1.0):
            x, u = x0.copy(), u0
            if j < n:
                x[j] += sign * h
            else:
                u += sign * h
            dx = _evaluate(rhs, x, u, dict(zip(rhs.states_names, x, strict=True)))
            ends.append((dx, rhs.output_value()))
        (f_plus, y_plus), (f_minus, y_minus) = ends
        columns.append((f_plus - f_minus) / (2.0 * h))
        outputs.append((y_plus - y_minus) / (2.0 * h))
    _evaluate(rhs, x0, u0, {})
    a = np.column_stack(columns[:n]) if n else np.zeros((0, 0))
    b = columns[n].reshape(n, 1)
    c, d = _output_rows(rhs, n, np.array(outputs))
    return a, b, c, d


def _output_rows(rhs, n: int, differences: np.ndarray):
    """``(C, D)``: exactly a unit row for an output that is a state, else the differences."""
    index = rhs.output_state()
    if index is not None:
        c = np.zeros((1, n))
        c[0, index] = 1.0
        return c, np.zeros((1, 1))
    return differences[:n].reshape(1, n), differences[n:].reshape(1, 1)


def _directional(rhs, x0: np.ndarray, u0: float):
    """``(A, B, C, D)`` from the FMU's directional derivatives (FMU units)."""
    n = len(x0)
    unknowns = list(rhs.derivative_vrs) + [rhs.output_vr]
    knowns = list(rhs.state_vrs) + [rhs.input_vr]
    _evaluate(rhs, x0, u0, {})
    jacobian = np.column_stack([rhs.directional(unknowns, known) for known in knowns])
    c, d = _output_rows(rhs, n, jacobian[n])
    return jacobian[:n, :n], jacobian[:n, n:], c, d
