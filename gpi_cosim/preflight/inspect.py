"""What an FMU offers, read from its model description (``gpi-cosim inspect``).

:func:`describe_fmu` reads the model description only (through fmpy) into an
:class:`FmuDescription`: FMI version, interfaces, generation tool, the inputs, outputs
and parameters with their units and start values, the capability flags and the default
experiment. :func:`format_description` turns it into the text ``inspect`` prints;
``--json`` prints :meth:`FmuDescription.to_dict`.

Examples
--------
>>> description = describe_fmu("SingleLinkManipulator_fmi2.fmu")        # doctest: +SKIP
>>> print(format_description(description))                             # doctest: +SKIP

Imports: fmi.description (read_description), fmi.versions. Never batch, report or cli.
"""

from __future__ import annotations

import textwrap
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

__all__ = ["VariableInfo", "InterfaceInfo", "FmuDescription", "describe_fmu",
           "format_description", "RESET_NOTE", "FLOAT_TYPES", "as_number"]

#: Capability flags by FMI version and interface: (name in the XML, fmpy attribute).
_FLAGS = {
    ("2.0", "cs"): [
        ("needsExecutionTool", "needsExecutionTool"),
        ("canHandleVariableCommunicationStepSize", "canHandleVariableCommunicationStepSize"),
        ("canInterpolateInputs", "canInterpolateInputs"),
        ("maxOutputDerivativeOrder", "maxOutputDerivativeOrder"),
        ("canRunAsynchronuously", "canRunAsynchronuously"),
        ("canBeInstantiatedOnlyOncePerProcess", "canBeInstantiatedOnlyOncePerProcess"),
        ("canNotUseMemoryManagementFunctions", "canNotUseMemoryManagementFunctions"),
        ("canGetAndSetFMUstate", "canGetAndSetFMUstate"),
        ("canSerializeFMUstate", "canSerializeFMUstate"),
        ("providesDirectionalDerivative", "providesDirectionalDerivative"),
    ],
    ("2.0", "me"): [
        ("needsExecutionTool", "needsExecutionTool"),
        ("completedIntegratorStepNotNeeded", "completedIntegratorStepNotNeeded"),
        ("canBeInstantiatedOnlyOncePerProcess", "canBeInstantiatedOnlyOncePerProcess"),
        ("canNotUseMemoryManagementFunctions", "canNotUseMemoryManagementFunctions"),
        ("canGetAndSetFMUstate", "canGetAndSetFMUstate"),
        ("canSerializeFMUstate", "canSerializeFMUstate"),
        ("providesDirectionalDerivative", "providesDirectionalDerivative"),
    ],
    ("3.0", "cs"): [
        ("needsExecutionTool", "needsExecutionTool"),
        ("canHandleVariableCommunicationStepSize", "canHandleVariableCommunicationStepSize"),
        ("fixedInternalStepSize", "fixedInternalStepSize"),
        ("maxOutputDerivativeOrder", "maxOutputDerivativeOrder"),
        ("recommendedIntermediateInputSmoothness", "recommendedIntermediateInputSmoothness"),
        ("providesIntermediateUpdate", "providesIntermediateUpdate"),
        ("mightReturnEarlyFromDoStep", "mightReturnEarlyFromDoStep"),
        ("canReturnEarlyAfterIntermediateUpdate", "canReturnEarlyAfterIntermediateUpdate"),
        ("hasEventMode", "hasEventMode"),
        ("providesEvaluateDiscreteStates", "providesEvaluateDiscreteStates"),
        ("canBeInstantiatedOnlyOncePerProcess", "canBeInstantiatedOnlyOncePerProcess"),
        ("canGetAndSetFMUState", "canGetAndSetFMUstate"),
        ("canSerializeFMUState", "canSerializeFMUstate"),
        ("providesDirectionalDerivatives", "providesDirectionalDerivative"),
        ("providesAdjointDerivatives", "providesAdjointDerivatives"),
        ("providesPerElementDependencies", "providesPerElementDependencies"),
    ],
    ("3.0", "me"): [
        ("needsExecutionTool", "needsExecutionTool"),
        ("needsCompletedIntegratorStep", "needsCompletedIntegratorStep"),
        ("providesEvaluateDiscreteStates", "providesEvaluateDiscreteStates"),
        ("canBeInstantiatedOnlyOncePerProcess", "canBeInstantiatedOnlyOncePerProcess"),
        ("canGetAndSetFMUState", "canGetAndSetFMUstate"),
        ("canSerializeFMUState", "canSerializeFMUstate"),
        ("providesDirectionalDerivatives", "providesDirectionalDerivative"),
        ("providesAdjointDerivatives", "providesAdjointDerivatives"),
        ("providesPerElementDependencies", "providesPerElementDependencies"),
    ],
}

#: What inspect says about reset, which no FMI 2.0/3.0 flag declares.
RESET_NOTE = "not declared by FMI; tested by `gpi-cosim check`"

#: The FMI types of floating-point variables (FMI 2 ``Real``, FMI 3 ``Float64``/``Float32``).
FLOAT_TYPES = ("Real", "Float64", "Float32")


def as_number(value: Any) -> Any:
    """A start value or attribute as float where it is numeric, else unchanged."""
    if value is None or isinstance(value, bool):
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        return value


@dataclass(frozen=True)
class VariableInfo:
    """One variable as ``inspect`` reports it.

    Attributes
    ----------
    name, causality, variability, type : str
        As in the model description (type: ``Real``, ``Float64``, ``Integer``, …).
    unit, display_unit : str or None
        Declared directly or through the variable's type definition.
    start : float, str or None
        The declared start value.
    description : str
    """

    name: str
    causality: str
    variability: str
    type: str
    unit: str | None
    display_unit: str | None
    start: Any
    description: str


@dataclass(frozen=True)
class InterfaceInfo:
    """One FMI interface (Co-Simulation or Model Exchange) of an FMU.

    Attributes
    ----------
    kind : {"cs", "me"}
    model_identifier : str
        Name of the shared library in ``binaries/<platform>/``.
    flags : dict
        Capability flags by their XML name, e.g. ``{"canGetAndSetFMUstate": True}``.
    """

    kind: str
    model_identifier: str
    flags: dict[str, Any]


@dataclass(frozen=True)
class FmuDescription:
    """What an FMU offers, read from its model description.

    Attributes
    ----------
    path : str
    fmi_version : str
        ``"2.0"`` or ``"3.0"``.
    model_name, description, generation_tool, generation_date, token : str or None
        ``token`` is the FMI 2 GUID or FMI 3 instantiation token.
    interfaces : tuple of InterfaceInfo
    platforms : tuple of str
        fmpy's names of the binaries the FMU carries, ``"c-code"`` for sources.
    inputs, outputs : tuple of VariableInfo
    states : tuple of VariableInfo
        The continuous states (``modelDescription.derivatives``), whatever their
        causality: a local one (Dymola's ``mass.s``) may play the loop's output too.
    tunable_parameters, fixed_parameters : tuple of VariableInfo
        Parameters that can change mid-run, and those set only before initialization.
    units : dict
        Unit definitions: name -> ``{"base": {exponent, …}, "factor", "offset",
        "display_units": {name: factor}}``.
    default_experiment : dict
        ``start_time``, ``stop_time``, ``step_size``, ``tolerance`` [s] (None when absent).
    continuous_states, event_indicators : int
    reset : str
        :data:`RESET_NOTE`: FMI declares no reset capability.
    """

    path: str
    fmi_version: str
    model_name: str | None
    description: str | None
    generation_tool: str | None
    generation_date: str | None
    token: str | None
    interfaces: tuple[InterfaceInfo, ...]
    platforms: tuple[str, ...]
    inputs: tuple[VariableInfo, ...]
    outputs: tuple[VariableInfo, ...]
    tunable_parameters: tuple[VariableInfo, ...]
    fixed_parameters: tuple[VariableInfo, ...]
    units: dict[str, dict]
    default_experiment: dict[str, float | None]
    continuous_states: int
    event_indicators: int
    reset: str = RESET_NOTE
    states: tuple[VariableInfo, ...] = ()

    def interface(self, kind: str) -> InterfaceInfo | None:
        """The interface ``"cs"`` or ``"me"``, or None."""
        return next((i for i in self.interfaces if i.kind == kind), None)

    def to_dict(self) -> dict:
        """Plain data for ``--json``: lists, dicts, strings, numbers and None."""
        data = asdict(self)
        for key in ("interfaces", "platforms", "inputs", "outputs", "tunable_parameters",
                    "fixed_parameters", "states"):
            data[key] = list(data[key])
        return data


def _variable_info(variable) -> VariableInfo:
    declared = variable.declaredType
    unit = variable.unit or (getattr(declared, "unit", None) if declared else None)
    display = variable.displayUnit or (getattr(declared, "displayUnit", None)
                                       if declared else None)
    return VariableInfo(
        name=variable.name, causality=variable.causality, variability=variable.variability,
        type=variable.type, unit=unit, display_unit=display, start=as_number(variable.start),
        description=variable.description or "")


def _interfaces(md, version: str) -> tuple[InterfaceInfo, ...]:
    """The CS and ME interfaces with their capability flags (booleans kept boolean)."""
    interfaces = []
    for kind, part in (("cs", md.coSimulation), ("me", md.modelExchange)):
        if part is None:
            continue
        flags = {name: as_number(getattr(part, attribute, None))
                 for name, attribute in _FLAGS[version, kind]}
        for name in ("canHandleVariableCommunicationStepSize", "canInterpolateInputs",
                     "canRunAsynchronuously"):
            if isinstance(flags.get(name), float):  # keep booleans boolean
                flags[name] = bool(flags[name])
        interfaces.append(InterfaceInfo(kind, part.modelIdentifier, flags))
    return tuple(interfaces)


def _units(md) -> dict[str, dict]:
    """Unit definitions: name -> base exponents, factor, offset and display units."""
    units = {}
    for unit in md.unitDefinitions:
        base = unit.baseUnit
        units[unit.name] = {
            "base": {k: getattr(base, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                     if base is not None and getattr(base, k)},
            "factor": float(base.factor) if base is not None else 1.0,
            "offset": float(base.offset) if base is not None else 0.0,
            "display_units": {d.name: float(d.factor) for d in unit.displayUnits},
        }
    return units


def _default_experiment(md) -> dict[str, float | None]:
    """``start_time``, ``stop_time``, ``step_size`` [s] and ``tolerance`` (None if absent)."""
    experiment = md.defaultExperiment
    return {key: as_number(getattr(experiment, attribute, None)) if experiment else None
            for key, attribute in (("start_time", "startTime"), ("stop_time", "stopTime"),
                                   ("step_size", "stepSize"), ("tolerance", "tolerance"))}


def describe_fmu(path, max_unpacked_size: int | None = None) -> FmuDescription:
    """Read an FMU's model description into an :class:`FmuDescription`.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.
    max_unpacked_size : int, optional
        The most bytes its members may unpack to; 1 GiB for None.

    Returns
    -------
    FmuDescription

    Raises
    ------
    FmuError
        If the file is missing, not an FMU, or its modelDescription.xml is invalid
        (one line naming the file and the fix); with ``--strict``, also if it breaks
        the FMI standard yet can be read.

    Warns
    -----
    ModelDescriptionWarning
        Once, if it breaks the FMI standard yet can be read (not strict); see
        :func:`gpi_cosim.fmi.description.read_description`.
    """
    import fmpy

    from gpi_cosim.fmi.description import read_description
    from gpi_cosim.fmi.versions import fmi_version

    path = Path(path)
    md = read_description(path, max_unpacked_size)
    version = fmi_version(md, path).name
    variables = [v for v in md.modelVariables if v.causality != "independent"]
    parameters = [v for v in variables if v.causality == "parameter"]
    return FmuDescription(
        path=str(path),
        fmi_version=version,
        model_name=md.modelName,
        description=md.description,
        generation_tool=md.generationTool,
        generation_date=md.generationDateAndTime,
        token=md.guid,
        interfaces=_interfaces(md, version),
        platforms=tuple(fmpy.supported_platforms(str(path))),
        inputs=tuple(_variable_info(v) for v in variables if v.causality == "input"),
        outputs=tuple(_variable_info(v) for v in variables if v.causality == "output"),
        tunable_parameters=tuple(_variable_info(v) for v in parameters
                                 if v.variability == "tunable"),
        fixed_parameters=tuple(_variable_info(v) for v in parameters
                               if v.variability != "tunable"),
        units=_units(md),
        default_experiment=_default_experiment(md),
        continuous_states=int(md.numberOfContinuousStates or 0),
        event_indicators=int(md.numberOfEventIndicators or 0),
        states=tuple(_variable_info(d.variable.derivative) for d in md.derivatives
                     if getattr(d.variable, "derivative", None) is not None),
    )


def _format_start(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _flat(text: str | None) -> str:
    """``text`` on one line: a description's newlines and tabs (Simulink writes them) as
    single spaces, so that every row of the table stays one line."""
    return " ".join(str(text).split()) if text else ""


def _format_flag(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else _format_start(value)


def _variable_table(variables: tuple[VariableInfo, ...]) -> list[str]:
    if not variables:
        return ["    (none)"]
    rows = [(v.name, v.unit or "-", f"[display {v.display_unit}]" if v.display_unit else "",
             _format_start(v.start) and f"start {_format_start(v.start)}", v.type,
             _flat(v.description)) for v in variables]
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    return ["    " + "  ".join(cell.ljust(widths[i]) if i < 5 else cell
                               for i, cell in enumerate(row)).rstrip() for row in rows]


def format_description(description: FmuDescription) -> str:
    """The text ``gpi-cosim inspect`` prints for an :class:`FmuDescription`.

    Parameters
    ----------
    description : FmuDescription

    Returns
    -------
    str
        Several lines, without a trailing newline.
    """
    d = description
    kinds = {"cs": "Co-Simulation", "me": "Model Exchange"}
    lines = [
        f"{d.path}",
        f"  model            {d.model_name}" + (f": {_flat(d.description)}" if d.description
                                                    else ""),
        f"  FMI version      {d.fmi_version}",
        "  interfaces       " + (", ".join(f"{kinds[i.kind]} (modelIdentifier "
                                           f"{i.model_identifier})" for i in d.interfaces)
                                 or "none"),
        f"  generation tool  {_flat(d.generation_tool) or 'not given'}"
        + (f", {d.generation_date}" if d.generation_date else ""),
        f"  platforms        {', '.join(d.platforms) or 'none'}",
        f"  states           {d.continuous_states} continuous, "
        f"{d.event_indicators} event indicators",
    ]
    experiment = ", ".join(f"{key.replace('_', ' ')} {_format_start(value)}"
                           + (" s" if key != "tolerance" else "")
                           for key, value in d.default_experiment.items() if value is not None)
    lines.append(f"  experiment       {experiment or 'none'} (default)")
    for title, variables in (("inputs", d.inputs), ("outputs", d.outputs),
                             ("states (readable, a local one too)", d.states),
                             ("tunable parameters", d.tunable_parameters),
                             ("fixed parameters (start values only)", d.fixed_parameters)):
        lines.append(f"  {title}:")
        lines += _variable_table(variables)
    lines.append("  capabilities:")
    for interface in d.interfaces:
        lines.append(f"    {kinds[interface.kind]}:")
        shown = [f"{name}={_format_flag(value)}" for name, value in interface.flags.items()
                 if value is not None]
        lines += textwrap.wrap(", ".join(shown), width=96, initial_indent="      ",
                               subsequent_indent="      ", break_on_hyphens=False)
    lines.append(f"    reset: {d.reset}")
    if d.units:
        lines.append("  units:")
        for name, unit in d.units.items():
            base = ".".join(f"{k}^{v}" if v != 1 else k for k, v in unit["base"].items()) or "1"
            extra = "" if unit["factor"] == 1.0 else f", factor {unit['factor']:.10g}"
            extra += "" if unit["offset"] == 0.0 else f", offset {unit['offset']:.10g}"
            shown = ", ".join(unit["display_units"])
            lines.append(f"    {name} = {base}{extra}" + (f" (display: {shown})" if shown else ""))
    return "\n".join(lines)

