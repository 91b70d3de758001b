"""The connectors and connections of an SSD's systems, flattened to component variables.

:class:`Wiring` holds the part of :mod:`gpi_cosim.system.ssp` that reads each system's
``ssd:Connectors`` and ``ssd:Connections``, then flattens them:

- **Connections** go from the connector that sends to the one that receives, whatever
  their start and end (:func:`role`). Each is an :class:`Edge`, ``target = factor ·
  source + offset``: the unit conversion between its ends' units (the connectors', SSP's
  "unit of the entity"), then its ``LinearTransformation``; the transformation alone
  with ``suppressUnitConversion="true"``. Chains through system connectors are followed
  to component variables (:meth:`Wiring.flatten`).
- **Slips the schema cannot catch**, each a one-line warning (an error if strict): a
  component's connector declaring another unit than its FMU declares for the variable,
  an unconnected one naming no variable of its FMU, and one of kind ``inout``, which
  SSP allows a signal dictionary's connectors only: an FMU's connector is of its
  variable's causality, so it is read as that (:meth:`Wiring.connectors`).

What it needs of the components (their FMU's variables, how messages name them) comes
through :class:`ComponentFmus`, which the SSP reader implements.

Imports: errors, system.fmu_units, system.model, system.ssp_xml.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import namedtuple
from typing import Protocol

from gpi_cosim.errors import ScenarioError, nonconformant
from gpi_cosim.system.fmu_units import DeclaredUnits
from gpi_cosim.system.model import Connection
from gpi_cosim.system.ssp_xml import (
    REALS,
    RECEIVES,
    SENDS,
    Doc,
    UnitScale,
    attribute,
    attribute_float,
    convert,
    find_all,
    local_name,
    unit_of,
)

#: A connector: its dotted ``path``, ``kind`` (as read), ``unit`` (None: none declared),
#: ``component`` (True: of a component, so a variable of its FMU), ``where`` it is
#: declared (``FILE:LINE``) and the kind it is ``written`` as, if not the one read.
Node = namedtuple("Node", "path kind unit component where written", defaults=(None,))
#: ``target = factor · source + offset``, declared at ``where``; ``linear``: with a
#: LinearTransformation that is not the identity.
Edge = namedtuple("Edge", "source target factor offset where linear", defaults=(False,))


class ComponentFmus(Protocol):
    """What :class:`Wiring` asks of the SSP reader about its components."""

    def owner(self, path: str) -> str | None:
        """The component whose variable ``path`` is, or None."""

    def declared_if_readable(self, component: str) -> DeclaredUnits | None:
        """The variables of ``component``'s FMU; None if its description cannot be read."""

    def shown(self, component: str) -> str:
        """How messages name ``component``'s FMU (``resources/arm.fmu``)."""


class Wiring:
    """The connectors and connections of one SSD, read system by system, then flattened.

    Parameters
    ----------
    doc : Doc
        The SSD, for ``FILE:LINE`` in messages.
    units : dict of str to UnitScale
        The SSD's ``ssd:Units``.
    strict : bool
        Raise instead of warning at a slip the schema cannot catch.
    fmus : ComponentFmus
        The components' FMUs.
    """

    def __init__(self, doc: Doc, units: dict[str, UnitScale], strict: bool,
                 fmus: ComponentFmus):
        self.doc, self.units, self.strict, self.fmus = doc, units, strict, fmus
        self.nodes: dict[str, Node] = {}
        self.incoming: dict[str, Edge] = {}
        self.outgoing: dict[str, list[Edge]] = {}

    def connectors(self, elem: ET.Element, prefix: str, component: bool) -> dict[str, Node]:
        """The connectors of the element ``elem`` at ``prefix`` (``"SuT.motor."``); a
        component's connector of kind ``inout`` as its FMU variable's causality (read
        the component first)."""
        out = {}
        for connector in find_all(elem, "ssd:Connectors"):
            name, unit = attribute(self.doc, connector, "name"), connector.get("unit")
            for typed in connector:
                if local_name(typed) in REALS and typed.get("unit"):
                    unit = typed.get("unit")
            written = connector.get("kind", "unspecified")
            kind = self._inout(connector, prefix + name, prefix[:-1]) \
                if component and written == "inout" else written
            out[name] = self.nodes[prefix + name] = Node(
                prefix + name, kind, unit, component, self.doc.where(connector),
                written if kind != written else None)
        return out

    def _inout(self, connector: ET.Element, path: str, component: str) -> str:
        """The kind an FMU component's ``inout`` connector is read as: its variable's
        causality if that is a kind connections use, else ``inout`` (start to end).

        SSP: "for referenced FMUs it must match the [...] causality", "the kind inout not
        being valid for either FMI 3.0, 2.0, or 1.0". The intent is clear from the FMU:
        a one-line warning, a ScenarioError if strict.
        """
        declared = self.fmus.declared_if_readable(component)
        causality = declared.causalities.get(path[len(component) + 1:]) if declared else None
        kind = causality if causality in SENDS + RECEIVES else None
        anyway = "its connections are read from start to end"
        if kind:
            anyway, fix = (f'read as kind="{kind}", its FMU variable\'s causality: write that',
                           f'write kind="{kind}", its FMU variable\'s causality')
        elif causality:  # a local or independent variable: no connector kind names it
            article = "an" if causality[0] in "aeiou" else "a"  # a local, an independent
            fix = (f"its FMU variable is {article} {causality}, which no SSP kind names: "
                   "connect an input, output or parameter of the FMU instead")
        elif declared:
            fix = "name a variable of its FMU, and write that variable's causality as its kind"
        else:
            fix = "write the kind of the FMU variable it names (input, output, parameter, ...)"
        nonconformant(f"{self.doc.where(connector)}: connector {path!r} of component "
                      f"{component!r} ({self.fmus.shown(component)}) is of kind \"inout\", "
                      "which SSP allows a signal dictionary's connectors, not an FMU's (whose "
                      "kinds are its variables' causalities)", ScenarioError,
                      read_anyway=anyway, fix=fix, strict=self.strict, stacklevel=5)
        return kind or "inout"

    def connection(self, elem: ET.Element, own: dict[str, Node],
                   children: dict[str, dict[str, Node]], label: str) -> None:
        """Add the edge of one ``ssd:Connection``, from the sender to the receiver."""
        where = self.doc.where(elem)
        ends = []
        for side in ("start", "end"):
            element = elem.get(side + "Element")
            name = attribute(self.doc, elem, side + "Connector")
            if element and element not in children:
                raise ScenarioError(f"{where}: {side}Element {element!r} is no element of "
                                    f"{label}; one of {', '.join(children) or '(none)'}")
            table, owner = (children[element], f"element {element!r}") if element else (own, label)
            if name not in table:
                raise ScenarioError(f"{where}: {side}Connector {name!r} is no connector of "
                                    f"{owner} (its connectors: {', '.join(table) or 'none'}); "
                                    "declare it in its <ssd:Connectors>")
            ends.append((table[name], role(table[name].kind, inside=not element)))
        (a, role_a), (b, role_b) = ends
        if role_a is not None and role_a == role_b:
            raise ScenarioError(f"{where}: the connection joins {a.path!r} ({_kind(a)}) and "
                                f"{b.path!r} ({_kind(b)}), which both "
                                f"{'send' if role_a == 'out' else 'receive'}; connect a "
                                "sender to a receiver")
        if role_a == "in" or role_b == "out":
            a, b = b, a
        self._add_edge(elem, a, b, where)

    def _add_edge(self, elem: ET.Element, source: Node, target: Node, where: str) -> None:
        factor, offset = 1.0, 0.0
        for transformation in elem:
            if local_name(transformation) == "LinearTransformation":
                factor = attribute_float(self.doc, transformation, "factor", 1.0)
                offset = attribute_float(self.doc, transformation, "offset", 0.0)
            elif local_name(transformation).endswith("MappingTransformation"):
                raise ScenarioError(f"{self.doc.where(transformation)}: "
                                    f"<{local_name(transformation)}> is not supported; map the "
                                    "values in a component")
        suppress = elem.get("suppressUnitConversion", "false").strip() in ("true", "1")
        if suppress:
            units = (1.0, 0.0)
        else:
            units = convert(self._end_unit(source, where), self._end_unit(target, where),
                            self.units, where)
        if target.path in self.incoming:
            first = self.incoming[target.path]
            raise ScenarioError(f"{where}: {target.path!r} has two drivers, {first.source!r} "
                                f"({first.where}) and {source.path!r}; remove one of the "
                                "connections")
        edge = Edge(source.path, target.path, factor * units[0], factor * units[1] + offset,
                    where, (factor, offset) != (1.0, 0.0))
        self.incoming[target.path] = edge
        self.outgoing.setdefault(source.path, []).append(edge)

    def _end_unit(self, node: Node, where: str) -> str | None:
        """The unit a connection's end carries its value in: its connector's (SSP: "the
        unit of the entity"). A component's connector that declares another unit than its
        FMU declares for the variable is a one-line warning (an error with ``--strict``):
        the connection converts from the connector's unit, so one of the two is wrong."""
        if not node.component or not node.unit:
            return node.unit
        component = self.fmus.owner(node.path)
        declared = self.fmus.declared_if_readable(component)
        unit = declared.units.get(node.path[len(component) + 1:]) if declared else None
        if unit is None or unit == node.unit:
            return node.unit
        try:
            ssd, fmu = (unit_of(u, d, where) for u, d in ((node.unit, self.units),
                                                             (unit, declared.definitions)))
        except ScenarioError:  # a unit neither file defines: the connection says so, if used
            return node.unit
        if ssd[0] == fmu[0] and all(math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-15)
                                    for a, b in zip(ssd[1:], fmu[1:], strict=True)):
            return node.unit  # another name of the same unit
        nonconformant(f"{where}: connector {node.path!r} declares unit {node.unit!r}, but the "
                      f"FMU of component {component!r} ({self.fmus.shown(component)}) "
                      f"declares {unit!r} for that variable", ScenarioError,
                      read_anyway=f"the connection converts from the connector's {node.unit!r}",
                      fix="declare the FMU's unit on the connector, or none", strict=self.strict,
                      stacklevel=4)
        return node.unit

    def check_unconnected(self) -> None:
        """A component's connector that nothing connects and that names no variable of
        its FMU (a stale connector, a typo): a one-line warning (an error with
        ``--strict``); one that is connected fails when the system is opened."""
        for node in self.nodes.values():
            if not node.component or node.path in self.incoming or node.path in self.outgoing:
                continue
            component = self.fmus.owner(node.path)
            declared = self.fmus.declared_if_readable(component)
            if declared is None or node.path[len(component) + 1:] in declared.units:
                continue
            nonconformant(f"{node.where}: connector {node.path!r} names no variable of the "
                          f"FMU of component {component!r} ({self.fmus.shown(component)})",
                          ScenarioError, read_anyway="it is ignored", fix="remove the "
                          "connector or name one of the FMU's variables", strict=self.strict,
                          stacklevel=4)

    def root(self, path: str) -> tuple[str, float, float]:
        """``(root, factor, offset)``: the connector driving ``path``, through chains."""
        factor, offset, seen = 1.0, 0.0, [path]
        while path in self.incoming:
            edge = self.incoming[path]
            factor, offset, path = factor * edge.factor, factor * edge.offset + offset, edge.source
            if path in seen:
                raise ScenarioError(f"{edge.where}: the connections form a loop through "
                                    f"{', '.join(seen)}; remove one")
            seen.append(path)
        return path, factor, offset

    def driven(self, path: str) -> list[tuple[str, float, float]]:
        """The component variables ``path`` drives, with ``variable = f · path + o``."""
        out, stack, seen = [], [(path, 1.0, 0.0)], set()
        while stack:
            at, factor, offset = stack.pop()
            seen.add(at)
            if self.nodes[at].component and at != path:
                out.append((at, factor, offset))
                continue
            for edge in reversed(self.outgoing.get(at, [])):
                if edge.target not in seen:
                    stack.append((edge.target, edge.factor * factor,
                                  edge.factor * offset + edge.offset))
        return out

    def flatten(self) -> tuple[list[Connection], dict[str, str], dict[str, tuple]]:
        """The connections between component variables, each system connector's variable
        and the conversion to it (``connector_scales``). A free input (driven by no
        component) fanning out to several inputs: connections from the first of them."""
        connections, free = [], {}
        for target, edge in self.incoming.items():
            if not self.nodes[target].component:
                continue
            root, factor, offset = self.root(target)
            if self.nodes[root].component:
                connections.append(Connection(root, target, factor, offset, edge.where, True))
            else:
                free.setdefault(root, []).append((target, factor, offset, edge.where))
        for targets in free.values():  # a free input driving several: from the first
            first, f0, o0, where = targets[0]
            if f0 == 0.0:
                raise ScenarioError(f"{where}: a LinearTransformation factor of 0 makes "
                                    f"{first!r} constant; remove it")
            connections += [Connection(first, t, f / f0, o - f * o0 / f0, w, True)
                            for t, f, o, w in targets[1:]]
        connectors, scales = {}, {}
        for node in self.nodes.values():
            if node.component:
                continue
            root, factor, offset = self.root(node.path)
            up = (root, factor, offset) if self.nodes[root].component else None
            down = [(v, 1.0 / f, -o / f) for v, f, o in self.driven(node.path)[:1] if f]
            down = down[0] if down else None
            found = (down or up) if node.kind in RECEIVES else (up or down)
            if found:
                connectors[node.path], scales[node.path] = found[0], found[1:]
        return connections, connectors, scales


def role(kind: str, inside: bool) -> str | None:
    """``"out"`` if a connector of ``kind`` sends, ``"in"`` if it receives, else None
    (seen from inside its system if ``inside``: the other way round)."""
    sent = "out" if kind in SENDS else "in" if kind in RECEIVES else None
    return {"out": "in", "in": "out"}.get(sent) if inside else sent


def _kind(node: Node) -> str:
    """A connector's kind for messages: ``output``, ``inout, read as output``."""
    return f"{node.written}, read as {node.kind}" if node.written else node.kind
