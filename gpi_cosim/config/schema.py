"""The scenario schema: the frozen parts of a validated scenario and the schema's facts.

:class:`Scenario` and its parts (:class:`PlantSpec` with :class:`PlantRoles`,
:class:`ControllerSpec`, :class:`SimulationSpec`) are what :mod:`gpi_cosim.config.load`
builds and everything downstream reads. The schema's constants live here too: the
default divergence limit, the most steps a run may take, the unit of every
scenario key (:data:`KEY_UNITS`, :func:`key_unit`), which the report labels axes with, and
the largest magnitude of every number (:func:`key_limit`).

Imports: control (the registry, for each kind's options and their units), fmi.archive
(the default unpacked-size limit), perturbations (the kinds' key units and value types)
and trajectory.
"""

from __future__ import annotations

import math
import pickle
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpi_cosim.control import CONTROLLERS
from gpi_cosim.fmi.archive import DEFAULT_MAX_UNPACKED_SIZE
from gpi_cosim.perturbations import KEY_UNITS as PERTURBATION_KEY_UNITS
from gpi_cosim.perturbations import Disturbance, ParameterJump, Sensor
from gpi_cosim.trajectory import SmoothStep

#: Default |error| [rad] that stops a run as diverged: a whole turn means the loop has
#: lost the link, however large the maneuver.
DIVERGENCE_LIMIT = 2 * math.pi
#: ``simulation.engine``: what runs the loop (:mod:`gpi_cosim.sim.native`); ``auto`` (the
#: default) takes the loop in C wherever the plant, the controller and the model allow it.
ENGINES = ("auto", "native", "python")

#: The top-level scenario keys that change no run's result, only how the scenario is
#: shown: a sweep's store leaves them out of what a resumed sweep must match
#: (:func:`gpi_cosim.batch.manifest.results_sha256`), so that a resume after an edit of
#: the ``description`` keeps the finished runs. ``name`` is not one: it names the
#: sweep's results (the default ``--out`` folder ``results/NAME``, manifest.json's
#: ``scenario``, the report's title), so a renamed scenario is another sweep.
DESCRIPTIVE_KEYS = ("description",)

#: The most communication steps one run may take: its trace is held in memory.
MAX_STEPS = 20_000_000

#: The unit of each scenario key that has one, by dotted key (the items of an array of
#: tables written ``events[].time``). ``controller.torque_limit`` is in the input's unit,
#: N·m for a torque (V for a voltage, N for a force: config names the model's). A
#: controller kind's own keys take theirs from the kind's ``scenario_options`` and a
#: perturbation kind's from its ``key_units``; a plant parameter's unit is the FMU's.
KEY_UNITS: dict[str, str] = {
    "plant.tolerance": "-", "plant.max_unpacked_size": "bytes",
    "plant.max_document_size": "bytes",
    "reference.initial": "rad", "reference.final": "rad",
    "reference.t_start": "s", "reference.t_end": "s",
    "controller.sample_period": "s", "controller.integrals": "count",
    "controller.delay": "samples", "controller.torque_limit": "N·m",
    "controller.design.wn": "rad per time unit", "controller.design.beta": "rad per time unit",
    "controller.design.chi": "-", "controller.design.bandwidth": "rad/s",
    "simulation.start_time": "s", "simulation.stop_time": "s", "simulation.substeps": "count",
    "simulation.divergence_limit": "rad", "simulation.settle_tolerance": "rad",
    **{f"controller.{key}": option.unit for kind in CONTROLLERS.values()
       for key, option in kind.scenario_options.items() if option.unit},
    **PERTURBATION_KEY_UNITS,
}

#: The keys in the loop's output unit: the schema says rad, which is m for a model whose
#: ``output_quantity`` is ``"position"`` (:func:`gpi_cosim.batch.units.swept_key_unit`).
OUTPUT_UNIT_KEYS = frozenset({"reference.initial", "reference.final",
                              "simulation.divergence_limit", "simulation.settle_tolerance"})

_ITEM_INDEX = re.compile(r"\[\d+\]")

#: The largest magnitude a scenario number may have, where neither its key
#: (:data:`KEY_LIMITS`) nor its unit (:data:`UNIT_LIMITS`) says otherwise: beyond any
#: experiment this tool runs, and small enough that the squares and products of a few
#: such numbers (a trajectory's duration², a model's m·l², a gain's ω0³) stay finite.
NUMBER_LIMIT = 1e12

#: The largest magnitude by unit: times within about 30 years, angles within about
#: 160 000 turns.
UNIT_LIMITS: dict[str, float] = {"s": 1e9, "rad": 1e6}

#: The largest seed of any random stream (``sensor.seed``, ``sweep.random.seed``,
#: ``tune --seed``): one range for every seed, the one numpy's legacy 32-bit Mersenne
#: twister (which scipy's differential_evolution may seed) accepts.
MAX_SEED = 2 ** 32 - 1

#: The largest value of the keys whose own meaning bounds them tighter (or looser).
KEY_LIMITS: dict[str, float] = {
    "plant.tolerance": 1.0,                      # a relative tolerance
    "plant.max_unpacked_size": 2.0 ** 50,        # 1 PiB
    "plant.max_document_size": 2.0 ** 30,        # 1 GiB: a document is read whole
    "controller.disturbance_order": 20,          # a polynomial of degree 19
    "sensor.counts_per_revolution": 2.0 ** 32,   # a 32-bit encoder
    "sensor.seed": MAX_SEED,
}


def key_unit(key: str) -> str | None:
    """The unit of a dotted scenario key, or None when the schema does not fix one.

    Parameters
    ----------
    key : str
        A dotted key such as ``controller.sample_period`` or ``events[0].factor``.

    Returns
    -------
    str or None
        None for keys whose unit is the FMU's (``plant.parameters.*``,
        ``events[i].value``) or that have none.

    Examples
    --------
    >>> key_unit("controller.sample_period"), key_unit("events[2].factor")
    ('s', '× nominal')
    """
    return KEY_UNITS.get(_ITEM_INDEX.sub("[]", key))


def key_limit(key: str) -> float:
    """The largest magnitude a dotted scenario key's number may have.

    Parameters
    ----------
    key : str
        A dotted key such as ``reference.t_end`` or ``controller.model.m``.

    Returns
    -------
    float
        :data:`KEY_LIMITS` of the key, else :data:`UNIT_LIMITS` of its unit, else
        :data:`NUMBER_LIMIT`.

    Examples
    --------
    >>> key_limit("reference.t_end"), key_limit("plant.tolerance"), key_limit("plant.parameters.m")
    (1000000000.0, 1.0, 1000000000000.0)
    """
    key = _ITEM_INDEX.sub("[]", key)
    if key in KEY_LIMITS:
        return float(KEY_LIMITS[key])
    return UNIT_LIMITS.get(KEY_UNITS.get(key), NUMBER_LIMIT)


@dataclass(frozen=True)
class PlantRoles:
    """Which FMU variables play which part in the loop.

    Attributes
    ----------
    input, output : str
        The control input (torque, voltage or force) and the measured angle.
    velocity : str or None
        The angle's derivative y', if the FMU outputs it.
    derivatives : tuple of str
        The FMU outputs giving ``y', y'', …`` for the measured-derivatives baseline of
        an order-n model; ``(velocity,)`` when empty.
    disturbance : str or None
        The disturbance torque input.
    record : tuple of str
        Further outputs recorded in the trace.
    nominal_model : str
        The controller's default nominal model (a key of ``gpi_cosim.models.MODELS``).
    """

    input: str
    output: str
    velocity: str | None = None
    disturbance: str | None = None
    record: tuple[str, ...] = ()
    nominal_model: str = "single_link"
    derivatives: tuple[str, ...] = ()

    def measured_derivatives(self) -> tuple[tuple[str, str], ...]:
        """``(scenario key, FMU name)`` of each measured derivative y', y'', …, in order."""
        if self.derivatives:
            return tuple((f"plant.derivatives[{i}]", name)
                         for i, name in enumerate(self.derivatives))
        return (("plant.velocity", self.velocity),) if self.velocity else ()


@dataclass(frozen=True)
class PlantSpec:
    """The plant: a built-in or third-party FMU and how it is opened.

    Attributes
    ----------
    model : str or None
        Built-in plant name (a folder of ``fmus/``), or None for ``fmu`` or ``system``.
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
    max_unpacked_size : int
        The most bytes the FMU archive's members may unpack to; 1 GiB by default
        (:data:`gpi_cosim.fmi.archive.DEFAULT_MAX_UNPACKED_SIZE`).
    system : System or None
        A system of FMUs (``plant.system`` or ``plant.components``) instead of one FMU;
        the roles and ``parameters`` name its variables by dotted path.
    coupling : {"gauss-seidel", "jacobi"}
        How a system's CS components are stepped.
    """

    model: str | None
    fmu: Path | None
    fmi_version: int
    interface: str
    roles: PlantRoles
    parameters: dict[str, float] = field(default_factory=dict)
    tolerance: float = 1e-11
    max_unpacked_size: int = DEFAULT_MAX_UNPACKED_SIZE
    system: Any = None
    coupling: str = "gauss-seidel"


@dataclass(frozen=True)
class ControllerSpec:
    """The controller and its design.

    A kind's own keys (``reconstructor`` of ``gpi``; ``observer_speed`` and
    ``observer_initial_velocity`` of ``observer``) are in :attr:`options`, and read as
    attributes too: ``spec.reconstructor``.

    Attributes
    ----------
    kind : str
        A key of :data:`gpi_cosim.control.CONTROLLERS`.
    sample_period : float
        h [s].
    integrals : int
        Iterated error integrals m (0: law 2.9, 1: the paper's law).
    delay : int
        Computation delay in samples (0 or 1).
    torque_limits : tuple of float
        Saturation (low, high), in the input's SI unit (N·m, V or N).
    model : object
        The nominal model the controller is built on.
    gains : tuple of float
        ``(k_{n+m−1}, …, k_0)`` in physical time, Hurwitz; n the model's order.
    options : dict
        The kind's ``scenario_options``, key -> value (the default when not given).
    bandwidth : float or None
        ``controller.design.bandwidth`` [rad/s], when the design gave it: every tracking
        pole at −bandwidth, and the observers' at −observer_speed · bandwidth.
    model_mismatch : tuple of str
        One line per parameter of the plant's own nominal model that the scenario sets
        apart from the plant's value (``controller.model.K = 90.0 differs from the
        plant's K = 96.0 (a nominal-model mismatch)``); run, sweep, export and check say them.
    """

    kind: str
    sample_period: float
    integrals: int
    delay: int
    torque_limits: tuple[float, float]
    model: Any
    gains: tuple[float, ...]
    options: dict[str, Any] = field(default_factory=dict)
    bandwidth: float | None = None
    model_mismatch: tuple[str, ...] = ()

    def __getattr__(self, name: str) -> Any:
        """A controller option as an attribute: this kind's value, else the default of
        the kind that declares it (``spec.observer_speed`` of a ``gpi`` spec is 5.0)."""
        options = self.__dict__.get("options")
        if options is not None and name in options:
            return options[name]
        for kind in CONTROLLERS.values():
            if name in kind.scenario_options:
                return kind.scenario_options[name].default
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __reduce_ex__(self, protocol):
        """Pickle a spec whose model is a user's ``module:Class`` with the folder the
        module was imported from, put on ``sys.path`` while the model unpickles (a sweep
        worker, the check process or any other fresh process finds the module)."""
        folder = _module_root(type(self.model))
        if folder is None:
            return super().__reduce_ex__(protocol)
        return _unpickle_with_folder, (folder, pickle.dumps(dict(self.__dict__), protocol))


def _module_root(cls: type) -> str | None:
    """The ``sys.path`` folder a user's model class's module was imported from; None for
    gpi-cosim's own models (and classes without a file)."""
    module = sys.modules.get(cls.__module__)
    file = getattr(module, "__file__", None)
    if cls.__module__.split(".")[0] in ("gpi_cosim", "builtins") or not file:
        return None
    depth = cls.__module__.count(".") + (Path(file).name == "__init__.py")
    return str(Path(file).resolve().parents[depth])


def _unpickle_with_folder(folder: str, data: bytes) -> ControllerSpec:
    """The spec whose fields ``data`` pickles, unpickled with ``folder`` on ``sys.path``
    (which is left as it was)."""
    added = folder not in sys.path
    if added:
        sys.path.append(folder)
    try:
        fields = pickle.loads(data)
    finally:
        if added and folder in sys.path:
            sys.path.remove(folder)
    spec = object.__new__(ControllerSpec)
    spec.__dict__.update(fields)  # as pickle restores a frozen dataclass
    return spec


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
    settle_tolerance : float or None
        [rad] A run that reaches its stop time is ``ok`` only if its final |error| is
        below this and no longer growing, else ``lost``
        (:func:`gpi_cosim.sim.verdict.verdict`); None: the default of
        :func:`gpi_cosim.sim.verdict.default_settle_tolerance` (a fraction of the
        reference's amplitude |final − initial|, with a floor).
    engine : {"auto", "native", "python"}
        What runs the loop (:data:`ENGINES`, :mod:`gpi_cosim.sim.native`): the loop in C, the
        Python loop, or C wherever the plant, the controller and the model allow it.
    """

    start_time: float
    stop_time: float
    substeps: int = 1
    divergence_limit: float = DIVERGENCE_LIMIT
    settle_tolerance: float | None = None
    engine: str = "auto"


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
    description : str
    perturbations : dict
        Each perturbation kind's validated value, by its top-level key: ``events``
        (tuple of ParameterJump), ``disturbance`` and ``sensor`` (or None).
    sweep : dict
        The raw ``[sweep]`` table, expanded by :func:`gpi_cosim.batch.plan.plan_sweep`.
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
    perturbations: dict[str, Any] = field(default_factory=dict)
    sweep: dict = field(default_factory=dict)

    @property
    def events(self) -> tuple[ParameterJump, ...]:
        """Parameter jumps, in time order."""
        return self.perturbations.get("events", ())

    @property
    def disturbance(self) -> Disturbance | None:
        """Torque on the plant's disturbance input, or None."""
        return self.perturbations.get("disturbance")

    @property
    def sensor(self) -> Sensor | None:
        """Noise and quantization of the measured angle, or None."""
        return self.perturbations.get("sensor")
