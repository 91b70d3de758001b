"""A system from an SSP 1.0 or 2.0 archive (``.ssp``) or ``.ssd`` file: :func:`read_system`.

The XML is parsed by :mod:`xml.parsers.expat` into an ElementTree, noting each element's
line (:class:`Doc`), and validated with ``xmlschema`` against the official XSDs of its
``version`` (``schemas/1.0`` from fmpy, ``schemas/2.0`` from the Modelica Association):
a violation is a :class:`SchemaWarning` naming ``FILE:LINE`` (a ScenarioError if
``strict``). The system is flattened into a :class:`~gpi_cosim.system.model.System`:

- **Paths** are dotted from the top-level system (its name left out): ``SuT.motor``,
  ``SuT.U`` (connector U of subsystem SuT), ``U`` (of the top-level system).
- **Connections** go from the connector that sends to the one that receives, whatever
  their start and end: a component's (or subsystem's) output or calculatedParameter
  sends, its input or parameter receives; a system's own connector, seen from inside,
  the other way round (other kinds: start sends). Chains through system connectors are
  followed to component variables, each step's conversion composed into
  ``target = factor · source + offset``. One step is the unit conversion between the
  two connectors' units (SI = factor · value + offset of each unit, from ``ssd:Units``,
  else :data:`gpi_cosim.fmi.units.UNITS`), then the ``LinearTransformation``; with
  ``suppressUnitConversion="true"`` the transformation alone. A free input (driven by
  no component) fanning out to several inputs: connections from the first of them.
- **Connectors** resolve to a component variable: an input or parameter to the first one
  it drives, others to the one driving it (else the other way); ``connector_scales``
  keeps the conversion.
- **Parameter bindings** (inline ``ssv:ParameterSet`` or an external ``.ssv``, names
  after the binding's ``prefix``): a binding of a component names its variables; a
  binding of a system names ``element path.variable`` or a system connector (which
  binds the variables it drives). A value with a unit goes to the unit of the variable's
  connector if it declares one, else to SI (our FMUs are SI); one without is kept. Later
  bindings of an element override earlier ones, an outer system's those of inner
  elements (SSP's rule); names matching nothing are ignored with a warning (SSP: ignored).
- ``DefaultExperiment``: start and stop time kept, annotations ignored. FMUs are not
  opened, only found; an ``.ssp``'s are unpacked into ``unpack_dir`` (default: a new
  folder of ``$TMPDIR``) once the whole system has been read.

Imports: errors, fmi.units, fmi.build (a built-in component, on use), system.model,
system.ssp_xml.
"""

from __future__ import annotations

import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections import namedtuple
from dataclasses import replace
from pathlib import Path

from gpi_cosim.errors import STRICT, ScenarioError
from gpi_cosim.system.model import Component, Connection, System
from gpi_cosim.system.ssp_xml import (
    FMU_TYPE,
    IMPLEMENTATION,
    INTEGERS,
    NS,
    REALS,
    RECEIVES,
    SENDS,
    Doc,
    Files,
    SchemaWarning,
    UnitScale,
    attribute,
    attribute_float,
    convert,
    document_version,
    find_all,
    local_name,
    parse,
    unit_definitions,
    unit_of,
    validate,
)

__all__ = ["SchemaWarning", "read_system"]


def read_system(path: Path, strict: bool | None = None, *, unpack_dir: Path | None = None
                ) -> System:
    """Read an ``.ssp`` archive or an ``.ssd`` file (resources beside it) into a System.

    Parameters
    ----------
    path : Path
        The ``.ssp`` (a zip with ``SystemStructure.ssd`` at its root) or ``.ssd`` file.
    strict : bool, optional
        Raise on a schema violation instead of warning; :data:`gpi_cosim.errors.STRICT`
        (``--strict``) if None.
    unpack_dir : Path, optional
        Where an ``.ssp``'s FMUs are unpacked; a new folder of ``$TMPDIR`` if None.

    Returns
    -------
    System
        Flattened: component FMUs, connections between component variables, connectors.

    Raises
    ------
    ScenarioError
        One line naming the file (and line) and the fix: not XML, not an SSD, an unknown
        version, a missing resource, an unknown element or connector, a unit mismatch,
        two drivers of one input; a schema violation if ``strict``.
    """
    strict, files = STRICT.get() if strict is None else strict, Files(Path(path))
    doc = parse(files.read(files.ssd, "the SSD"), files.label(files.ssd))
    version = document_version(doc, "ssd:SystemStructureDescription")
    validate(doc, doc.root, "Description", version, strict)
    system = _Reader(files, doc, strict).read()
    if files.zip is None:
        return system
    folder = Path(unpack_dir) if unpack_dir else Path(tempfile.mkdtemp(prefix="gpi-cosim-ssp-"))
    return replace(system, components=tuple(
        c if c.fmu is None else replace(c, fmu=files.unpack(c.fmu, folder))
        for c in system.components))


#: A component ``source`` of this scheme names a built-in plant (``gpi-cosim:DCMotorElectrics``),
#: built on first use: our own scenarios ship an SSD without FMU binaries.
BUILT_IN = "gpi-cosim:"


def _built_in(name: str, where: str) -> str:
    from gpi_cosim.fmi.build import plant_names

    if name not in plant_names():
        raise ScenarioError(f"{where}: source {BUILT_IN}{name}: no such built-in plant; one of "
                            f"{', '.join(plant_names())}")
    return name


_Node = namedtuple("_Node", "path kind unit component")
#: ``target = factor · source + offset``, declared at ``where``.
_Edge = namedtuple("_Edge", "source target factor offset where")


class _Reader:
    """Walks an SSD's systems, then flattens connections, connectors and bindings."""

    def __init__(self, files: Files, doc: Doc, strict: bool):
        self.files, self.doc, self.strict = files, doc, strict
        self.units = unit_definitions(doc, find_all(doc.root, "ssd:Units"))
        self.nodes: dict[str, _Node] = {}
        self.incoming: dict[str, _Edge] = {}
        self.outgoing: dict[str, list[_Edge]] = {}
        self.components: dict[str, tuple[str | None, str, str | None]] = {}
        self.bindings: list[tuple[int, str, bool, ET.Element]] = []  # level, owner, ...

    def read(self) -> System:
        top = self.doc.root.find("ssd:System", NS)
        if top is None:
            raise ScenarioError(f"{self.doc.where(self.doc.root)}: the SSD has no <ssd:System>; "
                                "add the top-level system")
        self._system(top, "", 0)
        connections, connectors, scales = self._flatten()
        parameters = self._parameters()
        base = Path() if self.files.zip else self.files.path.parent
        components = tuple(Component(path, base / rel if rel else None, model, impl,
                                     parameters.get(path, {}))
                           for path, (rel, impl, model) in self.components.items())
        experiment = self.doc.root.find("ssd:DefaultExperiment", NS)
        times = [attribute_float(self.doc, experiment, k, None) if experiment is not None else None
                 for k in ("startTime", "stopTime")]
        return System(attribute(self.doc, top, "name"), components, tuple(connections),
                      connectors, scales, str(self.files.path), times[0], times[1])

    def _system(self, elem: ET.Element, prefix: str, level: int) -> dict[str, _Node]:
        """Read the system ``elem`` at ``prefix`` (``""`` or ``"SuT."``); its connectors."""
        own = self._connectors(elem, prefix, component=False)
        children: dict[str, dict[str, _Node]] = {}
        for child in find_all(elem, "ssd:Elements"):
            name, kind = attribute(self.doc, child, "name"), local_name(child)
            if name in children:
                raise ScenarioError(f"{self.doc.where(child)}: a second element {name!r} in "
                                    f"one system; rename one")
            if kind == "Component":
                children[name] = self._connectors(child, f"{prefix}{name}.", component=True)
                self._component(child, prefix + name, level + 1)
            elif kind == "System":
                children[name] = self._system(child, f"{prefix}{name}.", level + 1)
        self.bindings += [(level, prefix, False, b)
                          for b in find_all(elem, "ssd:ParameterBindings")]
        label = f"system {prefix[:-1]!r}" if prefix else f"top system {elem.get('name')!r}"
        for connection in find_all(elem, "ssd:Connections"):
            self._connection(connection, own, children, label)
        return own

    def _connectors(self, elem: ET.Element, prefix: str, component: bool) -> dict[str, _Node]:
        out = {}
        for connector in find_all(elem, "ssd:Connectors"):
            name, unit = attribute(self.doc, connector, "name"), connector.get("unit")
            for typed in connector:
                if local_name(typed) in REALS and typed.get("unit"):
                    unit = typed.get("unit")
            out[name] = self.nodes[prefix + name] = _Node(
                prefix + name, connector.get("kind", "unspecified"), unit, component)
        return out

    def _component(self, elem: ET.Element, path: str, level: int) -> None:
        where, kind = self.doc.where(elem), elem.get("type", FMU_TYPE)
        if kind != FMU_TYPE:
            raise ScenarioError(f"{where}: component {path!r} is of type {kind!r}; gpi-cosim "
                                f"takes FMUs ({FMU_TYPE}) only: inline the nested system")
        implementation = elem.get("implementation", "any")
        if implementation not in IMPLEMENTATION:
            raise ScenarioError(f"{where}: component {path!r} has implementation "
                                f"{implementation!r}; use one of {', '.join(IMPLEMENTATION)}")
        source = attribute(self.doc, elem, "source")
        if source.startswith(BUILT_IN):
            self.components[path] = (None, IMPLEMENTATION[implementation],
                                     _built_in(source[len(BUILT_IN):], where))
        else:
            rel = self.files.resolve(source, where)
            self.files.check(rel, f"the FMU of component {path!r}", where)
            self.components[path] = (rel, IMPLEMENTATION[implementation], None)
        self.bindings += [(level, path, True, b) for b in find_all(elem, "ssd:ParameterBindings")]

    def _connection(self, elem: ET.Element, own: dict[str, _Node],
                    children: dict[str, dict[str, _Node]], label: str) -> None:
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
            ends.append((table[name], _role(table[name].kind, inside=not element)))
        (a, role_a), (b, role_b) = ends
        if role_a is not None and role_a == role_b:
            raise ScenarioError(f"{where}: the connection joins {a.path!r} ({a.kind}) and "
                                f"{b.path!r} ({b.kind}), which both "
                                f"{'send' if role_a == 'out' else 'receive'}; connect a "
                                "sender to a receiver")
        if role_a == "in" or role_b == "out":
            a, b = b, a
        self._add_edge(elem, a, b, where)

    def _add_edge(self, elem: ET.Element, source: _Node, target: _Node, where: str) -> None:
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
        units = (1.0, 0.0) if suppress else convert(source.unit, target.unit, self.units, where)
        if target.path in self.incoming:
            first = self.incoming[target.path]
            raise ScenarioError(f"{where}: {target.path!r} has two drivers, {first.source!r} "
                                f"({first.where}) and {source.path!r}; remove one of the "
                                "connections")
        edge = _Edge(source.path, target.path, factor * units[0], factor * units[1] + offset,
                     where)
        self.incoming[target.path] = edge
        self.outgoing.setdefault(source.path, []).append(edge)

    def _root(self, path: str) -> tuple[str, float, float]:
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

    def _driven(self, path: str) -> list[tuple[str, float, float]]:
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

    def _flatten(self) -> tuple[list[Connection], dict[str, str], dict[str, tuple]]:
        connections, free = [], {}
        for target, edge in self.incoming.items():
            if not self.nodes[target].component:
                continue
            root, factor, offset = self._root(target)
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
            root, factor, offset = self._root(node.path)
            up = (root, factor, offset) if self.nodes[root].component else None
            down = [(v, 1.0 / f, -o / f) for v, f, o in self._driven(node.path)[:1] if f]
            down = down[0] if down else None
            found = (down or up) if node.kind in RECEIVES else (up or down)
            if found:
                connectors[node.path], scales[node.path] = found[0], found[1:]
        return connections, connectors, scales

    def _parameters(self) -> dict[str, dict[str, float]]:
        """Each component's bound values: inner levels first, so outer ones win."""
        out: dict[str, dict[str, float]] = {}
        for _, owner, component, binding in sorted(self.bindings, key=lambda b: -b[0]):
            where = self.doc.where(binding)
            if binding.get("sourceBase", "SSD") != "SSD" or \
                    find_all(binding, "ssd:ParameterMapping"):
                raise ScenarioError(f"{where}: parameter mappings and sources inside a "
                                    "component are not supported; bind an .ssv of the "
                                    "SSP with the FMU's variable names")
            doc, pset = self._parameter_set(binding, where)
            defined = {**self.units, **unit_definitions(doc, find_all(pset, "ssv:Units"))}
            prefix = binding.get("prefix", "")
            for name, value, unit, at in _values(doc, pset):
                self._bind(out, owner, component, prefix + name, value, unit, defined, at)
        return out

    def _parameter_set(self, binding: ET.Element, where: str) -> tuple[Doc, ET.Element]:
        """The document and ``ssv:ParameterSet`` of a binding (external or inline)."""
        if source := binding.get("source"):
            rel = self.files.resolve(source, where)
            doc = parse(self.files.read(rel, "the parameter file", where),
                         self.files.label(rel))
            pset = doc.root
        else:
            doc, pset = self.doc, binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if pset is None:
                raise ScenarioError(f"{where}: the binding has neither a source nor an inline "
                                    "<ssv:ParameterSet>; add one")
        version = document_version(Doc(pset, doc.lines, doc.label), "ssv:ParameterSet")
        validate(doc, pset, "ParameterValues", version, self.strict)
        return doc, pset

    def _bind(self, out: dict, owner: str, component: bool, name: str, value: float,
              unit: str | None, defined: dict[str, UnitScale], where: str) -> None:
        """Bind ``name`` (relative to ``owner``) to ``value`` given in ``unit``."""
        path = f"{owner}.{name}" if component else owner + name
        node = self.nodes.get(path)
        if component or self._owner(path):
            targets = [(path, 1.0, 0.0)]
        elif node is not None:  # a system connector: the variables it drives
            targets = self._driven(path)
        else:
            warnings.warn(f"{where}: parameter {path!r} names no component variable or "
                          "connector of the system; the binding is ignored", stacklevel=2)
            return
        if unit and node is not None and node.unit:  # to the connector's unit, else SI
            factor, offset = convert(unit, node.unit, defined, where)
        else:
            factor, offset = unit_of(unit, defined, where)[1:] if unit else (1.0, 0.0)
        for target, f, o in targets:
            variable_of = owner if component else self._owner(target)
            out.setdefault(variable_of, {})[target[len(variable_of) + 1:]] = \
                f * (factor * value + offset) + o

    def _owner(self, path: str) -> str | None:
        """The component whose variable ``path`` is (the longest prefix), or None."""
        owners = [c for c in self.components if path.startswith(c + ".")]
        return max(owners, key=len) if owners else None


def _role(kind: str, inside: bool) -> str | None:
    """``"out"`` if a connector of ``kind`` sends, ``"in"`` if it receives, else None."""
    role = "out" if kind in SENDS else "in" if kind in RECEIVES else None
    return {"out": "in", "in": "out"}.get(role) if inside else role


def _values(doc: Doc, pset: ET.Element):
    """``(name, value, unit, where)`` of each scalar parameter of a ParameterSet."""
    for parameter in find_all(pset, "ssv:Parameters"):
        where, name = doc.where(parameter), attribute(doc, parameter, "name")
        typed = next((c for c in parameter if local_name(c) != "Annotations"), None)
        kind = local_name(typed) if typed is not None else "?"
        if kind not in REALS + INTEGERS + ("Boolean",):
            warnings.warn(f"{where}: parameter {name!r} is of type {kind}; gpi-cosim binds "
                          "numbers and booleans only, so it is ignored", stacklevel=3)
            continue
        if len(raw := attribute(doc, typed, "value").split()) != 1:
            raise ScenarioError(f"{where}: parameter {name!r} has {len(raw)} values; "
                                "gpi-cosim binds scalars only")
        booleans = {"true": 1.0, "1": 1.0, "false": 0.0, "0": 0.0}
        try:
            value = (booleans[raw[0]] if kind == "Boolean" else
                     float(int(raw[0])) if kind in INTEGERS else float(raw[0]))
        except (KeyError, ValueError):
            raise ScenarioError(f"{where}: parameter {name!r} = {raw[0]!r} is not a "
                                f"{kind}; fix the value") from None
        yield name, value, typed.get("unit") if kind in REALS else None, where

