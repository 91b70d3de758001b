"""Stand-in FMUs for the SSP reader's tests: a zip holding only a modelDescription.xml.

The reader never runs a component; it reads an FMU's model description only for the
units of its parameter bindings, so these carry names, causalities, types and units.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

#: Variables of the stand-ins used by tests/test_ssp.py: (name, causality, type, unit).
MOTOR = (("U", "input", "Real", "V"), ("w", "input", "Real", "rad/s"),
         ("tau", "output", "Real", "N.m"), ("L", "parameter", "Real", "H"),
         ("R", "parameter", "Real", "Ohm"), ("k", "parameter", "Real", None))
ARM = (("tau", "input", "Real", "N.m"), ("omega", "output", "Real", "rpm"),
       ("phi", "output", "Real", "rad"), ("m", "parameter", "Real", "kg"),
       ("phi0", "parameter", "Real", "rad"), ("lever", "parameter", "Real", "m"),
       ("n", "parameter", "Integer", None), ("on", "parameter", "Boolean", None))


def _variable(index: int, name: str, causality: str, kind: str, unit: str | None) -> str:
    varying = causality in ("input", "output")
    return (f'<ScalarVariable name="{name}" valueReference="{index}" causality="{causality}" '
            f'variability="{"continuous" if varying else "fixed"}"'
            + ("" if varying else ' initial="exact"') + f"><{kind}"
            + (f' unit="{unit}"' if unit else "")
            + ("" if causality == "output" else ' start="0"') + "/></ScalarVariable>")


def _unit(name: str, definitions: dict) -> str:
    if name not in definitions:
        return f'<Unit name="{name}"/>'
    exponents, factor, offset = definitions[name]
    base = " ".join(f'{k}="{v}"' for k, v in exponents.items())
    return (f'<Unit name="{name}"><BaseUnit {base} factor="{factor!r}" offset="{offset!r}"/>'
            "</Unit>")


def model_description(variables, definitions: dict | None = None) -> str:
    """An FMI 2.0 Co-Simulation model description declaring ``variables``, and the units
    of ``definitions`` (name -> (SI exponents, factor, offset)) with their BaseUnit."""
    units = sorted({unit for *_, unit in variables if unit})
    outputs = "".join(f'<Unknown index="{i}"/>' for i, v in enumerate(variables, 1)
                      if v[1] == "output")
    structure = f"<Outputs>{outputs}</Outputs><InitialUnknowns>{outputs}</InitialUnknowns>" \
        if outputs else ""
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
            'modelName="stub" guid="{0}"><CoSimulation modelIdentifier="stub"/>'
            + ("<UnitDefinitions>" + "".join(_unit(u, definitions or {}) for u in units)
               + "</UnitDefinitions>" if units else "")
            + "<ModelVariables>" + "".join(_variable(i, *v) for i, v in enumerate(variables, 1))
            + f"</ModelVariables><ModelStructure>{structure}</ModelStructure>"
            "</fmiModelDescription>")


def stub_fmu(path: Path, variables, definitions: dict | None = None) -> Path:
    """Write an FMU at ``path`` that declares ``variables`` (and ``definitions``, see
    :func:`model_description`) and holds no binary."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml", model_description(variables, definitions))
    return path
