"""The controller base class: sample time, saturation, delay, counters and reset.

A controller is a small class in the pattern of scipy's ``OdeSolver``: this base owns
what every sampled controller shares (saturation, delay, counters, reset), and a kind
writes its sample once, as plain arithmetic on its memory (:mod:`gpi_cosim.control.law`):

- :meth:`Controller.memory_layout`: the slots its state needs between samples;
- :attr:`Controller.phases`: how many start-up samples have a law of their own;
- :meth:`Controller.command`: the unsaturated input (a torque, a voltage or a force:
  the nominal model's input quantity) and the estimates, from the memory and the inputs;
- :attr:`Controller.extra_outputs`: estimates beyond the velocity, with their units.

That law is traced once per kind and configuration into generated Python, which
:meth:`Controller.step` runs, and into the exported FMU's C: a kind written this way is
exportable with nothing more. The arithmetic of each law is a pure function beside its
class, tested without any FMU.

A kind declares its own keys of the scenario's ``[controller]`` table in
:attr:`Controller.scenario_options` (:class:`ScenarioOption`: default, allowed values,
unit, doc), and :meth:`Controller.from_spec` builds the kind a validated controller
spec names, through the registry ``gpi_cosim.control.CONTROLLERS``.

Imports: cache_keys, codegen, control.law (the spec :meth:`Controller.from_spec` reads is
duck-typed, so that control stays below config).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from gpi_cosim.cache_keys import exact_key
from gpi_cosim.codegen import clip, name, select
from gpi_cosim.control.law import LawInputs, LawProgram, Memory, Phase, symbolic_inputs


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
    default : float, int or str
        The value when the key is not given; an int for a count (read as an integer).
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

    default: float | int | str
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
    estimates : dict of str to float
        The latest value of each of :attr:`extra_outputs`.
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
    #: Start-up samples with a law of their own: sample k runs phase min(k, phases − 1).
    phases = 1
    #: The outputs after the input and the velocity estimate: ``(name, unit, doc)``;
    #: the unit may name the model's order n as ``{n}`` (e.g. ``"rad/s{n}"``).
    extra_outputs: ClassVar[tuple[tuple[str, str, str], ...]] = ()
    #: ``L``, the kind's constant vector in the law (the observer gain); a constant of
    #: the generated C.
    constants: tuple[float, ...] = ()

    def __init__(self, options: ControllerOptions):
        self.options = options
        self.sample_period = options.sample_period
        self._limits, self._delay = options.torque_limits, options.delay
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
        self.estimates = {output: 0.0 for output, _, _ in self.extra_outputs}
        self._memory = (0.0,) * sum(size for _, size in self.memory_layout())

    def memory_layout(self) -> list[tuple[str, int]]:
        """The memory's slots, ``(name, size)`` in order; a kind adds its own after these.

        ``applied``: the input applied over the interval that ends at this sample;
        ``saturated``: 1.0 if the last command was clipped; ``pending``: the command
        held back by a one-sample delay.
        """
        return [("applied", 1), ("saturated", 1), ("pending", 1)]

    def memory(self) -> Memory:
        """The memory after the last sample, by slot (floats)."""
        return Memory(self.memory_layout(), self._memory)

    def law(self, memory: Memory, inputs: LawInputs, phase: int) -> list:
        """One sample: the memory updated in place, the outputs returned.

        The command of :meth:`command` clipped to the input limits, held back one
        sample with a delay; ``[u, velocity estimate, *extra outputs]``. Plain
        arithmetic: run on floats or traced (:mod:`gpi_cosim.control.law`).
        """
        command, estimates = self.command(memory, inputs, phase)
        clipped = clip(command, inputs.low, inputs.high)
        memory.saturated = select(clipped != command, 1.0, 0.0)
        if self._delay:
            clipped, memory.pending = memory.pending, clipped
        memory.applied = clipped
        return [clipped, *estimates]

    @abc.abstractmethod
    def command(self, memory: Memory, inputs: LawInputs, phase: int) -> tuple[Any, list]:
        """The unsaturated input at this sample and the estimates
        ``[velocity, *extra outputs]``, the memory updated in place."""

    def law_inputs(self) -> tuple[int, int]:
        """``(measured derivatives, gains)`` the law reads: the sizes of ``d`` and ``g``."""
        return 0, 0

    def trace(self) -> LawProgram:
        """The law in each phase, on symbols: what the generated Python and C compute."""
        layout = self.memory_layout()
        measured, gains = self.law_inputs()
        phases = []
        for phase in range(self.phases):
            inputs = symbolic_inputs(getattr(self, "order", 1), measured,
                                     self.reference_order, gains, len(self.constants))
            memory = Memory(layout, [name(f"m[{i}]") for i in range(_size(layout))])
            outputs = self.law(memory, inputs, phase)
            phases.append(Phase(memory.flat(), outputs))
        return LawProgram(phases, layout)

    def law_key(self) -> tuple:
        """What the traced law depends on besides its run-time arguments (the gains, the
        limits, b, ``L``, the model's terms): the kind, the delay and every public
        attribute that is a number, a word or a tuple of them (the order, the sample
        period, the rule, …). A kind whose law depends on anything else overrides this.
        """
        plain = tuple(sorted((key, value) for key, value in vars(self).items()
                             if not key.startswith("_") and key not in _RUNTIME and
                             _is_plain(value)))
        return (type(self), self._delay, plain)

    @property
    def law_program(self) -> LawProgram:
        """The traced law of this controller (shared by every controller of its
        :meth:`law_key`; looked up once per controller, whose configuration is fixed)."""
        try:
            return self._program
        except AttributeError:
            self._program = _law_program(self)
            return self._program

    def _arguments(self) -> tuple:
        """``(g, low, high, b, L, terms)`` of the generated phases."""
        low, high = self._limits
        return (), low, high, 1.0, self.constants, _no_terms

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
        try:
            runs, arguments = self._runs
        except AttributeError:  # the first step of this controller
            runs = self.law_program.run
            self._runs = runs, arguments = runs, self._arguments()
            self._saturated_slot = _slot_index(self.memory_layout(), "saturated")
        self._memory, outputs = runs[min(self.steps, len(runs) - 1)](
            self._memory, y, measured, reference, *arguments)
        u = outputs[0]
        self.saturated = self._memory[self._saturated_slot] != 0.0
        self.saturated_steps += self.saturated
        self.applied = u
        self.velocity_estimate = outputs[1]
        if self.extra_outputs:
            self.estimates = {output: value for (output, _, _), value in
                              zip(self.extra_outputs, outputs[2:], strict=True)}
        self.steps += 1
        return u


def _no_terms(y):
    return ()


#: Attributes that are run-time state or arguments, not configuration of the law.
_RUNTIME = frozenset({"gains", "constants", "steps", "saturated_steps", "applied", "saturated",
                      "velocity_estimate", "estimates", "options"})


def _is_plain(value) -> bool:
    if isinstance(value, tuple):
        return all(_is_plain(v) for v in value)
    return value is None or isinstance(value, (bool, int, float, complex, str))


def _size(layout) -> int:
    return sum(size for _, size in layout)


def _slot_index(layout, slot: str) -> int:
    at = 0
    for part, size in layout:
        if part == slot:
            return at
        at += size
    raise ValueError(f"no slot {slot!r}")


def _law_program(controller: Controller) -> LawProgram:
    """The controller's traced law, shared by every controller of the same configuration
    (:meth:`Controller.law_key`)."""
    key = exact_key(controller.law_key())  # a -0.0 traces its own law
    program = _PROGRAMS.get(key)
    if program is None:
        program = _PROGRAMS[key] = controller.trace()
        if len(_PROGRAMS) > 256:
            _PROGRAMS.pop(next(iter(_PROGRAMS)))
    return program


#: Traced laws by the :func:`~gpi_cosim.cache_keys.exact_key` of
#: :meth:`Controller.law_key`.
_PROGRAMS: dict[tuple, LawProgram] = {}
