"""Preflight: describe an FMU (``gpi-cosim inspect``) and check it (``gpi-cosim check``).

``inspect`` reads the model description only (through fmpy) and reports what a user
needs to write a scenario: FMI version, interfaces, generation tool, the inputs, outputs
and parameters with their units and start values, the capability flags and the default
experiment. :func:`describe_fmu` returns it as an :class:`FmuDescription`, and
:func:`format_description` turns that into text; ``--json`` prints
:meth:`FmuDescription.to_dict`.

``check`` runs the FMU the way the loop and the sweep engine will, through
:class:`gpi_cosim.plant.Plant`:

=============  ===========================================================================
validation     ``fmpy.validation.validate_fmu``
variables      (scenario only) the loop's variables exist, have the right causality and a
               unit convertible to SI; perturbation targets are tunable
step           instantiate, initialize and step at the smallest communication period
reset          start the same instance again: the trace must repeat exactly
parameters     set a tunable parameter mid-run and read it back
determinism    a fresh instance gives the same trace
leaks          100 instantiate/free cycles; the resident memory must not grow
=============  ===========================================================================

Everything that calls into the FMU runs in a child process, so that a segfault or a hang
in the FMU is reported as a failed check instead of killing ``check``. The report ends
with what the sweep engine can and cannot do with the FMU.

Examples
--------
>>> description = describe_fmu("SingleLinkManipulator_fmi2.fmu")        # doctest: +SKIP
>>> print(format_description(description))                             # doctest: +SKIP
>>> report = check_target("scenarios/paper_single_link.toml")           # doctest: +SKIP
>>> report.usable                                                       # doctest: +SKIP
True
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time
import zipfile
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .exceptions import FmuError, GpiCosimError

__all__ = [
    "VariableInfo", "InterfaceInfo", "FmuDescription", "describe_fmu", "format_description",
    "CheckOptions", "CheckResult", "CheckReport", "check_fmu", "check_target", "format_report",
    "inspect_command", "check_command",
]

# ----------------------------------------------------------------------------------------
# inspect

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

_FLOAT_TYPES = ("Real", "Float64", "Float32")


def _number(value: Any) -> Any:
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

    def interface(self, kind: str) -> InterfaceInfo | None:
        """The interface ``"cs"`` or ``"me"``, or None."""
        return next((i for i in self.interfaces if i.kind == kind), None)

    def to_dict(self) -> dict:
        """Plain data for ``--json``: lists, dicts, strings, numbers and None."""
        data = asdict(self)
        for key in ("interfaces", "platforms", "inputs", "outputs", "tunable_parameters",
                    "fixed_parameters"):
            data[key] = list(data[key])
        return data


def _variable_info(variable) -> VariableInfo:
    declared = variable.declaredType
    unit = variable.unit or (getattr(declared, "unit", None) if declared else None)
    display = variable.displayUnit or (getattr(declared, "displayUnit", None)
                                       if declared else None)
    return VariableInfo(
        name=variable.name, causality=variable.causality, variability=variable.variability,
        type=variable.type, unit=unit, display_unit=display, start=_number(variable.start),
        description=variable.description or "")


def describe_fmu(path) -> FmuDescription:
    """Read an FMU's model description into an :class:`FmuDescription`.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.

    Returns
    -------
    FmuDescription

    Raises
    ------
    FmuError
        If the file is missing, not an FMU, or its modelDescription.xml is invalid
        (one line naming the file and the fix).
    """
    import fmpy

    from .plant import read_description

    path = Path(path)
    md = read_description(path)
    version = "3.0" if md.fmiVersion.startswith("3") else "2.0"
    interfaces = []
    for kind, part in (("cs", md.coSimulation), ("me", md.modelExchange)):
        if part is None:
            continue
        flags = {name: _number(getattr(part, attribute, None))
                 for name, attribute in _FLAGS[version, kind]}
        for name in ("canHandleVariableCommunicationStepSize", "canInterpolateInputs",
                     "canRunAsynchronuously"):
            if isinstance(flags.get(name), float):  # keep booleans boolean
                flags[name] = bool(flags[name])
        interfaces.append(InterfaceInfo(kind, part.modelIdentifier, flags))
    variables = [v for v in md.modelVariables if v.causality != "independent"]
    by = {c: tuple(_variable_info(v) for v in variables if v.causality == c)
          for c in ("input", "output")}
    parameters = [v for v in variables if v.causality == "parameter"]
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
    experiment = md.defaultExperiment
    default = {key: _number(getattr(experiment, attribute, None)) if experiment else None
               for key, attribute in (("start_time", "startTime"), ("stop_time", "stopTime"),
                                      ("step_size", "stepSize"), ("tolerance", "tolerance"))}
    return FmuDescription(
        path=str(path),
        fmi_version=version,
        model_name=md.modelName,
        description=md.description,
        generation_tool=md.generationTool,
        generation_date=md.generationDateAndTime,
        token=md.guid,
        interfaces=tuple(interfaces),
        platforms=tuple(fmpy.supported_platforms(str(path))),
        inputs=by["input"],
        outputs=by["output"],
        tunable_parameters=tuple(_variable_info(v) for v in parameters
                                 if v.variability == "tunable"),
        fixed_parameters=tuple(_variable_info(v) for v in parameters
                               if v.variability != "tunable"),
        units=units,
        default_experiment=default,
        continuous_states=int(md.numberOfContinuousStates or 0),
        event_indicators=int(md.numberOfEventIndicators or 0),
    )


def _format_start(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _format_flag(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else _format_start(value)


def _variable_table(variables: tuple[VariableInfo, ...]) -> list[str]:
    if not variables:
        return ["    (none)"]
    rows = [(v.name, v.unit or "-", f"[display {v.display_unit}]" if v.display_unit else "",
             _format_start(v.start) and f"start {_format_start(v.start)}", v.type,
             v.description) for v in variables]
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
        f"  model            {d.model_name}" + (f": {d.description}" if d.description else ""),
        f"  FMI version      {d.fmi_version}",
        "  interfaces       " + (", ".join(f"{kinds[i.kind]} (modelIdentifier "
                                           f"{i.model_identifier})" for i in d.interfaces)
                                 or "none"),
        f"  generation tool  {d.generation_tool or 'not given'}"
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


def inspect_command(args) -> int:
    """``gpi-cosim inspect FMU [--json]``: print the FMU's description.

    Parameters
    ----------
    args : argparse.Namespace
        ``fmu`` (path) and ``json`` (bool).

    Returns
    -------
    int
        0.

    Raises
    ------
    FmuError
        If the file is not a readable FMU.
    """
    description = describe_fmu(args.fmu)
    if args.json:
        print(json.dumps(description.to_dict(), indent=2))
    else:
        print(format_description(description))
    return 0


# ----------------------------------------------------------------------------------------
# check: data


@dataclass(frozen=True)
class CheckOptions:
    """How ``check`` runs an FMU.

    Attributes
    ----------
    interface : {"auto", "cs", "me"}
    step_size : float
        Communication step h [s]: the smallest a run will use.
    steps : int
        Communication steps of each trace.
    start_time : float
        [s].
    start_values : dict of str to float
        Start values and parameters by FMU name, set before initialization.
    roles : dict or None
        ``{"input", "output", "velocity", "disturbance", "record"}`` for a scenario.
    events : tuple of dict
        A scenario's parameter jumps, ``{"parameter", "value", "factor"}``: the first is
        the one set mid-run (at half the trace). Without events, the first tunable
        parameter with a nonzero start is set to 1.5 times its start.
    source : str
        The scenario file (quoted in messages), or the FMU.
    leak_cycles : int
        Instantiate/free cycles of the leak check.
    leak_limit : float
        Growth of the resident set size [bytes] per instance that fails the leak check.
    timeout : float
        Seconds one check may take before it is recorded as a hang.
    """

    interface: str = "auto"
    step_size: float = 1e-3
    steps: int = 200
    start_time: float = 0.0
    start_values: dict = field(default_factory=dict)
    roles: dict | None = None
    events: tuple[dict, ...] = ()
    source: str = ""
    leak_cycles: int = 100
    leak_limit: float = 50e3
    timeout: float = 60.0


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one check.

    Attributes
    ----------
    name : str
        ``validation``, ``variables``, ``step``, ``reset``, ``parameters``,
        ``determinism`` or ``leaks``.
    status : {"pass", "fail", "skip"}
    reason : str
        One line.
    blocking : bool
        A failure that makes the FMU unusable (``check`` exits 1).
    data : dict
        Numbers behind the reason (e.g. ``rss_growth_per_instance`` [bytes]).
    """

    name: str
    status: str
    reason: str
    blocking: bool = False
    data: dict = field(default_factory=dict)


@dataclass(frozen=True)
class CheckReport:
    """All checks of one FMU, and what the sweep engine can do with it.

    Attributes
    ----------
    target : str
        The FMU or scenario checked.
    fmu : str
    interface : str
        The interface checked, ``"cs"`` or ``"me"`` (``"auto"`` if it never opened).
    step_size : float
        [s].
    checks : tuple of CheckResult
    summary : tuple of str
        What the sweep engine can and cannot do with the FMU.
    """

    target: str
    fmu: str
    interface: str
    step_size: float
    checks: tuple[CheckResult, ...]
    summary: tuple[str, ...]

    @property
    def usable(self) -> bool:
        """True unless a blocking check failed."""
        return not any(c.status == "fail" and c.blocking for c in self.checks)

    def result(self, name: str) -> CheckResult | None:
        """The check called ``name``, or None."""
        return next((c for c in self.checks if c.name == name), None)

    def to_dict(self) -> dict:
        """Plain data for ``--json``."""
        data = asdict(self)
        data["checks"] = list(data["checks"])
        data["summary"] = list(data["summary"])
        data["usable"] = self.usable
        return data


CHECK_NAMES = ("variables", "step", "reset", "parameters", "determinism", "leaks")


# ----------------------------------------------------------------------------------------
# check: the runtime checks (run in the child process)


def _traced_run(plant, options: CheckOptions, outputs: list[str], inputs: list[str],
                starts: list[float], set_at: tuple[int, dict] | None = None) -> list[list[float]]:
    """Start ``plant`` and step it, exciting every input; the outputs after each step.

    Each input follows ``start + A sin(2π k/steps)`` with ``A = 0.01 max(1, |start|)``,
    so the trace moves whatever the FMU's equilibrium.
    """
    from .plant import FMI_FAILURE

    plant.start(dict(options.start_values), options.start_time)
    read, out = plant.reader(outputs) if outputs else (None, [])
    write, inp = plant.writer(inputs) if inputs else (None, [])
    step = plant.stepper()
    h, t0 = options.step_size, options.start_time
    amplitude = [0.01 * max(1.0, abs(s)) for s in starts]
    trace = []
    for k in range(options.steps):
        t = t0 + k * h
        if set_at is not None and k == set_at[0]:
            plant.set_parameters(set_at[1], t)
        if write is not None:
            for i, (s, a) in enumerate(zip(starts, amplitude, strict=True)):
                inp[i] = s + a * math.sin(2.0 * math.pi * k / options.steps)
            if write() >= FMI_FAILURE:
                raise plant.fail(f"writing inputs at t = {t:.6g} s", FMI_FAILURE)
        status = step(t, h)
        if status >= FMI_FAILURE:
            raise plant.fail(f"doStep at t = {t:.6g} s", status)
        if read is not None:
            if read() >= FMI_FAILURE:
                raise plant.fail(f"reading outputs at t = {t + h:.6g} s", FMI_FAILURE)
            trace.append(list(out))
    return trace


def _difference(a: list[list[float]], b: list[list[float]]) -> float:
    """Largest absolute difference of two traces (inf if their shapes differ, NaN-aware)."""
    if len(a) != len(b):
        return math.inf
    worst = 0.0
    for row_a, row_b in zip(a, b, strict=True):
        for x, y in zip(row_a, row_b, strict=True):
            if x != y and not (math.isnan(x) and math.isnan(y)):
                worst = max(worst, abs(x - y) if math.isfinite(x - y) else math.inf)
    return worst


def _rss() -> int:
    import psutil

    return psutil.Process().memory_info().rss


class _Checker:
    """The runtime checks, in order, each reported through ``emit``."""

    def __init__(self, fmu: str, options: CheckOptions, emit):
        self.fmu = fmu
        self.options = options
        self.emit = emit
        self.plant = None
        self.base = None

    def result(self, name, status, reason, blocking=False, **data):
        self.emit({"result": asdict(CheckResult(name, status, reason, blocking, data))})

    def run(self) -> None:
        from .plant import Plant

        for name in CHECK_NAMES:
            self.emit({"start": name})
            if name == "variables" and self.options.roles is None:
                self.result(name, "skip", "no scenario: nothing to match")
                continue
            if name != "variables" and name != "step" and self.base is None:
                self.result(name, "skip", "not run: the FMU did not step")
                continue
            try:
                if name in ("variables", "step") and self.plant is None:
                    self.plant = Plant(self.fmu, interface=self.options.interface,
                                       instance_name="check")
                    self.emit({"interface": self.plant.interface})
                getattr(self, f"check_{name}")()
            except GpiCosimError as error:
                blocking = name in ("variables", "step", "reset", "determinism")
                self.result(name, "fail", " ".join(str(error).split()), blocking)
                if name in ("variables", "step"):
                    self.base = None
        if self.plant is not None:
            self.plant.close()

    # --- the checks ---------------------------------------------------------------------
    def _signals(self):
        md = self.plant.description
        floats = [v for v in md.modelVariables if v.type in _FLOAT_TYPES]
        self.outputs = [v.name for v in floats if v.causality == "output"]
        self.inputs = [v.name for v in floats if v.causality == "input"]
        self.input_starts = [float(v.start) if v.start is not None else 0.0
                             for v in floats if v.causality == "input"]

    def trace(self, plant=None, set_at=None):
        return _traced_run(plant or self.plant, self.options, self.outputs, self.inputs,
                           self.input_starts, set_at)

    def check_variables(self):
        from .scenario import PlantRoles

        roles = dict(self.options.roles)
        roles["record"] = tuple(roles.get("record") or ())
        self.plant.check_roles(PlantRoles(**roles), self.options.source)
        for parameter in dict.fromkeys(e["parameter"] for e in self.options.events):
            self.plant.require_tunable(parameter, f"{self.options.source}: events")
        self.result("variables", "pass", f"input {roles['input']}, output {roles['output']}"
                    " found, with units convertible to SI")

    def check_step(self):
        self._signals()
        if not self.outputs:
            raise FmuError(f"{self.fmu}: the FMU has no Float64 output for the loop to measure")
        begin = time.perf_counter()
        self.base = self.trace()
        elapsed = time.perf_counter() - begin
        finite = all(math.isfinite(x) for row in self.base for x in row)
        o = self.options
        span = f"{o.steps} steps of h = {o.step_size:g} s ({self.plant.interface.upper()})"
        if not finite:
            self.base = None
            raise FmuError(f"{self.fmu}: an output became NaN or infinite within {span}")
        self.result("step", "pass", f"{span}: outputs finite, {elapsed / o.steps * 1e6:.0f} "
                    "µs per step", per_step=elapsed / o.steps)

    def check_reset(self):
        again = self.trace()
        reset = self.plant.can_reset
        difference = _difference(self.base, again)
        if difference != 0.0:
            self.result("reset", "fail", f"the second run differs from the first by up to "
                        f"{difference:.3g}: the instance keeps state across a restart", True,
                        can_reset=reset, difference=difference)
        elif not reset:
            message = next((m for m in reversed(self.plant.log.messages) if "eset" in m),
                           "fmiReset failed")
            self.result("reset", "fail", f"no reset ({message.strip()}); re-instantiating "
                        "gives the same trace", False, can_reset=False)
        else:
            self.result("reset", "pass", "reset, then the same run again: identical trace",
                        can_reset=True)

    def _tunable_parameter(self):
        if self.options.events:
            return self.options.events[0]["parameter"]
        tunable = [v for v in self.plant.description.modelVariables
                   if v.causality == "parameter" and v.variability == "tunable"
                   and v.type in _FLOAT_TYPES]
        nonzero = [v for v in tunable if _number(v.start) not in (None, 0.0)]
        chosen = (nonzero or tunable or [None])[0]
        return chosen.name if chosen is not None else None

    def check_parameters(self):
        name = self._tunable_parameter()
        if name is None:
            self.result("parameters", "skip", "the FMU has no tunable Float64 parameter")
            return
        start = self.options.start_values.get(name)
        if start is None:
            start = _number(self.plant.variable(name).start) or 0.0
        new = 1.5 * start if start else 0.1
        if self.options.events:
            event = self.options.events[0]
            new = event["value"] if event.get("value") is not None else event["factor"] * start
        half = self.options.steps // 2
        t = self.options.start_time + half * self.options.step_size
        try:
            changed = self.trace(set_at=(half, {name: new}))
            read_back = self.plant.get([name])[0]
        except FmuError as error:
            self.result("parameters", "fail", f"setting {name} mid-run failed: "
                        f"{' '.join(str(error).split())}", parameter=name)
            return
        if read_back != new:
            self.result("parameters", "fail", f"set {name} = {new:g} at t = {t:g} s, but it "
                        f"reads back {read_back:g}", parameter=name)
            return
        before = _difference(self.base[:half], changed[:half])
        after = _difference(self.base[half:], changed[half:])
        effect = "the outputs changed after it" if after > 0 else \
            "no effect on the outputs seen"
        if before != 0.0:
            self.result("parameters", "fail", f"the run before setting {name} already "
                        f"differs by {before:.3g}", parameter=name)
            return
        self.result("parameters", "pass", f"set {name} {start:g} -> {new:g} at t = {t:g} s, "
                    f"read back; {effect}", parameter=name)

    def check_determinism(self):
        from .plant import Plant

        self.plant.close()
        self.plant = None
        self.plant = Plant(self.fmu, interface=self.options.interface, instance_name="check")
        difference = _difference(self.base, self.trace())
        if difference != 0.0:
            self.result("determinism", "fail", f"a fresh instance differs from the first by "
                        f"up to {difference:.3g}", False, difference=difference)
        else:
            self.result("determinism", "pass", "a fresh instance gives the identical trace")

    def check_leaks(self):
        """Instantiate/free cycles; the per-instance growth of the resident set size is
        measured over the second half, after the allocator has settled."""
        import gc

        plant = self.plant
        plant.can_reset = False  # every start() now frees and instantiates again
        cycles = self.options.leak_cycles
        warmup = cycles // 2
        options, self.options = self.options, _replace_steps(self.options, 1)
        try:
            for _ in range(warmup):
                self.trace()
            gc.collect()
            before = _rss()
            for _ in range(cycles - warmup):
                self.trace()
            gc.collect()
            after = _rss()
        finally:
            self.options = options
        growth = (after - before) / max(1, cycles - warmup)
        data = {"cycles": cycles, "rss_growth_per_instance": growth,
                "rss_before": before, "rss_after": after}
        text = (f"{cycles} instantiate/free cycles: resident memory {growth / 1e3:+.1f} kB "
                f"per instance over the last {cycles - warmup} "
                f"(limit {options.leak_limit / 1e3:g} kB)")
        if growth > options.leak_limit:
            self.result("leaks", "fail", text, False, **data)
        else:
            self.result("leaks", "pass", text, **data)


def _replace_steps(options: CheckOptions, steps: int) -> CheckOptions:
    from dataclasses import replace

    return replace(options, steps=steps)


_MARKER = "@@gpi-cosim-check "


def _child_main() -> None:
    """Entry point of the check process: options on stdin, JSON lines on stdout."""
    config = json.loads(sys.stdin.read())
    options = CheckOptions(**{**config["options"], "events": tuple(config["options"]["events"])})
    out = sys.stdout

    def emit(message):
        out.write(_MARKER + json.dumps(message) + "\n")
        out.flush()

    _Checker(config["fmu"], options, emit).run()
    emit({"done": True})


#: The check process's program (the package imports its heavy parts lazily).
_CHILD_START = "from gpi_cosim.preflight import _child_main; _child_main()"


def _child_environment() -> dict:
    """The child's environment: it imports what this process imports (gpi_cosim, user
    models on ``sys.path``)."""
    env = dict(os.environ)
    paths = [p for p in sys.path if p and os.path.isdir(p)]
    package_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([package_root, *paths])
    return env


def _run_child(fmu: Path, options: CheckOptions) -> tuple[list[CheckResult], str | None]:
    """Run the runtime checks in a child process; a crash or hang fails the running check.

    Returns
    -------
    results : list of CheckResult
        One per name in :data:`CHECK_NAMES`.
    interface : str or None
        The interface the child opened.
    """
    command = [sys.executable, "-c", _CHILD_START]
    config = {"fmu": str(fmu), "options": {**asdict(options), "events": list(options.events)}}
    process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=_child_environment())
    lines: queue.Queue = queue.Queue()

    stderr_tail: deque[str] = deque(maxlen=20)

    def pump_stdout():
        for line in process.stdout:
            lines.put(line)
        lines.put(None)

    def pump_stderr():
        for line in process.stderr:
            stderr_tail.append(line)

    threading.Thread(target=pump_stdout, daemon=True).start()
    threading.Thread(target=pump_stderr, daemon=True).start()
    process.stdin.write(json.dumps(config))
    process.stdin.close()

    results: dict[str, CheckResult] = {}
    running, interface, problem = None, None, None
    deadline = time.monotonic() + options.timeout
    while True:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            problem = f"no answer within {options.timeout:g} s: the FMU hangs"
            process.kill()
            break
        if line is None:
            break
        if not line.startswith(_MARKER):
            continue
        message = json.loads(line[len(_MARKER):])
        if "start" in message:
            running = message["start"]
            deadline = time.monotonic() + options.timeout
        elif "interface" in message:
            interface = message["interface"]
        elif "result" in message:
            result = CheckResult(**message["result"])
            results[result.name] = result
            running = None
        elif message.get("done"):
            running = None
    code = process.wait()
    if problem is None and code != 0:
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            problem = f"the FMU crashed the process ({name})"
        else:
            tail = " ".join("".join(stderr_tail).split())[-300:]
            problem = f"the check process exited with status {code}: {tail}"
    out = []
    for name in CHECK_NAMES:
        if name in results:
            out.append(results[name])
        elif problem is not None and name == running:
            out.append(CheckResult(name, "fail", problem, True))
        elif problem is not None:
            out.append(CheckResult(name, "skip", "not run: the check process ended early"))
        else:
            out.append(CheckResult(name, "skip", "not run"))
    return out, interface


# ----------------------------------------------------------------------------------------
# check: the parent


def _validation(fmu: Path) -> tuple[CheckResult, bool]:
    """fmpy's validation; ``(result, readable)`` where readable means Plant can open it."""
    from fmpy.validation import validate_fmu

    from .plant import read_description

    problems = validate_fmu(str(fmu))
    try:
        read_description(fmu)
        readable = True
    except FmuError:
        with zipfile.ZipFile(fmu) as archive:  # read_description checked it is a zip
            if "modelDescription.xml" not in archive.namelist():
                raise
        readable = False
    if not problems and readable:
        return CheckResult("validation", "pass", "fmpy.validation.validate_fmu: no problems"), \
            True
    shown = "; ".join(" ".join(p.split()) for p in problems[:3]) or "unreadable"
    more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
    if readable:
        return CheckResult("validation", "fail", f"{len(problems)} problem(s): {shown}{more}; "
                           "gpi-cosim can still read it", False), True
    return CheckResult("validation", "fail", f"invalid modelDescription.xml: {shown}{more}",
                       True), False


def _summary(description: FmuDescription | None, interface: str,
             checks: list[CheckResult]) -> list[str]:
    """What the sweep engine can and cannot do, from the checks and the flags."""
    by = {c.name: c for c in checks}
    lines = []
    crashed = [c for c in checks if c.status == "fail" and ("crashed" in c.reason
                                                            or "hangs" in c.reason)]
    for c in crashed:
        if "hangs" in c.reason:
            lines.append(f"hangs during the {c.name} check: sweep it only with --timeout, "
                         "which kills and records hung runs")
        else:
            lines.append(f"crashes the process during the {c.name} check: only the process "
                         "executor (the default) survives it, recording such runs as failed; "
                         "never use --serial")
    if interface == "me":
        lines.append("Model Exchange: runs are integrated by fmpy's CVODE on the controller's "
                     "grid")
    elif interface == "cs":
        lines.append("Co-Simulation: the FMU's own solver steps it")
    reset = by.get("reset")
    if reset and reset.status == "pass":
        lines.append("reset works: a sweep worker keeps one instance and resets it between runs")
    elif reset and reset.status == "fail" and reset.data.get("can_reset") is False \
            and not reset.blocking:
        lines.append("no reset: the sweep re-instantiates each run (slower, same results)")
    elif reset and reset.status == "fail" and reset.blocking and reset.name not in \
            [c.name for c in crashed]:
        lines.append("reset does not restore the initial state: results after the first run "
                     "of a worker would be wrong")
    parameters = by.get("parameters")
    if parameters and parameters.status == "pass":
        lines.append(f"tunable parameters can jump mid-run ({parameters.data.get('parameter')}"
                     "): parameter events and their sweeps work")
    elif parameters and parameters.status == "fail" and parameters not in crashed:
        lines.append("tunable parameters cannot be changed mid-run: no [[events]]; sweep them "
                     "as start values (plant.parameters) instead")
    elif parameters and parameters.status == "skip" and "tunable" in parameters.reason:
        lines.append("no tunable parameters: no [[events]]; sweep start values "
                     "(plant.parameters) instead")
    determinism = by.get("determinism")
    if determinism and determinism.status == "pass":
        lines.append("deterministic: a run repeats exactly, so sweep results are reproducible")
    elif determinism and determinism.status == "fail" and determinism not in crashed:
        lines.append("not deterministic: repeated runs differ, so sweep results are not "
                     "reproducible")
    leaks = by.get("leaks")
    if leaks and leaks.status == "fail" and leaks not in crashed:
        lines.append(f"leaks about {leaks.data['rss_growth_per_instance'] / 1e3:.0f} kB per "
                     "instance: long sweeps should restart their workers now and then")
    if description is not None:
        part = description.interface(interface) if interface in ("cs", "me") else None
        flags = part.flags if part else {}
        if flags.get("canBeInstantiatedOnlyOncePerProcess"):
            lines.append("one instance per process: each sweep worker process holds one plant")
        if flags.get("needsExecutionTool"):
            lines.append("needs its execution tool: install it on every sweep worker")
        if interface == "cs" and flags.get("canHandleVariableCommunicationStepSize") is False:
            lines.append("fixed communication step: keep sample_period/substeps equal to the "
                         "FMU's step")
    blocking = [c.name for c in checks if c.status == "fail" and c.blocking]
    if blocking:
        lines.append(f"NOT usable: {', '.join(blocking)} failed")
    else:
        lines.append("usable in the loop and in sweeps")
    return lines


def check_fmu(fmu, options: CheckOptions | None = None, target: str | None = None) \
        -> CheckReport:
    """Preflight-check one FMU.

    Parameters
    ----------
    fmu : path-like
        The ``.fmu`` file.
    options : CheckOptions, optional
        By default: interface ``auto``, the FMU's default experiment step (else 1 ms).
    target : str, optional
        What the user named (a scenario), for the report.

    Returns
    -------
    CheckReport

    Raises
    ------
    FmuError
        If the file is missing or not an FMU at all (an invalid model description is a
        failed check instead).
    """
    fmu = Path(fmu)
    validation, readable = _validation(fmu)
    description = describe_fmu(fmu) if readable else None
    if options is None:
        options = default_options(description)
    checks = [validation]
    interface = options.interface
    if readable:
        runtime, opened = _run_child(fmu, options)
        checks += runtime
        interface = opened or interface
    else:
        checks += [CheckResult(name, "skip", "not run: the model description is invalid")
                   for name in CHECK_NAMES]
    return CheckReport(target=str(target or fmu), fmu=str(fmu), interface=interface,
                       step_size=options.step_size, checks=tuple(checks),
                       summary=tuple(_summary(description, interface, checks)))


def default_options(description: FmuDescription | None, **changes) -> CheckOptions:
    """Options for an FMU alone: its default experiment's step (else 1 ms) and start."""
    experiment = description.default_experiment if description else {}
    step = experiment.get("step_size")
    start = experiment.get("start_time")
    return CheckOptions(step_size=float(step) if isinstance(step, float) and step > 0 else 1e-3,
                        start_time=float(start) if isinstance(start, float) else 0.0,
                        source=description.path if description else "", **changes)


def _smallest_step(scenario) -> float:
    """The smallest communication step (sample_period / substeps) of a scenario's runs."""
    steps = [scenario.controller.sample_period / scenario.simulation.substeps]
    if scenario.sweep:
        from .sweep import plan_sweep

        plan = plan_sweep(scenario, validate=True)
        steps += [s.controller.sample_period / s.simulation.substeps for s in plan.scenarios
                  if s.plant.fmu == scenario.plant.fmu and s.plant.model == scenario.plant.model]
    return min(steps)


def check_target(target, timeout: float | None = None) -> CheckReport:
    """Check an FMU, or the FMU of a scenario with the scenario's variables and periods.

    Parameters
    ----------
    target : path-like
        A ``.fmu`` file or a scenario ``.toml`` file.
    timeout : float, optional
        Seconds a check may take before it counts as a hang (default 60).

    Returns
    -------
    CheckReport

    Raises
    ------
    GpiCosimError
        ScenarioError for an invalid scenario; FmuError if the FMU is not an FMU at all;
        BuildError if a built-in plant cannot be built.
    """
    from dataclasses import replace

    path = Path(target)
    extra = {} if timeout is None else {"timeout": timeout}
    if path.suffix.lower() != ".toml" and not _looks_like_scenario(path):
        readable = True
        try:
            description = describe_fmu(path)
        except FmuError:
            if not (path.is_file() and zipfile.is_zipfile(path)):
                raise
            description, readable = None, False
        options = default_options(description, **extra) if readable else CheckOptions(**extra)
        return check_fmu(path, options)

    from .fmu_build import fmu_path
    from .scenario import load_scenario

    scenario = load_scenario(path)
    spec = scenario.plant
    fmu = spec.fmu if spec.fmu is not None else fmu_path(spec.model, spec.fmi_version)
    roles = spec.roles
    options = CheckOptions(
        interface=spec.interface,
        step_size=_smallest_step(scenario),
        start_time=scenario.simulation.start_time,
        start_values=dict(spec.parameters),
        roles={"input": roles.input, "output": roles.output, "velocity": roles.velocity,
               "disturbance": roles.disturbance, "record": list(roles.record),
               "nominal_model": roles.nominal_model},
        events=tuple({"parameter": e.parameter, "value": e.value, "factor": e.factor}
                     for e in scenario.events),
        source=scenario.source,
        **extra,
    )
    report = check_fmu(fmu, options, target=str(path))
    return replace(report, target=str(path))


def _looks_like_scenario(path: Path) -> bool:
    return path.is_file() and not zipfile.is_zipfile(path) and path.suffix.lower() != ".fmu"


def format_report(report: CheckReport) -> str:
    """The text ``gpi-cosim check`` prints for a :class:`CheckReport`."""
    lines = [f"{report.target}" + (f" (FMU {report.fmu})" if report.target != report.fmu
                                   else ""),
             f"  interface {report.interface}, h = {report.step_size:g} s"]
    width = max(len(c.name) for c in report.checks)
    for c in report.checks:
        lines.append(f"  {c.status:<4}  {c.name:<{width}}  {c.reason}")
    lines.append("what the sweep engine can do with it:")
    lines += [f"  - {line}" for line in report.summary]
    return "\n".join(lines)


def check_command(args) -> int:
    """``gpi-cosim check SCENARIO_OR_FMU [--json]``.

    Parameters
    ----------
    args : argparse.Namespace
        ``target`` (path) and ``json`` (bool).

    Returns
    -------
    int
        0 if the FMU is usable, 1 if a check that makes it unusable failed.

    Raises
    ------
    GpiCosimError
        If the target cannot be checked at all (missing file, not an FMU, bad scenario).
    """
    timeout = getattr(args, "timeout", None)
    if timeout is not None and not 0 < timeout <= 1e6:
        raise GpiCosimError(f"--timeout {timeout}: must be a number of seconds in (0, 1e6]")
    report = check_target(args.target, timeout=timeout)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(format_report(report))
    return 0 if report.usable else 1
