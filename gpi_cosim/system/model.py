"""A system of FMUs as one plant: its components, its connections and its names.

A system is read from an SSP archive or ``.ssd`` file (:mod:`gpi_cosim.system.ssp`) or
from the scenario's inline ``[[plant.components]]`` and ``[[plant.connections]]``
(:mod:`gpi_cosim.system.inline`); both give a :class:`System`, already flattened:

- each :class:`Component` has its dotted path from the top-level system (``SuT.motor``),
  its FMU (a file, or a built-in plant name) and its parameter bindings;
- each :class:`Connection` joins one component variable to another, with the unit
  conversion and any ``LinearTransformation`` composed into ``target = factor · source +
  offset``;
- :attr:`System.connectors` maps each system connector's path (``SuT.U``) to the
  component variable it stands for, so that every name a scenario gives resolves to
  ``component path.variable`` (:meth:`System.resolve`).

Imports: errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from gpi_cosim.errors import ScenarioError

#: What a component's ``implementation`` may be (SSP's CoSimulation, ModelExchange, any).
IMPLEMENTATIONS = ("any", "cs", "me")

#: How the components of a CS system are coupled (``plant.coupling``), the default first.
COUPLINGS = ("gauss-seidel", "jacobi")


@dataclass(frozen=True)
class Component:
    """One FMU of a system.

    Attributes
    ----------
    path : str
        Dotted path from the top-level system, e.g. ``"SuT.motor"``.
    fmu : Path or None
        The FMU file; None for a built-in plant.
    model : str or None
        A built-in plant (a folder of ``fmus/``), instead of ``fmu``.
    implementation : {"any", "cs", "me"}
        The interface the system asks for.
    parameters : dict of str to float
        Parameter bindings by variable name, in the FMU's units (SSD/SSV bindings,
        converted from their own units).
    named : str or None
        How messages name ``fmu`` where it is an .ssp archive's member unpacked into
        the cache: ``"plant.ssp/resources/arm.fmu"``; None for a file of the user's.
    key : str or None
        The scenario key that declares it, for a system declared inline
        (``"plant.components[0]"``); None for a component of an SSP file.
    """

    path: str
    fmu: Path | None = None
    model: str | None = None
    implementation: str = "any"
    parameters: dict[str, float] = field(default_factory=dict)
    named: str | None = None
    key: str | None = None

    @property
    def shown(self) -> str:
        """The component's FMU as messages name it (:attr:`named`, else the file)."""
        return self.named or str(self.fmu)


@dataclass(frozen=True)
class Connection:
    """``target = factor · source + offset``, both ``"component path.variable"``.

    Attributes
    ----------
    source, target : str
        Component variables (an output or a parameter; an input).
    factor, offset : float
        The unit conversion between their units composed with any linear
        transformation of the connection.
    origin : str
        Where it was declared, for messages (``"file.ssd:12"`` or a scenario key).
    units_applied : bool
        Whether ``factor`` and ``offset`` already hold the unit conversion (an SSD's
        connector units); if not, the master converts between the two variables' FMU
        units first (an inline connection).
    """

    source: str
    target: str
    factor: float = 1.0
    offset: float = 0.0
    origin: str = ""
    units_applied: bool = False


@dataclass(frozen=True)
class System:
    """A flattened system of FMUs.

    Attributes
    ----------
    name : str
        The top-level system's name.
    components : tuple of Component
    connections : tuple of Connection
    connectors : dict of str to str
        Each system connector's dotted path -> the component variable it resolves to.
    connector_scales : dict of str to (float, float)
        Each connector of :attr:`connectors` -> ``(factor, offset)`` with ``connector value
        = factor · variable value + offset``: the unit conversions and
        ``LinearTransformation`` between the connector and its variable; ``(1, 0)`` if
        absent.
    source : str
        The file (or scenario key) it came from, quoted in errors.
    start_time, stop_time, step_size : float or None
        The ``DefaultExperiment``, if any [s].
    transformed_connectors : frozenset of str
        The connectors of :attr:`connectors` whose connection to their variable has a
        ``LinearTransformation`` (not the identity): the loop's roles may not name them.
    scenario : str or None
        The scenario that declares the system inline (``plant.components``), as errors
        name it; None for an SSP file's. Commands are pointed at it
        (``gpi-cosim inspect SCENARIO``), not at :attr:`source`.
    """

    name: str
    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    connectors: dict[str, str] = field(default_factory=dict)
    connector_scales: dict[str, tuple[float, float]] = field(default_factory=dict)
    source: str = ""
    start_time: float | None = None
    stop_time: float | None = None
    step_size: float | None = None
    transformed_connectors: frozenset[str] = frozenset()
    scenario: str | None = None

    def component(self, path: str) -> Component:
        """The component at ``path``; ScenarioError naming the paths there are."""
        for component in self.components:
            if component.path == path:
                return component
        raise ScenarioError(f"{self.source}: no component {path!r}; components: "
                            f"{', '.join(c.path for c in self.components)}")

    def resolve(self, name: str, key: str) -> tuple[Component, str]:
        """``(component, variable)`` that the dotted ``name`` denotes.

        ``name`` is a system connector's path (``SuT.U``) or ``component path.variable``
        (``SuT.motor.phi``, the longest component path that prefixes it).

        Raises
        ------
        ScenarioError
            Naming ``key``, if no component or connector matches.
        """
        target = self.connectors.get(name, name)
        best = None
        for component in self.components:
            prefix = component.path + "."
            if target.startswith(prefix) and (best is None or len(prefix) > len(best.path) + 1):
                best = component
        if best is None:
            known = sorted(self.connectors) + [f"{c.path}.<variable>" for c in self.components]
            raise ScenarioError(f"{key}: {name!r} names no connector or component of the "
                                f"system {self.name!r}; one of {', '.join(known)}")
        return best, target[len(best.path) + 1:]
