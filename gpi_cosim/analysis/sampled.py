"""The sampled closed loop, linearized: the controller's discrete state-space from its
traced law, the plant's exact zero-order-hold discretization, and the loop they close.

**The controller.** Every kind's sample is a traced :class:`~gpi_cosim.control.law.
LawProgram`; its steady phase (the last) maps the memory m, the measured angle y, the
measured derivatives d (the ``measured_velocity`` kind only) and the reference r to the
next memory and the outputs. :func:`linearize_controller` takes the exact Jacobian of
that recorded tree (:mod:`gpi_cosim.codegen.derivative`: forward mode, the nominal
model's ``φ_k`` differentiated on their own trees) at the equilibrium the loop reaches at
rest at y = r, with the input that holds the nominal model there, ``u = −φ_0(y)/b``
(found on the law without its limits, then linearized with them):

    m⁺ = Ac m + By y + Bd d + Br r,      u = Cc m + Dy y + Dd d + Dr r,

in deviations from that point. A ``select`` follows its branch there, so a ``clip``
inside its limits is the identity: the saturation is assumed inactive (the operating
point says when it is not). Memory slots that nothing else reads (the delay's
``pending`` slot without a delay, GPI's unused ``ζ_0``, the ``saturated`` flag) are
removed with their own eigenvalue, which is not a pole of the loop.

**The loop as :func:`gpi_cosim.sim.loop.run_loop` runs it.** At ``t_k = t0 + k h`` the
master reads ``y_k`` (before writing the new input), the controller computes ``u_k``
(a delay of one sample is the law's own ``pending`` slot), and ``u_k`` is held on
``[t_k, t_k+1)``. With the plant ``x' = A x + B u``, ``y = C x + D u`` discretized
exactly, ``x_{k+1} = Φ x_k + Γ u_k`` (``Φ = e^{Ah}``, ``Γ = ∫_0^h e^{As} ds B``, from
scipy's ``expm`` of the augmented matrix ``[[A, B], [0, 0]] h``), and ``y_k = C x_k + D
u_{k−1}`` (the input written at the previous sample). The loop broken at the plant input
is ``L(z) = −K(z) P(z)``: the loop closes with ``u = +K y``, so ``1 + L = 0`` is its
characteristic equation in the usual negative-feedback sign.

Imports: codegen, control, models.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from gpi_cosim.codegen import name
from gpi_cosim.codegen.derivative import evaluate_with_gradients
from gpi_cosim.control import Controller
from gpi_cosim.models.base import terms_of

#: How the controller's Jacobian is taken.
CONTROLLER_METHOD = "forward-mode derivatives of the traced law (exact)"
#: The relative step of the central differences of a model without expression trees.
MODEL_STEP = 1e-6


@dataclass(frozen=True)
class ControllerLinearization:
    """The controller's law linearized at an operating point (deviations from it).

    Attributes
    ----------
    Ac, By, Bd, Br, Cc, Dy, Dd, Dr : ndarray
        ``m⁺ = Ac m + By y + Bd d + Br r``, ``u = Cc m + Dy y + Dd d + Dr r``; By and Cc
        as (M,) and Dy a float for the one angle; Bd (M, n−1), Br (M, R) and their
        D rows by derivative and reference entry.
    states : tuple of str
        The memory slots kept, e.g. ``"zeta[1]"``.
    removed : tuple of (str, float)
        The slots nothing reads, with their own eigenvalue.
    memory : tuple of float
        The full memory at the operating point.
    angle, input : float
        y = r [rad or m] and the input u there (N·m, N or V).
    saturated : bool
        Whether the input is at a limit there (then the loop is open through it).
    model_method : str
        How the nominal model's φ_k were differentiated in y.
    """

    Ac: np.ndarray
    By: np.ndarray
    Bd: np.ndarray
    Br: np.ndarray
    Cc: np.ndarray
    Dy: float
    Dd: np.ndarray
    Dr: np.ndarray
    states: tuple[str, ...]
    removed: tuple[tuple[str, float], ...]
    memory: tuple[float, ...]
    angle: float
    input: float
    saturated: bool
    model_method: str


def slot_names(layout: Sequence[tuple[str, int]]) -> list[str]:
    """``"name"`` or ``"name[i]"`` of each memory value, in layout order."""
    return [slot if size == 1 else f"{slot}[{i}]" for slot, size in layout
            for i in range(size)]


def _model_jets(model, y: float, size: int, at: int) -> tuple[dict, str]:
    """``jets[k][j]`` of the nominal model at y as dual numbers (value, gradient along
    direction ``at`` of ``size``): forward mode on the model's own trees when it has them
    (:func:`_model_trees`), else central differences of its ``terms``."""
    unit = np.zeros(size)
    unit[at] = 1.0
    found = _model_trees(model)
    out = {}
    if found is not None:
        rows, values, method = found
        leaves = {name: (value, np.zeros(1)) for name, value in values.items()}
        leaves["y"] = (y, np.ones(1))
        for k, row in enumerate(rows):
            for j, tree in enumerate(row):
                value, slope = evaluate_with_gradients([0.0 if tree is None else tree],
                                                       leaves, 1)
                out[f"jets[{k}][{j}]"] = (float(value[0]), float(slope[0, 0]) * unit)
        return out, method
    terms = terms_of(model)
    step = MODEL_STEP * max(1.0, abs(y))
    here, up, down = terms(y), terms(y + step), terms(y - step)
    for k, row in enumerate(here):
        for j, value in enumerate(row):
            slope = (up[k][j] - down[k][j]) / (2 * step)
            out[f"jets[{k}][{j}]"] = (float(value), float(slope) * unit)
    return out, f"central differences of the model's terms, step {MODEL_STEP:g}·max(1, |y|)"


def _model_trees(model):
    """``(jets trees, {name: value}, method)`` of a model whose φ_k are trees in y: an
    expression-defined model (its sympy-derived trees) or one whose ``jets(y)`` is plain
    arithmetic that runs on a traced y (the ``chain``, ``linear``, ``tabulated`` kinds);
    None for any other."""
    statement = getattr(model, "statement", None)
    if statement is not None:
        from gpi_cosim.models.expression import derivation

        stated = statement()
        values = {name: float(getattr(model, name)) for name in stated.names}
        return (derivation(stated).jets, values,
                "the model's expression trees, forward mode (exact)")
    jets = getattr(model, "jets", None)
    if callable(jets):
        try:
            rows = jets(name("y"))
        except (TypeError, ValueError):  # arithmetic that leaves the trace
            return None
        return rows, {}, "the model's traced jets, forward mode (exact)"
    return None


class _LawPoint:
    """The controller's steady phase as a function of (m, y, d, r), with its Jacobian."""

    def __init__(self, controller: Controller, angle: float):
        program = controller.law_program
        self.phase = program.phases[-1]
        self.layout = program.layout
        self.memory_size = len(slot_names(self.layout))
        measured, _ = controller.law_inputs()
        self.measured = measured
        self.references = controller.reference_order + 1
        self.size = self.memory_size + 1 + measured + self.references
        gains, low, high, b, constants, _ = controller._arguments()
        self.fixed = {"low": low, "high": high, "b": b,
                      **{f"g[{i}]": v for i, v in enumerate(gains)},
                      **{f"L[{i}]": v for i, v in enumerate(constants)}}
        self.angle = angle
        self.jets, self.model_method = _model_jets(
            getattr(controller, "model", None), angle, self.size, self.memory_size) \
            if getattr(controller, "model", None) is not None else ({}, "none")

    def _direction(self, at: int) -> np.ndarray:
        unit = np.zeros(self.size)
        unit[at] = 1.0
        return unit

    def evaluate(self, memory: np.ndarray, limits: bool = True
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Values and Jacobian of ``(next memory, outputs)`` at memory, y = r, rest;
        without ``limits``, of the law with its input limits at ±inf."""
        M, zero = self.memory_size, np.zeros(self.size)
        fixed = self.fixed if limits else {**self.fixed, "low": -math.inf, "high": math.inf}
        leaves = {**{f"m[{i}]": (float(memory[i]), self._direction(i)) for i in range(M)},
                  "y": (self.angle, self._direction(M)),
                  **{f"d[{i}]": (0.0, self._direction(M + 1 + i)) for i in range(self.measured)},
                  **{f"r[{i}]": (self.angle if i == 0 else 0.0,
                                 self._direction(M + 1 + self.measured + i))
                     for i in range(self.references)},
                  **{key: (float(value), zero) for key, value in fixed.items()},
                  **self.jets}
        return evaluate_with_gradients([*self.phase.memory, *self.phase.outputs], leaves,
                                       self.size)


def _equilibrium(point: _LawPoint, u_eq: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The memory at rest at y = r whose input is ``u_eq`` (Gauss–Newton, least squares:
    the slots nothing fixes are left at zero), its values and Jacobian.

    The search runs on the law without its input limits (from zero memory the command
    may be far outside them, where the clipped law has no slope to follow); the values
    and the Jacobian returned are the limited law's, at the memory found. The solution
    is sampled twice more by the law itself, as the loop would: the slots the law sets
    outright (the ``saturated`` flag) take their exact values, not the least-squares
    round-off, which a ``select`` on them would magnify."""
    M = point.memory_size
    memory = np.zeros(M)
    for _ in range(8):
        values, jac = point.evaluate(memory, limits=False)
        residual = np.concatenate([values[:M] - memory, [values[M] - u_eq]])
        if np.max(np.abs(residual)) <= 1e-13 * max(1.0, abs(u_eq), np.max(np.abs(memory))):
            break
        J = np.vstack([jac[:M, :M] - np.eye(M), jac[M:M + 1, :M]])
        memory = memory - np.linalg.lstsq(J, residual, rcond=None)[0]
    for _ in range(2):
        memory = point.evaluate(memory, limits=False)[0][:M]
    return memory, *point.evaluate(memory)


def _dead_states(Am: np.ndarray, Cm: np.ndarray) -> list[int]:
    """Indices of the memory values that no other value and no output reads."""
    alive = list(range(len(Am)))
    changed = True
    while changed:
        changed = False
        for j in list(alive):
            others = [i for i in alive if i != j]
            if not np.any(Am[others, j]) and Cm[j] == 0.0:
                alive.remove(j)
                changed = True
    return [j for j in range(len(Am)) if j not in alive]


def linearize_controller(controller: Controller, angle: float,
                         input_value: float | None = None) -> ControllerLinearization:
    """The controller's steady law linearized at rest at ``y = r = angle``.

    Parameters
    ----------
    controller : Controller
        Any kind whose law is traced (every kind of ``CONTROLLERS``).
    angle : float
        The operating angle y = r [rad, or m for a position].
    input_value : float, optional
        The input that holds the plant at rest there (N·m, N or V); by default the
        nominal model's, ``−φ_0(y)/b`` (at rest every ``D^k φ_k`` with k ≥ 1 vanishes).

    Returns
    -------
    ControllerLinearization
    """
    point = _LawPoint(controller, angle)
    if input_value is None:
        input_value = -point.jets["jets[0][0]"][0] / point.fixed["b"] if point.jets else 0.0
    memory, values, jac = _equilibrium(point, input_value)
    M, measured = point.memory_size, point.measured
    rows, u_row = jac[:M], jac[M]
    dead = _dead_states(rows[:, :M], u_row[:M])
    keep = [i for i in range(M) if i not in dead]
    names = slot_names(point.layout)
    low, high = point.fixed["low"], point.fixed["high"]
    column = slice(M + 1 + measured, None)
    return ControllerLinearization(
        Ac=rows[np.ix_(keep, keep)], By=rows[keep, M], Bd=rows[keep, M + 1:M + 1 + measured],
        Br=rows[keep, column], Cc=u_row[keep], Dy=float(u_row[M]),
        Dd=u_row[M + 1:M + 1 + measured], Dr=u_row[column],
        states=tuple(names[i] for i in keep),
        removed=tuple((names[i], float(rows[i, i])) for i in dead),
        memory=tuple(float(v) for v in memory), angle=angle, input=float(values[M]),
        saturated=bool(not low < values[M] < high), model_method=point.model_method)


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact zero-order-hold discretization ``(Φ, Γ)`` at period h [s]: ``expm`` of
    ``[[A, B], [0, 0]] h`` is ``[[Φ, Γ], [0, I]]``."""
    A, B = np.atleast_2d(np.asarray(A, float)), np.asarray(B, float).reshape(len(A), -1)
    n, p = B.shape
    block = np.zeros((n + p, n + p))
    block[:n, :n], block[:n, n:] = A * h, B * h
    full = expm(block)
    return full[:n, :n], full[:n, n:]


@dataclass(frozen=True)
class SampledLoop:
    """The linearized sampled loop on ``[x; m]`` (plant states, then the controller's).

    Attributes
    ----------
    matrix : ndarray
        The closed-loop matrix.
    open_loop : tuple of ndarray
        ``(A, B, C, D)`` of ``L(z) = −K(z) P(z)``, the loop broken at the plant input.
    poles : ndarray
        Eigenvalues of ``matrix``, by decreasing modulus.
    spectral_radius : float
        The largest modulus of the poles other than the equilibrium modes.
    sample_period : float
        h [s].
    equilibrium_modes : int
        Poles at exactly z = 1 whose eigenvectors leave the measured output unmoved: a
        family of equilibria, which a perturbation shifts but never grows (GPI's
        reconstructor is wrong by a constant its integral absorbs; a plant state the
        output does not see, such as a carriage driven by the shaft, comes to rest
        anywhere). They are left out of the spectral radius.
    """

    matrix: np.ndarray
    open_loop: tuple
    poles: np.ndarray
    spectral_radius: float
    sample_period: float
    equilibrium_modes: int = 0

    @property
    def stable(self) -> bool:
        """Every pole strictly inside the unit circle."""
        return bool(self.spectral_radius < 1.0)


def derivative_outputs(A: np.ndarray, C: np.ndarray, count: int) -> np.ndarray:
    """``(C A, …, C A^count)``: the measured ``y', …`` of a plant whose relative degree is
    above ``count`` (the ``measured_velocity`` kind's derivatives)."""
    rows, row = [], np.asarray(C, float).reshape(1, -1)
    for _ in range(count):
        row = row @ A
        rows.append(row[0])
    return np.array(rows).reshape(count, A.shape[0])


def sampled_loop(A, B, C, D, law: ControllerLinearization, h: float,
                 equilibrium: int | None = None) -> SampledLoop:
    """Close the discretized plant ``(A, B, C, D)`` (one input, one output, the loop's SI
    units) with the linearized controller at period h [s] (see the module).

    ``equilibrium`` is the number of equilibrium modes to leave out of the spectral
    radius; by default :func:`count_equilibrium_modes` of this loop (a structural
    number: a scan over h computes it once, at the scenario's h, and passes it on)."""
    A = np.atleast_2d(np.asarray(A, float))
    B, C = np.asarray(B, float).reshape(-1, 1), np.asarray(C, float).reshape(1, -1)
    feedthrough = float(np.asarray(D, float).reshape(-1)[0]) if np.size(D) else 0.0
    Phi, Gamma = zoh(A, B, h)
    measured = derivative_outputs(A, C, law.Bd.shape[1]) if law.Bd.size else \
        np.zeros((0, len(A)))
    if feedthrough:  # y_k = C x_k + D u_{k−1}: the held input is a plant state
        Phi = np.block([[Phi, Gamma], [np.zeros((1, len(A))), np.zeros((1, 1))]])
        Gamma = np.vstack([Gamma, [[1.0]]])
        C = np.hstack([C, [[feedthrough]]])
        measured = np.hstack([measured, np.zeros((len(measured), 1))])
    into_memory = np.outer(law.By, C[0]) + law.Bd @ measured
    into_input = law.Dy * C[0] + law.Dd @ measured
    n, M = len(Phi), len(law.Ac)
    open_a = np.block([[Phi, np.zeros((n, M))], [into_memory, law.Ac]])
    open_b = np.vstack([Gamma, np.zeros((M, 1))])
    open_c = -np.concatenate([into_input, law.Cc]).reshape(1, -1)
    matrix = open_a - open_b @ open_c
    poles = np.linalg.eigvals(matrix)
    poles = poles[np.argsort(-np.abs(poles), kind="stable")]
    modes = count_equilibrium_modes(matrix, np.concatenate([C[0], np.zeros(M)]), poles) \
        if equilibrium is None else equilibrium
    rest = np.delete(poles, np.argsort(np.abs(poles - 1.0), kind="stable")[:modes])
    return SampledLoop(matrix, (open_a, open_b, open_c, np.zeros((1, 1))), poles,
                       float(np.max(np.abs(rest))) if len(rest) else 0.0, h, modes)


#: Relative size of a singular value of ``matrix − I`` that counts as zero.
EQUILIBRIUM_TOLERANCE = 1e-10
#: How close to z = 1 the poles of a Jordan block at 1 are computed (a block of size q
#: splits by about eps^(1/q): 1e-5 holds q ≤ 3 with room).
CLUSTER_RADIUS = 1e-5


def count_equilibrium_modes(matrix: np.ndarray, output: np.ndarray, poles: np.ndarray) -> int:
    """The equilibrium modes of a loop: its :func:`equilibrium_modes`, and when there is
    one, every pole of the cluster at z = 1 (within :data:`CLUSTER_RADIUS`).

    GPI's reconstructor of order n is wrong by a polynomial in t of degree up to n − 2
    when it starts away from rest; its integrals of e absorb it, so the output tracks
    while the controller's memory drifts along it: a Jordan block at z = 1 of size
    n − 1, of which only one eigenvector is an equilibrium. Its poles are computed
    about eps^(1/(n−1)) apart, on either side of the circle; they are one family, not
    a pole that grows.
    """
    geometric = equilibrium_modes(matrix, output)
    if not geometric:
        return 0
    return max(geometric, int(np.sum(np.abs(poles - 1.0) <= CLUSTER_RADIUS)))


def equilibrium_modes(matrix: np.ndarray, output: np.ndarray) -> int:
    """How many independent directions of ``[x; m]`` are equilibria of the loop that leave
    the measured output where it is: the null space of ``[matrix − I; output]``.

    Parameters
    ----------
    matrix : (N, N) ndarray
        The closed-loop matrix.
    output : (N,) ndarray
        The measured output's row on ``[x; m]``.
    """
    stacked = np.vstack([matrix - np.eye(len(matrix)), np.reshape(output, (1, -1))])
    singular = np.linalg.svd(stacked, compute_uv=False)
    scale = max(1.0, float(np.max(np.abs(stacked))))
    return int(np.sum(singular <= EQUILIBRIUM_TOLERANCE * scale))


def controller_at(spec, sample_period: float) -> Controller:
    """The scenario's controller rebuilt at another sample period [s] (its law, observer
    gains and discretization depend on h; the gains in physical time do not)."""
    return Controller.from_spec(dataclasses.replace(spec, sample_period=sample_period))
