"""The XML layer of the SSP reader: documents with line numbers, schema validation,
typed attributes and units.

:func:`parse` builds an ElementTree with each element's line (:class:`Doc`), refusing
XML nested deeper than :data:`~gpi_cosim.system.ssp_files.MAX_XML_DEPTH` elements;
:func:`validate` checks an element against the official XSD of its version
(``schemas/``; :func:`document_version`, inferred from the schemas for a file without
one), warning with :class:`SchemaWarning` or, if strict, raising (:func:`breach`, for
the rules the schema cannot state too); :func:`unit_definitions` and
:func:`convert` read ``ssc:Unit`` definitions and convert between two units.

Imports: errors, fmi.units, system.ssp_files.
"""

from __future__ import annotations

import functools
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from xml.parsers import expat

from gpi_cosim.errors import ConformanceWarning, ScenarioError, nonconformant
from gpi_cosim.fmi.units import BASE_UNITS, UNITS
from gpi_cosim.system.ssp_files import MAX_XML_DEPTH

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


class SchemaWarning(ConformanceWarning):
    """An SSD or SSV file breaks its SSP schema; the message names ``FILE:LINE``."""


@dataclass
class Doc:
    """A parsed XML file with each element's line (ElementTree keeps none)."""

    root: ET.Element
    lines: dict[int, int]
    label: str

    def where(self, elem: ET.Element | None) -> str:
        line = self.lines.get(id(elem)) if elem is not None else None
        return f"{self.label}:{line}" if line else self.label


def clark(name: str) -> str:
    return "{" + name if "}" in name else name


def parse(data: bytes, label: str) -> Doc:
    """Parse ``data`` with expat into an ElementTree, noting each element's line.

    Raises
    ------
    ScenarioError
        ``label:line``: not XML, or elements nested deeper than :data:`MAX_XML_DEPTH`
        (which the schema validator could not recurse into).
    """
    builder = ET.TreeBuilder()
    parser = expat.ParserCreate(namespace_separator="}")
    lines: dict[int, int] = {}
    depth = [0]

    def start(tag, attributes):
        depth[0] += 1
        if depth[0] > MAX_XML_DEPTH:
            raise ScenarioError(f"{label}:{parser.CurrentLineNumber}: elements nested more "
                                f"than {MAX_XML_DEPTH} deep; flatten the file's hierarchy")
        elem = builder.start(clark(tag), {clark(k): v for k, v in attributes.items()})
        lines[id(elem)] = parser.CurrentLineNumber

    def end(tag):
        depth[0] -= 1
        builder.end(clark(tag))

    parser.StartElementHandler, parser.EndElementHandler = start, end
    parser.CharacterDataHandler = builder.data
    try:
        parser.Parse(data, True)
    except expat.ExpatError as error:
        raise ScenarioError(f"{label}:{error.lineno}: not an XML file "
                            f"({expat.ErrorString(error.code)}); export it again") from None
    return Doc(builder.close(), lines, label)


def shorten(text: str) -> str:
    """``text`` with namespaces as prefixes, on one line."""
    for prefix, uri in NS.items():
        text = text.replace("{" + uri + "}", prefix + ":")
    return " ".join(text.split())[:300]


def document_version(doc: Doc, root: str, kind: str, strict: bool) -> str:
    """The ``version`` of ``doc``, whose root must be ``root`` (of the schema ``kind``).

    A root in SSP's namespace without ``version`` (OMSimulator reads such files) is SSP
    1.0 or 2.0, which share their namespaces: it is read as the first of
    :data:`VERSIONS` whose schema it meets (else the last), with a one-line warning (a
    ScenarioError if ``strict``), and given that version, so that its schema check does
    not report the attribute again.

    Raises
    ------
    ScenarioError
        ``FILE:LINE``: another root element, a version gpi-cosim does not read, or (if
        ``strict``) none.
    """
    prefix, name = root.split(":")
    if doc.root.tag != f"{{{NS[prefix]}}}{name}":
        raise ScenarioError(f"{doc.where(doc.root)}: the root element is "
                            f"<{shorten(doc.root.tag)}>, not <{root}>; name an SSP file")
    version = doc.root.get("version")
    if version is None:
        version, met = inferred_version(doc.root, kind)
        nonconformant(f"{doc.where(doc.root)}: <{root}> has no version attribute, which SSP "
                      "requires (1.0 and 2.0 share their namespaces)", ScenarioError,
                      read_anyway=f"read as SSP {version}, "
                      + ("the first version whose schema it meets" if met else
                         "the later version (it meets neither schema)"),
                      fix='add version="2.0" (or "1.0", as the file was written)',
                      category=SchemaWarning, strict=strict, stacklevel=4)
        doc.root.set("version", version)
    if version not in VERSIONS:
        raise ScenarioError(f"{doc.where(doc.root)}: SSP version {version!r} is not one "
                            f"gpi-cosim reads ({' or '.join(VERSIONS)}); export the file "
                            "as SSP 1.0 or 2.0")
    return version


def inferred_version(elem: ET.Element, kind: str) -> tuple[str, bool]:
    """``(version, met)``: the first of :data:`VERSIONS` whose schema ``kind`` the SSP
    document ``elem`` (its ``version`` left out) meets, and True; else the last, False."""
    for version in VERSIONS:
        elem.set("version", version)
        try:
            met = next(iter(schema(version, kind).iter_errors(elem)), None) is None
        except RecursionError:  # validate() says so
            met = False
        finally:
            elem.attrib.pop("version")
        if met:
            return version, True
    return VERSIONS[-1], False


#: The SSP documents an SSD may hold inline, and their schemas.
INLINE = {"ssv:ParameterSet": "ParameterValues", "ssm:ParameterMapping": "ParameterMapping"}


def inline_versions(doc: Doc, strict: bool) -> None:
    """Settle the version of each document held inline in the SSD ``doc`` (a parameter
    set, a mapping) before the SSD's schema check: one without is then one warning, not
    a schema violation of the SSD too (:func:`document_version`)."""
    for root, kind in INLINE.items():
        prefix, name = root.split(":")
        for elem in doc.root.iter(f"{{{NS[prefix]}}}{name}"):
            if elem is not doc.root and elem.get("version") is None:
                document_version(Doc(elem, doc.lines, doc.label), root, kind, strict)


@functools.cache
def schema(version: str, kind: str):
    import xmlschema

    return xmlschema.XMLSchema10(str(SCHEMAS / version / f"SystemStructure{kind}.xsd"))


def validate(doc: Doc, elem: ET.Element, kind: str, version: str, strict: bool) -> None:
    """Warn (raise if ``strict``) at each violation of the SSP ``version`` schema."""
    try:
        errors = list(schema(version, kind).iter_errors(elem))
    except RecursionError:  # parse() bounds the depth; this is the last guard
        raise ScenarioError(f"{doc.where(elem)}: nested too deeply to check against the "
                            "SSP schema; flatten the file's hierarchy") from None
    for error in errors:
        at, index = error.elem, getattr(error, "index", None)
        if at is not None and isinstance(index, int) and 0 <= index < len(at):
            at = at[index]
        breach(f"{doc.where(at)}: breaks the SSP {version} schema "
               f"({shorten(error.reason or error.message)}); fix the file", strict, 5)


def breach(message: str, strict: bool, stacklevel: int = 3) -> None:
    """A file breaking a rule of SSP: a :class:`SchemaWarning`, or a ScenarioError if
    ``strict``."""
    if strict:
        raise ScenarioError(message)
    warnings.warn(SchemaWarning(message), stacklevel=stacklevel)


def find_all(elem: ET.Element | None, path: str) -> list[ET.Element]:
    """The children of ``elem``'s child ``path`` (``[]`` if either is absent)."""
    found = elem.find(path, NS) if elem is not None else None
    return list(found) if found is not None else []


def local_name(elem: ET.Element) -> str:
    return elem.tag.rpartition("}")[2]


def attribute(doc: Doc, elem: ET.Element, name: str) -> str:
    value = elem.get(name)
    if value is None:
        raise ScenarioError(f"{doc.where(elem)}: <{shorten(elem.tag)}> has no {name} "
                            "attribute; add it")
    return value


def attribute_float(doc: Doc, elem: ET.Element, name: str, default: float | None) -> float | None:
    value = elem.get(name)
    try:
        return default if value is None else float(value)
    except ValueError:
        raise ScenarioError(f"{doc.where(elem)}: {name}={value!r} is not a number; "
                            "fix it") from None


#: A unit: (base-unit exponents, factor, offset) with SI = factor · value + offset.
UnitScale = tuple[dict[str, int], float, float]


def unit_definitions(doc: Doc, elems: list[ET.Element]) -> dict[str, UnitScale]:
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
        out[attribute(doc, unit, "name")] = (exponents, attribute_float(doc, base, "factor", 1.0),
                                         attribute_float(doc, base, "offset", 0.0))
    return out


def unit_of(name: str, defined: dict[str, UnitScale], where: str) -> UnitScale:
    if name in defined:
        return defined[name]
    if name in UNITS:
        return UNITS[name][0], UNITS[name][1], 0.0
    raise ScenarioError(f"{where}: unit {name!r} is neither defined in the file's Units nor "
                        f"known to gpi-cosim ({', '.join(UNITS)}); define it in <ssd:Units>")


def dimension(exponents: dict[str, int]) -> str:
    return ".".join(f"{k}^{v}" for k, v in exponents.items()) or "1"


def convert(unit: str | None, to: str | None, defined: dict[str, UnitScale],
            where: str, to_defined: dict[str, UnitScale] | None = None,
            fix: str = "connect connectors of one quantity or fix their units"
            ) -> tuple[float, float]:
    """``(factor, offset)`` from a value in ``unit`` to one in ``to`` (None: no change).

    ``unit`` is looked up in ``defined``, ``to`` in ``to_defined`` (``defined`` if None),
    then in :data:`~gpi_cosim.fmi.units.UNITS`. ScenarioError naming ``where`` and ``fix``
    if they are of different quantities.
    """
    to_defined = defined if to_defined is None else to_defined
    if not unit or not to or (unit == to and defined is to_defined):
        return 1.0, 0.0
    (e1, f1, o1), (e2, f2, o2) = unit_of(unit, defined, where), unit_of(to, to_defined, where)
    if e1 != e2:
        raise ScenarioError(f"{where}: unit {unit!r} ({dimension(e1)}) cannot be converted "
                            f"to {to!r} ({dimension(e2)}); {fix}")
    return f1 / f2, (o1 - o2) / f2


#: A connector: of a component (a variable) or of a system.


def transformed(incoming: dict, outgoing: dict, path: str) -> bool:
    """Whether a LinearTransformation lies between connector ``path`` and the variable it
    resolves to: on the chain of connections driving it, or on a chain of single
    connections down from it (``incoming``: target -> edge; ``outgoing``: source -> edges;
    an edge's ``linear`` says whether it has one that is not the identity)."""
    at, edges = path, []
    while (edge := incoming.get(at)) is not None and edge.source != path:
        edges.append(edge)
        at = edge.source
    at = path
    while len(down := outgoing.get(at, [])) == 1 and down[0].target != path:
        edges.append(down[0])
        at = down[0].target
    return any(edge.linear for edge in edges)
