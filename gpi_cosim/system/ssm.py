"""Parameter mappings (SSM, SSP 1.0 and 2.0): :func:`read_mapping` and
:meth:`ParameterMapping.apply`.

A binding's ``ssd:ParameterMapping`` (an ``.ssm`` file or an inline
``ssm:ParameterMapping``) maps the names of its parameter set (after the binding's
``prefix``) to names of the component or system bound, and may transform the values.
The rules, from SSP 2.0 §7 (SSM) and the SSC's transformation choice:

- With a mapping, only the parameters an ``ssm:MappingEntry`` names (``source``) are
  applied, under the entry's ``target``; one source may have several targets. Two
  entries with one target break a MUST of the standard: a :class:`SchemaWarning` (the
  later wins), an error if strict.
- The value is converted from its unit to the target's, unless
  ``suppressUnitConversion="true"``: then it is taken in the target's unit.
- ``LinearTransformation``: ``target = factor · source + offset``, after the unit
  conversion (for Real parameters).
- ``BooleanMappingTransformation``, ``IntegerMappingTransformation``: a table of source
  value -> target value; values it does not list are kept. ``Enumeration…`` maps
  enumeration parameters, which gpi-cosim does not bind (they are ignored with a warning).
  A transformation on a parameter of another type breaks the standard: a warning, and
  a table is not applied (a LinearTransformation still is), an error if strict.

Imports: errors, system.ssp_xml, system.ssv.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace

from gpi_cosim.errors import ScenarioError
from gpi_cosim.system.ssp_xml import (
    Doc,
    attribute,
    attribute_float,
    breach,
    local_name,
)
from gpi_cosim.system.ssv import BOOLEANS, Parameter

#: The MIME type of an SSP parameter mapping, the only one defined.
MAPPING_TYPE = "application/x-ssp-parameter-mapping"
#: Each table transformation and the parameter type it applies to.
TABLES = {"BooleanMappingTransformation": "Boolean", "IntegerMappingTransformation": "Integer",
          "EnumerationMappingTransformation": "Enumeration"}


@dataclass(frozen=True)
class MappingEntry:
    """One ``ssm:MappingEntry``: ``source`` (in the parameter set) -> ``target``.

    Attributes
    ----------
    source, target : str
        The names.
    suppress_unit_conversion : bool
        Take the value in the target's unit as it is.
    transformation : str or None
        ``"LinearTransformation"``, one of :data:`TABLES`, or None.
    factor, offset : float
        The LinearTransformation's.
    table : dict of float to float
        A table transformation's source value -> target value (booleans as 1.0, 0.0).
    where : str
        ``FILE:LINE``, for messages.
    """

    source: str
    target: str
    suppress_unit_conversion: bool = False
    transformation: str | None = None
    factor: float = 1.0
    offset: float = 0.0
    table: dict = field(default_factory=dict)
    where: str = ""


@dataclass(frozen=True)
class ParameterMapping:
    """The entries of one mapping, by source name."""

    entries: dict[str, list[MappingEntry]]
    strict: bool = False

    def apply(self, parameter: Parameter) -> list[Parameter]:
        """The parameters ``parameter`` becomes: one per entry naming it, none if no entry
        does (SSP: not applied)."""
        return [self._entry(entry, parameter) for entry in self.entries.get(parameter.name, [])]

    def _entry(self, entry: MappingEntry, parameter: Parameter) -> Parameter:
        out = replace(parameter, name=entry.target,
                      unit=None if entry.suppress_unit_conversion else parameter.unit)
        kind = entry.transformation
        if kind is None:
            return out
        wanted = TABLES.get(kind, "Real")
        if parameter.kind != wanted:
            breach(f"{entry.where}: <{kind}> applies to {wanted} parameters, and "
                   f"{parameter.name!r} ({parameter.where}) is {parameter.kind}; "
                   f"{'applied anyway' if wanted == 'Real' else 'not applied'} (fix the "
                   "mapping)", self.strict, 4)
            if wanted != "Real":
                return out
        if kind == "LinearTransformation":
            return replace(out, factor=entry.factor, offset=entry.offset)
        return replace(out, value=entry.table.get(parameter.value, parameter.value))


def read_mapping(doc: Doc, root: ET.Element, strict: bool) -> ParameterMapping:
    """The :class:`ParameterMapping` of an ``ssm:ParameterMapping`` element.

    Raises
    ------
    ScenarioError
        For an entry without source or target, or a value that is not of its type;
        two entries with one target, or an ambiguous table, if ``strict``.
    """
    entries: dict[str, list[MappingEntry]] = {}
    targets: dict[str, str] = {}
    for elem in root:
        if local_name(elem) != "MappingEntry":
            continue
        entry = _entry(doc, elem, strict)
        if entry.target in targets:
            breach(f"{entry.where}: a second mapping entry targets {entry.target!r} (the "
                   f"first: {targets[entry.target]}); SSP maps one parameter to a name, so "
                   "the later one wins: remove one", strict)
            for listed in entries.values():
                listed[:] = [e for e in listed if e.target != entry.target]
        targets[entry.target] = entry.where
        entries.setdefault(entry.source, []).append(entry)
    return ParameterMapping(entries, strict)


def _entry(doc: Doc, elem: ET.Element, strict: bool) -> MappingEntry:
    where = doc.where(elem)
    suppress = elem.get("suppressUnitConversion", "false").strip() in ("true", "1")
    entry = MappingEntry(attribute(doc, elem, "source"), attribute(doc, elem, "target"),
                         suppress, where=where)
    for child in elem:
        kind = local_name(child)
        if kind == "LinearTransformation":
            return replace(entry, transformation=kind,
                           factor=attribute_float(doc, child, "factor", 1.0),
                           offset=attribute_float(doc, child, "offset", 0.0))
        if kind in TABLES:
            return replace(entry, transformation=kind, table=_table(doc, child, strict))
    return entry


def _table(doc: Doc, elem: ET.Element, strict: bool) -> dict:
    """A mapping transformation's ``MapEntry`` table, source value -> target value."""
    kind, table = local_name(elem), {}
    for entry in elem:
        if local_name(entry) != "MapEntry":
            continue
        where = doc.where(entry)
        pair = [attribute(doc, entry, side).strip() for side in ("source", "target")]
        try:
            source, target = (
                [BOOLEANS[v] for v in pair] if kind == "BooleanMappingTransformation" else
                [float(int(v)) for v in pair] if kind == "IntegerMappingTransformation" else
                pair)
        except (KeyError, ValueError):
            raise ScenarioError(f"{where}: MapEntry source={pair[0]!r} target={pair[1]!r} "
                                f"are not values of <{kind}>; fix them") from None
        if source in table:
            breach(f"{where}: a second MapEntry for the source value {pair[0]!r}; SSP "
                   "wants one, so the later one wins: remove one", strict)
        table[source] = target
    return table
