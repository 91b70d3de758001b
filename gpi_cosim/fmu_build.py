"""Build the plant FMUs from their C sources.

Each plant is one folder ``fmus/<Plant>/`` holding ``model.toml`` (every variable declared
once, plus model-level facts) and ``model.c`` (the equations only). From ``model.toml`` this
module generates the C tables (``model_gen.h``/``model_gen.c``), the FMI 2.0 and FMI 3.0
``modelDescription.xml`` and the FMI 3.0 ``buildDescription.xml``; together with the shared
FMI layer in ``fmus/common/`` they form source-code FMUs, which fmpy compiles with CMake.

Built FMUs are cached under ``$GPI_COSIM_CACHE`` (default ``~/.cache/gpi-cosim``) in a folder
named after a content hash of every input, so editing any source rebuilds on next use, and
parallel processes never see a half-built FMU (each builds in a temporary folder that is
renamed into place atomically).

Examples
--------
>>> from gpi_cosim.fmu_build import fmu_path, plant_names
>>> plant_names()
['InertiaWheelPendulum', 'SingleLinkManipulator']
>>> fmu_path("SingleLinkManipulator", fmi_version=3).name
'SingleLinkManipulator_fmi3.fmu'
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from gpi_cosim.exceptions import BuildError
from gpi_cosim.units import DISPLAY_UNITS, UNITS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["plant_names", "fmu_path", "build_plant", "build_fmus", "source_root", "cache_root"]

FMI_VERSIONS = (2, 3)
INTERFACES = ("cs", "me")
GENERATION_TOOL = "gpi-cosim fmu_build"
MAX_SUBSTEP_NAME = "solver_max_substep"

CAUSALITIES = ("independent", "parameter", "calculatedParameter", "input", "output", "local")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")


# ----------------------------------------------------------------------------------------
# Locations


def source_root() -> Path:
    """Folder holding ``common/`` and one folder per built-in plant.

    Returns
    -------
    pathlib.Path
        The folder of the package ``gpi_cosim.fmu_sources`` when installed (pyproject maps
        ``fmus/`` to it), else ``<checkout>/fmus``.
    """
    import importlib.util

    try:  # installed: fmus/ is the (namespace) package gpi_cosim.fmu_sources
        spec = importlib.util.find_spec("gpi_cosim.fmu_sources")
    except (ImportError, ValueError):
        spec = None
    for location in (spec.submodule_search_locations or []) if spec else []:
        if (Path(location) / "common").is_dir():
            return Path(location)
    return Path(__file__).resolve().parents[1] / "fmus"


def cache_root() -> Path:
    """Cache folder for built FMUs: ``$GPI_COSIM_CACHE`` or ``~/.cache/gpi-cosim``."""
    env = os.environ.get("GPI_COSIM_CACHE")
    root = Path(env).expanduser() if env else Path.home() / ".cache" / "gpi-cosim"
    if root.exists() and not root.is_dir():
        raise BuildError(f"{root}: the FMU cache is a file; point GPI_COSIM_CACHE at a folder")
    return root


def plant_names() -> list[str]:
    """Names of the built-in plants (folders of ``fmus/`` with a ``model.toml``), sorted."""
    root = source_root()
    return sorted(
        p.name for p in root.iterdir() if p.name != "common" and (p / "model.toml").is_file()
    )


# ----------------------------------------------------------------------------------------
# model.toml


@dataclass(frozen=True)
class Variable:
    """One scalar Float64 variable of a plant."""

    name: str
    value_reference: int
    causality: str
    variability: str
    initial: str | None
    start: float | None
    unit: str | None
    display_unit: str | None
    description: str
    derivative_of: int | None = None  # value reference of the state this is der() of
    event_indicator: int | None = None  # index in z[] when this is an event indicator


@dataclass(frozen=True)
class Plant:
    """A parsed and checked ``model.toml``."""

    name: str
    description: str
    directory: Path
    variables: tuple[Variable, ...]
    state_vrs: tuple[int, ...]
    derivative_vrs: tuple[int, ...]
    state_start_vrs: tuple[int, ...]
    max_substep_vr: int
    event_indicator_vrs: tuple[int, ...]
    fmi_versions: tuple[int, ...]
    interfaces: tuple[str, ...]
    can_reset: bool
    start_time: float
    stop_time: float | None
    step_size: float | None
    token: str


def _derivative_unit(unit: str | None) -> str | None:
    if unit is None:
        return None
    if unit.endswith("/s"):
        return unit + "2"
    return unit + "/s"


def load_plant(plant_dir: Path) -> Plant:
    """Read and check ``plant_dir/model.toml``.

    Raises
    ------
    BuildError
        If the file is missing or a key is invalid; the message names the file and key.
    """
    plant_dir = Path(plant_dir).resolve()
    toml_path = plant_dir / "model.toml"
    try:
        text = toml_path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise BuildError(f"{toml_path}: not found; a plant folder needs model.toml") from None
    except tomllib.TOMLDecodeError as exc:
        raise BuildError(f"{toml_path}: invalid TOML: {exc}") from None

    def fail(key: str, message: str) -> BuildError:
        return BuildError(f"{toml_path}: {key}: {message}")

    model = data.get("model", {})
    name = model.get("name", plant_dir.name)
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", str(name)):
        raise fail("model.name", f"{name!r} is not a C identifier")

    raw_vars = data.get("variables", [])
    if not raw_vars:
        raise fail("variables", "declare at least one [[variables]] table")
    names = [v.get("name") for v in raw_vars]
    state_names = list(model.get("states", []))
    allowed_keys = {
        "name", "causality", "variability", "unit", "display_unit", "start", "description",
        "state_start",
    }

    # VR 0 is time; declared variables follow in order; then der(states); then the solver;
    # then one local per event indicator (model.event_indicators).
    variables: list[Variable] = [
        Variable("time", 0, "independent", "continuous", None, None, "s", None,
                 "simulation time"),
    ]
    state_start_names: dict[str, str] = {}
    for i, raw in enumerate(raw_vars):
        key = f"variables[{i}]"
        vname = raw.get("name")
        if not isinstance(vname, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", vname):
            raise fail(f"{key}.name", f"{vname!r} is not an identifier")
        if names.count(vname) > 1 or vname in ("time", MAX_SUBSTEP_NAME):
            raise fail(f"{key}.name", f"{vname!r} is declared twice or reserved")
        unknown = set(raw) - allowed_keys
        if unknown:
            raise fail(key, f"unknown keys {sorted(unknown)}; allowed: {sorted(allowed_keys)}")
        causality = raw.get("causality", "local")
        if causality not in CAUSALITIES[1:]:
            raise fail(f"{key}.causality", f"{causality!r} not in {CAUSALITIES[1:]}")
        if causality == "calculatedParameter":
            raise fail(f"{key}.causality", "calculatedParameter is not supported yet")
        is_state = vname in state_names
        default_var = "tunable" if causality == "parameter" else "continuous"
        variability = raw.get("variability", default_var)
        if variability not in VARIABILITIES:
            raise fail(f"{key}.variability", f"{variability!r} not in {VARIABILITIES}")
        unit = raw.get("unit")
        if unit is not None and unit not in UNITS:
            raise fail(f"{key}.unit", f"unknown unit {unit!r}; known: {sorted(UNITS)}")
        display = raw.get("display_unit")
        if display is not None and display not in DISPLAY_UNITS.get(unit, {}):
            raise fail(f"{key}.display_unit",
                       f"{display!r} is not a display unit of {unit!r}")
        start = raw.get("start")
        if is_state:
            if causality not in ("output", "local") or variability != "continuous":
                raise fail(key, "a state must be a continuous output or local")
            if start is not None:
                raise fail(f"{key}.start", "a state takes its start from `state_start`")
            src = raw.get("state_start")
            if src not in names:
                raise fail(f"{key}.state_start", f"name the parameter giving the initial "
                           f"value of state {vname!r} (got {src!r})")
            state_start_names[vname] = src
            initial = "calculated"
        else:
            if "state_start" in raw:
                raise fail(f"{key}.state_start", f"{vname!r} is not listed in model.states")
            discrete_local = causality == "local" and variability == "discrete"
            needs_start = (causality in ("parameter", "input") or variability == "constant"
                           or discrete_local)
            if needs_start and not isinstance(start, (int, float)):
                raise fail(f"{key}.start", f"{causality} {vname!r} needs a numeric start")
            if not needs_start:
                raise fail(f"{key}.causality", f"{vname!r}: only states may be computed "
                           "outputs or locals; make it a parameter, input, constant or a "
                           "discrete local (changed by model_event_update)")
            if variability == "constant" and causality not in ("output", "local"):
                raise fail(f"{key}.variability", "a constant must be an output or local")
            initial = "exact" if causality != "input" else None
        variables.append(Variable(
            vname, len(variables), causality, variability, initial,
            None if start is None else float(start), unit, display,
            str(raw.get("description", "")),
        ))
    by_name = {v.name: v for v in variables}
    for sname in state_names:
        if sname not in by_name:
            raise fail("model.states", f"state {sname!r} is not declared in [[variables]]")
    for sname, src in state_start_names.items():
        if by_name[src].causality != "parameter":
            raise fail("variables.state_start", f"{src!r} (start of {sname!r}) must be a "
                       "parameter")
    if not state_names:
        raise fail("model.states", "list the continuous states, e.g. [\"theta\", \"omega\"]")

    derivative_vrs = []
    for sname in state_names:
        state = by_name[sname]
        derivative_vrs.append(len(variables))
        variables.append(Variable(
            f"der({sname})", len(variables), "local", "continuous", "calculated", None,
            _derivative_unit(state.unit), None, f"time derivative of {sname}",
            derivative_of=state.value_reference,
        ))
    for u in {v.unit for v in variables if v.unit}:
        if u not in UNITS:
            raise fail("variables", f"derived unit {u!r} is unknown; add it to UNITS")

    solver = data.get("solver", {})
    max_substep = float(solver.get("max_substep", 1e-4))
    if not max_substep > 0:
        raise fail("solver.max_substep", "must be positive")
    max_substep_vr = len(variables)
    variables.append(Variable(
        MAX_SUBSTEP_NAME, max_substep_vr, "parameter", "fixed", "exact", max_substep, "s", None,
        "largest substep of the fixed-step RK4 solver used by Co-Simulation doStep",
    ))

    # Event indicators z[i] (state events): `event_indicators = N` or a list of names.
    raw_events = model.get("event_indicators", 0)
    if isinstance(raw_events, bool) or not isinstance(raw_events, (int, list)):
        raise fail("model.event_indicators", "give a count (e.g. 1) or a list of names")
    if isinstance(raw_events, int):
        if raw_events < 0:
            raise fail("model.event_indicators", "must not be negative")
        event_names = [f"event_indicator_{i}" for i in range(raw_events)]
    else:
        event_names = list(raw_events)
    taken = {v.name for v in variables}
    event_indicator_vrs = []
    for i, ename in enumerate(event_names):
        if not isinstance(ename, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", ename):
            raise fail(f"model.event_indicators[{i}]", f"{ename!r} is not an identifier")
        if ename in taken:
            raise fail(f"model.event_indicators[{i}]", f"{ename!r} is already a variable")
        taken.add(ename)
        event_indicator_vrs.append(len(variables))
        variables.append(Variable(
            ename, len(variables), "local", "continuous", None, None, None, None,
            f"event indicator {i}: a state event when it changes sign (model_event_indicators)",
            event_indicator=i,
        ))

    versions = tuple(int(x) for x in model.get("fmi_versions", FMI_VERSIONS))
    if not versions or not set(versions) <= set(FMI_VERSIONS):
        raise fail("model.fmi_versions", f"{list(versions)} must be a non-empty subset of [2, 3]")
    interfaces = tuple(model.get("interfaces", INTERFACES))
    if not interfaces or not set(interfaces) <= set(INTERFACES):
        raise fail("model.interfaces", f"{list(interfaces)} must be a non-empty subset of "
                   "[\"cs\", \"me\"]")
    experiment = data.get("default_experiment", {})
    digest = hashlib.sha256(text.encode("utf-8")).digest()
    return Plant(
        name=name,
        description=str(model.get("description", "")),
        directory=plant_dir,
        variables=tuple(variables),
        state_vrs=tuple(by_name[s].value_reference for s in state_names),
        derivative_vrs=tuple(derivative_vrs),
        state_start_vrs=tuple(by_name[state_start_names[s]].value_reference
                              for s in state_names),
        max_substep_vr=max_substep_vr,
        event_indicator_vrs=tuple(event_indicator_vrs),
        fmi_versions=versions,
        interfaces=interfaces,
        can_reset=bool(model.get("can_reset", True)),
        start_time=float(experiment.get("start_time", 0.0)),
        stop_time=experiment.get("stop_time"),
        step_size=experiment.get("step_size"),
        token="{" + str(uuid.UUID(bytes=digest[:16])) + "}",
    )


# ----------------------------------------------------------------------------------------
# Generated files


def _c_double(x: float) -> str:
    return repr(float(x))


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def generate_c_header(plant: Plant) -> str:
    """``model_gen.h``: value-reference and state-index constants for model.c."""
    lines = [
        f"/* Generated by {GENERATION_TOOL} from {plant.name}/model.toml. Do not edit. */",
        f"#ifndef MODEL_GEN_{plant.name.upper()}_H",
        f"#define MODEL_GEN_{plant.name.upper()}_H",
        "",
        '#include "fmi_core.h"',
        "",
        f'#define MODEL_IDENTIFIER "{plant.name}"',
        f"#define N_VARIABLES {len(plant.variables)}",
        f"#define N_STATES {len(plant.state_vrs)}",
        f"#define N_EVENT_INDICATORS {len(plant.event_indicator_vrs)}",
        "",
        "/* value references */",
        "enum {",
    ]
    for v in plant.variables:
        if v.event_indicator is not None:
            lines.append(f"    VR_{v.name} = {v.value_reference},")
        elif v.derivative_of is None:
            lines.append(f"    VR_{v.name} = {v.value_reference},")
        else:
            state = plant.variables[v.derivative_of].name
            lines.append(f"    VR_der_{state} = {v.value_reference},")
    lines += ["};", "", "/* index of each state in x[] and dx[] */", "enum {"]
    for i, vr in enumerate(plant.state_vrs):
        lines.append(f"    STATE_{plant.variables[vr].name} = {i},")
    lines += ["};", ""]
    if plant.event_indicator_vrs:
        lines += ["/* index of each event indicator in z[] */", "enum {"]
        for i, vr in enumerate(plant.event_indicator_vrs):
            lines.append(f"    EVENT_{plant.variables[vr].name} = {i},")
        lines += ["};", ""]
    lines += ["#endif", ""]
    return "\n".join(lines)


def generate_c_tables(plant: Plant) -> str:
    """``model_gen.c``: the ``model_info`` tables read by fmus/common/fmi_core.c."""
    cause = {c: f"CAUSALITY_{c.upper()}" for c in CAUSALITIES}
    cause["calculatedParameter"] = "CAUSALITY_CALCULATED_PARAMETER"
    var = {v: f"VARIABILITY_{v.upper()}" for v in VARIABILITIES}

    def table(ctype: str, name: str, items: list[str]) -> list[str]:
        out = [f"static const {ctype} {name}[] = {{"]
        out += [f"    {item}," for item in items]
        return out + ["};", ""]

    vs = plant.variables
    lines = [
        f"/* Generated by {GENERATION_TOOL} from {plant.name}/model.toml. Do not edit. */",
        '#include "model_gen.h"',
        "",
    ]
    lines += table("double", "start", [
        f"{_c_double(v.start or 0.0)} /* {v.name} */" for v in vs])
    lines += table("unsigned char", "causality", [cause[v.causality] for v in vs])
    lines += table("unsigned char", "variability", [var[v.variability] for v in vs])
    lines += table("char *const", "names", [_c_string(v.name) for v in vs])
    lines += table("unsigned", "state_vrs", [str(x) for x in plant.state_vrs])
    lines += table("unsigned", "derivative_vrs", [str(x) for x in plant.derivative_vrs])
    lines += table("unsigned", "state_start_vrs", [str(x) for x in plant.state_start_vrs])
    if plant.event_indicator_vrs:
        lines += table("unsigned", "event_indicator_vrs",
                       [str(x) for x in plant.event_indicator_vrs])
    else:  # no events: no-op hooks, so model.c need not define them
        lines += [
            "void model_event_indicators(const double *v, double *z)",
            "{",
            "    (void)v;",
            "    (void)z;",
            "}",
            "",
            "void model_event_update(double *v) { (void)v; }",
            "",
        ]
    flag = {True: "true", False: "false"}
    lines += [
        "const ModelInfo model_info = {",
        f"    {_c_string(plant.name)},",
        f"    {_c_string(plant.token)},",
        "    N_VARIABLES,",
        "    N_STATES,",
        "    start,",
        "    causality,",
        "    variability,",
        "    names,",
        "    state_vrs,",
        "    derivative_vrs,",
        "    state_start_vrs,",
        "    0,",
        f"    {plant.max_substep_vr},",
        f"    {flag['cs' in plant.interfaces]},",
        f"    {flag['me' in plant.interfaces]},",
        f"    {flag[plant.can_reset]},",
        f"    {len(plant.event_indicator_vrs)},",
        "    event_indicator_vrs," if plant.event_indicator_vrs else "    NULL,",
        "};",
        "",
    ]
    return "\n".join(lines)


def _source_files(fmi_version: int) -> list[str]:
    return ["fmi_core.c", f"fmi{fmi_version}.c", "model_gen.c", "model.c"]


def _unit_definitions(plant: Plant) -> list[str]:
    used = sorted({v.unit for v in plant.variables if v.unit})
    lines = ["  <UnitDefinitions>"]
    for name in used:
        exponents, factor = UNITS[name]
        attrs = "".join(f" {k}={quoteattr(str(e))}" for k, e in exponents.items())
        if factor != 1.0:
            attrs += f' factor="{factor!r}"'
        lines.append(f"    <Unit name={quoteattr(name)}>")
        lines.append(f"      <BaseUnit{attrs}/>")
        for dname, dfactor in DISPLAY_UNITS.get(name, {}).items():
            lines.append(f'      <DisplayUnit name={quoteattr(dname)} factor="{dfactor!r}"/>')
        lines.append("    </Unit>")
    lines.append("  </UnitDefinitions>")
    return lines


def _experiment(plant: Plant) -> str:
    attrs = f' startTime="{plant.start_time!r}"'
    if plant.stop_time is not None:
        attrs += f' stopTime="{float(plant.stop_time)!r}"'
    if plant.step_size is not None:
        attrs += f' stepSize="{float(plant.step_size)!r}"'
    return f"  <DefaultExperiment{attrs}/>"


def _common_attributes(v: Variable) -> str:
    attrs = f"name={quoteattr(v.name)} valueReference=\"{v.value_reference}\""
    if v.description:
        attrs += f" description={quoteattr(v.description)}"
    attrs += f' causality="{v.causality}" variability="{v.variability}"'
    if v.initial is not None and v.causality != "input":
        attrs += f' initial="{v.initial}"'
    return attrs


def _type_attributes(v: Variable, fmi_version: int) -> str:
    attrs = ""
    if v.unit:
        attrs += f" unit={quoteattr(v.unit)}"
    if v.display_unit:
        attrs += f" displayUnit={quoteattr(v.display_unit)}"
    if v.derivative_of is not None:
        ref = v.derivative_of + 1 if fmi_version == 2 else v.derivative_of
        attrs += f' derivative="{ref}"'
    if v.start is not None:
        attrs += f' start="{v.start!r}"'
    return attrs


def _initial_unknowns(plant: Plant) -> list[Variable]:
    return [v for v in plant.variables if v.initial == "calculated"]


def _outputs(plant: Plant) -> list[Variable]:
    return [v for v in plant.variables if v.causality == "output"]


def generate_model_description(plant: Plant, fmi_version: int) -> str:
    """The ``modelDescription.xml`` of ``plant`` for FMI 2.0 or 3.0."""
    model_id = plant.name
    head = (f'  modelName={quoteattr(plant.name)}\n'
            f'  description={quoteattr(plant.description)}\n'
            f'  generationTool="{GENERATION_TOOL}"\n'
            '  variableNamingConvention="structured"')
    state_flags = 'canGetAndSetFMUstate="true" canSerializeFMUstate="false"'
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    if fmi_version == 2:
        sources = ["    <SourceFiles>"]
        sources += [f'      <File name="{f}"/>' for f in _source_files(2)]
        sources += ["    </SourceFiles>"]
        lines += [f'<fmiModelDescription\n  fmiVersion="2.0"\n{head}\n'
                  f'  guid="{plant.token}"\n'
                  f'  numberOfEventIndicators="{len(plant.event_indicator_vrs)}">']
        if "me" in plant.interfaces:
            lines += [f'  <ModelExchange modelIdentifier="{model_id}" {state_flags}>',
                      *sources, "  </ModelExchange>"]
        if "cs" in plant.interfaces:
            lines += [f'  <CoSimulation modelIdentifier="{model_id}" '
                      f'canHandleVariableCommunicationStepSize="true" {state_flags}>',
                      *sources, "  </CoSimulation>"]
        lines += _unit_definitions(plant)
        lines.append(_experiment(plant))
        lines.append("  <ModelVariables>")
        for v in plant.variables:
            lines.append(f"    <!-- index {v.value_reference + 1} -->")
            lines.append(f"    <ScalarVariable {_common_attributes(v)}>")
            lines.append(f"      <Real{_type_attributes(v, 2)}/>")
            lines.append("    </ScalarVariable>")
        lines.append("  </ModelVariables>")
        lines.append("  <ModelStructure>")
        for tag, items in (("Outputs", _outputs(plant)),
                           ("Derivatives", [plant.variables[vr] for vr in plant.derivative_vrs]),
                           ("InitialUnknowns", _initial_unknowns(plant))):
            lines.append(f"    <{tag}>")
            lines += [f'      <Unknown index="{v.value_reference + 1}"/>' for v in items]
            lines.append(f"    </{tag}>")
        lines.append("  </ModelStructure>")
    else:
        state_flags = state_flags.replace("FMUstate", "FMUState")
        lines += [f'<fmiModelDescription\n  fmiVersion="3.0"\n{head}\n'
                  f'  instantiationToken="{plant.token}">']
        if "me" in plant.interfaces:
            lines.append(f'  <ModelExchange modelIdentifier="{model_id}" {state_flags}/>')
        if "cs" in plant.interfaces:
            lines.append(f'  <CoSimulation modelIdentifier="{model_id}" '
                         f'canHandleVariableCommunicationStepSize="true" {state_flags}/>')
        lines += _unit_definitions(plant)
        lines.append(_experiment(plant))
        lines.append("  <ModelVariables>")
        for v in plant.variables:
            lines.append(f"    <Float64 {_common_attributes(v)}{_type_attributes(v, 3)}/>")
        lines.append("  </ModelVariables>")
        lines.append("  <ModelStructure>")
        lines += [f'    <Output valueReference="{v.value_reference}"/>' for v in _outputs(plant)]
        lines += [f'    <ContinuousStateDerivative valueReference="{vr}"/>'
                  for vr in plant.derivative_vrs]
        lines += [f'    <InitialUnknown valueReference="{v.value_reference}"/>'
                  for v in _initial_unknowns(plant)]
        lines += [f'    <EventIndicator valueReference="{vr}"/>'
                  for vr in plant.event_indicator_vrs]
        lines.append("  </ModelStructure>")
    lines += ["</fmiModelDescription>", ""]
    return "\n".join(lines)


def generate_build_description(plant: Plant) -> str:
    """The FMI 3.0 ``sources/buildDescription.xml``."""
    files = "\n".join(f'      <SourceFile name="{f}"/>' for f in _source_files(3))
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiBuildDescription fmiVersion="3.0">\n'
        f'  <BuildConfiguration modelIdentifier="{plant.name}">\n'
        '    <SourceFileSet language="C99">\n'
        f"{files}\n"
        "    </SourceFileSet>\n"
        "  </BuildConfiguration>\n"
        "</fmiBuildDescription>\n"
    )


# ----------------------------------------------------------------------------------------
# Building


def _common_dir() -> Path:
    return source_root() / "common"


def _input_files(plant_dir: Path) -> list[Path]:
    files = [p for p in sorted(Path(plant_dir).iterdir()) if p.suffix in (".toml", ".c", ".h")]
    files += [p for p in sorted(_common_dir().iterdir()) if p.suffix in (".c", ".h")]
    generator = Path(__file__).resolve()
    return files + [generator, generator.with_name("units.py")]


def source_hash(plant_dir: Path) -> str:
    """Hash of everything a plant's FMUs are built from (sources, generator, fmpy, platform)."""
    import fmpy

    h = hashlib.sha256()
    h.update(f"{fmpy.__version__}|{fmpy.platform_tuple}|{sys.platform}".encode())
    for path in _input_files(plant_dir):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _find_compiler() -> None:
    if not any(shutil.which(cc) for cc in ("cc", "gcc", "clang")):
        raise BuildError("no C compiler found on PATH: install gcc (Debian/Ubuntu: apt-get "
                         "install build-essential) and retry")
    if not shutil.which("cmake"):
        raise BuildError("cmake not found on PATH: pip install cmake (or apt-get install "
                         "cmake) and retry")


def _stage_sources(plant: Plant, fmi_version: int, unzip_dir: Path) -> None:
    sources = unzip_dir / "sources"
    sources.mkdir(parents=True)
    (unzip_dir / "modelDescription.xml").write_text(
        generate_model_description(plant, fmi_version), encoding="utf-8")
    (sources / "model_gen.h").write_text(generate_c_header(plant), encoding="utf-8")
    (sources / "model_gen.c").write_text(generate_c_tables(plant), encoding="utf-8")
    for name in ("fmi_core.h", "fmi_core.c", f"fmi{fmi_version}.c"):
        shutil.copyfile(_common_dir() / name, sources / name)
    for path in plant.directory.iterdir():
        if path.suffix in (".c", ".h"):
            shutil.copyfile(path, sources / path.name)
    if fmi_version == 3:
        (sources / "buildDescription.xml").write_text(
            generate_build_description(plant), encoding="utf-8")


_BUILD_SCRIPT = (
    "import sys\n"
    "from fmpy.build import build_platform_binary\n"
    "build_platform_binary(sys.argv[1], build_dir=sys.argv[2], all_warnings=True)\n"
)


def _log_summary(log_path: Path, max_lines: int = 8) -> str:
    """The compiler's error lines (else the last lines) of a build log, on one line."""
    text = log_path.read_text(encoding="utf-8", errors="replace")
    text = text.split("Traceback (most recent call last)")[0]  # drop fmpy's traceback
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    errors = [line for line in lines if "error" in line.lower() and "gmake" not in line
              and "make[" not in line]
    return " | ".join((errors or lines)[-max_lines:])


def build_plant(plant_dir: Path, out_dir: Path) -> list[Path]:
    """Build every FMU a plant folder declares into ``out_dir``.

    Parameters
    ----------
    plant_dir : pathlib.Path
        Folder with ``model.toml`` and ``model.c``; it may live outside ``fmus/``
        (the shared FMI layer always comes from ``fmus/common/``).
    out_dir : pathlib.Path
        Destination; created if missing. A build log ``<Plant>_fmi<N>.log`` is kept beside
        each FMU.

    Returns
    -------
    list of pathlib.Path
        ``out_dir/<Plant>_fmi2.fmu`` and/or ``out_dir/<Plant>_fmi3.fmu``, as declared.

    Raises
    ------
    BuildError
        If model.toml is invalid, no C compiler or cmake is found, or compilation fails
        (the message holds the last compiler lines and the log path).
    """
    from fmpy.util import create_zip_archive

    plant = load_plant(Path(plant_dir))
    _find_compiler()
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    results: list[Path] = []
    with tempfile.TemporaryDirectory(prefix=f"gpi-cosim-{plant.name}-") as tmp:
        jobs = []
        for version in plant.fmi_versions:
            unzip_dir = Path(tmp, f"fmi{version}", "fmu").resolve()
            build_dir = Path(tmp, f"fmi{version}", "build").resolve()
            build_dir.mkdir(parents=True)
            _stage_sources(plant, version, unzip_dir)
            log_path = out_dir / f"{plant.name}_fmi{version}.log"
            log = open(log_path, "w", encoding="utf-8")
            proc = subprocess.Popen(
                [sys.executable, "-c", _BUILD_SCRIPT, str(unzip_dir), str(build_dir)],
                stdout=log, stderr=subprocess.STDOUT, cwd=tmp,
            )
            jobs.append((version, unzip_dir, log_path, log, proc))
        try:
            for version, unzip_dir, log_path, log, proc in jobs:
                code = proc.wait()
                log.close()
                if code != 0:
                    raise BuildError(f"building {plant.name} (FMI {version}) failed: "
                                     f"{_log_summary(log_path)} (full log: {log_path})")
                fmu = out_dir / f"{plant.name}_fmi{version}.fmu"
                partial = out_dir / f".{fmu.name}.{os.getpid()}.partial"
                create_zip_archive(partial, unzip_dir)
                os.replace(partial, fmu)
                results.append(fmu)
        finally:  # after a failure, stop the other builds before their folder goes
            for _, _, _, log, proc in jobs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                log.close()
    return results


@contextlib.contextmanager
def _lock(path: Path):
    """Exclusive inter-process lock (POSIX flock; no-op where unavailable)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(path, "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _plant_dir(plant: str) -> Path:
    names = plant_names()
    if plant not in names:
        raise BuildError(f"unknown plant {plant!r}; available plants: {', '.join(names)}")
    return source_root() / plant


def _cached_plant(plant: str) -> Path:
    """Folder of the cached, fully built FMUs of a built-in plant, building it if needed."""
    plant_dir = _plant_dir(plant)
    base = cache_root() / "fmus"
    final = base / f"{plant}-{source_hash(plant_dir)}"
    if final.is_dir():
        return final
    base.mkdir(parents=True, exist_ok=True)
    with _lock(base / f".{final.name}.lock"):
        if final.is_dir():  # another process finished while we waited
            return final
        if sys.stderr.isatty():  # a person is waiting: say why (scripts and tests see nothing)
            print(f"gpi-cosim: building the {plant} FMUs from C into {base} (first use, a "
                  "few seconds)", file=sys.stderr)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}-", dir=base))
        try:
            try:
                build_plant(plant_dir, tmp)
            except BuildError as error:  # keep the logs the message points to
                logs = base / "logs"
                logs.mkdir(exist_ok=True)
                for log in tmp.glob("*.log"):
                    shutil.copy2(log, logs / log.name)
                raise BuildError(str(error).replace(str(tmp), str(logs))) from None
            tmp.chmod(0o755)  # mkdtemp makes it private
            try:
                os.rename(tmp, final)
            except OSError:
                if not final.is_dir():
                    raise
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    return final


def fmu_path(plant: str, fmi_version: int = 2) -> Path:
    """Path of the built FMU of a built-in plant, building and caching it on first use.

    Parameters
    ----------
    plant : str
        A name from :func:`plant_names`, e.g. ``"SingleLinkManipulator"``.
    fmi_version : int
        2 or 3.

    Returns
    -------
    pathlib.Path
        ``<cache>/fmus/<plant>-<hash>/<plant>_fmi<version>.fmu``; it offers both
        Co-Simulation and Model Exchange unless model.toml says otherwise.

    Raises
    ------
    BuildError
        Unknown plant or FMI version, or the build failed.
    """
    if fmi_version not in FMI_VERSIONS:
        raise BuildError(f"FMI version {fmi_version!r} is not supported; use 2 or 3")
    path = _cached_plant(plant) / f"{plant}_fmi{fmi_version}.fmu"
    if not path.is_file():
        raise BuildError(f"plant {plant!r} does not declare FMI {fmi_version} "
                         f"(model.fmi_versions in {source_root() / plant / 'model.toml'})")
    return path


def build_fmus(out_dir: Path | None = None, plants: list[str] | None = None) -> list[Path]:
    """Build the built-in plants' FMUs.

    Parameters
    ----------
    out_dir : pathlib.Path, optional
        Where to write ``<Plant>_fmi<N>.fmu``; by default the cache used by :func:`fmu_path`.
    plants : list of str, optional
        Plant names; all of :func:`plant_names` by default.

    Returns
    -------
    list of pathlib.Path
        The FMU files.

    Raises
    ------
    BuildError
        Unknown plant or failed build.
    """
    names = plant_names() if plants is None else list(plants)
    paths: list[Path] = []
    for name in names:
        plant_dir = _plant_dir(name)
        if out_dir is None:
            folder = _cached_plant(name)
            paths += sorted(folder.glob(f"{name}_fmi*.fmu"))
        else:
            paths += build_plant(plant_dir, Path(out_dir))
    return paths
