"""The unit of every column of a sweep's runs.parquet, and of a swept key.

:func:`column_units` gives ``{column: unit}`` for the columns of runs.parquet: a swept
key's by :func:`swept_key_unit`, each metric's by
:func:`~gpi_cosim.sim.metrics.metric_unit` in the loop's input unit, ``diverged_at``
in s and :data:`~gpi_cosim.sim.units.NO_UNIT` (``"-"``) for ``run_id``, ``status``,
``error`` and a key without a unit. :func:`~gpi_cosim.batch.store.build_manifest`
keeps them in manifest.json's ``units``, and runs.parquet carries them as each field's
metadata ``unit`` (:func:`field_metadata`), which readers of the columns' data
(pandas, pyarrow) do not see unless they ask for the schema.

Imports: errors, config (the keys' units, a model parameter's unit), sim.metrics, sim.result
(the input's unit), sim.units (the plant's declared units), batch.rows.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from gpi_cosim.batch.rows import RESULT_COLUMNS
from gpi_cosim.config.reader import parameter_unit
from gpi_cosim.config.schema import OUTPUT_UNIT_KEYS, key_unit
from gpi_cosim.errors import GpiCosimError
from gpi_cosim.sim.metrics import METRIC_KEYS, metric_unit
from gpi_cosim.sim.result import input_unit, loop_output_unit
from gpi_cosim.sim.units import NO_UNIT, plant_units

if TYPE_CHECKING:
    from gpi_cosim.config.load import Scenario


def swept_key_unit(key: str, input_unit: str, fmu_unit: Callable[[str], str | None],
                   model: type | None, output_unit: str) -> str | None:
    """The unit of a swept dotted key, or None where nothing states one.

    Parameters
    ----------
    key : str
        e.g. ``controller.sample_period``, ``plant.parameters.m``, ``events[0].factor``.
    input_unit : str
        The loop's input unit, of ``controller.torque_limit``.
    fmu_unit : callable
        ``fmu_unit(variable) -> str or None``: the unit the plant's FMU declares, for a
        ``plant.parameters.*`` key.
    model : type or None
        The nominal model's class, whose docstring states its parameters' units, for a
        ``controller.model.*`` key.
    output_unit : str
        The loop's output unit (rad, or m), of the reference's values and the limits
        (:data:`~gpi_cosim.config.schema.OUTPUT_UNIT_KEYS`).

    Returns
    -------
    str or None
        The schema's unit (:func:`~gpi_cosim.config.schema.key_unit`), the FMU's, the
        model's, or None.
    """
    if key == "controller.torque_limit":
        return input_unit
    if key in OUTPUT_UNIT_KEYS:
        return output_unit
    unit = key_unit(key)
    if unit is not None:
        return unit
    if key.startswith("plant.parameters."):
        return fmu_unit(key[len("plant.parameters."):])
    if key.startswith("controller.model.") and model is not None:
        return parameter_unit(model, key.rsplit(".", 1)[1])
    return None


def column_units(scenario: Scenario, keys) -> dict[str, str]:
    """``{column: unit}`` of the runs.parquet of a sweep of ``scenario`` over ``keys``,
    in the table's column order (``run_id``, the keys, the result columns)."""
    unit, output = input_unit(scenario), loop_output_unit(scenario)
    declared = plant_units(scenario)

    def fmu_unit(name: str) -> str | None:
        try:
            return declared(name)
        except GpiCosimError:  # an FMU that cannot be read: the sweep's runs say why
            return None

    model = type(scenario.controller.model)
    units = {"run_id": NO_UNIT}
    for key in keys:
        units[key] = swept_key_unit(key, unit, fmu_unit, model, output) or NO_UNIT
    disturbance = scenario.perturbations.get("disturbance")
    if "disturbance.amplitude" in units and disturbance is not None:  # a ramp's is a rate
        units["disturbance.amplitude"] = "N·m, or N·m/s for a ramp" \
            if "disturbance.kind" in units else disturbance.amplitude_unit
    for name in RESULT_COLUMNS[1:]:
        units[name] = metric_unit(name, unit, output) if name in METRIC_KEYS else \
            "s" if name == "diverged_at" else NO_UNIT
    return units


def field_metadata(units: dict[str, str], name: str) -> dict[bytes, bytes] | None:
    """The Parquet field metadata of column ``name``: ``{b"unit": unit}`` (UTF-8), or
    None if ``units`` does not list it."""
    unit = units.get(name)
    return None if unit is None else {b"unit": unit.encode()}
