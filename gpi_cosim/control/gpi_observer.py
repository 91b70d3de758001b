"""The GPI observer: an extended-state observer of the total disturbance (flatness ADRC).

For a nominal model of order n (:mod:`gpi_cosim.models.base`) the plant is written as

    y^(n) = Σ_k D^k φ_k(y) + b u + ξ(t),

where the total disturbance ξ gathers what the model misses: model error, load torques,
parameter jumps. The GPI observer models ξ as a polynomial of degree p − 1 in t (its p-th
derivative zero) and estimates it with the chain of :mod:`gpi_cosim.control.structural`
extended by p states: n chain states ζ_0 … ζ_{n−1} (ζ_{n−1}' = φ_0(y) + b u + ξ), then
ξ, ξ', …, ξ^(p−1). Its error obeys linear dynamics of order n + p, whose poles are all
at ``−observer_bandwidth`` [rad/s]. The law cancels the estimate,

    u = (y*^(n) − Σ_i k_i (ŷ^(i) − y*^(i)) − Σ_k D^k φ_k(y) − ξ̂) / b,

with a tracking polynomial of degree n and no integrals of e: the observer does their
work. It integrates the applied (saturated) input, so it does not wind up.

Discretized at h as the Luenberger observer is (:func:`gpi_cosim.control.observer.
observer_rule`): the extended chain's exact solution over each sample, the input held,
the functions of y held (n ≤ 2) or through their last three samples, with the gain placed
by Ackermann at ``exp(−observer_bandwidth · h)``.

Imports: errors, models, control.base, control.linearizing, control.observer,
control.structural.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gpi_cosim.control.base import ControllerOptions, ScenarioOption
from gpi_cosim.control.linearizing import LinearizingController, _as_list
from gpi_cosim.control.observer import chain_matrix, observer_gain, observer_rule
from gpi_cosim.control.structural import Chain, derivatives, state_from
from gpi_cosim.models import NominalModel


def _checked_poles(poles: Sequence[complex], count: int) -> np.ndarray:
    """``observer_poles`` as an array, checked: n + p stable poles, real or in pairs."""
    values = np.asarray(poles, dtype=complex)
    if len(values) != count:
        raise ValueError(f"observer_poles: give {count} poles (n + p), got {len(values)}")
    if not np.all(values.real < 0):
        raise ValueError(f"observer_poles: every pole must have a negative real part, got "
                         f"{list(poles)}")
    if np.max(np.abs(np.poly(values).imag)) > 1e-9 * np.max(np.abs(np.poly(values))):
        raise ValueError("observer_poles: complex poles must come in conjugate pairs")
    return values


class GPIObserverController(LinearizingController):
    """Linearization on an extended-state observer of the total disturbance.

    Parameters
    ----------
    model : NominalModel
        The nominal model, of order n.
    gains : sequence of float
        ``(k_{n−1}, …, k_0)`` of the tracking polynomial in physical time (more, for
        extra integrals of e, are allowed but not needed).
    options : ControllerOptions
        Sample period, input limits and delay.
    disturbance_order : int
        p ≥ 1: the disturbance is modeled as a polynomial of degree p − 1.
    bandwidth : float
        The observer's poles, all at −bandwidth [rad/s]; 0 for ``speed`` times the
        design's bandwidth, or without one the largest tracking pole's modulus.
    speed : float
        How many times faster than the tracking poles the observer is, when
        ``bandwidth`` is 0.
    poles : sequence of complex, optional
        The n + p observer poles in full [rad/s] (``observer_poles``), over
        ``bandwidth``.
    """

    scenario_options = {
        "disturbance_order": ScenarioOption(
            1, "p: the total disturbance as a polynomial of degree p − 1", "count",
            positive=True),
        "observer_bandwidth": ScenarioOption(
            0.0, "all observer poles at −observer_bandwidth (0: observer_speed × the "
            "tracking poles)", "rad/s", argument="bandwidth"),
        "observer_speed": ScenarioOption(
            5.0, "observer poles this many times faster than the controller's",
            "× controller poles", positive=True, argument="speed"),
        "observer_poles": ScenarioOption(
            (), "the n + p observer poles in full, instead of observer_bandwidth", "rad/s",
            argument="poles", poles=True),
    }

    @classmethod
    def gain_checks(cls, order: int, bandwidth: float | None) -> tuple:
        """None of the constructor's refusals depends on the gains' values."""
        return ()

    @classmethod
    def default_integrals(cls, order: int) -> int:
        """0: the observer absorbs what integrals of e would."""
        return 0

    def __init__(self, model: NominalModel, gains: Sequence[float], options: ControllerOptions,
                 disturbance_order: int = 1, bandwidth: float = 0.0, speed: float = 5.0,
                 poles: Sequence[complex] = ()):
        p = int(disturbance_order)
        if p != disturbance_order or p < 1:
            raise ValueError(f"disturbance_order: must be an integer >= 1, got "
                             f"{disturbance_order}")
        self.disturbance_order = p  # the memory's layout needs it
        super().__init__(model, gains, options)
        n, h = self.order, options.sample_period
        if bandwidth <= 0 and options.bandwidth:
            bandwidth = speed * options.bandwidth
        elif bandwidth <= 0:
            roots = np.roots([1.0, *self.gains[:n]])
            bandwidth = speed * float(np.max(np.abs(roots)))
        self.disturbance_order, self.observer_bandwidth = p, bandwidth
        self.A = chain_matrix(n + p, h)
        continuous = np.full(n + p, -bandwidth, dtype=complex) if not len(poles) else \
            _checked_poles(poles, n + p)
        self.observer_poles = tuple(continuous)
        self.L = observer_gain(self.A, self.observer_poles, h)
        self.constants = tuple(self.L)
        # the extended chain: its last p states (the disturbance) are driven by nothing
        self.chain = Chain(n + p, h, observer_rule(n), first=0)

    #: Sample 0 starts the observer, sample 1 has no sample before the last one.
    phases = 3
    extra_outputs = (("disturbance_estimate", "rad/s{n}",
                      "the estimated total disturbance ξ̂"),)

    def estimator_layout(self) -> list[tuple[str, int]]:
        """The extended chain ``zeta`` (n + p states) and the forcing at the last two
        samples."""
        n = self.order
        return [("zeta", n + self.disturbance_order), ("phi_before", n), ("phi_older", n)]

    def _extended(self, phi, b_input) -> list:
        """The extended chain's forcing: nothing on the p disturbance states, φ_0(y) + b u
        (the input held over this sample) on state n − 1, φ_k on the others."""
        return [0.0] * self.disturbance_order + [phi[0] + b_input] + list(phi[1:])

    def derivative_estimates(self, memory, inputs, phase):
        n, jets = self.order, inputs.jets
        phi = [jet[0] for jet in jets]
        if phase:
            x = _as_list(memory.zeta)
            innovation = memory.y_previous - x[0]
            b_input = inputs.b * memory.applied
            older = self._extended(_as_list(memory.phi_older), b_input) if phase >= 2 \
                else None
            x = self.chain.step(x, self._extended(_as_list(memory.phi_before), b_input),
                                self._extended(phi, b_input), 0.0, older)
            x = [v + gain * innovation for v, gain in zip(x, inputs.constants, strict=True)]
            memory.phi_older = memory.phi_before
        else:
            x = state_from(inputs.y, [0.0] * (n - 1), jets) + [0.0] * self.disturbance_order
        memory.zeta, memory.phi_before = x, phi
        return derivatives(x[:n], jets)

    def command(self, memory, inputs, phase):
        """The linearizing input less the estimated disturbance (state n of the extended
        chain just estimated) over b."""
        command, estimates = super().command(memory, inputs, phase)
        disturbance = _as_list(memory.zeta)[self.order]
        return command - disturbance / inputs.b, [*estimates, disturbance]

    @property
    def disturbance_estimate(self) -> float:
        """The latest estimate of the total disturbance ξ̂ [rad/s^n]."""
        return self.estimates["disturbance_estimate"]
