"""The values of an SSV parameter set (``ssv:ParameterSet``), as the SSP reader binds them.

:func:`parameter_values` yields one :class:`Parameter` per scalar number or boolean of a
set; other types (enumerations, strings, binaries: an FMU's mode, a table's file) are
ignored with a one-line warning, and refused if strict; array values are refused.

Imports: errors, system.ssp_xml.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass

from gpi_cosim.errors import ScenarioError, nonconformant
from gpi_cosim.system.ssp_xml import INTEGERS, REALS, Doc, attribute, find_all, local_name

#: The values an ``xs:boolean`` may be written as.
BOOLEANS = {"true": 1.0, "1": 1.0, "false": 0.0, "0": 0.0}


@dataclass(frozen=True)
class Parameter:
    """One value to bind: ``factor · (value converted from unit) + offset``.

    Attributes
    ----------
    name : str
        Its name in the parameter set (after the binding's prefix), then its target's.
    value : float
        As written; a boolean is 1.0 or 0.0.
    kind : {"Real", "Integer", "Boolean"}
        Its type's family (``Float64``, ``Float32``: Real; ``Int8`` … ``UInt64``: Integer).
    unit : str or None
        The unit ``value`` is in; None: the target's own (no conversion).
    where : str
        ``FILE:LINE`` of the parameter, for messages.
    factor, offset : float
        A mapping's ``LinearTransformation``, applied in the target's unit.
    """

    name: str
    value: float
    kind: str
    unit: str | None
    where: str
    factor: float = 1.0
    offset: float = 0.0


def parameter_values(doc: Doc, pset: ET.Element, strict: bool = False) -> Iterator[Parameter]:
    """Each scalar number or boolean of the ParameterSet ``pset``.

    Parameters
    ----------
    doc : Doc
        The document of ``pset``, for ``FILE:LINE`` in messages.
    pset : Element
        The ``ssv:ParameterSet``.
    strict : bool
        Refuse a parameter of another type (``ssv:Enumeration``, ``ssv:String``,
        ``ssv:Binary``) instead of ignoring it with a warning.

    Raises
    ------
    ScenarioError
        For an array value or one that is not of its type (``FILE:LINE``); a parameter of
        another type if ``strict``.
    """
    for parameter in find_all(pset, "ssv:Parameters"):
        where, name = doc.where(parameter), attribute(doc, parameter, "name")
        typed = next((c for c in parameter if local_name(c) != "Annotations"), None)
        kind = local_name(typed) if typed is not None else "?"
        if kind not in REALS + INTEGERS + ("Boolean",):  # a mode, a file name: not bound
            fix = "give the item's value as an ssv:Integer, or leave the parameter out" \
                if kind == "Enumeration" else "set it in the FMU, or leave the parameter out"
            nonconformant(f"{where}: parameter {name!r} is an ssv:{kind}, which gpi-cosim "
                          "does not bind (it binds numbers and booleans)", ScenarioError,
                          read_anyway="it is ignored", fix=fix, category=UserWarning,
                          strict=strict, stacklevel=4)
            continue
        if len(raw := attribute(doc, typed, "value").split()) != 1:
            raise ScenarioError(f"{where}: parameter {name!r} has {len(raw)} values; "
                                "gpi-cosim binds scalars only")
        family = "Real" if kind in REALS else "Integer" if kind in INTEGERS else "Boolean"
        try:
            value = (BOOLEANS[raw[0]] if family == "Boolean" else
                     float(int(raw[0])) if family == "Integer" else float(raw[0]))
        except (KeyError, ValueError):
            raise ScenarioError(f"{where}: parameter {name!r} = {raw[0]!r} is not a "
                                f"{kind}; fix the value") from None
        yield Parameter(name, value, family, typed.get("unit") if family == "Real" else None,
                        where)
