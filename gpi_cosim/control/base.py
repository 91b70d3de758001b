"""The controller base class: sample time, saturation, delay, counters and reset.

A controller is a small class in the pattern of scipy's ``OdeSolver``: this base owns
what every sampled controller shares, and a subclass writes one method,
``_command(y, measured, reference) -> input``, that computes the unsaturated input
(a torque, a voltage or a force: the nominal model's input quantity) at a sample from
its own state. The arithmetic of each law is a pure function beside
its class, tested without any FMU.

A kind declares its own keys of the scenario's ``[controller]`` table in
:attr:`Controller.scenario_options` (:class:`ScenarioOption`: default, allowed values,
unit, doc), and :meth:`Controller.from_spec` builds the kind a validated controller
spec names, through the registry ``gpi_cosim.control.CONTROLLERS``.

Imports: nothing of gpi_cosim (the spec :meth:`Controller.from_spec` reads is duck-typed,
so that control stays below config).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar


@dataclass(frozen=True)
class ControllerOptions:
    """What every sampled controller shares.

    Parameters
    ----------
    sample_period : float
        h [s], the period at which the controller samples the angle and updates the
        zero-order-held torque.
    torque_limits : tuple of float
        Actuator saturation ``(low, high)`` in the input's SI unit (N·m, V or N);
        ``(-inf, inf)`` for none.
    delay : int
        Computation delay in samples: 0 applies the input computed at t_k on
        [t_k, t_k+1); 1 applies it one sample later.
    bandwidth : float, optional
        The design's bandwidth [rad/s] (``controller.design.bandwidth``): observers put
        their poles at −observer_speed · bandwidth; None when the design gave gains.
    """

    sample_period: float
    torque_limits: tuple[float, float] = (-math.inf, math.inf)
    delay: int = 0
    bandwidth: float | None = None


@dataclass(frozen=True)
class ScenarioOption:
    """One key a controller kind reads from the scenario's ``[controller]`` table.

    Parameters
    ----------
    default : float or str
        The value when the key is not given.
    doc : str
        One line for the scenario format, e.g. "observer poles over the controller's".
    unit : str
        The value's unit ("-" for a pure number, "" for a word).
    choices : tuple of str, optional
        The allowed words; None for a number.
    positive : bool
        A number must be > 0.
    argument : str, optional
        The keyword of the kind's constructor that takes the value; the key by default.
    poles : bool
        The value is a list of poles [rad/s] (complex ones as strings, "-1+2j"), a tuple
        of complex; empty by default.
    """

    default: float | str
    doc: str
    unit: str = ""
    choices: tuple[str, ...] | None = None
    positive: bool = False
    argument: str = ""
    poles: bool = False


class Controller(abc.ABC):
    """Base of all sampled controllers.

    Attributes
    ----------
    steps : int
        Samples taken since the last :meth:`reset`.
    saturated_steps : int
        Samples whose command was clipped by the torque limits.
    applied : float
        Input applied over the interval that ends at the current sample (N·m, V or
        N); the reconstructor and observers integrate this, the saturated and delayed
        value.
    saturated : bool
        Whether the last command was clipped (integrators freeze: anti-windup).
    velocity_estimate : float
        The controller's latest angular-velocity estimate ŷ' [rad/s], recorded in
        traces.
    """

    #: Whether :meth:`step` needs the measured derivatives of the angle (only the ideal
    #: baseline); the scenario must then name the plant's outputs that give them.
    needs_velocity = False
    #: The highest derivative of the reference :meth:`step` reads; the loop passes
    #: ``y*, …, y*^(reference_order)``.
    reference_order = 2
    #: The kind's own keys of the ``[controller]`` table, read by config.
    scenario_options: ClassVar[Mapping[str, ScenarioOption]] = {}
    #: ``controller.kind`` -> class, which :meth:`from_spec` dispatches through;
    #: :mod:`gpi_cosim.control` sets it to its ``CONTROLLERS``.
    registry: ClassVar[Mapping[str, type[Controller]]] = {}

    def __init__(self, options: ControllerOptions):
        self.options = options
        self.sample_period = options.sample_period
        self._limits, self._delay = options.torque_limits, options.delay  # read per sample
        self.reset()

    @classmethod
    def from_spec(cls, spec: Any) -> Controller:
        """The controller a validated spec describes, ready to :meth:`reset`.

        Parameters
        ----------
        spec : ControllerSpec
            From :func:`gpi_cosim.config.load.load_scenario` (``scenario.controller``):
            its ``kind``, ``sample_period`` [s], ``torque_limits`` [N·m], ``delay``
            [samples], ``model``, ``gains`` and ``options`` (the kind's own keys).

        Returns
        -------
        Controller
            An instance of ``registry[spec.kind]``.

        Raises
        ------
        ValueError
            If ``spec.kind`` is not a registered kind.
        """
        kind = cls.registry.get(spec.kind)
        if kind is None:
            raise ValueError(f"unknown controller kind {spec.kind!r}; one of "
                             f"{', '.join(cls.registry)}")
        return kind._from_spec(spec, ControllerOptions(spec.sample_period, spec.torque_limits,
                                                       spec.delay, spec.bandwidth))

    @classmethod
    def _from_spec(cls, spec: Any, options: ControllerOptions) -> Controller:
        """``cls(model, gains, options, **kind options)``, each option by its argument.

        Every kind's constructor takes the nominal model, the gains and the shared
        :class:`ControllerOptions`, then its :attr:`scenario_options` by keyword; a kind
        built differently overrides this.
        """
        arguments = {option.argument or key: spec.options[key]
                     for key, option in cls.scenario_options.items()}
        return cls(spec.model, spec.gains, options, **arguments)

    @classmethod
    def gain_checks(cls, order: int,
                    bandwidth: float | None) -> tuple[tuple[int, float], ...] | None:
        """What the constructor refuses of valid, Hurwitz gains, as polynomial checks.

        A sweep plan checks many designs at once
        (:func:`gpi_cosim.control.design.hurwitz_refusals`) instead of building each
        kind: it may only when the kind states every refusal of its constructor that
        depends on the gains' values. Each ``(count, tolerance)`` says that
        ``s^count + gains[0] s^(count−1) + … + gains[count−1]`` (physical time) must be
        Hurwitz with that relative margin, or the constructor raises.

        Parameters
        ----------
        order : int
            The nominal model's order n.
        bandwidth : float or None
            ``controller.design.bandwidth`` [rad/s], if the design gives one.

        Returns
        -------
        tuple of (int, float), or None
            ``()``: no refusal depends on the gains; None (the default): not stated,
            so each design is built alone. A subclass whose constructor refuses more
            must say so here.
        """
        return None

    @classmethod
    def default_integrals(cls, order: int) -> int:
        """``controller.integrals`` when the scenario does not say: n − 1, which absorb
        the estimates' error from unknown initial conditions."""
        return order - 1

    def reset(self) -> None:
        """Forget all state: the next :meth:`step` is the first sample of a run."""
        self.steps = 0
        self.saturated_steps = 0
        self.applied = 0.0
        self.saturated = False
        self.velocity_estimate = 0.0
        self._pending = 0.0
        self._reset()

    def _reset(self) -> None:  # noqa: B027 - optional hook, empty by default
        """Reset the subclass's own state."""

    @abc.abstractmethod
    def _command(self, y: float, measured: Sequence[float] | None,
                 reference: Sequence[float]) -> float:
        """Unsaturated input at this sample; see :meth:`step`."""

    def step(self, y: float, measured: Sequence[float] | None,
             reference: Sequence[float]) -> float:
        """Take one sample and return the input to hold until the next one.

        Parameters
        ----------
        y : float
            Measured angle [rad].
        measured : sequence of float or None
            The plant's measured ``(y', …, y^(n−1))`` [rad/s, rad/s², …] if
            :attr:`needs_velocity`, else None.
        reference : sequence of float
            ``(y*, y*', …, y*^(reference_order))`` at this sample [rad, rad/s, …].

        Returns
        -------
        float
            The applied input (N·m, V or N), after saturation and delay.
        """
        command = self._command(y, measured, reference)
        low, high = self._limits
        clipped = low if command < low else (high if command > high else command)
        self.saturated = clipped != command
        self.saturated_steps += self.saturated
        if self._delay:
            clipped, self._pending = self._pending, clipped
        self.applied = clipped
        self.steps += 1
        return clipped
