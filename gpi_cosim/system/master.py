"""A system of FMUs stepped as one plant: the multi-FMU master.

:class:`SystemPlant` opens every component of a :class:`~gpi_cosim.system.model.System`
as a :class:`~gpi_cosim.fmi.plant.Plant` and offers the same methods the loop, the
perturbations and the checks use on one FMU: ``variable``, ``reader``, ``writer``,
``stepper``, ``start``, ``set_parameters``, ``get``, ``fail``, ``close``, and the role
checks of :mod:`gpi_cosim.fmi.roles` (its :attr:`~SystemPlant.description` lists every
component variable under its dotted path). So a system is a plant like any other.

Stepping (:meth:`SystemPlant.stepper`): each component is stepped by its own FMU over the
communication step, its connected inputs set from its sources' outputs first:

- ``"gauss-seidel"`` (the default) steps the components in :attr:`SystemPlant.order`, so
  each reads what the ones before it reached at t + h;
- ``"jacobi"`` sets every input from the outputs at t, then steps all.

The order is the connection graph's topological order, a cycle broken at the component
declared first. A cycle of direct feedthrough (an output that depends on an input at the
same instant, by each FMU's ModelStructure, through connections back to that input) is
an algebraic loop, refused before the run. An input that the loop itself drives
(``plant.input``, ``plant.disturbance``) is no longer fed by its connection, neither
before a step nor inside the coupled ME integration: the controller's signal replaces it.

Imports: errors, config.reader (file_of), fmi.adapters (the failure status), fmi.plant,
fmi.roles, fmi.units, fmi.build (built-in components, on first use), system.model,
system.coupled and system.native_program (on use).
"""

from __future__ import annotations

import copy
import ctypes
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from gpi_cosim.config.reader import file_of
from gpi_cosim.errors import FmuError, ScenarioError
from gpi_cosim.fmi.adapters import FMI_FAILURE
from gpi_cosim.fmi.plant import Plant
from gpi_cosim.fmi.roles import (
    RoleChecks,
    closest_names,
    is_float64,
    variable_kind,
    with_article,
)
from gpi_cosim.fmi.units import UnitError, declared_unit, unit_scale
from gpi_cosim.system.model import Component, System


@dataclass
class SystemDescription:
    """What :mod:`gpi_cosim.fmi.roles` reads of a plant's model description: every
    component variable under its dotted path, and the components' unit definitions."""

    modelVariables: list  # noqa: N815 - fmpy's name, read by the role checks
    unitDefinitions: list  # noqa: N815


class ReplacedConnection(UserWarning):
    """The loop drives an input that a connection of the system drove."""


def _require_float64(variable, name: str, where: str) -> None:
    """Refuse a connection end the master's Float64 calls cannot pass: another type (an FMI
    2.0 Integer would be read as the Real of its value reference) or an array."""
    if not is_float64(variable):
        raise ScenarioError(f"{where}: connection of {name!r}: it is {variable_kind(variable)}; "
                            "gpi-cosim passes scalar Real (FMI 2.0) or Float64 (FMI 3.0) "
                            "signals only; connect such variables, or remove the connection")


def component_fmu(component: Component, fmi_version: int = 2) -> Path:
    """The FMU file of a component: its own, or a built-in plant's, built on first use."""
    if component.fmu is not None:
        return component.fmu
    from gpi_cosim.fmi.build import fmu_path

    return fmu_path(component.model, fmi_version)


class SystemPlant(RoleChecks):
    """A :class:`System` opened as one plant.

    Parameters
    ----------
    system : System
        The flattened system.
    interface : {"auto", "cs", "me"}
        ``"auto"`` honours each component's ``implementation`` (CS when ``"any"`` and the
        FMU offers it); ``"cs"`` or ``"me"`` forces all.
    tolerance : float
        CVODE's relative tolerance for ME components.
    max_unpacked_size : int, optional
        The most bytes each component archive may unpack to.
    coupling : {"gauss-seidel", "jacobi"}
        How the components are stepped.
    fmi_version : int
        The FMI version of built-in components.

    Raises
    ------
    FmuError
        Naming the component, if one cannot be opened (missing, corrupt, without the
        requested interface); the ones already opened are closed.
    ScenarioError
        For a connection between variables that cannot be connected, or an algebraic loop.
    """

    def __init__(self, system: System, interface: str = "auto", tolerance: float = 1e-11,
                 max_unpacked_size: int | None = None, coupling: str = "gauss-seidel",
                 fmi_version: int = 2):
        self.system, self.coupling = system, coupling
        self.path = Path(file_of(system.scenario or system.source or system.name))  # as
        # commands name it: an .ssp or .ssd file, or the scenario declaring it inline
        self.plants: dict[str, Plant] = {}
        try:
            for component in system.components:
                self.plants[component.path] = self._open(component, interface, tolerance,
                                                         max_unpacked_size, fmi_version)
            self._variables = self._index_variables()
            self.description = SystemDescription(
                [variable for name, (_, variable) in self._variables.items()
                 if name not in system.connectors],
                [unit for plant in self.plants.values()
                 for unit in plant.description.unitDefinitions])
            self._check_connections()
            self.order = self._step_order()
        except BaseException:
            self.close()
            raise
        self._loop_inputs: set[str] = set()
        self._replaced: set[str] = set()  # said once per plant
        self._steppers: list[list] = []  # each stepper's step, rebuilt by a later writer
        self._failed = system.components[0].path
        self._tolerance = tolerance
        #: The ME components integrated together (two or more; one steps on its own).
        me = [p for p in self.order if self.plants[p].interface == "me"]
        self.coupled = me if len(me) > 1 else []
        self._group = None

    def _open(self, component, interface, tolerance, max_unpacked_size, fmi_version) -> Plant:
        wanted = interface if interface != "auto" else \
            ("auto" if component.implementation == "any" else component.implementation)
        try:
            return Plant(component_fmu(component, fmi_version), interface=wanted,
                         instance_name=component.path, tolerance=tolerance,
                         max_unpacked_size=max_unpacked_size, label=component.named)
        except FmuError as error:  # an .ssp's member named as the archive's, not the cache's
            if str(error.source) == str(component.fmu):
                error = error.copy_with(source=component.shown)
            raise error.within(self.system.source, f"component {component.path!r}") \
                from error

    def _index_variables(self) -> dict[str, tuple[str, object]]:
        """Dotted name -> (component path, the variable renamed to it); connectors too."""
        index = {}
        for path, plant in self.plants.items():
            for variable in plant.description.modelVariables:
                renamed = copy.copy(variable)
                renamed.name = f"{path}.{variable.name}"
                index[renamed.name] = (path, renamed)
        for connector, target in self.system.connectors.items():
            if target in index:
                index[connector] = index[target]
        return index

    # --- variables -------------------------------------------------------------------------
    def check_roles(self, roles, source: str, input_quantity: str = "torque",
                    output_quantity: str = "angle") -> None:
        """:meth:`RoleChecks.check_roles`, after refusing a role on a system connector whose
        connection has a ``LinearTransformation``: the loop reads and writes the
        component's variable, so the transformation would be silently lost."""
        named = {"plant.input": roles.input, "plant.output": roles.output,
                 "plant.velocity": roles.velocity, "plant.disturbance": roles.disturbance,
                 **{f"plant.record[{i}]": name for i, name in enumerate(roles.record)}}
        for key, name in named.items():
            if name in self.system.transformed_connectors:
                raise ScenarioError(
                    f"{self.system.source}: the connection of system connector {name!r} has a "
                    "LinearTransformation, which gpi-cosim does not apply to the loop's "
                    "signals", source=source, key=key,
                    fix=f"name its component variable ({self.system.connectors[name]}) and "
                    "put the transformation in the controller's model, or remove it")
        super().check_roles(roles, source, input_quantity, output_quantity)

    def check_settable(self, names, source: str, keys=None) -> None:
        """:meth:`RoleChecks.check_settable` of ``names`` (the scenario's dotted
        ``plant.parameters``), after the components' own bindings: those declared inline
        (``plant.components[i].parameters``), each named by its own key, and an SSP
        file's (SSD or SSV), named by the system's file (a value its variable's type
        cannot hold, before any run)."""
        for inline in (True, False):
            parts = [c for c in self.system.components if (c.key is not None) == inline]
            bindings = {f"{c.path}.{name}": f"{c.key}.parameters.{name}" if inline else
                        f"the parameter binding of {c.path}.{name}"
                        for c in parts for name in c.parameters}
            values = {f"{c.path}.{name}": value for c in parts
                      for name, value in c.parameters.items()}
            super().check_settable(values, source if inline else self.system.source,
                                   bindings)
        super().check_settable(names, source, keys)

    def variable(self, name: str, key: str = "plant", causality: str | None = None):
        """The component variable at the dotted ``name`` (a connector's path too).

        Raises
        ------
        FmuError
            Naming ``key`` and the closest dotted names (of ``causality`` first, if given).
        """
        try:
            return self._variables[name][1]
        except KeyError:
            close = closest_names(name, {n: v.causality for n, (_, v) in
                                         self._variables.items()}, causality)
            raise FmuError(f"the system {self.system.name!r} has no variable '{name}'", key=key,
                           fix=f"{close} (`gpi-cosim inspect {self.path}` lists all)") from None

    def _locate(self, name: str, key: str = "plant") -> tuple[str, int]:
        """``(component path, value reference)`` of a dotted name."""
        variable = self.variable(name, key)
        return self._variables[name][0], variable.valueReference

    def locate(self, name: str, key: str = "plant") -> tuple[str, int]:
        """``(component path, value reference)`` of the dotted ``name``."""
        return self._locate(name, key)

    @property
    def group(self):
        """The coupled ME components (a :class:`~gpi_cosim.system.coupled.CoupledModelExchange`)
        once started, or None when fewer than two components are ME."""
        return self._group

    def _local(self, name: str, key: str = "plant") -> tuple[str, str]:
        """``(component path, the component's own name for the variable)``."""
        variable = self.variable(name, key)
        path = self._variables[name][0]
        return path, variable.name[len(path) + 1:]

    def _grouped(self, names, key: str) -> dict[str, list[tuple[int, int]]]:
        """Component path -> [(position in ``names``, value reference)]."""
        groups: dict[str, list[tuple[int, int]]] = defaultdict(list)
        for position, name in enumerate(names):
            path, reference = self._locate(name, key)
            groups[path].append((position, reference))
        return groups

    def si_conversion(self, name: str, quantity: str, key: str) -> tuple[float, float]:
        """``(factor, offset)`` to SI, from the component's own unit definitions."""
        path, local = self._local(name, key)
        return self.plants[path].si_conversion(local, quantity, key)

    # --- connections ------------------------------------------------------------------------
    def _check_connections(self) -> None:
        """Each connection joins an output or parameter (or a free input fanned out to
        others) to an input; one driver per input."""
        drivers: dict[str, str] = {}
        self.scales = {}
        for connection in self.system.connections:
            where = connection.origin or self.system.source
            source = self.variable(connection.source, f"{where}: connection from")
            target = self.variable(connection.target, f"{where}: connection to")
            if source.causality not in ("output", "parameter", "calculatedParameter",
                                        "structuralParameter", "input"):
                raise ScenarioError(f"{where}: connection from {connection.source!r}: it is "
                                    f"{with_article(source.causality)}, not an output; connect "
                                    "an output")
            if target.causality != "input":
                raise ScenarioError(f"{where}: connection to {connection.target!r}: it is "
                                    f"{with_article(target.causality)}, not an input; connect to "
                                    "an input")
            for name, variable in ((connection.source, source), (connection.target, target)):
                _require_float64(variable, name, where)
            if connection.target in drivers:
                raise ScenarioError(f"{where}: {connection.target!r} is driven twice (from "
                                    f"{drivers[connection.target]!r} and "
                                    f"{connection.source!r}); keep one connection")
            drivers[connection.target] = connection.source
            self.scales[connection] = self._scale(connection, source, target, where)
        cycle = self._feedthrough_cycle()
        if cycle:
            raise ScenarioError(f"{self.system.source}: algebraic loop {' → '.join(cycle)}: "
                                "each of these outputs depends on an input at the same "
                                "instant; break the cycle (an FMU with a state in between)")

    def _scale(self, connection, source, target, where: str) -> tuple[float, float]:
        """``(factor, offset)`` with ``target = factor · source + offset`` in the two FMUs'
        units: the connection's own, after the conversion between the variables' units
        unless it holds it already (an SSD's)."""
        if connection.units_applied:
            return connection.factor, connection.offset
        ends = []
        for name, variable in ((connection.source, source), (connection.target, target)):
            unit = declared_unit(variable)
            definitions = {u.name: u.baseUnit for u in
                           self.plants[self._variables[name][0]].description.unitDefinitions
                           if u.baseUnit is not None}
            try:
                ends.append(unit_scale(unit, definitions) if unit else None)
            except UnitError as error:
                raise ScenarioError(f"{where}: {name!r}: {error}") from None
        if None in ends:  # a variable without a unit takes the other's
            return connection.factor, connection.offset
        (exp_s, f_s, o_s), (exp_t, f_t, o_t) = ends
        if exp_s != exp_t:
            raise ScenarioError(f"{where}: {connection.source!r} ({source.unit or '?'}) "
                                f"cannot drive {connection.target!r} ({target.unit or '?'}): "
                                "their units are of different quantities; connect variables "
                                "of one quantity")
        # SI = f_s·x + o_s; the target's unit: (SI − o_t)/f_t; then factor·… + offset
        factor = connection.factor * f_s / f_t
        return factor, connection.factor * (o_s - o_t) / f_t + connection.offset

    def _feedthrough(self, path: str) -> dict[str, list[str]]:
        """Within component ``path``: input name -> outputs that depend on it directly."""
        description = self.plants[path].description
        inputs = [v.name for v in description.modelVariables if v.causality == "input"]
        edges: dict[str, list[str]] = defaultdict(list)
        for unknown in description.outputs:
            depends = unknown.dependencies
            sources = inputs if depends is None else \
                [v.name for v in depends if v.causality == "input"]
            for name in sources:
                edges[f"{path}.{name}"].append(f"{path}.{unknown.variable.name}")
        return edges

    def _feedthrough_cycle(self) -> list[str]:
        """A cycle of connections and direct feedthrough, as dotted names; empty if none."""
        graph: dict[str, list[str]] = defaultdict(list)
        for path in self.plants:
            for name, outputs in self._feedthrough(path).items():
                graph[name] += outputs
        for connection in self.system.connections:
            graph[self.variable(connection.source).name].append(
                self.variable(connection.target).name)
        state: dict[str, int] = {}

        def visit(node, trail):
            state[node] = 1
            for nxt in graph.get(node, ()):
                if state.get(nxt) == 1:
                    return trail[trail.index(nxt):] + [nxt] if nxt in trail else [node, nxt]
                if nxt not in state and (found := visit(nxt, trail + [nxt])):
                    return found
            state[node] = 2
            return []

        for node in list(graph):
            if node not in state and (found := visit(node, [node])):
                return found
        return []

    def _step_order(self) -> list[str]:
        """Components in topological order of the connections; a cycle is broken at the
        component declared first."""
        paths = list(self.plants)
        feeds = {path: set() for path in paths}
        for connection in self.system.connections:
            source = self._variables[connection.source][0]
            target = self._variables[connection.target][0]
            if source != target:
                feeds[target].add(source)
        order: list[str] = []
        while len(order) < len(paths):
            ready = [p for p in paths if p not in order and feeds[p] <= set(order)]
            order.append(ready[0] if ready else next(p for p in paths if p not in order))
        return order

    # --- running ----------------------------------------------------------------------------
    def start(self, values: dict[str, float] | None = None, start_time: float = 0.0,
              stop_time: float | None = None) -> None:
        """(Re)initialize every component: its bindings, then the scenario's ``values``
        (dotted names) over them; then the connected inputs from the outputs at start."""
        own = {c.path: dict(c.parameters) for c in self.system.components}
        for name, value in (values or {}).items():
            path, local = self._local(name, "plant.parameters")
            own[path][local] = value
        for component in self.system.components:
            self.plants[component.path].start(own[component.path], start_time, stop_time)
        for feed in self._feeds(set()).values():
            if (code := feed()) >= FMI_FAILURE:
                raise self.fail(f"setting the connected inputs at t = {start_time:g} s", code)
        if self.coupled:
            from gpi_cosim.system.coupled import CoupledModelExchange

            self._group = CoupledModelExchange(
                {p: self.plants[p] for p in self.coupled}, self._group_feeds(),
                self._tolerance, start_time, self.system.source)

    def _group_feeds(self) -> list[tuple[str, object]]:
        """``(path, feed)`` of the connections inside the coupled ME group, in step order,
        without those into an input the loop drives (its signal replaces them)."""
        inner = self._feeds(self._loop_inputs, within=True)
        return [(p, inner[p]) for p in self.order if p in inner]

    def set_parameters(self, values: dict[str, float], time: float) -> None:
        """Change tunable parameters (dotted names) mid-run at ``time`` [s]."""
        own: dict[str, dict[str, float]] = defaultdict(dict)
        for name, value in values.items():
            path, local = self._local(name, "events")
            own[path][local] = value
        for path, local_values in own.items():
            self.plants[path].set_parameters(local_values, time)

    def get(self, names) -> list[float]:
        """Current values of the named variables (slow path)."""
        names = list(names)
        out = [0.0] * len(names)
        for path, group in self._grouped(names, "plant").items():
            values = self.plants[path].adapter.get_values([r for _, r in group])
            for (position, _), value in zip(group, values, strict=True):
                out[position] = value
        return out

    def reader(self, names):
        """``(read, values)``: ``read()`` fills ``values`` with the named outputs."""
        return self._bound(list(names), "reader", True)

    def writer(self, names):
        """``(write, values)``: ``write()`` sends ``values`` to the named inputs; the loop
        drives them, so their connections no longer do."""
        names = list(names)  # added to those of earlier writers: a connection stays replaced
        self._loop_inputs |= {self.variable(name, "plant.input").name for name in names}
        for connection in self.system.connections:
            target = self.variable(connection.target).name
            if target in self._loop_inputs and target not in self._replaced:
                self._replaced.add(target)
                warnings.warn(f"{self.system.source}: {target!r} is driven by the loop, so its "
                              f"connection from {connection.source!r} is replaced",
                              ReplacedConnection, stacklevel=2)
        if self._group is not None:  # the joint ODE no longer applies them either
            self._group.feeds = self._group_feeds()
        for cell in self._steppers:  # nor do steppers made before this writer
            cell[0] = self._stepper()
        return self._bound(names, "writer", False)

    def _bound(self, names, kind: str, reading: bool):
        values = (ctypes.c_double * max(len(names), 1))()
        parts = []
        for path, group in self._grouped(names, "plant").items():
            call, local = getattr(self.plants[path].adapter, kind)([r for _, r in group])
            parts.append((path, call, local, [p for p, _ in group]))

        def run() -> int:
            for path, call, local, positions in parts:
                if not reading:
                    for i, position in enumerate(positions):
                        local[i] = values[position]
                if (code := call()) >= FMI_FAILURE:
                    self._failed = path
                    return code
                if reading:
                    for i, position in enumerate(positions):
                        values[position] = local[i]
            return 0
        return run, values

    def _feeds(self, skipped: set[str], within: bool | None = None) -> dict[str, object]:
        """Component path -> ``feed() -> status`` setting its connected inputs from their
        sources' current outputs (``target = factor · source + offset``).

        ``skipped`` are inputs the loop drives. ``within`` True keeps only connections
        between two coupled ME components, False only the others, None all.
        """
        return {path: self._feed(path, connections)
                for path, connections in self._fed(skipped, within).items()}

    def _fed(self, skipped: set[str], within: bool | None = None) -> dict[str, list]:
        """Component path -> the connections into its inputs (see :meth:`_feeds`)."""
        fed = {}
        for path in self.plants:
            connections = [c for c in self.system.connections
                           if self._variables[c.target][0] == path
                           and self.variable(c.target).name not in skipped
                           and (within is None or within == self._internal(c))]
            if connections:
                fed[path] = connections
        return fed

    def _internal(self, connection) -> bool:
        """Whether both ends are components of the coupled ME group."""
        return {self._variables[connection.source][0],
                self._variables[connection.target][0]} <= set(self.coupled)

    def _feed_layout(self, connections) -> tuple[dict[str, list[int]], list[tuple], list[int]]:
        """``(sources, plan, targets)`` of a feed: the value references read of each source
        component (in order of first use), ``(source path, index there, factor, offset)``
        of each connection, and the target component's value references."""
        sources: dict[str, list[int]] = {}
        plan = []
        for connection in connections:
            source_path, reference = self._locate(connection.source)
            sources.setdefault(source_path, []).append(reference)
            plan.append((source_path, len(sources[source_path]) - 1,
                         *self.scales[connection]))
        return sources, plan, [self._locate(c.target)[1] for c in connections]

    def _feed(self, path: str, connections):
        sources, plan, targets = self._feed_layout(connections)
        reads = {p: self.plants[p].adapter.reader(refs) for p, refs in sources.items()}
        write, inputs = self.plants[path].adapter.writer(targets)
        steps = [(reads[p][1], i, f, o) for p, i, f, o in plan]

        def feed() -> int:
            for source_path, (read, _) in reads.items():
                if (code := read()) >= FMI_FAILURE:
                    self._failed = source_path
                    return code
            for j, (values, i, factor, offset) in enumerate(steps):
                inputs[j] = factor * values[i] + offset
            if (code := write()) >= FMI_FAILURE:
                self._failed = path
            return code
        return feed

    # --- the loop in C ---------------------------------------------------------------------
    def native_handles(self):
        """The system as the loop in C sees it: handles of interface ``"system"``, whose
        calls come per run from :meth:`native_program`."""
        from gpi_cosim.fmi.adapters import NativeHandles

        return NativeHandles(2, "system", 0, {})

    def native_program(self, read_names, write_names):
        """The calls of :meth:`reader`, :meth:`writer` and :meth:`stepper` for the loop in
        C (:func:`gpi_cosim.system.native_program.system_program`)."""
        from gpi_cosim.system.native_program import system_program

        return system_program(self, read_names, write_names)

    def stepper(self):
        """``step(t, h) -> status``: every component from t [s] by h [s], coupled as
        :attr:`coupling` says; a writer made after it replaces its connections from the
        next step on."""
        cell = [self._stepper()]
        self._steppers.append(cell)
        return lambda t, h: cell[0](t, h)

    def _stepper(self):
        """:meth:`stepper`'s step for the loop's inputs as they are now."""
        feeds = self._feeds(self._loop_inputs, within=False if self.coupled else None)
        steps = []
        for path in self.order:
            if path not in self.coupled:
                steps.append((path, [feeds[path]] if path in feeds else [],
                              self.plants[path].stepper()))
            elif path == next(p for p in self.order if p in self.coupled):
                steps.append((path, [feeds[p] for p in self.coupled if p in feeds],
                              lambda t, h: self._group.step(t, h)))
        jacobi = self.coupling == "jacobi"

        def step(t: float, h: float) -> int:
            if jacobi:
                for _, component_feeds, _ in steps:
                    for feed in component_feeds:
                        if (code := feed()) >= FMI_FAILURE:
                            return code
            for path, component_feeds, advance in steps:
                for feed in () if jacobi else component_feeds:
                    if (code := feed()) >= FMI_FAILURE:
                        return code
                if (code := advance(t, h)) >= FMI_FAILURE:
                    self._failed = path
                    return code
            return 0
        return step

    @property
    def unzip_dir(self) -> str:
        """The first component's extraction folder (each is extracted once per worker)."""
        return self.plants[self.system.components[0].path].unzip_dir

    def fail(self, what: str, status: int) -> FmuError:
        """An FmuError naming the component whose call failed."""
        return self.plants[self._failed].fail(f"{what} (component {self._failed})", status)

    def close(self) -> None:
        """Close every open component."""
        for plant in self.plants.values():
            try:
                plant.close()
            except Exception:  # noqa: BLE001 - close the others all the same
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
