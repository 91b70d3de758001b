"""One sample of a controller, written once: traced into generated Python and C.

A controller kind writes its sample as plain arithmetic on a :class:`Memory` (the
controller's state between samples, in named slots) and a :class:`LawInputs` (the
measured angle, the reference, the gains, …): :meth:`Controller.law
<gpi_cosim.control.base.Controller.law>`. Run on :mod:`gpi_cosim.codegen` symbols, the
law records what it computes, in Python's order of operations; :class:`LawProgram`
prints that record as one Python function per start-up phase, which the Python loop
calls at every sample, and the same record is what ``gpi-cosim export`` prints as C
(:mod:`gpi_cosim.export.law_c`). There is no second copy of any law to keep equal.

The phases: the first samples of a run may need their own law (the first sample starts
the chain at rest, the second has no sample before the last one). A kind states how many
phases it has (:attr:`Controller.phases <gpi_cosim.control.base.Controller.phases>`);
sample k runs phase ``min(k, phases − 1)``.

What the generated code reads, by its spelling in Python (the C spells some of them as
value references or literals, :mod:`gpi_cosim.export.law_c`):

- ``m[i]``: slot i of the memory at the start of the sample (:meth:`Memory.flat` order);
- ``y``, ``d[i]`` (the measured ``y^(i+1)``), ``r[i]`` (the reference's ``y*^(i)``);
- ``g[i]`` the gains ``(k_{N−1}, …, k_0)``, ``low`` and ``high`` the input limits,
  ``b`` the model's input gain, ``L[i]`` a kind's constant vector (the observer gain);
- ``jets[k][l]``: the model's ``terms(y)``.

Imports: codegen.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from gpi_cosim.codegen import Node, Program, name
from gpi_cosim.codegen.expr import lift
from gpi_cosim.codegen.render import compile_python

#: The outputs every kind gives, first: the applied input and the velocity estimate.
OUTPUTS = ("u", "velocity_estimate")


def affine(value, scale, offset):
    """``value · scale + offset``: every unit conversion of the loop's signals (the Python
    loop's and the exported FMU's)."""
    return value * scale + offset


def sample_time(start, period, count):
    """``start + period · count`` [s]: the time of sample ``count`` (floats or arrays)."""
    return start + period * count


class Memory:
    """The controller's memory during one sample: named slots, read then written.

    Reading a slot gives its value (at the start of the sample, until the law writes
    it); writing it sets its value at the end of the sample. A slot of size 1 is a
    value; a larger one a list.

    Parameters
    ----------
    layout : sequence of (str, int)
        Each slot's name and size, in memory order. A slot of size 1 reads as its value
        and may be written as a value or a list of one.
    values : sequence
        The flat memory, ``sum(sizes)`` values (floats or nodes).
    """

    __slots__ = ("_layout", "_values")

    def __init__(self, layout: Sequence[tuple[str, int]], values: Sequence[Any]):
        object.__setattr__(self, "_layout", tuple(layout))
        slots, at = {}, 0
        for slot, size in layout:
            part = list(values[at:at + size])
            slots[slot] = part[0] if size == 1 else part
            at += size
        if at != len(values):
            raise ValueError(f"memory of {len(values)} values for a layout of {at}")
        object.__setattr__(self, "_values", slots)

    def __getattr__(self, slot: str):
        try:
            return self._values[slot]
        except KeyError:
            raise AttributeError(f"the memory has no slot {slot!r}") from None

    def __setattr__(self, slot: str, value) -> None:
        sizes = dict(self._layout)
        if slot not in sizes:
            raise AttributeError(f"the memory has no slot {slot!r}")
        if isinstance(value, (list, tuple)):
            value = list(value)
            if len(value) != sizes[slot]:
                raise ValueError(f"slot {slot!r} holds {sizes[slot]} values, got {len(value)}")
            if sizes[slot] == 1:
                value = value[0]
        elif sizes[slot] != 1:
            raise ValueError(f"slot {slot!r} holds {sizes[slot]} values, got one")
        self._values[slot] = value

    def flat(self) -> list:
        """Every slot's value, in layout order."""
        out: list = []
        for slot, size in self._layout:
            value = self._values[slot]
            out += [value] if size == 1 else value
        return out


@dataclass(frozen=True)
class LawInputs:
    """What one sample reads besides the memory (floats, or symbols when traced).

    Attributes
    ----------
    y : float
        Measured angle [rad].
    measured : sequence
        The plant's measured ``(y', …, y^(n−1))`` (``needs_velocity`` kinds), else empty.
    reference : sequence
        ``(y*, …, y*^(reference_order))`` [rad, rad/s, …].
    gains : sequence
        ``(k_{N−1}, …, k_0)``.
    low, high : float
        Input limits (SI).
    b : float
        The model's input gain.
    constants : sequence
        The kind's constant vector ``L`` (the observer gain), else empty.
    jets : sequence of sequence
        The model's ``terms(y)``.
    """

    y: Any
    measured: Sequence[Any]
    reference: Sequence[Any]
    gains: Sequence[Any]
    low: Any
    high: Any
    b: Any
    constants: Sequence[Any]
    jets: Sequence[Sequence[Any]]


def symbolic_inputs(order: int, measured: int, reference_order: int, gains: int,
                    constants: int) -> LawInputs:
    """The inputs as named symbols, spelled as the module says."""
    return LawInputs(
        y=name("y"), measured=[name(f"d[{i}]") for i in range(measured)],
        reference=[name(f"r[{i}]") for i in range(reference_order + 1)],
        gains=[name(f"g[{i}]") for i in range(gains)], low=name("low"), high=name("high"),
        b=name("b"), constants=[name(f"L[{i}]") for i in range(constants)],
        jets=[[name(f"jets[{k}][{j}]") for j in range(k + 1)] for k in range(order)])


@dataclass(frozen=True)
class Phase:
    """One phase of a law, traced: the memory and the outputs at the end of a sample.

    Attributes
    ----------
    memory : list of Node
        Each memory value at the end of the sample, in layout order.
    outputs : list of Node
        The outputs: :data:`OUTPUTS`, then the kind's ``extra_outputs``.
    """

    memory: list
    outputs: list

    def program(self, memory_target: str = "next", output_target: str = "out") -> Program:
        """The phase as straight-line code assigning ``next[i]`` and ``out[i]``."""
        return Program([(f"{memory_target}[{i}]", _node(v)) for i, v in enumerate(self.memory)]
                       + [(f"{output_target}[{i}]", _node(v))
                          for i, v in enumerate(self.outputs)])


def _node(value) -> Node:
    return lift(value)


#: The signature of every generated Python phase.
PYTHON_ARGUMENTS = "m, y, d, r, g, low, high, b, L, terms"


def python_source(phase: Phase, function: str = "sample") -> str:
    """A phase as a Python function ``sample(m, y, d, r, g, low, high, b, L, terms)``
    returning ``(memory, outputs)``, two tuples."""
    memory = [f"_m{i}" for i in range(len(phase.memory))]
    outputs = [f"_o{i}" for i in range(len(phase.outputs))]
    program = Program([*((target, _node(v)) for target, v in zip(memory, phase.memory,
                                                                  strict=True)),
                       *((target, _node(v)) for target, v in zip(outputs, phase.outputs,
                                                                  strict=True))])
    body = "".join(f"    {line}\n" for line in program.python_lines())
    return (f"def {function}({PYTHON_ARGUMENTS}):\n    jets = terms(y)\n{body}"
            f"    return ({', '.join(memory)},), ({', '.join(outputs)},)\n")


@lru_cache(maxsize=512)
def _compiled(source: str) -> Callable:
    return compile_python(source, "sample", filename="<gpi_cosim.control.law>")


class LawProgram:
    """A controller's law traced in each of its phases, and compiled as Python.

    Parameters
    ----------
    phases : sequence of Phase
        Phase k is sample k of a run; the last repeats.
    layout : sequence of (str, int)
        The memory's slots.
    """

    def __init__(self, phases: Sequence[Phase], layout: Sequence[tuple[str, int]]):
        self.phases, self.layout = list(phases), list(layout)
        #: The Python source of each phase.
        self.sources = [python_source(phase) for phase in self.phases]
        #: The compiled phases: ``run[k](m, y, d, r, g, low, high, b, L, terms)``.
        self.run = [_compiled(source) for source in self.sources]
