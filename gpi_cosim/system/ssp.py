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
  after the binding's ``prefix``, then through its parameter mapping if any:
  :mod:`gpi_cosim.system.ssm`; files beside the SSD or, ``sourceBase="component"``,
  inside the component's FMU; other MIME types refused): a binding of a component
  names its variables; a binding of a system names ``element path.variable`` or a
  system connector (which binds the variables it drives). A value with a unit is
  converted to the unit of the connector it names if that declares one, else to the
  unit the FMU declares for the variable (:mod:`gpi_cosim.system.fmu_units`; SI if it
  declares none), and refused if they are of different quantities; one without is
  kept. Later bindings of an element override earlier ones, an outer system's those of
  inner elements (SSP's rule); names matching no connector or FMU variable are ignored
  with a warning (SSP: ignored).
- ``DefaultExperiment``: start and stop time kept, annotations ignored. FMUs are found,
  and their model descriptions read only for the names and units of bindings; an
  ``.ssp``'s are unpacked into ``unpack_dir`` (default: :func:`unpack_cache`, a folder
  of the FMU cache named by the archive's sha256).
- **Limits** (:class:`~gpi_cosim.system.ssp_files.SspLimits`): resource paths stay in the
  folder or archive, members and documents are bounded in size, systems in depth.

Imports: errors, fmi.build (a built-in component, on use), system.fmu_units,
system.model, system.ssm, system.ssp_files, system.ssp_xml, system.ssv.
"""

from __future__ import annotations

import hashlib
import math
import warnings
import xml.etree.ElementTree as ET
from collections import namedtuple
from dataclasses import replace
from pathlib import Path

from gpi_cosim.errors import STRICT, ScenarioError, nonconformant
from gpi_cosim.system.fmu_units import DeclaredUnits, declared_units
from gpi_cosim.system.model import Component, Connection, System
from gpi_cosim.system.ssm import MAPPING_TYPE, ParameterMapping, read_mapping
from gpi_cosim.system.ssp_files import CHUNK, Files, SspLimits
from gpi_cosim.system.ssp_xml import (
    FMU_TYPE,
    IMPLEMENTATION,
    NS,
    REALS,
    RECEIVES,
    SENDS,
    Doc,
    SchemaWarning,
    UnitScale,
    attribute,
    attribute_float,
    convert,
    document_version,
    find_all,
    local_name,
    parse,
    transformed,
    unit_definitions,
    unit_of,
    validate,
)
from gpi_cosim.system.ssv import Parameter, parameter_values

__all__ = ["SchemaWarning", "SspLimits", "read_system"]


def read_system(path: Path, strict: bool | None = None, *, unpack_dir: Path | None = None,
                limits: SspLimits | None = None) -> System:
    """Read an ``.ssp`` archive or an ``.ssd`` file (resources beside it) into a System.

    Parameters
    ----------
    path : Path
        The ``.ssp`` (a zip with ``SystemStructure.ssd`` at its root) or ``.ssd`` file.
    strict : bool, optional
        Raise on a schema violation instead of warning; :data:`gpi_cosim.errors.STRICT`
        (``--strict``) if None.
    unpack_dir : Path, optional
        Where an ``.ssp``'s FMUs are unpacked; :func:`unpack_cache` if None.
    limits : SspLimits, optional
        Sizes [bytes] and depth allowed; the defaults (1 GiB unpacked, 64 MiB per
        document, 32 systems deep) if None.

    Returns
    -------
    System
        Flattened: component FMUs, connections between component variables, connectors.

    Raises
    ------
    ScenarioError
        One line naming the file (and line) and the fix: not XML, not an SSD, an unknown
        version, a missing resource or one outside the folder or archive, a file beyond
        a limit, an unknown element or connector, a unit mismatch (of a connection or a
        binding), two drivers of one input; a schema violation if ``strict``.
    """
    strict = STRICT.get() if strict is None else strict
    with Files(Path(path), limits) as files:
        folder = unpack_dir
        if folder is None and files.zip is not None:
            folder = unpack_cache(Path(path))
        doc = parse(files.read(files.ssd, "the SSD"), files.label(files.ssd))
        version = document_version(doc, "ssd:SystemStructureDescription")
        validate(doc, doc.root, "Description", version, strict)
        return _Reader(files, doc, strict, folder).read()


def unpack_cache(archive: Path) -> Path:
    """The folder an ``.ssp``'s FMUs are unpacked into when no ``unpack_dir`` is given.

    ``$GPI_COSIM_CACHE/ssp/<sha256 of the archive>``: named by content, so reading one
    archive again (every run of a sweep, every key a tune checks) unpacks nothing, and an
    edited archive never meets a stale FMU. Members are renamed into place whole
    (:meth:`Files.unpack`), so processes may share the folder.
    """
    from gpi_cosim.fmi.build import cache_root

    digest = hashlib.sha256()
    with open(archive, "rb") as stream:
        while chunk := stream.read(CHUNK):
            digest.update(chunk)
    return cache_root() / "ssp" / digest.hexdigest()[:16]


#: A component ``source`` of this scheme names a built-in plant (``gpi-cosim:DCMotorElectrics``),
#: built on first use: our own scenarios ship an SSD without FMU binaries.
BUILT_IN = "gpi-cosim:"


def _built_in(name: str, where: str) -> str:
    from gpi_cosim.fmi.build import plant_names

    if name not in plant_names():
        raise ScenarioError(f"{where}: source {BUILT_IN}{name}: no such built-in plant; one of "
                            f"{', '.join(plant_names())}")
    return name


#: The MIME type of an SSP parameter set, the only one defined.
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
_FIX = "give the value in a unit of the parameter's quantity"

_Node = namedtuple("_Node", "path kind unit component where")
#: ``target = factor · source + offset``, declared at ``where``; ``linear``: with a
#: LinearTransformation that is not the identity.
_Edge = namedtuple("_Edge", "source target factor offset where linear", defaults=(False,))


class _Reader:
    """Walks an SSD's systems, then flattens connections, connectors and bindings."""

    def __init__(self, files: Files, doc: Doc, strict: bool, folder: Path | None):
        self.files, self.doc, self.strict, self.folder = files, doc, strict, folder
        self.declared: dict[str, DeclaredUnits] = {}
        self.unreadable: set[str] = set()  # components whose FMU description cannot be read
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
        self._check_unconnected()
        connections, connectors, scales = self._flatten()
        linear = frozenset(c for c in connectors
                           if transformed(self.incoming, self.outgoing, c))
        parameters = self._parameters()
        archive = self.files.zip is not None
        components = tuple(Component(path, self._fmu(rel) if rel else None, model, impl,
                                     parameters.get(path, {}),
                                     f"{self.files.path}/{rel}" if rel and archive else None)
                           for path, (rel, impl, model) in self.components.items())
        experiment = self.doc.root.find("ssd:DefaultExperiment", NS)
        times = [attribute_float(self.doc, experiment, k, None) if experiment is not None else None
                 for k in ("startTime", "stopTime")]
        return System(attribute(self.doc, top, "name"), components, tuple(connections),
                      connectors, scales, str(self.files.path), times[0], times[1],
                      transformed_connectors=linear)

    def _fmu(self, rel: str) -> Path:
        """The FMU file of the resource ``rel``: beside the SSD, or unpacked."""
        if self.files.zip is None:
            return self.files.path.parent / rel
        return self.files.unpack(rel, self.folder)

    def _system(self, elem: ET.Element, prefix: str, level: int) -> dict[str, _Node]:
        """Read the system ``elem`` at ``prefix`` (``""`` or ``"SuT."``); its connectors."""
        if level >= (limit := self.files.limits.max_depth):
            raise ScenarioError(f"{self.doc.where(elem)}: system {prefix[:-1]!r} is nested "
                                f"more than {limit} systems deep; flatten the hierarchy")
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
                prefix + name, connector.get("kind", "unspecified"), unit, component,
                self.doc.where(connector))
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
        source = self._forward(attribute(self.doc, elem, "source"), where)
        if source.startswith(BUILT_IN):
            self.components[path] = (None, IMPLEMENTATION[implementation],
                                     _built_in(source[len(BUILT_IN):], where))
        else:
            rel = self.files.resolve(source, where)
            self.files.check(rel, f"the FMU of component {path!r}", where)
            self.components[path] = (rel, IMPLEMENTATION[implementation], None)
        self.bindings += [(level, path, True, b) for b in find_all(elem, "ssd:ParameterBindings")]

    def _forward(self, source: str, where: str) -> str:
        """``source`` with a Windows path's backslashes as '/' (the intent is clear: a
        one-line warning, an error with ``--strict``); the path rules apply after."""
        if "\\" not in source or "\x00" in source:
            return source
        forward = source.replace("\\", "/")
        nonconformant(f"{where}: source '{source}' writes its path with backslashes, but "
                      "SSP's are URIs, with '/'", ScenarioError,
                      read_anyway=f"read as '{forward}'", fix="write the path with forward "
                      "slashes", strict=self.strict, stacklevel=5)
        return forward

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
        edge = _Edge(source.path, target.path, factor * units[0], factor * units[1] + offset,
                     where, (factor, offset) != (1.0, 0.0))
        self.incoming[target.path] = edge
        self.outgoing.setdefault(source.path, []).append(edge)

    def _end_unit(self, node: _Node, where: str) -> str | None:
        """The unit a connection's end carries its value in: its connector's (SSP: "the
        unit of the entity"). A component's connector that declares another unit than its
        FMU declares for the variable is a one-line warning (an error with ``--strict``):
        the connection converts from the connector's unit, so one of the two is wrong."""
        if not node.component or not node.unit:
            return node.unit
        component = self._owner(node.path)
        declared = self._declared_if_readable(component)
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
        rel, _, model = self.components[component]
        nonconformant(f"{where}: connector {node.path!r} declares unit {node.unit!r}, but the "
                      f"FMU of component {component!r} ({rel or 'built-in ' + model}) "
                      f"declares {unit!r} for that variable", ScenarioError,
                      read_anyway=f"the connection converts from the connector's {node.unit!r}",
                      fix="declare the FMU's unit on the connector, or none", strict=self.strict,
                      stacklevel=4)
        return node.unit

    def _check_unconnected(self) -> None:
        """A component's connector that nothing connects and that names no variable of
        its FMU (a stale connector, a typo): a one-line warning (an error with
        ``--strict``); one that is connected fails when the system is opened."""
        for node in self.nodes.values():
            if not node.component or node.path in self.incoming or node.path in self.outgoing:
                continue
            component = self._owner(node.path)
            declared = self._declared_if_readable(component)
            if declared is None or node.path[len(component) + 1:] in declared.units:
                continue
            rel, _, model = self.components[component]
            nonconformant(f"{node.where}: connector {node.path!r} names no variable of the "
                          f"FMU of component {component!r} ({rel or 'built-in ' + model})",
                          ScenarioError, read_anyway="it is ignored", fix="remove the "
                          "connector or name one of the FMU's variables", strict=self.strict,
                          stacklevel=4)

    def _declared(self, component: str) -> DeclaredUnits:
        """The variables and units a component's FMU declares (read once)."""
        if component not in self.declared:
            rel, _, model = self.components[component]
            self.declared[component] = declared_units(
                self._fmu(rel) if rel else None, model, self.files.limits.max_unpacked_size,
                f"{self.files.path}/{rel}" if rel and self.files.zip is not None else None)
        return self.declared[component]

    def _declared_if_readable(self, component: str) -> DeclaredUnits | None:
        """:meth:`_declared`, or None for an FMU whose description cannot be read: the
        checks of connectors leave it to the opening of the plant to say why."""
        if component in self.unreadable:
            return None
        try:
            return self._declared(component)
        except ScenarioError:
            self.unreadable.add(component)
            return None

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
            at = owner if component else None
            doc, pset = self._parameter_set(binding, where, at)
            mapping = self._mapping(binding, where, at)
            defined = {**self.units, **unit_definitions(doc, find_all(pset, "ssv:Units"))}
            prefix = binding.get("prefix", "")
            for parameter in parameter_values(doc, pset):
                parameter = replace(parameter, name=prefix + parameter.name)
                for bound in mapping.apply(parameter) if mapping else [parameter]:
                    self._bind(out, owner, component, bound, defined)
        return out

    @staticmethod
    def _supported(elem: ET.Element, kind: str, what: str, where: str) -> None:
        """Refuse, in one line, a ``type`` other than SSP's own (none other is defined)."""
        if elem.get("type", kind) != kind:
            raise ScenarioError(f"{where}: {what} of type {elem.get('type')!r} is not "
                                f"supported; give an SSP {what} ({kind})")

    def _files(self, elem: ET.Element, component: str | None, where: str) -> Files:
        """Where ``elem``'s source is: beside the SSD, or (``sourceBase="component"``)
        inside the FMU of ``component`` (None: a system's binding)."""
        if elem.get("sourceBase", "SSD") != "component":
            return self.files
        rel = self.components[component][0] if component else None
        if rel is None:
            owner = f"the built-in plant of {component!r}" if component else "a system"
            raise ScenarioError(f"{where}: sourceBase=\"component\" names a file inside "
                                f"{owner}, which has none; name the file relative to the SSD")
        return Files.inside(self._fmu(rel), self.files.limits)

    def _document(self, elem: ET.Element, root: str, kind: str, what: str, where: str,
                  component: str | None) -> tuple[Doc, ET.Element]:
        """The document and root element ``root`` of ``elem``'s source (else inline),
        validated against the schema ``kind``."""
        if source := elem.get("source"):
            files = self._files(elem, component, where)
            try:
                rel = files.resolve(self._forward(source, where), where)
                doc = parse(files.read(rel, f"the {what}", where), files.label(rel))
            finally:
                if files is not self.files:  # an FMU's archive, opened for this document
                    files.close()
            top = doc.root
        else:
            doc, top = self.doc, elem.find(root, NS)
            if top is None:
                raise ScenarioError(f"{where}: the {what} has neither a source nor an inline "
                                    f"<{root}>; add one")
        version = document_version(Doc(top, doc.lines, doc.label), root)
        validate(doc, top, kind, version, self.strict)
        return doc, top

    def _parameter_set(self, binding: ET.Element, where: str, component: str | None
                       ) -> tuple[Doc, ET.Element]:
        """The document and ``ssv:ParameterSet`` of a binding (external or inline)."""
        self._supported(binding, PARAMETER_SET_TYPE, "parameter file", where)
        if not binding.get("source"):
            values = binding.find("ssd:ParameterValues", NS)
            binding = values if values is not None else binding
        return self._document(binding, "ssv:ParameterSet", "ParameterValues", "parameter file",
                              where, component)

    def _mapping(self, binding: ET.Element, where: str, component: str | None
                 ) -> ParameterMapping | None:
        """The binding's parameter mapping (an .ssm or inline), or None."""
        elem = binding.find("ssd:ParameterMapping", NS)
        if elem is None:
            return None
        where = self.doc.where(elem)
        self._supported(elem, MAPPING_TYPE, "parameter mapping", where)
        doc, root = self._document(elem, "ssm:ParameterMapping", "ParameterMapping",
                                   "parameter mapping", where, component)
        return read_mapping(doc, root, self.strict)

    def _bind(self, out: dict, owner: str, component: bool, parameter: Parameter,
              defined: dict[str, UnitScale]) -> None:
        """Bind ``parameter`` (its name relative to ``owner``), converted to its target's
        unit, then transformed, then through the connections to the variables."""
        name, where = parameter.name, parameter.where
        path = f"{owner}.{name}" if component else owner + name
        node = self.nodes.get(path)
        if component or self._owner(path):
            targets = [(path, 1.0, 0.0)]
        elif node is not None:  # a system connector: the variables it drives
            targets = self._driven(path)
        else:
            warnings.warn(f"{where}: parameter {path!r} names no component variable or "
                          "connector of the system; the binding is ignored", stacklevel=3)
            return
        at_node = parameter.unit and node is not None and node.unit
        if at_node:  # to the connector's unit
            scale = convert(parameter.unit, node.unit, defined, where, fix=_FIX)
        for target, f, o in targets:
            variable_of = owner if component else self._owner(target)
            variable = target[len(variable_of) + 1:]
            if not at_node:
                scale = self._to_variable(parameter, variable_of, variable, defined)
                if scale is None:
                    continue
            value = parameter.factor * (scale[0] * parameter.value + scale[1]) + \
                parameter.offset
            out.setdefault(variable_of, {})[variable] = f * value + o

    def _to_variable(self, parameter: Parameter, component: str, variable: str,
                     defined: dict[str, UnitScale]) -> tuple[float, float] | None:
        """``(factor, offset)`` from the parameter's unit to the one the FMU declares for
        ``variable`` (SI if none; no change for a value without a unit); None, with a
        warning, if the FMU has no such variable (SSP: the binding is ignored)."""
        declared = self._declared(component)
        if variable not in declared.units:
            warnings.warn(f"{parameter.where}: parameter {parameter.name!r}: {declared.source} "
                          f"has no variable {variable!r}; the binding is ignored", stacklevel=4)
            return None
        unit = declared.units[variable]
        if not parameter.unit:
            return 1.0, 0.0
        if unit is None:
            return unit_of(parameter.unit, defined, parameter.where)[1:]
        return convert(parameter.unit, unit, defined, f"{parameter.where}: parameter "
                       f"{parameter.name!r} of {component}.{variable} ({declared.source})",
                       declared.definitions, _FIX)

    def _owner(self, path: str) -> str | None:
        """The component whose variable ``path`` is (the longest prefix), or None."""
        owners = [c for c in self.components if path.startswith(c + ".")]
        return max(owners, key=len) if owners else None


def _role(kind: str, inside: bool) -> str | None:
    """``"out"`` if a connector of ``kind`` sends, ``"in"`` if it receives, else None."""
    role = "out" if kind in SENDS else "in" if kind in RECEIVES else None
    return {"out": "in", "in": "out"}.get(role) if inside else role
