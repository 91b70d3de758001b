"""Loading a scenario: TOML (or a dict of the same shape) into a validated Scenario.

A scenario says which plant to step, which reference to track, which controller to
close the loop with, and for how long. :func:`load_scenario` turns a TOML file (or a
dict of the same shape) into a frozen :class:`~gpi_cosim.config.schema.Scenario`, and
every bad key or value raises :class:`~gpi_cosim.errors.ScenarioError` naming the file,
the dotted key and the fix. Each part of the scenario has its reader here but the
``[controller]`` table's (:mod:`gpi_cosim.config.controller`); the perturbations
(``[[events]]``, ``[disturbance]``, ``[sensor]``, each a kind of
:data:`gpi_cosim.perturbations.PERTURBATIONS`) are read by their kinds through
:func:`gpi_cosim.perturbations.parse_all`. Every key is documented in
:mod:`gpi_cosim.config.keys`, which the tables take the keys they accept from and the
documentation's scenario reference is rendered from. :func:`validate_data` reads the
parts in :data:`PARTS` order, each through an optional cache, which is how a sweep plan
validates its runs without re-reading what they share.

The schema's names (:class:`Scenario` and its parts, :data:`DIVERGENCE_LIMIT`,
:data:`MAX_STEPS`) and the dotted-key helpers (:func:`set_dotted`,
:func:`parse_override`) are re-exported from :mod:`gpi_cosim.config.schema` and
:mod:`gpi_cosim.config.overrides`, where they live.

Imports: config.reader, config.controller (the ``[controller]`` table), config.keys (the
keys each table accepts), config.schema,
config.overrides, errors, perturbations (the registry's keys and ``parse_all``),
trajectory, fmi.archive (the default unpacked-size limit), fmi.versions (the FMI
versions), system (a system of FMUs:
inline, or from SSP on first use), and fmi.build (the built-in plants' ``[loop]`` tables,
on first use).
"""

from __future__ import annotations

import contextlib
import contextvars
import copy
import os
import re
from collections.abc import Callable, Hashable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from gpi_cosim.config.controller import plant_nominal_parameters, read_controller
from gpi_cosim.config.keys import table_keys
from gpi_cosim.config.overrides import parse_override, set_dotted
from gpi_cosim.config.reader import Reader, plain_numbers
from gpi_cosim.config.schema import (
    DIVERGENCE_LIMIT,
    ENGINES,
    KEY_UNITS,
    MAX_STEPS,
    ControllerSpec,
    PlantRoles,
    PlantSpec,
    Scenario,
    SimulationSpec,
    key_limit,
    key_unit,
)
from gpi_cosim.errors import ScenarioError, argument_error
from gpi_cosim.fmi.archive import DEFAULT_MAX_UNPACKED_SIZE
from gpi_cosim.fmi.versions import NUMBERS as FMI_NUMBERS
from gpi_cosim.perturbations import PERTURBATION_KEYS, parse_all
from gpi_cosim.system.inline import read_inline
from gpi_cosim.system.model import COUPLINGS
from gpi_cosim.trajectory import SmoothStep

__all__ = [
    "DIVERGENCE_LIMIT", "KEY_UNITS", "MAX_STEPS", "ControllerSpec", "PlantRoles", "PlantSpec",
    "Scenario", "SimulationSpec", "built_in_roles", "load_scenario", "parse_override",
    "set_dotted", "PARTS", "ScenarioPart", "shared_roles", "validate_data",
]

#: Every top-level key of a scenario (:data:`gpi_cosim.config.keys.KEYS`): the
#: perturbation kinds' keys are theirs.
TOP_LEVEL_KEYS = table_keys("")


def built_in_roles(model: str) -> PlantRoles:
    """The parts the variables of a built-in plant play, from its ``[loop]`` table.

    Each plant's ``fmus/<Plant>/model.toml`` is the one declaration of its variables,
    and its ``[loop]`` table (read by :func:`gpi_cosim.fmi.build.loop_roles`) names its
    torque input, angle output, velocity output, disturbance input, recorded outputs
    and nominal model.

    Raises
    ------
    KeyError
        If ``model`` is not a built-in plant.
    BuildError
        If its model.toml is invalid or has no ``[loop]`` table.
    """
    from gpi_cosim.fmi.build import loop_roles

    loop = loop_roles(model)
    return PlantRoles(input=loop.input, output=loop.output, velocity=loop.velocity,
                      derivatives=loop.derivatives, disturbance=loop.disturbance,
                      record=loop.record, nominal_model=loop.nominal_model)


#: The built-in plants' roles by name, while :func:`shared_roles` is active.
_SHARED_ROLES: contextvars.ContextVar[dict | None] = contextvars.ContextVar(
    "gpi_cosim_shared_roles", default=None)


@contextlib.contextmanager
def shared_roles(memo: dict):
    """While active, each built-in plant's roles are read once, into ``memo``.

    For a sweep plan, whose plants do not change while its runs are validated; outside
    it, :func:`built_in_roles` reads the plant's model.toml every time.
    """
    token = _SHARED_ROLES.set(memo)
    try:
        yield memo
    finally:
        _SHARED_ROLES.reset(token)


def _roles_of(model: str) -> PlantRoles:
    memo = _SHARED_ROLES.get()
    if memo is None:
        return built_in_roles(model)
    if model not in memo:
        memo[model] = built_in_roles(model)
    return memo[model]


# --- the parts ---------------------------------------------------------------------------

def _plant_source(read: Reader, table: dict, folder: Path | None):
    """``(fmu, system, model, roles)`` of the plant: a file, a system or a built-in plant
    (whose ``[loop]`` table gives the roles)."""
    fmu = system = None
    sources = [k for k in ("model", "fmu", "system", "components") if k in table]
    if len(sources) > 1:
        raise read.error("plant", f"give one of model (a built-in plant), fmu (a file), "
                         f"system (an .ssp or .ssd) or components; got {', '.join(sources)}")
    if "fmu" in table:
        if not isinstance(table["fmu"], str):
            raise read.error("plant.fmu", f"must be a path to an .fmu file, got {table['fmu']!r}")
        fmu = _relative(table["fmu"], folder)
    elif "system" in table or "components" in table:
        system = _system(read, table, folder)
    if fmu is None and system is None:
        model = table.get("model", "SingleLinkManipulator")
        try:
            return None, None, model, _roles_of(model)
        except KeyError:
            from gpi_cosim.fmi.build import plant_names

            raise read.error("plant.model", f"unknown plant {model!r}", "built-in plants: "
                             f"{', '.join(plant_names())}, or set plant.fmu to a file") from None
    missing = [k for k in ("input", "output") if k not in table]
    if missing:
        what = "FMU variable" if fmu is not None else "dotted variable of the system"
        raise read.error(f"plant.{missing[0]}", "is required for a third-party FMU or a "
                         "system", f"name the {what} (`gpi-cosim inspect` lists them)")
    return fmu, system, None, PlantRoles(input="", output="", nominal_model="")


def _plant(read: Reader, data: dict, folder: Path | None) -> PlantSpec:
    role_keys = ("input", "output", "velocity", "derivatives", "disturbance", "record")
    table = read.table(data.get("plant"), "plant", table_keys("plant"))
    fmu, system, model, roles = _plant_source(read, table, folder)
    overrides = {}
    for key in role_keys:
        if key not in table:
            continue
        value = table[key]
        listed = key in ("record", "derivatives")
        ok = (all(isinstance(v, str) for v in value) if isinstance(value, list) else False) \
            if listed else isinstance(value, str)
        if not ok:
            kind = "a list of FMU variable names" if listed else "an FMU variable name"
            raise read.error(f"plant.{key}", f"must be {kind}, got {value!r}")
        overrides[key] = tuple(value) if listed else value
    return PlantSpec(
        model=model,
        fmu=fmu,
        fmi_version=read.integer(table, "fmi_version", "plant", 2, FMI_NUMBERS),
        interface=read.choice(table, "interface", "plant",
                              "auto" if fmu is not None or system is not None else "cs",
                              ("cs", "me", "auto")),
        roles=replace(roles, **overrides),
        parameters=read.numbers(table, "parameters", "plant"),
        tolerance=read.number(table, "tolerance", "plant", 1e-11, positive=True),
        max_unpacked_size=read.integer(table, "max_unpacked_size", "plant",
                                       DEFAULT_MAX_UNPACKED_SIZE, minimum=1),
        system=system,
        coupling=read.choice(table, "coupling", "plant", COUPLINGS[0], COUPLINGS),
    )


def _relative(path: str, folder: Path | None) -> Path:
    """``path`` from the scenario's folder (``~`` expanded)."""
    path = Path(path).expanduser()
    return path if path.is_absolute() or folder is None else folder / path


def _system(read: Reader, table: dict, folder: Path | None):
    """The system of ``plant.system`` (an .ssp or .ssd) or of ``plant.components``."""
    if "connections" in table and "components" not in table:
        raise read.error("plant.connections", "needs plant.components (or put the "
                         "connections in the .ssd of plant.system)")
    if "components" in table:
        return read_inline(read, table, folder)
    if not isinstance(table["system"], str):
        raise read.error("plant.system", f"must be a path to an .ssp or .ssd file, got "
                         f"{table['system']!r}")
    from gpi_cosim.system.ssp import SspLimits, read_system
    from gpi_cosim.system.ssp_files import DEFAULT_MAX_DOCUMENT_SIZE

    limits = SspLimits(
        max_unpacked_size=read.integer(table, "max_unpacked_size", "plant",
                                       DEFAULT_MAX_UNPACKED_SIZE, minimum=1),
        max_document_size=read.integer(table, "max_document_size", "plant",
                                       DEFAULT_MAX_DOCUMENT_SIZE, minimum=1))
    try:
        return read_system(_relative(table["system"], folder), limits=limits)
    except ScenarioError as error:
        raise error.within(read.source, "plant.system") from error


def _reference(read: Reader, data: dict, start_time: float) -> SmoothStep:
    table = read.table(data.get("reference"), "reference", table_keys("reference"))
    read.choice(table, "kind", "reference", "smooth_step", ("smooth_step",))
    t_start = read.number(table, "t_start", "reference", start_time)
    t_end = read.number(table, "t_end", "reference")
    if t_end <= t_start:
        raise read.error("reference.t_end", f"must be after reference.t_start ({t_start} s), "
                         f"got {t_end} s")
    return SmoothStep(initial=read.number(table, "initial", "reference", angle=True),
                      final=read.number(table, "final", "reference", angle=True),
                      t_start=t_start, t_end=t_end)


def _simulation(read: Reader, data: dict) -> SimulationSpec:
    table = read.table(data.get("simulation"), "simulation", table_keys("simulation"))
    start = read.number(table, "start_time", "simulation", 0.0)
    stop = read.number(table, "stop_time", "simulation")
    if stop <= start:
        raise read.error("simulation.stop_time", f"must be after start_time ({start} s), "
                         f"got {stop} s")
    substeps = read.integer(table, "substeps", "simulation", 1)
    if substeps < 1:
        raise read.error("simulation.substeps", f"must be >= 1, got {substeps}")
    return SimulationSpec(start_time=start, stop_time=stop, substeps=substeps,
                          divergence_limit=read.number(table, "divergence_limit", "simulation",
                                                       DIVERGENCE_LIMIT, positive=True),
                          settle_tolerance=read.number(table, "settle_tolerance", "simulation",
                                                       None, positive=True),
                          engine=read.choice(table, "engine", "simulation", "auto", ENGINES))


def load_scenario(source: str | Path | dict, name: str | None = None,
                  folder: str | Path | None = None, label: str | None = None) -> Scenario:
    """Read and validate a scenario.

    Parameters
    ----------
    source : path or dict
        A TOML file, or a dict of the same shape; a numpy scalar in the dict is read as
        the Python number it is (:func:`~gpi_cosim.config.reader.plain_numbers`).
    name : str, optional
        The scenario's name; defaults to its ``name`` key or the file's stem.
    folder : path, optional
        Where relative paths (``plant.fmu``) point from, for a dict; a file's own
        folder otherwise.
    label : str, optional
        How errors name the source; the file's path, or ``"<dict>"``, by default.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        For a missing or unreadable file, an unknown key, a wrong type or value, or a
        gain design that is not Hurwitz; the message names the file, the dotted key
        and the fix. For an argument of a type it does not take, the message names the
        argument (``load_scenario(source)``), what it got and what it takes.

    Examples
    --------
    >>> s = load_scenario({"reference": {"initial": "pi", "final": "-pi/2",
    ...                    "t_start": 0.4, "t_end": 1.2},
    ...                    "simulation": {"stop_time": 2.0}})
    >>> round(s.controller.gains[0], 3)   # k2 = 5.4 ω0 for the paper's design
    26.729
    """
    _check_arguments(source, name, folder, label)
    if isinstance(source, dict):
        label, data = label or "<dict>", plain_numbers(copy.deepcopy(source))
    else:
        label, data, name, folder = _read_file(Path(source), name, label)
    return validate_data(data, name, Path(folder) if folder is not None else None, label)


def _check_arguments(source, name, folder, label) -> None:
    """Refuse an argument of :func:`load_scenario` of a type it does not take."""
    if not isinstance(source, (str, os.PathLike, dict)):
        raise argument_error("load_scenario(source)", source, "a scenario file's path (str "
                             "or os.PathLike) or a dict of its tables", ScenarioError)
    for argument, value, takes in (("name", name, "a str"),
                                   ("folder", folder, "a path (str or os.PathLike)"),
                                   ("label", label, "a str")):
        kinds = (str, os.PathLike) if argument == "folder" else str
        if value is not None and not isinstance(value, kinds):
            raise argument_error(f"load_scenario({argument})", value, f"{takes} or None",
                                 ScenarioError)


#: How :func:`validate_data` reads each part: ``cache(part, parts, read_part)`` returns
#: ``read_part()``, or the value it remembers for the same part and inputs.
PartCache = Callable[["ScenarioPart", dict, Callable[[], Any]], Any]


def validate_data(data: dict, name: str | None, folder: Path | None, label: str,
                  cache: PartCache | None = None) -> Scenario:
    """Validate a scenario's raw ``data`` (not copied) part by part, in :data:`PARTS` order.

    Parameters
    ----------
    data : dict
        The raw scenario; kept (not copied) as :attr:`Scenario.data`.
    name, folder, label : see :func:`load_scenario`.
    cache : callable, optional
        ``cache(part, parts, read_part) -> value``: how each :class:`ScenarioPart` is read,
        given the parts read before it; ``read_part()`` by default. A sweep plan passes a
        memo (one base scenario: ``name``, ``folder`` and ``label`` fixed), so that its runs
        re-read only the parts their swept keys touch.

    Raises
    ------
    ScenarioError
        As :func:`load_scenario`, the same error for the same data, cache or not.
    """
    read = Reader(label, key_unit, key_limit)
    read.table(data, "", TOP_LEVEL_KEYS)
    parts: dict[str, Any] = {}
    for part in PARTS:
        def read_part(part=part):
            return part.read(read, data, folder, name, parts)

        parts[part.name] = read_part() if cache is None else cache(part, parts, read_part)
    return Scenario(name=parts["name"], source=label, data=data, folder=folder,
                    plant=parts["plant"], reference=parts["reference"],
                    controller=parts["controller"], simulation=parts["simulation"],
                    description=data.get("description", ""),
                    perturbations=parts["perturbations"],
                    sweep=read.table(data.get("sweep"), "sweep", None))


def _read_file(path: Path, name: str | None,
               label: str | None) -> tuple[str, dict, str | None, Path]:
    """A scenario file's ``(label, data, name, folder)``; the name defaults to the stem.

    Raises
    ------
    ScenarioError
        If the file is missing, a folder, not UTF-8 text, unreadable or not TOML.
    """
    label = label or str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError("no such scenario file", source=label, fix="check the path") \
            from None
    except IsADirectoryError:
        raise ScenarioError("is a folder", source=label, fix="name a scenario .toml file") \
            from None
    except UnicodeDecodeError:
        raise ScenarioError("not a UTF-8 text file", source=label,
                            fix="a scenario is TOML text") from None
    except OSError as error:
        raise ScenarioError(f"cannot be read ({error.strerror})", source=label) from None
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"not valid TOML ({error})", source=label, fix="fix the syntax") \
            from None
    if not isinstance(data.get("name"), str):  # the file's stem, made a plain name
        name = name or re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem).lstrip("._-") or None
    return label, data, name, path.resolve().parent


def _name(read: Reader, data: dict, name: str | None) -> str:
    """The scenario's name (``name`` or its ``name`` key), checked with ``description``."""
    name = name or data.get("name", "scenario")
    for value in (data.get("name", name), name):  # a name key set by a sweep or --set too
        if not isinstance(value, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", value):
            raise read.error("name", f"must be a plain name (letters, digits, _ . -), as it "
                             f"names result folders; got {value!r}")
    if not isinstance(data.get("description", ""), str):
        raise read.error("description", "must be a string")
    return name


def _check_run_length(read: Reader, simulation: SimulationSpec,
                      controller: ControllerSpec) -> None:
    duration = simulation.stop_time - simulation.start_time
    if controller.sample_period > duration:
        raise read.error("controller.sample_period", f"{controller.sample_period} s is longer "
                         f"than the run ({duration} s)", "shorten it or run longer")
    steps = duration / controller.sample_period * simulation.substeps
    if steps > MAX_STEPS:
        raise read.error("simulation.stop_time", f"the run would take {steps:.3g} steps "
                         f"(limit {MAX_STEPS:.0e})", "shorten the run, or raise "
                         "controller.sample_period or lower simulation.substeps")


# --- the parts, in the order they are read ---------------------------------------------

@dataclass(frozen=True)
class ScenarioPart:
    """One part of a scenario as :func:`validate_data` reads it.

    Attributes
    ----------
    name : str
        Its key in the parts (``"plant"``, ``"controller"``, …).
    tables : tuple of str
        The top-level keys of the raw data it reads (a swept key under one of them
        touches this part).
    read : callable
        ``read(reader, data, folder, name, parts) -> value``, ``parts`` the parts read
        before it.
    reads : tuple of str
        The parts before it that ``read`` uses.
    inputs : callable
        ``inputs(parts) -> hashable``: all that ``read`` uses of those parts. With the
        same ``tables`` and ``inputs``, ``read`` returns an equal value.
    """

    name: str
    tables: tuple[str, ...]
    read: Callable[..., Any]
    reads: tuple[str, ...] = ()
    inputs: Callable[[dict], Hashable] = lambda parts: ()


def _read_name(read, data, folder, name, parts):
    return _name(read, data, name)


def _read_simulation(read, data, folder, name, parts):
    return _simulation(read, data)


def _read_plant(read, data, folder, name, parts):
    return _plant(read, data, folder)


def _read_controller(read, data, folder, name, parts):
    return read_controller(read, data, parts["plant"], folder)


def _read_run_length(read, data, folder, name, parts):
    return _check_run_length(read, parts["simulation"], parts["controller"])


def _read_reference(read, data, folder, name, parts):
    return _reference(read, data, parts["simulation"].start_time)


def _read_perturbations(read, data, folder, name, parts):
    return parse_all(read, data, parts["simulation"])


#: Every part of a scenario, in the order :func:`validate_data` reads (and checks) them.
PARTS = (
    ScenarioPart("name", ("name", "description"), _read_name),
    ScenarioPart("simulation", ("simulation",), _read_simulation),
    ScenarioPart("plant", ("plant",), _read_plant),
    ScenarioPart("controller", ("controller",), _read_controller, ("plant",),
                 lambda parts: (parts["plant"].roles,
                                tuple(plant_nominal_parameters(parts["plant"]).items()))),
    ScenarioPart("run_length", (), _read_run_length, ("simulation", "controller"),
                 lambda parts: (parts["simulation"], parts["controller"].sample_period)),
    ScenarioPart("reference", ("reference",), _read_reference, ("simulation",),
                 lambda parts: parts["simulation"].start_time),
    ScenarioPart("perturbations", PERTURBATION_KEYS, _read_perturbations, ("simulation",),
                 lambda parts: parts["simulation"]),
)
