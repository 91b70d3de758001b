"""The TOML scenario schema and its validation.

A scenario says which plant to step, which reference to track, which controller to
close the loop with, and for how long. :func:`load_scenario` turns a TOML file (or a
dict of the same shape) into a frozen :class:`Scenario`, and every bad key or value
raises :class:`~gpi_cosim.exceptions.ScenarioError` naming the file, the dotted key
and the fix. See the README's "Scenario format" section for every key.
"""

from __future__ import annotations

import copy
import difflib
import importlib
import math
import re
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from .control.design import (
    damped_design,
    poles_design,
    require_hurwitz,
    to_physical_time,
)
from .exceptions import ScenarioError
from .models import MODELS, NominalModel
from .perturb import DISTURBANCE_KINDS, Disturbance, ParameterJump, Sensor
from .trajectory import SmoothStep


@dataclass(frozen=True)
class PlantRoles:
    """Which FMU variables play which part in the loop."""

    input: str
    output: str
    velocity: str | None = None
    disturbance: str | None = None
    record: tuple[str, ...] = ()
    nominal_model: str = "single_link"


def built_in_roles(model: str) -> PlantRoles:
    """The parts the variables of a built-in plant play, from its ``[loop]`` table.

    Each plant's ``fmus/<Plant>/model.toml`` is the one declaration of its variables,
    and its ``[loop]`` table names its torque input, angle output, velocity output,
    disturbance input, recorded outputs and nominal model.

    Raises
    ------
    KeyError
        If ``model`` is not a built-in plant.
    """
    from .fmu_build import plant_names, source_root

    if model not in plant_names():
        raise KeyError(model)
    loop = tomllib.loads((source_root() / model / "model.toml").read_text())["loop"]
    return PlantRoles(input=loop["input"], output=loop["output"],
                      velocity=loop.get("velocity"), disturbance=loop.get("disturbance"),
                      record=tuple(loop.get("record", ())), nominal_model=loop["nominal_model"])


#: Default |error| [rad] that stops a run as diverged: a whole turn means the loop has
#: lost the link, however large the maneuver.
DIVERGENCE_LIMIT = 2 * math.pi

CONTROLLER_KINDS = ("gpi", "measured_velocity", "backward_difference", "observer")


@dataclass(frozen=True)
class PlantSpec:
    """The plant: a built-in or third-party FMU and how it is opened.

    Attributes
    ----------
    model : str or None
        Built-in plant name (a folder of ``fmus/``), or None for ``fmu``.
    fmu : Path or None
        A third-party FMU file (resolved against the scenario's folder).
    fmi_version : int
        2 or 3, for a built-in plant.
    interface : str
        ``"cs"``, ``"me"`` or ``"auto"`` (CS when offered).
    roles : PlantRoles
        Input, output, velocity, disturbance and recorded variable names.
    parameters : dict
        Parameter and start-value overrides by FMU name, in the FMU's own units.
    tolerance : float
        Relative tolerance of CVODE for Model Exchange.
    """

    model: str | None
    fmu: Path | None
    fmi_version: int
    interface: str
    roles: PlantRoles
    parameters: dict[str, float] = field(default_factory=dict)
    tolerance: float = 1e-11


@dataclass(frozen=True)
class ControllerSpec:
    """The controller and its design.

    Attributes
    ----------
    kind : str
        One of :data:`CONTROLLER_KINDS`.
    sample_period : float
        h [s].
    integrals : int
        Iterated error integrals m (0: law 2.9, 1: the paper's GPI law).
    reconstructor : str
        ``"trapezoid"`` or ``"euler"``.
    delay : int
        Computation delay in samples (0 or 1).
    torque_limits : tuple of float
        Saturation (low, high) [N·m].
    model : object
        The nominal model the controller is built on.
    gains : tuple of float
        ``(k_{m+1}, …, k_0)`` in physical time, Hurwitz.
    observer_speed : float
        Observer poles over the controller's (``kind = "observer"`` only).
    observer_initial_velocity : float
        The observer's initial velocity estimate [rad/s].
    """

    kind: str
    sample_period: float
    integrals: int
    reconstructor: str
    delay: int
    torque_limits: tuple[float, float]
    model: Any
    gains: tuple[float, ...]
    observer_speed: float = 5.0
    observer_initial_velocity: float = 0.0


@dataclass(frozen=True)
class SimulationSpec:
    """The experiment interval and the recording grid.

    Attributes
    ----------
    start_time, stop_time : float
        [s].
    substeps : int
        Communication steps per controller sample (the plant is recorded at h/k).
    divergence_limit : float
        A run whose |error| exceeds this [rad] stops early as ``diverged``; one turn
        (2π) by default.
    """

    start_time: float
    stop_time: float
    substeps: int = 1
    divergence_limit: float = DIVERGENCE_LIMIT


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    name : str
    source : str
        The file it came from, or ``"<dict>"``; quoted in errors.
    data : dict
        The raw scenario, as given; sweeps override its dotted keys.
    folder : Path or None
        The folder relative paths in the scenario start from.
    plant, reference, controller, simulation
        The validated parts.
    events : tuple of ParameterJump
        Parameter jumps, in time order.
    disturbance : Disturbance or None
        Torque on the plant's disturbance input.
    sensor : Sensor or None
        Noise and quantization of the measured angle.
    sweep : dict
        The raw ``[sweep]`` table, expanded by :mod:`gpi_cosim.sweep`.
    """

    name: str
    source: str
    data: dict
    folder: Path | None
    plant: PlantSpec
    reference: SmoothStep
    controller: ControllerSpec
    simulation: SimulationSpec
    description: str = ""
    events: tuple[ParameterJump, ...] = ()
    disturbance: Disturbance | None = None
    sensor: Sensor | None = None
    sweep: dict = field(default_factory=dict)


# --- reading values --------------------------------------------------------------------

_PI_EXPRESSION = re.compile(
    r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)?)\s*\*?\s*pi\s*(?:/\s*(\d+\.?\d*|\.\d+))?\s*$")


class _Reader:
    """Takes typed values out of a scenario table, naming the dotted key on error."""

    def __init__(self, source: str):
        self.source = source

    def error(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {key}: {message}")

    def table(self, data: Any, key: str, allowed: tuple[str, ...] | None) -> dict:
        """``data`` as a table; ``allowed`` None takes any key."""
        if data is None:
            return {}
        if not isinstance(data, dict):
            raise self.error(key or "scenario", f"must be a table, got {data!r}")
        for name in data if allowed is not None else ():
            if name not in allowed:
                close = difflib.get_close_matches(name, allowed, n=1)
                hint = f"did you mean '{close[0]}'?" if close else \
                    f"allowed keys: {', '.join(allowed)}"
                raise self.error(f"{key}.{name}" if key else name, f"unknown key; {hint}")
        return data

    def number(self, table: dict, key: str, path: str, default: Any = ..., *,
               positive: bool = False, angle: bool = False) -> float:
        if key not in table:
            if default is ...:
                raise self.error(f"{path}.{key}", "is required")
            return default
        value = table[key]
        if angle and isinstance(value, str):
            value = self._pi(value, f"{path}.{key}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            kind = "a number or a multiple of pi such as \"-pi/2\"" if angle else "a number"
            raise self.error(f"{path}.{key}", f"must be {kind}, got {value!r}")
        try:
            value = float(value)
        except OverflowError:
            raise self.error(f"{path}.{key}", "is too large for a float") from None
        if not math.isfinite(value):
            raise self.error(f"{path}.{key}", f"must be finite, got {value}")
        if positive and value <= 0:
            raise self.error(f"{path}.{key}", f"must be > 0, got {value}")
        return value

    def _pi(self, text: str, key: str) -> float:
        match = _PI_EXPRESSION.match(text)
        if not match:
            raise self.error(key, f"cannot read {text!r} as an angle; write a number in rad "
                             "or a multiple of pi such as \"-pi/2\"")
        factor = match.group(1)
        factor = {"": 1.0, "+": 1.0, "-": -1.0}.get(factor) or float(factor)
        divisor = float(match.group(2)) if match.group(2) else 1.0
        if divisor == 0:
            raise self.error(key, f"{text!r} divides by zero")
        return factor * math.pi / divisor

    def integer(self, table: dict, key: str, path: str, default: int, choices=None,
                minimum: int | None = None) -> int:
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f"{path}.{key}", f"must be an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(f"{path}.{key}", f"must be >= {minimum}, got {value}")
        if choices is not None and value not in choices:
            raise self.error(f"{path}.{key}", f"must be one of {list(choices)}, got {value}")
        return value

    def choice(self, table: dict, key: str, path: str, default: Any, choices) -> str:
        value = table.get(key, default)
        if value not in choices:
            raise self.error(f"{path}.{key}", f"must be one of {list(choices)}, got {value!r}")
        return value

    def numbers(self, table: dict, key: str, path: str) -> dict[str, float]:
        values = self.table(table.get(key), f"{path}.{key}", None)
        return {name: self.number(values, name, f"{path}.{key}", angle=True) for name in values}


# --- the parts ---------------------------------------------------------------------------

def _plant(read: _Reader, data: dict, folder: Path | None) -> PlantSpec:
    role_keys = ("input", "output", "velocity", "disturbance", "record")
    table = read.table(data.get("plant"), "plant", ("model", "fmu", "fmi_version", "interface",
                                                    "parameters", "tolerance") + role_keys)
    fmu = None
    if "fmu" in table:
        if "model" in table:
            raise read.error("plant", "give either model (a built-in plant) or fmu (a file)")
        if not isinstance(table["fmu"], str):
            raise read.error("plant.fmu", f"must be a path to an .fmu file, got {table['fmu']!r}")
        fmu = Path(table["fmu"]).expanduser()
        if not fmu.is_absolute() and folder is not None:
            fmu = folder / fmu
        missing = [k for k in ("input", "output") if k not in table]
        if missing:
            raise read.error(f"plant.{missing[0]}", "is required for a third-party FMU: name "
                             "the FMU variable (`gpi-cosim inspect FMU` lists them)")
        roles = PlantRoles(input="", output="", nominal_model="")
        model = None
    else:
        model = table.get("model", "SingleLinkManipulator")
        try:
            roles = built_in_roles(model)
        except KeyError:
            from .fmu_build import plant_names

            raise read.error("plant.model", f"unknown plant {model!r}; built-in plants: "
                             f"{', '.join(plant_names())}, or set plant.fmu to a file") from None
    overrides = {}
    for key in role_keys:
        if key not in table:
            continue
        value = table[key]
        ok = (all(isinstance(v, str) for v in value) if isinstance(value, list) else False) \
            if key == "record" else isinstance(value, str)
        if not ok:
            kind = "a list of FMU variable names" if key == "record" else "an FMU variable name"
            raise read.error(f"plant.{key}", f"must be {kind}, got {value!r}")
        overrides[key] = tuple(value) if key == "record" else value
    return PlantSpec(
        model=model,
        fmu=fmu,
        fmi_version=read.integer(table, "fmi_version", "plant", 2, (2, 3)),
        interface=read.choice(table, "interface", "plant", "auto" if fmu else "cs",
                              ("cs", "me", "auto")),
        roles=replace(roles, **overrides),
        parameters=read.numbers(table, "parameters", "plant"),
        tolerance=read.number(table, "tolerance", "plant", 1e-11, positive=True),
    )


def _reference(read: _Reader, data: dict, start_time: float) -> SmoothStep:
    table = read.table(data.get("reference"), "reference",
                       ("kind", "initial", "final", "t_start", "t_end"))
    read.choice(table, "kind", "reference", "smooth_step", ("smooth_step",))
    t_start = read.number(table, "t_start", "reference", start_time)
    t_end = read.number(table, "t_end", "reference")
    if t_end <= t_start:
        raise read.error("reference.t_end", f"must be after reference.t_start ({t_start} s), "
                         f"got {t_end} s")
    return SmoothStep(initial=read.number(table, "initial", "reference", angle=True),
                      final=read.number(table, "final", "reference", angle=True),
                      t_start=t_start, t_end=t_end)


def _import_model(read: _Reader, path: str, folder: Path | None) -> type:
    """The user's model class named ``package.module:Class``, from sys.path or ``folder``."""
    module_name, _, class_name = path.partition(":")
    if not module_name or not class_name:
        raise read.error("controller.model.kind", f"{path!r} is not of the form "
                         "package.module:Class")
    try:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError:
            if folder is None or str(folder) in sys.path:
                raise
            sys.path.append(str(folder))  # a module beside the scenario file
            module = importlib.import_module(module_name)
        return getattr(module, class_name)
    except Exception as error:  # noqa: BLE001 - any failure of the user's module is reported
        detail = " ".join(f"{type(error).__name__}: {error}".split())
        raise read.error("controller.model.kind", f"cannot import {path!r} ({detail}); put "
                         "the module on PYTHONPATH or beside the scenario file") from None


def _nominal_model(read: _Reader, table: dict, default_kind: str, folder: Path | None):
    model_table = read.table(table.get("model"), "controller.model", None)
    if not default_kind and "kind" not in model_table:
        raise read.error("controller.model.kind", "is required for a third-party FMU: one of "
                         f"{', '.join(MODELS)}, or package.module:Class")
    kind = model_table.get("kind", default_kind)
    parameters = {k: v for k, v in model_table.items() if k != "kind"}
    if isinstance(kind, str) and ":" in kind:
        cls = _import_model(read, kind, folder)
        values = {name: read.number(parameters, name, "controller.model") for name in parameters}
        try:
            model = cls(**values)
        except Exception as error:  # noqa: BLE001 - the user's class says why, in one line
            detail = " ".join(f"{type(error).__name__}: {error}".split())
            raise read.error("controller.model", f"{kind} rejects these parameters ({detail})") \
                from None
        if not isinstance(model, NominalModel):
            raise read.error("controller.model.kind", f"{kind} does not implement the nominal-"
                             "model protocol: attributes b, c, natural_frequency and a(y)")
        return model
    kind = read.choice(model_table, "kind", "controller.model", default_kind, tuple(MODELS))
    cls = MODELS[kind]
    fields = tuple(cls.__dataclass_fields__)
    read.table(model_table, "controller.model", ("kind",) + fields)
    signed = ("friction", "c1", "damping", "k")
    return cls(**{name: read.number(parameters, name, "controller.model",
                                    positive=name not in signed) for name in parameters})


def _gains(read: _Reader, table: dict, model, integrals: int) -> tuple[float, ...]:
    design = read.table(table.get("design"), "controller.design",
                        ("time", "chi", "wn", "beta", "gains", "poles"))
    time = read.choice(design, "time", "controller.design", "normalized",
                       ("normalized", "physical"))
    given = [k for k in ("gains", "poles") if k in design]
    order = integrals + 2
    if len(given) > 1 or (given and any(k in design for k in ("chi", "wn", "beta"))):
        raise read.error("controller.design", "give one of (chi, wn, beta), gains or poles")
    try:
        if given:
            gains = _listed_design(read, given[0], design[given[0]], order, integrals)
        else:
            gains = damped_design(read.number(design, "chi", "controller.design", 0.85),
                                  read.number(design, "wn", "controller.design", 2.0),
                                  read.number(design, "beta", "controller.design", 2.0),
                                  integrals)
        if time == "normalized":
            gains = to_physical_time(gains, model.natural_frequency)
    except (OverflowError, ArithmeticError):
        raise read.error("controller.design", "the gains overflow; choose smaller values") \
            from None
    if not all(math.isfinite(k) for k in gains):
        raise read.error("controller.design", f"the gains {gains} are not finite; choose "
                         "smaller values")
    try:
        require_hurwitz(gains)
    except ScenarioError as error:
        raise ScenarioError(f"{read.source}: {error}") from None
    return gains


def _listed_design(read: _Reader, key: str, values: Any, order: int,
                   integrals: int) -> tuple[float, ...]:
    """Gains from ``design.gains``, or from ``design.poles`` (complex ones as "-1+2j")."""
    path = f"controller.design.{key}"
    if not isinstance(values, list) or len(values) != order:
        raise read.error(path, f"must be a list of {order} values for {integrals} integral(s), "
                         f"got {values!r}")
    numbers = []
    for value in values:
        try:
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                raise ValueError
            number = complex(value.replace(" ", "")) if isinstance(value, str) else \
                float(value)
        except (ValueError, OverflowError):
            raise read.error(path, f"{value!r} is not a number" + (
                " (complex poles as strings, e.g. \"-1+2j\")" if key == "poles" else "")) \
                from None
        if not (math.isfinite(number.real) and math.isfinite(number.imag)):
            raise read.error(path, f"{value!r} is not finite")
        if key == "gains" and isinstance(number, complex):
            raise read.error(path, f"gains are real numbers, got {value!r}")
        numbers.append(number)
    if key == "gains":
        return tuple(float(v) for v in numbers)
    try:
        return poles_design(numbers)
    except ValueError as error:
        raise read.error(path, f"{error}, e.g. [\"-1+2j\", \"-1-2j\", -3]") from None


def _controller(read: _Reader, data: dict, plant: PlantSpec,
                folder: Path | None) -> ControllerSpec:
    table = read.table(data.get("controller"), "controller",
                       ("kind", "sample_period", "integrals", "reconstructor", "delay",
                        "torque_limit", "model", "design", "observer_speed",
                        "observer_initial_velocity"))
    kind = read.choice(table, "kind", "controller", "gpi", CONTROLLER_KINDS)
    if kind == "measured_velocity" and plant.roles.velocity is None:
        raise read.error("controller.kind", "measured_velocity reads the plant's velocity: set "
                         "plant.velocity to the FMU output that gives it")
    integrals = read.integer(table, "integrals", "controller", 1, range(0, 6))
    model = _nominal_model(read, table, plant.roles.nominal_model, folder)
    limit = table.get("torque_limit", math.inf)
    if isinstance(limit, list) and len(limit) == 2:
        limits = tuple(read.number(dict(enumerate(limit)), i, "controller.torque_limit")
                       for i in range(2))
    else:
        limit = read.number(table, "torque_limit", "controller", math.inf, positive=True)
        limits = (-limit, limit)
    if not limits[0] < limits[1]:
        raise read.error("controller.torque_limit", f"low must be below high, got {limits}")
    return ControllerSpec(
        kind=kind,
        sample_period=read.number(table, "sample_period", "controller", 1e-3, positive=True),
        integrals=integrals,
        reconstructor=read.choice(table, "reconstructor", "controller", "trapezoid",
                                  ("trapezoid", "euler")),
        delay=read.integer(table, "delay", "controller", 0, (0, 1)),
        torque_limits=limits,
        model=model,
        gains=_gains(read, table, model, integrals),
        observer_speed=read.number(table, "observer_speed", "controller", 5.0, positive=True),
        observer_initial_velocity=read.number(table, "observer_initial_velocity", "controller",
                                              0.0),
    )


def _simulation(read: _Reader, data: dict) -> SimulationSpec:
    table = read.table(data.get("simulation"), "simulation",
                       ("start_time", "stop_time", "substeps", "divergence_limit"))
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
                                                       DIVERGENCE_LIMIT, positive=True))


def _events(read: _Reader, data: dict, simulation: SimulationSpec) -> tuple[ParameterJump, ...]:
    items = data.get("events", [])
    if not isinstance(items, list):
        raise read.error("events", "must be an array of tables: [[events]] time = ..., "
                         "parameter = ..., factor = ... (or value = ...)")
    events = []
    for index, item in enumerate(items):
        key = f"events[{index}]"
        table = read.table(item, key, ("time", "parameter", "value", "factor"))
        if not isinstance(table.get("parameter"), str):
            raise read.error(f"{key}.parameter", "must name a tunable FMU parameter, e.g. \"m\"")
        if ("value" in table) == ("factor" in table):
            raise read.error(key, "give exactly one of value (the new value) or factor "
                             "(a multiple of the value at the start)")
        time = read.number(table, "time", key)
        if not simulation.start_time <= time <= simulation.stop_time:
            raise read.error(f"{key}.time", f"must lie in the run [{simulation.start_time}, "
                             f"{simulation.stop_time}] s, got {time}")
        events.append(ParameterJump(
            time=time, parameter=table["parameter"],
            value=read.number(table, "value", key, None),
            factor=read.number(table, "factor", key, None)))
    return tuple(sorted(events, key=lambda e: e.time))


def _disturbance(read: _Reader, data: dict) -> Disturbance | None:
    if "disturbance" not in data:
        return None
    table = read.table(data["disturbance"], "disturbance",
                       ("kind", "amplitude", "start", "stop", "frequency"))
    start = read.number(table, "start", "disturbance", 0.0)
    stop = read.number(table, "stop", "disturbance", math.inf) if "stop" in table else math.inf
    if stop <= start:
        raise read.error("disturbance.stop", f"must be after disturbance.start ({start} s), "
                         f"got {stop} s")
    return Disturbance(
        kind=read.choice(table, "kind", "disturbance", "step", DISTURBANCE_KINDS),
        amplitude=read.number(table, "amplitude", "disturbance"),
        start=start, stop=stop,
        frequency=read.number(table, "frequency", "disturbance", 1.0, positive=True))


def _sensor(read: _Reader, data: dict) -> Sensor | None:
    if "sensor" not in data:
        return None
    table = read.table(data["sensor"], "sensor", ("noise_std", "seed", "counts_per_revolution"))
    noise = read.number(table, "noise_std", "sensor", 0.0)
    if noise < 0:
        raise read.error("sensor.noise_std", f"must be >= 0 rad, got {noise}")
    counts = table.get("counts_per_revolution")
    if counts is not None and (isinstance(counts, bool) or not isinstance(counts, int)
                               or counts < 1):
        raise read.error("sensor.counts_per_revolution",
                         f"must be a positive integer (e.g. 4096), got {counts!r}")
    return Sensor(noise_std=noise, seed=read.integer(table, "seed", "sensor", 0, minimum=0),
                  counts_per_revolution=counts)


def load_scenario(source: str | Path | dict, name: str | None = None,
                  folder: str | Path | None = None, label: str | None = None) -> Scenario:
    """Read and validate a scenario.

    Parameters
    ----------
    source : path or dict
        A TOML file, or a dict of the same shape.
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
        and the fix.

    Examples
    --------
    >>> s = load_scenario({"reference": {"initial": "pi", "final": "-pi/2",
    ...                    "t_start": 0.4, "t_end": 1.2},
    ...                    "simulation": {"stop_time": 2.0}})
    >>> round(s.controller.gains[0], 3)   # k2 = 5.4 ω0 for the paper's design
    26.729
    """
    if isinstance(source, dict):
        label, data = label or "<dict>", copy.deepcopy(source)
    else:
        path = Path(source)
        label = label or str(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ScenarioError(f"{label}: no such scenario file; check the path") from None
        except IsADirectoryError:
            raise ScenarioError(f"{label}: is a folder; name a scenario .toml file") from None
        except UnicodeDecodeError:
            raise ScenarioError(f"{label}: not a UTF-8 text file; a scenario is TOML text") \
                from None
        except OSError as error:
            raise ScenarioError(f"{label}: cannot be read ({error.strerror})") from None
        except tomllib.TOMLDecodeError as error:
            raise ScenarioError(f"{label}: not valid TOML ({error}); fix the syntax") from None
        folder = path.resolve().parent
        if not isinstance(data.get("name"), str):  # the file's stem, made a plain name
            name = name or re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem).lstrip("._-") or None
    folder = Path(folder) if folder is not None else None
    read = _Reader(label)
    read.table(data, "", ("name", "description", "plant", "reference", "controller",
                          "simulation", "events", "disturbance", "sensor", "sweep"))
    name = name or data.get("name", "scenario")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        raise read.error("name", f"must be a plain name (letters, digits, _ . -), as it names "
                         f"result folders; got {name!r}")
    if not isinstance(data.get("description", ""), str):
        raise read.error("description", "must be a string")
    simulation = _simulation(read, data)
    plant = _plant(read, data, folder)
    controller = _controller(read, data, plant, folder)
    _check_run_length(read, simulation, controller)
    return Scenario(
        name=name,
        source=label,
        data=data,
        folder=folder,
        plant=plant,
        reference=_reference(read, data, simulation.start_time),
        controller=controller,
        simulation=simulation,
        description=data.get("description", ""),
        events=_events(read, data, simulation),
        disturbance=_disturbance(read, data),
        sensor=_sensor(read, data),
        sweep=read.table(data.get("sweep"), "sweep", None),
    )


#: The most communication steps one run may take: its trace is held in memory.
MAX_STEPS = 20_000_000


def _check_run_length(read: _Reader, simulation: SimulationSpec,
                      controller: ControllerSpec) -> None:
    duration = simulation.stop_time - simulation.start_time
    if controller.sample_period > duration:
        raise read.error("controller.sample_period", f"{controller.sample_period} s is longer "
                         f"than the run ({duration} s); shorten it or run longer")
    steps = duration / controller.sample_period * simulation.substeps
    if steps > MAX_STEPS:
        raise read.error("simulation.stop_time", f"the run would take {steps:.3g} steps "
                         f"(limit {MAX_STEPS:.0e}); shorten the run, or raise "
                         "controller.sample_period or lower simulation.substeps")


_PATH_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def set_dotted(data: dict, path: str, value: Any, source: str = "<override>") -> None:
    """Set ``data`` at a dotted path such as ``controller.design.wn`` or ``events[0].t``.

    Missing tables along the path are created; list items must exist.

    Raises
    ------
    ScenarioError
        If the path is malformed or runs through a value that is not a table or list.
    """
    parts = [(name, int(index) if index else None) for name, index in _PATH_PART.findall(path)]
    if not parts:
        raise ScenarioError(f"{source}: {path!r}: not a dotted key such as controller.design.wn")
    node: Any = data
    for position, (name, index) in enumerate(parts):
        last = position == len(parts) - 1
        key: Any = name if name else index
        if isinstance(node, dict) and name:
            if last:
                node[key] = value
                return
            node = node.setdefault(key, {})
        elif isinstance(node, list) and index is not None and index < len(node):
            if last:
                node[key] = value
                return
            node = node[key]
        else:
            raise ScenarioError(f"{source}: {path}: no such table or list item in the scenario")


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``key=value`` and read the value as TOML (number, string, list, bool).

    Examples
    --------
    >>> parse_override("controller.sample_period=0.02")
    ('controller.sample_period', 0.02)
    """
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ScenarioError(f"--set {text!r}: write KEY=VALUE, e.g. controller.sample_period=0.02")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.strip(), value
