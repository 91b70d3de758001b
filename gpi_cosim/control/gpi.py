"""The Generalized PI controller with integral reconstructors of the angle's derivatives.

For a nominal model of order n, ``y^(n) = Σ_k D^k φ_k(y) + b u``, the structural
estimates ``ŷ', …, ŷ^(n−1)`` are the chain of :mod:`gpi_cosim.control.structural`
integrated from rest at the first measured angle: iterated integrals of the applied
input and of the ``φ_k(y)``, with no observer. For n = 2 (paper 2.11, 3.13, NOTES.md)
that is ``ŷ' = ∫ (a(y) + b u) dt − c (y − y(0))``. The law is the exact linearization of
:mod:`gpi_cosim.control.linearizing` on these estimates, with m iterated integrals of
the error.

From a state other than rest the estimates are wrong by polynomials in t of degree up
to n − 2, coming from the unknown initial conditions; ``m = n − 1`` integrals (the
default, 1 for the paper) absorb them when every ``φ_k`` with k ≥ 1 is linear. When one
is not (the DC motor's ``(m g l/Jt) sin θ`` in φ_1, the flexible joint's
``(m g l/I) sin q1`` in φ_2), the law multiplies those growing estimate errors by
functions of y (``cos θ``, ``cos q1``, ``sin q1``), which is no polynomial in t: an
unknown initial velocity is then compensated only for a while, and the loop is lost
once the product grows (docs/findings.md, "Unknown initial conditions"). ``m = 0`` is the
paper's law (2.9), whose error settles at ``k2 y'(0) / k1`` for n = 2.

Imports: models, control.base, control.linearizing, control.structural.
"""

from __future__ import annotations

from collections.abc import Sequence

from gpi_cosim.control.base import ControllerOptions, ScenarioOption
from gpi_cosim.control.linearizing import LinearizingController, _as_list
from gpi_cosim.control.structural import RULES, Chain, derivatives, rest_state
from gpi_cosim.models import NominalModel

#: The reconstructors: how the chain integrates over a sample; ``"auto"`` is the
#: trapezoid rule for n ≤ 2 (the paper's reconstructor) and the quadratic one above.
RECONSTRUCTORS = ("auto", *RULES)


def default_rule(order: int) -> str:
    """The rule ``reconstructor = "auto"`` means for a model of order n.

    For n ≤ 2 the trapezoid rule, the paper's. Above, the chain's integrators feed one
    another and the model's large coefficients (a stiff joint's K/J, a motor's R/L)
    multiply every integration error: the quadratic rule's O(h³) estimates leave the
    loop's error to the zero-order hold alone, as if the derivatives were measured.
    """
    return "trapezoid" if order <= 2 else "quadratic"


class GPIController(LinearizingController):
    """GPI control of an order-n model from the angle and the applied input.

    Parameters
    ----------
    model : NominalModel
        The controller's nominal model.
    gains : sequence of float
        ``(k_{n+m−1}, …, k_0)`` in physical time; ``m = len(gains) − n`` integrals.
    options : ControllerOptions
        Sample period, input limits and delay.
    reconstructor : {"auto", "trapezoid", "quadratic", "hold", "euler"}
        How the reconstructor integrates the functions of y over a sample
        (:mod:`gpi_cosim.control.structural`; ``"auto"``: :func:`default_rule`). The
        held input is integrated exactly, except by ``"euler"``, which also integrates
        the error by forward Euler; the others integrate it by the trapezoid rule.
    """

    scenario_options = {
        "reconstructor": ScenarioOption(
            "auto", "how the reconstructor integrates the functions of y over a sample",
            "", choices=RECONSTRUCTORS),
    }

    @classmethod
    def gain_checks(cls, order: int, bandwidth: float | None) -> tuple:
        """None of the constructor's refusals depends on the gains' values."""
        return ()

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions,
                 reconstructor: str = "auto"):
        if reconstructor not in RECONSTRUCTORS:
            raise ValueError(f"reconstructor must be one of {RECONSTRUCTORS}")
        super().__init__(model, gains, options, trapezoid=reconstructor != "euler")
        rule = default_rule(self.order) if reconstructor == "auto" else reconstructor
        self.reconstructor = rule
        self.chain = Chain(self.order, options.sample_period, rule, first=1)

    #: Sample 0 starts the chain at rest, sample 1 has no sample before the last one.
    phases = 3

    def estimator_layout(self) -> list[tuple[str, int]]:
        """The chain ``zeta`` (n states) and the forcing φ_k(y) at the last sample and the
        one before (``phi_before``, ``phi_older``)."""
        n = self.order
        return [("zeta", n), ("phi_before", n), ("phi_older", n)]

    def derivative_estimates(self, memory, inputs, phase):
        """The chain advanced from the previous sample, started at rest at y(0)."""
        jets, phi = inputs.jets, [jet[0] for jet in inputs.jets]
        if phase:
            zeta = self.chain.step(_as_list(memory.zeta), _as_list(memory.phi_before), phi,
                                   inputs.b * memory.applied,
                                   _as_list(memory.phi_older) if phase >= 2 else None)
            memory.phi_older = memory.phi_before
        else:
            zeta = rest_state(inputs.y, jets)
        memory.zeta, memory.phi_before = zeta, phi
        return derivatives(zeta, jets)
