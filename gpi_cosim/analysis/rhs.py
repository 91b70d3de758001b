"""The right-hand side x' = f(x, u), y = g(x, u) of a plant opened for Model Exchange.

Linearization and the sampling of a(y) ask a plant the same few things: its states, to set
them, the derivatives there, to set the loop's input and to read its output. Two views
answer them: :class:`FmuRhs` for one FMU (which may also give directional derivatives) and
:class:`SystemRhs` for a system, whose Model Exchange components are joined into one ODE by
:class:`~gpi_cosim.system.coupled.CoupledModelExchange`. Values are in the FMU's own units;
:mod:`gpi_cosim.analysis.linearize` converts to the loop's.

Imports: errors, fmi.description, system.coupled.
"""

from __future__ import annotations

import numpy as np

from gpi_cosim.errors import FmuError
from gpi_cosim.fmi.description import provides_directional_derivatives


def state_name(derivative) -> str:
    """The name of the state a ``der(...)`` variable is the derivative of.

    A tool that declares no ``derivative`` attribute (or an odd one) still names the
    derivative ``der(x)``: the state is read from that name then.
    """
    state = getattr(derivative, "derivative", None)
    if state is not None and hasattr(state, "name"):
        return state.name
    name = derivative.name
    return name[4:-1] if name.startswith("der(") and name.endswith(")") else name


def _reference(plant, name: str) -> int | None:
    """The value reference of ``name``, or None if the FMU has no such variable."""
    try:
        return plant.variable(name).valueReference
    except FmuError:
        return None


class FmuRhs:
    """One FMU opened with ``interface = "me"`` and started.

    Parameters
    ----------
    plant : Plant
        The started plant.
    input, output : str
        The loop's input and output variables.
    """

    def __init__(self, plant, input: str, output: str):
        self.plant, self.adapter = plant, plant.adapter
        md = plant.description
        derivatives = [u.variable for u in md.derivatives]
        self.size = len(derivatives)
        self.states_names = tuple(state_name(d) for d in derivatives)
        self.derivative_vrs = [d.valueReference for d in derivatives]
        self.state_vrs = [_reference(plant, name) for name in self.states_names]
        self.input_vr = plant.variable(input, "--input", "input").valueReference
        self.output_vr = plant.variable(output, "--output", "output").valueReference
        self.provides_directional = provides_directional_derivatives(plant.unzip_dir) and \
            None not in self.state_vrs
        self.label = str(plant.path)

    def output_state(self) -> int | None:
        """The index of the state the output is (or an alias of), else None."""
        return self.state_vrs.index(self.output_vr) if self.output_vr in self.state_vrs \
            else None

    def states(self) -> np.ndarray:
        return np.array(self.adapter.states(self.size))

    def set_states(self, x) -> None:
        self.adapter.set_states([float(v) for v in x])

    def derivatives(self) -> np.ndarray:
        return np.array(self.adapter.derivatives(self.size))

    def input_value(self) -> float:
        return self.adapter.get_values([self.input_vr])[0]

    def set_input(self, value: float) -> None:
        self.adapter.set_values([self.input_vr], [float(value)])

    def output_value(self) -> float:
        return self.adapter.get_values([self.output_vr])[0]

    def directional(self, unknowns: list[int], known: int) -> np.ndarray:
        """The FMU's ``∂unknowns/∂known`` (value references)."""
        return np.array(self.adapter.directional_derivative(unknowns, [known], [1.0]))


class SystemRhs:
    """A system opened with ``interface = "me"`` and started: its components' states as
    one vector, the connections among them applied at every evaluation, the loop's input
    written in place of its connection.

    Parameters
    ----------
    plant : SystemPlant
        The started system (every component Model Exchange).
    input, output : str
        Dotted names (or the system's connectors).
    """

    provides_directional = False

    def __init__(self, plant, input: str, output: str):
        from gpi_cosim.system.coupled import CoupledModelExchange

        self.plant, self.label = plant, str(plant.path)
        self._write, self._input = plant.writer([input])
        self._read, self._output = plant.reader([output])
        group = plant.group
        if group is None:  # one component: a group of one (never stepped: any tolerance)
            group = CoupledModelExchange(dict(plant.plants), [], 1e-10, 0.0,
                                         plant.system.source)
        self.group = group
        self.size = group.size
        names, vrs = [], []
        for path, component in group.plants.items():
            for unknown in component.description.derivatives:
                name = state_name(unknown.variable)
                names.append(f"{path}.{name}")
                vrs.append((path, component.variable(name).valueReference))
        self.states_names, self._state_refs = tuple(names), vrs
        self._output_ref = plant.locate(output, "--output")
        self._input_name = input

    def output_state(self) -> int | None:
        return self._state_refs.index(self._output_ref) \
            if self._output_ref in self._state_refs else None

    def states(self) -> np.ndarray:
        return np.array(self.group.states())

    def set_states(self, x) -> None:
        self.group.set_states([float(v) for v in x])

    def derivatives(self) -> np.ndarray:
        return np.array(self.group.derivatives())

    def input_value(self) -> float:
        return self.plant.get([self._input_name])[0]

    def set_input(self, value: float) -> None:
        self._input[0] = float(value)
        if self._write() >= 2:
            raise FmuError(f"{self.label}: setting {self._input_name!r} failed")
        self.group.set_states(self.group.states())  # the connections from it, again

    def output_value(self) -> float:
        if self._read() >= 2:
            raise FmuError(f"{self.label}: reading the output failed")
        return self._output[0]
