"""A system from an SSP 1.0 or 2.0 archive (``.ssp``) or ``.ssd`` file: :func:`read_system`.

The XML is parsed by :mod:`xml.parsers.expat` into an ElementTree, noting each element's
line (:class:`_Doc`), and validated with ``xmlschema`` against the official XSDs of its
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

Imports: errors, fmi.units, system.model.
"""

from __future__ import annotations

import functools
import posixpath
import tempfile
import warnings
import xml.etree.ElementTree as ET
import zipfile
from collections import namedtuple
from dataclasses import dataclass, replace
from pathlib import Path
from urllib.parse import unquote, urlsplit
from xml.parsers import expat

from gpi_cosim.errors import ScenarioError
from gpi_cosim.fmi.units import BASE_UNITS, UNITS
from gpi_cosim.system.model import Component, Connection, System

__all__ = ["SchemaWarning", "read_system"]

_SSP = "http://ssp-standard.org/SSP1/SystemStructure"
#: The namespaces of SSP 1.0 and 2.0 (2.0 keeps 1.0's).
NS = {"ssd": _SSP + "Description", "ssc": _SSP + "Common", "ssv": _SSP + "ParameterValues",
      "ssm": _SSP + "ParameterMapping", "ssb": _SSP + "SignalDictionary"}
SCHEMAS = Path(__file__).resolve().parent / "schemas"
VERSIONS = ("1.0", "2.0")
FMU_TYPE = "application/x-fmu-sharedlibrary"
IMPLEMENTATION = {"any": "any", "CoSimulation": "cs", "ModelExchange": "me"}
REALS = ("Real", "Float64", "Float32")
INTEGERS = ("Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64",
            "UInt64")
#: Connector kinds that send, seen from outside their element (from inside for the
#: other set); the remaining kinds follow the connection's start -> end.
SENDS = ("output", "calculatedParameter")
RECEIVES = ("input", "parameter", "structuralParameter")


class SchemaWarning(UserWarning):
    """An SSD or SSV file breaks its SSP schema; the message names ``FILE:LINE``."""


def read_system(path: Path, strict: bool = False, *, unpack_dir: Path | None = None) -> System:
    """Read an ``.ssp`` archive or an ``.ssd`` file (resources beside it) into a System.

    Parameters
    ----------
    path : Path
        The ``.ssp`` (a zip with ``SystemStructure.ssd`` at its root) or ``.ssd`` file.
    strict : bool
        Raise on a schema violation instead of warning.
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
    files = _Files(Path(path))
    doc = _parse(files.read(files.ssd, "the SSD"), files.label(files.ssd))
    version = _version(doc, "ssd:SystemStructureDescription")
    _validate(doc, doc.root, "Description", version, strict)
    system = _Reader(files, doc, strict).read()
    if files.zip is None:
        return system
    folder = Path(unpack_dir) if unpack_dir else Path(tempfile.mkdtemp(prefix="gpi-cosim-ssp-"))
    return replace(system, components=tuple(replace(c, fmu=files.unpack(c.fmu, folder))
                                            for c in system.components))


class _Files:
    """The SSD and its resources: in an ``.ssp`` archive, or in the ``.ssd``'s folder."""

    def __init__(self, path: Path):
        self.path, self.zip = path, None
        suffix = path.suffix.lower()
        if suffix not in (".ssp", ".ssd"):
            raise ScenarioError(f"{path}: not an .ssp archive or .ssd file; name one of those")
        if not path.is_file():
            raise ScenarioError(f"{path}: no such file; fix the path")
        if suffix == ".ssd":
            self.ssd = path.name
            return
        self.ssd = "SystemStructure.ssd"
        try:
            self.zip = zipfile.ZipFile(path)
            self.names = set(self.zip.namelist())
        except (zipfile.BadZipFile, OSError) as error:
            raise ScenarioError(f"{path}: not an SSP archive ({error}); an .ssp is a zip "
                                "file with SystemStructure.ssd at its root") from None

    def label(self, rel: str) -> str:  # how messages name the resource rel
        return f"{self.path}/{rel}" if self.zip else str(self.path.parent / rel)

    def exists(self, rel: str) -> bool:
        return rel in self.names if self.zip else (self.path.parent / rel).is_file()

    def check(self, rel: str, what: str, where: str = "") -> None:
        """ScenarioError naming ``where`` if the resource ``rel`` is missing."""
        if not self.exists(rel):
            place = f"the archive {self.path}" if self.zip else f"the folder {self.path.parent}"
            raise ScenarioError(f"{where or self.path}: {what} {rel!r} is not in {place}; "
                                "add the file there or fix the source attribute")

    def read(self, rel: str, what: str, where: str = "") -> bytes:
        """The bytes of ``rel``; ScenarioError naming ``where`` if it is missing."""
        self.check(rel, what, where)
        return self.zip.read(rel) if self.zip else (self.path.parent / rel).read_bytes()

    def resolve(self, source: str, where: str) -> str:
        """The resource a ``source`` URI names, relative to the SSD."""
        parts, rel = urlsplit(source), unquote(urlsplit(source).path)
        if parts.scheme not in ("", "file") or parts.netloc or rel.startswith("/"):
            raise ScenarioError(f"{where}: source {source!r} is not a relative path; give "
                                "the resource's path relative to the SSD (resources/x.fmu)")
        rel = posixpath.normpath(rel)
        if self.zip and (rel == ".." or rel.startswith("../")):
            raise ScenarioError(f"{where}: source {source!r} points outside the archive "
                                f"{self.path}; put the resource inside it")
        return rel

    def unpack(self, rel: Path | None, folder: Path) -> Path:
        """Write the archive member ``rel`` under ``folder`` (once) and return its path."""
        target = folder / str(rel)
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(self.zip.read(str(rel)))
        return target


@dataclass
class _Doc:
    """A parsed XML file with each element's line (ElementTree keeps none)."""

    root: ET.Element
    lines: dict[int, int]
    label: str

    def where(self, elem: ET.Element | None) -> str:
        line = self.lines.get(id(elem)) if elem is not None else None
        return f"{self.label}:{line}" if line else self.label


def _clark(name: str) -> str:
    return "{" + name if "}" in name else name


def _parse(data: bytes, label: str) -> _Doc:
    """Parse ``data`` with expat into an ElementTree, noting each element's line."""
    builder = ET.TreeBuilder()
    parser = expat.ParserCreate(namespace_separator="}")
    lines: dict[int, int] = {}

    def start(tag, attributes):
        elem = builder.start(_clark(tag), {_clark(k): v for k, v in attributes.items()})
        lines[id(elem)] = parser.CurrentLineNumber

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: builder.end(_clark(tag))
    parser.CharacterDataHandler = builder.data
    try:
        parser.Parse(data, True)
    except expat.ExpatError as error:
        raise ScenarioError(f"{label}:{error.lineno}: not an XML file "
                            f"({expat.ErrorString(error.code)}); export it again") from None
    return _Doc(builder.close(), lines, label)


def _short(text: str) -> str:
    """``text`` with namespaces as prefixes, on one line."""
    for prefix, uri in NS.items():
        text = text.replace("{" + uri + "}", prefix + ":")
    return " ".join(text.split())[:300]


def _version(doc: _Doc, root: str) -> str:
    """The ``version`` of ``doc``, whose root must be ``root``."""
    prefix, name = root.split(":")
    if doc.root.tag != f"{{{NS[prefix]}}}{name}":
        raise ScenarioError(f"{doc.where(doc.root)}: the root element is "
                            f"<{_short(doc.root.tag)}>, not <{root}>; name an SSP file")
    version = doc.root.get("version")
    if version not in VERSIONS:
        raise ScenarioError(f"{doc.where(doc.root)}: SSP version {version!r} is not one "
                            f"gpi-cosim reads ({' or '.join(VERSIONS)}); export the file "
                            "as SSP 1.0 or 2.0")
    return version


@functools.cache
def _schema(version: str, kind: str):
    import xmlschema

    return xmlschema.XMLSchema10(str(SCHEMAS / version / f"SystemStructure{kind}.xsd"))


def _validate(doc: _Doc, elem: ET.Element, kind: str, version: str, strict: bool) -> None:
    """Warn (raise if ``strict``) at each violation of the SSP ``version`` schema."""
    for error in _schema(version, kind).iter_errors(elem):
        at, index = error.elem, getattr(error, "index", None)
        if at is not None and isinstance(index, int) and 0 <= index < len(at):
            at = at[index]
        message = (f"{doc.where(at)}: breaks the SSP {version} schema "
                   f"({_short(error.reason or error.message)}); fix the file")
        if strict:
            raise ScenarioError(message)
        warnings.warn(SchemaWarning(message), stacklevel=4)


def _find(elem: ET.Element | None, path: str) -> list[ET.Element]:
    """The children of ``elem``'s child ``path`` (``[]`` if either is absent)."""
    found = elem.find(path, NS) if elem is not None else None
    return list(found) if found is not None else []


def _local(elem: ET.Element) -> str:
    return elem.tag.rpartition("}")[2]


def _attr(doc: _Doc, elem: ET.Element, name: str) -> str:
    value = elem.get(name)
    if value is None:
        raise ScenarioError(f"{doc.where(elem)}: <{_short(elem.tag)}> has no {name} "
                            "attribute; add it")
    return value


def _float(doc: _Doc, elem: ET.Element, name: str, default: float | None) -> float | None:
    value = elem.get(name)
    try:
        return default if value is None else float(value)
    except ValueError:
        raise ScenarioError(f"{doc.where(elem)}: {name}={value!r} is not a number; "
                            "fix it") from None


#: A unit: (base-unit exponents, factor, offset) with SI = factor · value + offset.
_Unit = tuple[dict[str, int], float, float]


def _units(doc: _Doc, elems: list[ET.Element]) -> dict[str, _Unit]:
    """The ``ssc:Unit`` definitions of a ``Units`` block, by name."""
    out = {}
    for unit in elems:
        base = unit.find("ssc:BaseUnit", NS)
        base = base if base is not None else ET.Element("BaseUnit")
        try:
            exponents = {k: int(base.get(k, 0)) for k in BASE_UNITS if int(base.get(k, 0))}
        except ValueError:
            raise ScenarioError(f"{doc.where(base)}: a base-unit exponent is not an "
                                "integer; fix it") from None
        out[_attr(doc, unit, "name")] = (exponents, _float(doc, base, "factor", 1.0),
                                         _float(doc, base, "offset", 0.0))
    return out


def _unit(name: str, defined: dict[str, _Unit], where: str) -> _Unit:
    if name in defined:
        return defined[name]
    if name in UNITS:
        return UNITS[name][0], UNITS[name][1], 0.0
    raise ScenarioError(f"{where}: unit {name!r} is neither defined in the file's Units nor "
                        f"known to gpi-cosim ({', '.join(UNITS)}); define it in <ssd:Units>")


def _dimension(exponents: dict[str, int]) -> str:
    return ".".join(f"{k}^{v}" for k, v in exponents.items()) or "1"


def _convert(unit: str | None, to: str | None, defined: dict[str, _Unit],
             where: str) -> tuple[float, float]:
    """``(factor, offset)`` from a value in ``unit`` to one in ``to`` (None: no change)."""
    if not unit or not to or unit == to:
        return 1.0, 0.0
    (e1, f1, o1), (e2, f2, o2) = _unit(unit, defined, where), _unit(to, defined, where)
    if e1 != e2:
        raise ScenarioError(f"{where}: unit {unit!r} ({_dimension(e1)}) cannot be converted "
                            f"to {to!r} ({_dimension(e2)}); connect connectors of one "
                            "quantity or fix their units")
    return f1 / f2, (o1 - o2) / f2


#: A connector: of a component (a variable) or of a system.
_Node = namedtuple("_Node", "path kind unit component")
#: ``target = factor · source + offset``, declared at ``where``.
_Edge = namedtuple("_Edge", "source target factor offset where")


class _Reader:
    """Walks an SSD's systems, then flattens connections, connectors and bindings."""

    def __init__(self, files: _Files, doc: _Doc, strict: bool):
        self.files, self.doc, self.strict = files, doc, strict
        self.units = _units(doc, _find(doc.root, "ssd:Units"))
        self.nodes: dict[str, _Node] = {}
        self.incoming: dict[str, _Edge] = {}
        self.outgoing: dict[str, list[_Edge]] = {}
        self.components: dict[str, tuple[str, str]] = {}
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
        components = tuple(Component(path, base / rel, None, impl, parameters.get(path, {}))
                           for path, (rel, impl) in self.components.items())
        experiment = self.doc.root.find("ssd:DefaultExperiment", NS)
        times = [_float(self.doc, experiment, k, None) if experiment is not None else None
                 for k in ("startTime", "stopTime")]
        return System(_attr(self.doc, top, "name"), components, tuple(connections),
                      connectors, scales, str(self.files.path), times[0], times[1])

    def _system(self, elem: ET.Element, prefix: str, level: int) -> dict[str, _Node]:
        """Read the system ``elem`` at ``prefix`` (``""`` or ``"SuT."``); its connectors."""
        own = self._connectors(elem, prefix, component=False)
        children: dict[str, dict[str, _Node]] = {}
        for child in _find(elem, "ssd:Elements"):
            name, kind = _attr(self.doc, child, "name"), _local(child)
            if name in children:
                raise ScenarioError(f"{self.doc.where(child)}: a second element {name!r} in "
                                    f"one system; rename one")
            if kind == "Component":
                children[name] = self._connectors(child, f"{prefix}{name}.", component=True)
                self._component(child, prefix + name, level + 1)
            elif kind == "System":
                children[name] = self._system(child, f"{prefix}{name}.", level + 1)
        self.bindings += [(level, prefix, False, b) for b in _find(elem, "ssd:ParameterBindings")]
        label = f"system {prefix[:-1]!r}" if prefix else f"top system {elem.get('name')!r}"
        for connection in _find(elem, "ssd:Connections"):
            self._connection(connection, own, children, label)
        return own

    def _connectors(self, elem: ET.Element, prefix: str, component: bool) -> dict[str, _Node]:
        out = {}
        for connector in _find(elem, "ssd:Connectors"):
            name, unit = _attr(self.doc, connector, "name"), connector.get("unit")
            for typed in connector:
                if _local(typed) in REALS and typed.get("unit"):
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
        rel = self.files.resolve(_attr(self.doc, elem, "source"), where)
        self.files.check(rel, f"the FMU of component {path!r}", where)
        self.components[path] = (rel, IMPLEMENTATION[implementation])
        self.bindings += [(level, path, True, b) for b in _find(elem, "ssd:ParameterBindings")]

    def _connection(self, elem: ET.Element, own: dict[str, _Node],
                    children: dict[str, dict[str, _Node]], label: str) -> None:
        """Add the edge of one ``ssd:Connection``, from the sender to the receiver."""
        where = self.doc.where(elem)
        ends = []
        for side in ("start", "end"):
            element = elem.get(side + "Element")
            name = _attr(self.doc, elem, side + "Connector")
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
            if _local(transformation) == "LinearTransformation":
                factor = _float(self.doc, transformation, "factor", 1.0)
                offset = _float(self.doc, transformation, "offset", 0.0)
            elif _local(transformation).endswith("MappingTransformation"):
                raise ScenarioError(f"{self.doc.where(transformation)}: "
                                    f"<{_local(transformation)}> is not supported; map the "
                                    "values in a component")
        suppress = elem.get("suppressUnitConversion", "false").strip() in ("true", "1")
        units = (1.0, 0.0) if suppress else _convert(source.unit, target.unit, self.units, where)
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
            if binding.get("sourceBase", "SSD") != "SSD" or _find(binding, "ssd:ParameterMapping"):
                raise ScenarioError(f"{where}: parameter mappings and sources inside a "
                                    "component are not supported; bind an .ssv of the "
                                    "SSP with the FMU's variable names")
            doc, pset = self._parameter_set(binding, where)
            defined = {**self.units, **_units(doc, _find(pset, "ssv:Units"))}
            prefix = binding.get("prefix", "")
            for name, value, unit, at in _values(doc, pset):
                self._bind(out, owner, component, prefix + name, value, unit, defined, at)
        return out

    def _parameter_set(self, binding: ET.Element, where: str) -> tuple[_Doc, ET.Element]:
        """The document and ``ssv:ParameterSet`` of a binding (external or inline)."""
        if source := binding.get("source"):
            rel = self.files.resolve(source, where)
            doc = _parse(self.files.read(rel, "the parameter file", where),
                         self.files.label(rel))
            pset = doc.root
        else:
            doc, pset = self.doc, binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if pset is None:
                raise ScenarioError(f"{where}: the binding has neither a source nor an inline "
                                    "<ssv:ParameterSet>; add one")
        version = _version(_Doc(pset, doc.lines, doc.label), "ssv:ParameterSet")
        _validate(doc, pset, "ParameterValues", version, self.strict)
        return doc, pset

    def _bind(self, out: dict, owner: str, component: bool, name: str, value: float,
              unit: str | None, defined: dict[str, _Unit], where: str) -> None:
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
            factor, offset = _convert(unit, node.unit, defined, where)
        else:
            factor, offset = _unit(unit, defined, where)[1:] if unit else (1.0, 0.0)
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


def _values(doc: _Doc, pset: ET.Element):
    """``(name, value, unit, where)`` of each scalar parameter of a ParameterSet."""
    for parameter in _find(pset, "ssv:Parameters"):
        where, name = doc.where(parameter), _attr(doc, parameter, "name")
        typed = next((c for c in parameter if _local(c) != "Annotations"), None)
        kind = _local(typed) if typed is not None else "?"
        if kind not in REALS + INTEGERS + ("Boolean",):
            warnings.warn(f"{where}: parameter {name!r} is of type {kind}; gpi-cosim binds "
                          "numbers and booleans only, so it is ignored", stacklevel=3)
            continue
        if len(raw := _attr(doc, typed, "value").split()) != 1:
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

