"""The typed ``model.toml`` of a plant: its variables, model-level facts and loop roles.

Each plant folder holds one ``model.toml``, the one declaration of the plant. This module
reads and checks it into a frozen :class:`PlantDeclaration`: every :class:`Variable` with
its value reference (``time`` is 0, declared variables follow in order, then
``der(<state>)`` for every state, then the solver's ``solver_max_substep`` (none without
states: a sampled model, ``model.fixed_step``) and one local per event indicator), the FMI
versions and interfaces to build, the default experiment, and the optional ``[loop]``
table as :class:`LoopRoles` (the parts variables play in gpi-cosim's loop, i.e. a
scenario's defaults for a built-in plant). Each output also gets
the knowns it depends on (the ModelStructure's ``dependencies``): a state output its own
state, a ``computed = true`` output the inputs and states its ``depends_on`` lists, and
one without ``depends_on`` every known (no attribute in the XML).

Every problem raises :class:`~gpi_cosim.errors.BuildError` naming the file and the key.

Imports: errors, fmi.units, fmi.versions, fmi.build.loop (the ``[loop]`` table).

Examples
--------
>>> from gpi_cosim.fmi.build import load_plant, source_root
>>> plant = load_plant(source_root() / "SingleLinkManipulator")
>>> plant.loop.input, plant.loop.output
('T', 'theta')
"""

from __future__ import annotations

import hashlib
import re
import sys
import uuid
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

from gpi_cosim.errors import BuildError
from gpi_cosim.fmi.build.loop import LoopRoles, read_loop_roles
from gpi_cosim.fmi.units import DISPLAY_UNITS, UNITS
from gpi_cosim.fmi.versions import NUMBERS as FMI_VERSIONS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

INTERFACES = ("cs", "me")
MAX_SUBSTEP_NAME = "solver_max_substep"
TOLERANCE_NAME = "solver_tolerance"

CAUSALITIES = ("independent", "parameter", "calculatedParameter", "input", "output", "local")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")

#: Keys a ``[[variables]]`` table may hold.
VARIABLE_KEYS = frozenset({
    "name", "causality", "variability", "unit", "display_unit", "start", "description",
    "state_start", "computed", "depends_on", "min", "max",
})
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: A variable's name: an identifier, or dotted identifiers as other tools name the
#: variables of their components (``mass.s``); C spells it with ``_`` (:func:`c_name`).
_VARIABLE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")

#: ``fail(key, message) -> BuildError`` naming the model.toml file.
Fail = Callable[[str, str], BuildError]


@dataclass(frozen=True)
class Variable:
    """One scalar Float64 variable of a plant.

    Attributes
    ----------
    name : str
        Variable name, a C identifier (``der(x)`` for a derivative).
    value_reference : int
        Its FMI value reference, also its index in the C tables.
    causality, variability : str
        FMI causality and variability (camelCase as in the XML).
    initial : str or None
        FMI ``initial`` attribute, or None where FMI forbids or defaults it.
    start : float or None
        Start value, in ``unit``.
    unit, display_unit : str or None
        Unit names from :data:`gpi_cosim.fmi.units.UNITS` and ``DISPLAY_UNITS``.
    description : str
        One line for the model description.
    derivative_of : int or None
        Value reference of the state this is ``der()`` of.
    event_indicator : int or None
        Index in ``z[]`` when this is an event indicator.
    depends_on : tuple of int or None
        Value references of the knowns (inputs and states) an output depends on, sorted;
        None for every known (and for a variable that is not an output).
    """

    name: str
    value_reference: int
    causality: str
    variability: str
    initial: str | None
    start: float | None
    unit: str | None
    display_unit: str | None
    description: str
    derivative_of: int | None = None
    event_indicator: int | None = None
    depends_on: tuple[int, ...] | None = None
    min: float | None = None
    max: float | None = None


@dataclass(frozen=True)
class PlantDeclaration:
    """A parsed and checked ``model.toml``.

    Attributes
    ----------
    name, description : str
        The model identifier (a C identifier) and its one-line description.
    directory : pathlib.Path
        The plant folder (absolute).
    variables : tuple of Variable
        Every variable, indexed by value reference.
    state_vrs, derivative_vrs, state_start_vrs : tuple of int
        Per state: its value reference, that of its derivative, that of its start parameter.
    max_substep_vr : int or None
        Value reference of ``solver_max_substep`` [s]; None without continuous states.
    tolerance_vr : int or None
        Value reference of ``solver_tolerance`` [-], if ``[solver]`` gives a tolerance.
    event_indicator_vrs : tuple of int
        Value references of the event indicators, in ``z[]`` order.
    fmi_versions : tuple of int
        FMI versions to build (2 and/or 3).
    interfaces : tuple of str
        ``"cs"`` and/or ``"me"``.
    can_reset : bool
        Whether the FMU implements ``fmiXReset``.
    start_time, stop_time, step_size : float or None
        The default experiment [s].
    tolerance : float or None
        The default experiment's relative tolerance (what an importer's ME solver uses).
    token : str
        GUID / instantiation token, derived from the file's content.
    loop : LoopRoles or None
        The ``[loop]`` table, or None if the file has none.
    fixed_step_vr : int or None
        Value reference of the fixed parameter ``model.fixed_step`` names: the one
        communication step [s] of a sampled model, whose model.c supplies
        ``model_sample()`` (a discrete controller); None for a plant.
    directional_derivatives : bool
        ``model.directional_derivatives``: model.c supplies
        ``model_directional_derivatives()``, and the FMUs provide directional derivatives.
    domain_check : bool
        ``model.domain_check``: model.c supplies ``model_domain_error()``, and the
        derivatives return an error where it says they are undefined.
    """

    name: str
    description: str
    directory: Path
    variables: tuple[Variable, ...]
    state_vrs: tuple[int, ...]
    derivative_vrs: tuple[int, ...]
    state_start_vrs: tuple[int, ...]
    max_substep_vr: int | None
    event_indicator_vrs: tuple[int, ...]
    fmi_versions: tuple[int, ...]
    interfaces: tuple[str, ...]
    can_reset: bool
    start_time: float
    stop_time: float | None
    step_size: float | None
    token: str
    loop: LoopRoles | None = None
    tolerance_vr: int | None = None
    tolerance: float | None = None
    fixed_step_vr: int | None = None
    directional_derivatives: bool = False
    domain_check: bool = False

    @property
    def computed_vrs(self) -> tuple[int, ...]:
        """Value references of the ``computed = true`` variables, which model.c's
        ``model_outputs()`` computes."""
        states = set(self.state_vrs)
        return tuple(v.value_reference for v in self.variables
                     if v.initial == "calculated" and v.value_reference not in states
                     and v.derivative_of is None and v.event_indicator is None)


def _error(toml_path: Path, key: str, message: str) -> BuildError:
    return BuildError(message, source=toml_path, key=key)


def _is_identifier(name) -> bool:
    return isinstance(name, str) and _IDENTIFIER.fullmatch(name) is not None


def c_name(name: str) -> str:
    """A variable's name as a C identifier: dots become underscores (``mass.s`` →
    ``mass_s``, so model.c reads ``v[VR_mass_s]``).

    Examples
    --------
    >>> c_name("mass.s"), c_name("theta")
    ('mass_s', 'theta')
    """
    return name.replace(".", "_")


def _derivative_unit(unit: str | None) -> str | None:
    if unit is None:
        return None
    if unit.endswith("/s"):
        return unit + "2"
    return unit + "/s"


def _read_toml(toml_path: Path) -> tuple[str, dict]:
    """The text and the parsed table of ``toml_path``."""
    try:
        text = toml_path.read_text(encoding="utf-8")
        return text, tomllib.loads(text)
    except FileNotFoundError:
        raise BuildError("not found", source=toml_path, fix="a plant folder needs model.toml") \
            from None
    except tomllib.TOMLDecodeError as exc:
        raise BuildError(f"invalid TOML: {exc}", source=toml_path) from None


def _check_name(raw: dict, key: str, names: list, fail: Fail) -> str:
    """The checked ``name`` of one ``[[variables]]`` table and its keys."""
    vname = raw.get("name")
    if not (isinstance(vname, str) and _VARIABLE_NAME.fullmatch(vname)):
        raise fail(f"{key}.name", f"{vname!r} is not an identifier (or dotted identifiers)")
    spelled = [c_name(n) for n in names if isinstance(n, str)]
    if spelled.count(c_name(vname)) > 1 or vname in ("time", MAX_SUBSTEP_NAME, TOLERANCE_NAME):
        raise fail(f"{key}.name", f"{vname!r} is declared twice (in C: {c_name(vname)}) or "
                   "reserved")
    unknown = set(raw) - VARIABLE_KEYS
    if unknown:
        raise fail(key, f"unknown keys {sorted(unknown)}; allowed: {sorted(VARIABLE_KEYS)}")
    return vname


def _check_kind(raw: dict, key: str, fail: Fail) -> tuple[str, str, str | None, str | None]:
    """``(causality, variability, unit, display_unit)`` of one variable, checked."""
    causality = raw.get("causality", "local")
    if causality not in CAUSALITIES[1:]:
        raise fail(f"{key}.causality", f"{causality!r} not in {CAUSALITIES[1:]}")
    if causality == "calculatedParameter":
        raise fail(f"{key}.causality", "calculatedParameter is not supported yet")
    default_variability = "tunable" if causality == "parameter" else "continuous"
    variability = raw.get("variability", default_variability)
    if variability not in VARIABILITIES:
        raise fail(f"{key}.variability", f"{variability!r} not in {VARIABILITIES}")
    unit = raw.get("unit")
    if unit is not None and unit not in UNITS:
        raise fail(f"{key}.unit", f"unknown unit {unit!r}; known: {sorted(UNITS)}")
    display = raw.get("display_unit")
    if display is not None and display not in DISPLAY_UNITS.get(unit, {}):
        raise fail(f"{key}.display_unit", f"{display!r} is not a display unit of {unit!r}")
    return causality, variability, unit, display


def _state_initial(raw: dict, key: str, vname: str, kind: tuple, names: list,
                   fail: Fail) -> str:
    """Check a state's table; return its ``initial`` (``"calculated"``)."""
    causality, variability = kind[:2]
    if causality not in ("output", "local") or variability != "continuous":
        raise fail(key, "a state must be a continuous output or local")
    if raw.get("start") is not None:
        raise fail(f"{key}.start", "a state takes its start from `state_start`")
    source = raw.get("state_start")
    if source not in names:
        raise fail(f"{key}.state_start", f"name the parameter giving the initial "
                   f"value of state {vname!r} (got {source!r})")
    return "calculated"


def _other_initial(raw: dict, key: str, vname: str, kind: tuple, fail: Fail) -> str | None:
    """Check a table that is not a state; return its ``initial``."""
    causality, variability = kind[:2]
    if "state_start" in raw:
        raise fail(f"{key}.state_start", f"{vname!r} is not listed in model.states")
    computed = raw.get("computed", False)
    if computed is not False:
        if computed is not True or causality not in ("output", "local") or \
                variability not in ("continuous", "discrete") or "start" in raw:
            raise fail(f"{key}.computed", "true marks a continuous or discrete output or local "
                       "without a start, which model.c's model_outputs() computes from the "
                       "states, inputs and discrete locals")
        return "calculated"
    start = raw.get("start")
    discrete_local = causality == "local" and variability == "discrete"
    needs_start = (causality in ("parameter", "input") or variability == "constant"
                   or discrete_local)
    if needs_start and not isinstance(start, (int, float)):
        raise fail(f"{key}.start", f"{causality} {vname!r} needs a numeric start")
    if not needs_start:
        raise fail(f"{key}.causality", f"{vname!r}: only states and `computed = true` "
                   "variables may be continuous outputs or locals; make it a parameter, "
                   "input, constant or a discrete local (changed by model_event_update)")
    if variability == "constant" and causality not in ("output", "local"):
        raise fail(f"{key}.variability", "a constant must be an output or local")
    return "exact" if causality != "input" else None


def _declared_variables(raw_vars: list, state_names: list, fail: Fail
                        ) -> tuple[list[Variable], dict[str, str]]:
    """``time`` and the ``[[variables]]``, and each state's start parameter by state name."""
    names = [v.get("name") for v in raw_vars]
    variables = [Variable("time", 0, "independent", "continuous", None, None, "s", None,
                          "simulation time")]
    state_start_names: dict[str, str] = {}
    for i, raw in enumerate(raw_vars):
        key = f"variables[{i}]"
        vname = _check_name(raw, key, names, fail)
        kind = _check_kind(raw, key, fail)
        if vname in state_names:
            initial = _state_initial(raw, key, vname, kind, names, fail)
            state_start_names[vname] = raw.get("state_start")
        else:
            initial = _other_initial(raw, key, vname, kind, fail)
        start = raw.get("start")
        causality, variability, unit, display = kind
        low, high = _range(raw, key, start, fail)
        variables.append(Variable(
            vname, len(variables), causality, variability, initial,
            None if start is None else float(start), unit, display,
            str(raw.get("description", "")), min=low, max=high,
        ))
    return variables, state_start_names


def _range(raw: dict, key: str, start, fail: Fail) -> tuple[float | None, float | None]:
    """A variable's declared ``min`` and ``max`` (None where not given), checked: numbers,
    min <= max, and the start value inside them."""
    bounds = []
    for bound in ("min", "max"):
        value = raw.get(bound)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise fail(f"{key}.{bound}", f"must be a number, got {value!r}")
        bounds.append(None if value is None else float(value))
    low, high = bounds
    if low is not None and high is not None and low > high:
        raise fail(f"{key}.min", f"{low} is above max {high}")
    if isinstance(start, (int, float)) and not ((low is None or low <= start) and
                                                (high is None or start <= high)):
        raise fail(f"{key}.start", f"{start} is outside [min, max] = [{low}, {high}]")
    return low, high


def _check_states(by_name: dict, state_names: list, state_start_names: dict,
                  fail: Fail, sampled: bool = False) -> None:
    """Every listed state is declared, and starts from a parameter; a model without states
    must be sampled."""
    for sname in state_names:
        if sname not in by_name:
            raise fail("model.states", f"state {sname!r} is not declared in [[variables]]")
    for sname, source in state_start_names.items():
        if by_name[source].causality != "parameter":
            raise fail("variables.state_start", f"{source!r} (start of {sname!r}) must be a "
                       "parameter")
    if not state_names and not sampled:
        raise fail("model.states", "list the continuous states, e.g. [\"theta\", \"omega\"] "
                   "(a model without any samples: give model.fixed_step)")


def _is_known(name, by_name: dict, state_names: list) -> bool:
    """Whether ``name`` is a known of the ModelStructure: a state or an input."""
    return isinstance(name, str) and (
        name in state_names or (name in by_name and by_name[name].causality == "input"))


def _add_dependencies(variables: list[Variable], raw_vars: list, state_names: list,
                      fail: Fail) -> None:
    """Set ``depends_on`` of every output: a state its own state, a ``computed = true``
    output the inputs and states its ``depends_on`` lists (None without the key)."""
    by_name = {v.name: v for v in variables}
    for i, raw in enumerate(raw_vars):
        key, variable = f"variables[{i}].depends_on", variables[i + 1]
        names = raw.get("depends_on")
        if variable.causality != "output":
            if names is not None:
                raise fail(key, "only an output declares what it depends on")
            continue
        if variable.name in state_names:
            if names is not None:
                raise fail(key, "a state output depends on its own state alone: drop it")
            depends_on = (variable.value_reference,)
        elif names is None:
            continue
        elif variable.initial != "calculated":
            raise fail(key, "only a `computed = true` output declares depends_on")
        elif not isinstance(names, list) or not all(
                _is_known(name, by_name, state_names) for name in names) or \
                len(set(names)) != len(names):
            raise fail(key, f"give a list of distinct inputs and states (got {names!r}); "
                       "[] for none")
        else:
            depends_on = tuple(sorted(by_name[name].value_reference for name in names))
        variables[i + 1] = replace(variable, depends_on=depends_on)


def _add_derivatives(variables: list[Variable], by_name: dict, state_names: list,
                     fail: Fail) -> list[int]:
    """Append ``der(<state>)`` for every state; return their value references."""
    derivative_vrs = []
    for sname in state_names:
        state = by_name[sname]
        derivative_vrs.append(len(variables))
        variables.append(Variable(
            f"der({sname})", len(variables), "local", "continuous", "calculated", None,
            _derivative_unit(state.unit), None, f"time derivative of {sname}",
            derivative_of=state.value_reference,
        ))
    for unit in {v.unit for v in variables if v.unit}:
        if unit not in UNITS:
            raise fail("variables", f"derived unit {unit!r} is unknown; add it to UNITS")
    return derivative_vrs


def _add_solver(variables: list[Variable], solver: dict, fail: Fail,
                has_states: bool = True) -> tuple[int | None, int | None]:
    """Append the fixed parameters ``solver_max_substep`` [s] and, when ``[solver]`` gives a
    ``tolerance``, ``solver_tolerance`` [-]; return their value references (None, None for
    a model without continuous states, which has no solver)."""
    unknown = set(solver) - {"max_substep", "tolerance"}
    if unknown:
        raise fail("solver", f"unknown keys {sorted(unknown)}; allowed: max_substep, tolerance")
    if not has_states:
        if solver:
            raise fail("solver", "a model without continuous states has no solver: drop it")
        return None, None
    max_substep = float(solver.get("max_substep", 1e-4))
    if not max_substep > 0:
        raise fail("solver.max_substep", "must be positive")
    max_substep_vr = len(variables)
    variables.append(Variable(
        MAX_SUBSTEP_NAME, max_substep_vr, "parameter", "fixed", "exact", max_substep, "s", None,
        "largest substep of the RK4 solver used by Co-Simulation doStep",
    ))
    if "tolerance" not in solver:
        return max_substep_vr, None
    tolerance = solver["tolerance"]
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or tolerance < 0:
        raise fail("solver.tolerance", f"must be a number >= 0, got {tolerance!r}")
    variables.append(Variable(
        TOLERANCE_NAME, len(variables), "parameter", "fixed", "exact", float(tolerance), None,
        None, "error per doStep of the CS solver, relative to 1 + |state|: the RK4 substeps "
        "double until met (0: the substeps of solver_max_substep)",
    ))
    return max_substep_vr, len(variables) - 1


def _add_event_indicators(variables: list[Variable], raw_events, fail: Fail) -> list[int]:
    """Append one local per event indicator (``model.event_indicators``: N or names)."""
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
        if not _is_identifier(ename):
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
    return event_indicator_vrs


def _fixed_step(name, by_name: dict, fail: Fail) -> int | None:
    """The value reference of the parameter ``model.fixed_step`` names, checked: a fixed
    parameter with a positive start [s]; None without the key."""
    if name is None:
        return None
    variable = by_name.get(name) if isinstance(name, str) else None
    if variable is None or variable.causality != "parameter" or \
            variable.variability != "fixed" or not (variable.start or 0.0) > 0:
        raise fail("model.fixed_step", f"name a fixed parameter with a positive start, the "
                   f"step [s] of every doStep (got {name!r})")
    return variable.value_reference


def _versions_and_interfaces(model: dict, fail: Fail, sampled: bool = False
                             ) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """The checked ``model.fmi_versions`` and ``model.interfaces`` (Co-Simulation alone
    for a ``sampled`` model)."""
    versions = tuple(int(x) for x in model.get("fmi_versions", FMI_VERSIONS))
    if not versions or not set(versions) <= set(FMI_VERSIONS):
        raise fail("model.fmi_versions", f"{list(versions)} must be a non-empty subset of "
                   f"{list(FMI_VERSIONS)}")
    interfaces = tuple(model.get("interfaces", INTERFACES))
    if not interfaces or not set(interfaces) <= set(INTERFACES):
        raise fail("model.interfaces", f"{list(interfaces)} must be a non-empty subset of "
                   "[\"cs\", \"me\"]")
    if sampled and interfaces != ("cs",):
        raise fail("model.interfaces", "a sampled model (model.fixed_step) is Co-Simulation "
                   "only: give [\"cs\"]")
    return versions, interfaces


def _hooks(model: dict, fail: Fail) -> dict[str, bool]:
    """The optional model hooks model.c supplies: ``model.directional_derivatives`` and
    ``model.domain_check``, checked booleans (False without them)."""
    hooks = {}
    for key in ("directional_derivatives", "domain_check"):
        hooks[key] = model.get(key, False)
        if not isinstance(hooks[key], bool):
            raise fail(f"model.{key}", f"give true or false (got {hooks[key]!r})")
    return hooks


def load_plant(plant_dir: Path) -> PlantDeclaration:
    """Read and check ``plant_dir/model.toml``.

    Parameters
    ----------
    plant_dir : pathlib.Path
        A plant folder holding ``model.toml``.

    Returns
    -------
    PlantDeclaration
        Every variable with its value reference, and the model-level facts.

    Raises
    ------
    BuildError
        If the file is missing or a key is invalid; the message names the file and key.
    """
    plant_dir = Path(plant_dir).resolve()
    toml_path = plant_dir / "model.toml"
    text, data = _read_toml(toml_path)
    fail = partial(_error, toml_path)
    model = data.get("model", {})
    name = model.get("name", plant_dir.name)
    if not _IDENTIFIER.fullmatch(str(name)):
        raise fail("model.name", f"{name!r} is not a C identifier")
    raw_vars = data.get("variables", [])
    if not raw_vars:
        raise fail("variables", "declare at least one [[variables]] table")
    state_names = list(model.get("states", []))
    variables, state_start_names = _declared_variables(raw_vars, state_names, fail)
    _add_dependencies(variables, raw_vars, state_names, fail)
    by_name = {v.name: v for v in variables}
    fixed_step_vr = _fixed_step(model.get("fixed_step"), by_name, fail)
    _check_states(by_name, state_names, state_start_names, fail, fixed_step_vr is not None)
    derivative_vrs = _add_derivatives(variables, by_name, state_names, fail)
    max_substep_vr, tolerance_vr = _add_solver(variables, data.get("solver", {}), fail,
                                               has_states=bool(state_names))
    event_indicator_vrs = _add_event_indicators(variables, model.get("event_indicators", 0),
                                                fail)
    versions, interfaces = _versions_and_interfaces(model, fail, fixed_step_vr is not None)
    loop = read_loop_roles(data.get("loop"), by_name, fail)
    experiment, digest = data.get("default_experiment", {}), hashlib.sha256(text.encode()).digest()
    return PlantDeclaration(
        name=name, description=str(model.get("description", "")), directory=plant_dir,
        variables=tuple(variables),
        state_vrs=tuple(by_name[s].value_reference for s in state_names),
        derivative_vrs=tuple(derivative_vrs),
        state_start_vrs=tuple(by_name[state_start_names[s]].value_reference
                              for s in state_names),
        max_substep_vr=max_substep_vr, tolerance_vr=tolerance_vr,
        event_indicator_vrs=tuple(event_indicator_vrs),
        fmi_versions=versions, interfaces=interfaces,
        can_reset=bool(model.get("can_reset", True)),
        start_time=float(experiment.get("start_time", 0.0)),
        stop_time=experiment.get("stop_time"), step_size=experiment.get("step_size"),
        tolerance=experiment.get("tolerance"),
        token="{" + str(uuid.UUID(bytes=digest[:16])) + "}", loop=loop,
        fixed_step_vr=fixed_step_vr, **_hooks(model, fail))
