"""The unit of every column of a run's trace and of every metric: what ``units.json`` holds.

``gpi-cosim run`` writes ``trace.csv`` and ``metrics.json`` unchanged (so every reader
of their columns and keys keeps working) and beside them ``units.json``::

    {"trace.csv": {"time": "s", "reference": "rad", …, "control": "V", …},
     "metrics.json": {"iae": "rad·s", …, "peak_abs_control": "V", "status": "-", …}}

A sidecar rather than a second header row (which ``pandas.read_csv`` would read as the
first data row) or a ``units`` key inside metrics.json (which a reader that takes every
key of metrics.json for a metric would trip on): one small file states the units of
both, and neither file changes shape.

Units are written as figures label them (``N·m``, ``rad/s²``, :func:`metric_unit`),
except a recorded plant variable's, which is the unit name its FMU declares (e.g.
``N.m``, a name of its ``UnitDefinitions``), since the trace holds it in the FMU's
units. :data:`NO_UNIT` (``"-"``) marks a value without one: the ``status`` label, or a
variable whose FMU (or a plug-in model's derived signal, without a ``derived_units``
mapping) declares none, or whose FMU can no longer be read.

Imports: errors, fmi.units (the output's units), models.base (the output quantity),
perturbations (the disturbance's unit), sim.metrics, system.fmu_units
(an FMU's declared units, on use), config (the Scenario type only).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from gpi_cosim.errors import GpiCosimError
from gpi_cosim.fmi.units import output_unit
from gpi_cosim.models.base import output_quantity
from gpi_cosim.perturbations import KEY_UNITS as PERTURBATION_KEY_UNITS
from gpi_cosim.sim.metrics import METRIC_KEYS, metric_unit

if TYPE_CHECKING:
    from gpi_cosim.config.load import Scenario

#: The unit of a value that has none (a label), or whose source declares none.
NO_UNIT = "-"
#: The unit of every trace column the loop itself writes, besides ``control`` (the
#: input's unit) and the plant's recorded variables (their FMU's units), for a loop
#: whose output is an angle; :func:`loop_units` gives them for either output quantity.
LOOP_UNITS = {
    "time": "s",
    "reference": "rad",
    "output": "rad",
    "error": "rad",
    "velocity_estimate": "rad/s",
    "measured": "rad",
    "disturbance": PERTURBATION_KEY_UNITS["disturbance.amplitude"],  # the torque it adds
}
#: The columns of :data:`LOOP_UNITS` in the output's unit (0) or its rate's (1).
_OUTPUT_COLUMNS = {"reference": 0, "output": 0, "error": 0, "measured": 0,
                   "velocity_estimate": 1}


def loop_units(quantity: str = "angle") -> dict[str, str]:
    """:data:`LOOP_UNITS` for a loop whose output is ``quantity`` (``"angle"`` or
    ``"position"``, the nominal model's ``output_quantity``).

    Examples
    --------
    >>> loop_units("position")["error"], loop_units("position")["velocity_estimate"]
    ('m', 'm/s')
    """
    return {name: output_unit(quantity, _OUTPUT_COLUMNS[name]) if name in _OUTPUT_COLUMNS
            else unit for name, unit in LOOP_UNITS.items()}


#: The name of the units file beside trace.csv and metrics.json.
UNITS_FILE = "units.json"


def metrics_units(input_unit: str, output_unit: str = "rad") -> dict[str, str]:
    """The unit of every key of :attr:`SimulationResult.metrics` (metrics.json).

    Parameters
    ----------
    input_unit : str
        The loop's input unit (N·m, V or N), of ``peak_abs_control`` and ``rms_control``.
    output_unit : str
        The loop's output unit (rad, or m for a position), of the error metrics.

    Examples
    --------
    >>> metrics_units("V")["rms_control"], metrics_units("V")["diverged_at"]
    ('V', 's')
    >>> metrics_units("N", "m")["iae"]
    'm·s'
    """
    units = {key: metric_unit(key, input_unit, output_unit) for key in METRIC_KEYS}
    return {**units, "status": NO_UNIT, "diverged_at": "s"}


def trace_units(scenario: Scenario, columns, input_unit: str) -> dict[str, str]:
    """The unit of every trace column in ``columns``, in their order.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario: its model's derived signals (``derived_units``) and its
        plant's FMU (or built-in plant, or system of FMUs) for the recorded variables.
    columns : iterable of str
        The trace's columns.
    input_unit : str
        The unit of ``control`` (:func:`gpi_cosim.sim.result.input_unit`).

    Returns
    -------
    dict of str to str
        :func:`loop_units` of the model's output quantity, ``control``: ``input_unit``,
        the model's derived signals' units, and each recorded variable's FMU unit
        (:data:`NO_UNIT` if none).

    Examples
    --------
    A plug-in model states its derived signals' units as a class attribute
    ``derived_units = {"current_nominal": "A"}`` beside its ``derived_signals``.
    """
    derived = getattr(scenario.controller.model, "derived_units", {}) or {}
    declared = plant_units(scenario)
    loop = loop_units(output_quantity(scenario.controller.model))
    units = {}
    for name in columns:
        if name == "control":
            units[name] = input_unit
        elif name in loop:
            units[name] = loop[name]
        elif name in derived:
            units[name] = derived[name]
        else:
            try:
                units[name] = declared(name) or NO_UNIT
            except GpiCosimError:  # the FMU is gone since the run: say nothing wrong
                units[name] = NO_UNIT
    return units


def plant_units(scenario: Scenario):
    """``unit(name) -> str or None``: the unit the plant declares for variable ``name``
    (a system's ``component.variable`` by its component's FMU), read on first use.

    Raises
    ------
    ScenarioError
        When called, if the FMU cannot be read.
    """
    from gpi_cosim.system.fmu_units import declared_units

    spec = scenario.plant
    cache: dict = {}

    def units_of(key, fmu, model):
        if key not in cache:
            cache[key] = declared_units(fmu, model, spec.max_unpacked_size).units
        return cache[key]

    def unit(name: str) -> str | None:
        if spec.system is None:
            return units_of(None, spec.fmu, spec.model).get(name)
        paths = [c for c in spec.system.components if name.startswith(c.path + ".")]
        if not paths:
            return None
        component = max(paths, key=lambda c: len(c.path))
        return units_of(component.path, component.fmu, component.model).get(
            name[len(component.path) + 1:])

    return unit
