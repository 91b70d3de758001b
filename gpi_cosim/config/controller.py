"""Reading the ``[controller]`` table: the nominal model, its order, the gains and the kind.

:func:`read_controller` builds the :class:`~gpi_cosim.config.schema.ControllerSpec` of a
scenario. Its nominal model is a built-in one of :data:`gpi_cosim.models.MODELS` (the
plant's own by default: the plant as the scenario sets it, ``plant.parameters`` included,
since a built-in model takes its plant's names; a ``[controller.model]`` key that differs
is a stated mismatch) or a user's ``package.module:Class``. The model's order n sets
the rest: ``controller.integrals`` defaults to n − 1, the gains are those of a Hurwitz
polynomial of degree n + m, the reference must be n times differentiable, and the
measured-derivatives baseline needs n − 1 plant outputs. Every kind is built once here,
so that what its constructor refuses is a one-line error at load, not mid-sweep.

Imports: config.keys (the keys each table accepts), config.reader, config.plugin,
config.schema, control (the registry and the
gain design), errors, fmi.units (the input quantities), models, trajectory.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from gpi_cosim.config.keys import KEYS, model_field_type, table_keys
from gpi_cosim.config.plugin import is_user_model_kind, user_model
from gpi_cosim.config.reader import Reader, parameter_unit
from gpi_cosim.config.schema import ControllerSpec, PlantSpec, key_limit, key_unit
from gpi_cosim.control import CONTROLLERS, Controller
from gpi_cosim.control.design import (
    damped_coefficients,
    in_both_times,
    poles_design,
    repeated_pole_coefficients,
    require_hurwitz,
)
from gpi_cosim.errors import ScenarioError
from gpi_cosim.fmi.units import label_unit
from gpi_cosim.models import MODELS
from gpi_cosim.models.base import (
    INPUT_QUANTITIES,
    OUTPUT_QUANTITIES,
    RENAMED_IN,
    ParameterError,
    input_quantity,
    model_order,
    output_quantity,
)
from gpi_cosim.trajectory import SMOOTH_STEP_SMOOTHNESS

#: ``controller.design``'s damped design when a key is not given: χ [-], ωn and β [rad
#: per time unit], the paper's.
DAMPED_DEFAULTS = {key: KEYS[f"controller.design.{key}"].default for key in ("chi", "wn", "beta")}
#: The keys of the [controller] table that every kind reads
#: (:data:`gpi_cosim.config.keys.KEYS`).
CONTROLLER_KEYS = table_keys("controller")


def _built_in_model(read: Reader, kind: str, values: dict):
    """``MODELS[kind]`` built from ``values``: its int fields (``order``) as integers, its
    string fields as one of the class's ``choices``, its tuple fields as lists of
    numbers, the others as numbers, required where the class has no default. A parameter of an
    earlier version (the class's ``renamed_parameters``) is refused with its new name."""
    cls = MODELS[kind]
    for old, new in getattr(cls, "renamed_parameters", {}).items():
        if old in values:
            raise read.error(f"controller.model.{old}", f"renamed to {new} in {RENAMED_IN} "
                             f"(the plant's name): write controller.model.{new}")
    fields = {field.name: field for field in dataclasses.fields(cls)}  # no ClassVars
    read.table(values, "controller.model", ("kind",) + tuple(fields))
    signed = getattr(cls, "signed_parameters", ())
    arguments = {}
    for name in values:
        if name == "kind":
            continue
        value_type = model_field_type(cls, fields[name])
        if value_type == "integer":
            arguments[name] = read.integer(values, name, "controller.model",
                                           fields[name].default, getattr(cls, "orders", None))
        elif value_type == "string":
            arguments[name] = read.choice(values, name, "controller.model",
                                          fields[name].default, cls.choices[name])
        elif value_type == "list of numbers":
            arguments[name] = _number_list(read, values[name], f"controller.model.{name}",
                                           parameter_unit(cls, name))
        else:
            arguments[name] = read.number(values, name, "controller.model",
                                          positive=name not in signed,
                                          unit=parameter_unit(cls, name))
    for name, field in fields.items():
        if name not in arguments and field.default is dataclasses.MISSING:
            unit = parameter_unit(cls, name)
            raise read.error(f"controller.model.{name}", f"is required by the {kind} model: "
                             f"give it{f' in {unit}' if unit else ''}")
    try:
        return cls(**arguments)
    except ParameterError as error:
        raise read.error(f"controller.model.{error.key}", str(error)) from None


def _number_list(read: Reader, values: Any, path: str, unit: str | None) -> tuple[float, ...]:
    """A model's list-valued key (``controller.model.a``): finite numbers, as a tuple."""
    if not isinstance(values, list):
        shown = f" [{unit}]" if unit else ""
        raise read.error(path, f"must be a list of numbers{shown}, got {values!r}")
    return tuple(_numbers(read, path, values, complex_ok=False))


def _model_parameters(kind: str) -> dict[str, Any]:
    """The number parameters of the built-in model ``kind`` and their defaults (for a
    plant's own model, the plant's start values: its model.toml)."""
    return {field.name: field.default for field in dataclasses.fields(MODELS[kind])
            if field.type not in ("int", int)}


def plant_nominal_parameters(plant: PlantSpec) -> dict[str, float]:
    """What the scenario sets of the plant's own nominal model's parameters: the values of
    ``plant.parameters`` under the model's names (which are the FMU's); empty for a plant
    without a nominal model (a third-party FMU, a system)."""
    if plant.roles.nominal_model not in MODELS:
        return {}
    names = _model_parameters(plant.roles.nominal_model)
    return {name: value for name, value in plant.parameters.items() if name in names}


def model_mismatch(kind: str, plant: PlantSpec, model) -> tuple[str, ...]:
    """One line per parameter of the plant's own nominal ``model`` that differs from the
    plant's value (``plant.parameters``, else its model.toml start value): a deliberate
    nominal-model mismatch, which run, sweep, export and check state."""
    lines = []
    for name, default in _model_parameters(kind).items():
        value, plant_value = getattr(model, name), plant.parameters.get(name, default)
        if value != plant_value:
            lines.append(f"controller.model.{name} = {value!r} differs from the plant's "
                         f"{name} = {plant_value!r} (a nominal-model mismatch)")
    return tuple(lines)


def _nominal_model(read: Reader, table: dict, plant: PlantSpec, folder: Path | None):
    """The controller's nominal model and its stated mismatch with the plant.

    Without ``controller.model.kind``, or with the plant's own kind, the model is the
    plant's own, built from the plant as the scenario sets it
    (:func:`plant_nominal_parameters`) with the table's keys changed
    (:func:`model_mismatch` states each). With another kind, the ``[controller.model]``
    table is the whole model.
    """
    roles = plant.roles
    model_table = read.table(table.get("model"), "controller.model", None)
    if not roles.nominal_model and "kind" not in model_table:
        raise read.error("controller.model.kind", "is required for a third-party FMU: one of "
                         f"{', '.join(MODELS)}, or package.module:Class")
    kind = model_table.get("kind", roles.nominal_model)
    parameters = {k: v for k, v in model_table.items() if k != "kind"}
    if is_user_model_kind(kind):
        return user_model(read, kind, parameters, folder), ()
    kind = read.choice(model_table, "kind", "controller.model", roles.nominal_model,
                       tuple(MODELS))
    if kind != roles.nominal_model:
        return _built_in_model(read, kind, parameters), ()
    model = _built_in_model(read, kind, plant_nominal_parameters(plant) | parameters)
    return model, model_mismatch(kind, plant, model)


def _check_order(read: Reader, table: dict, model, plant: PlantSpec, kind: str) -> int:
    """n of the model, checked against the reference, the input and the measured outputs."""
    n = model_order(model)
    key = "controller.model.order" if "order" in table.get("model", {}) else \
        "controller.model.kind"
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise read.error(key, f"the model's order must be an integer >= 1, got {n!r}")
    if n > SMOOTH_STEP_SMOOTHNESS:
        raise read.error(key, f"an order-{n} model needs a reference {n} times "
                         "differentiable, and the smooth step (reference.kind = "
                         f"\"smooth_step\", paper 2.14) is only C{SMOOTH_STEP_SMOOTHNESS}: "
                         f"use a model of order {SMOOTH_STEP_SMOOTHNESS} or less")
    quantity = input_quantity(model)
    if quantity not in INPUT_QUANTITIES:
        raise read.error("controller.model.kind", f"the model's input_quantity must be one of "
                         f"{', '.join(INPUT_QUANTITIES)}, got {quantity!r}")
    output = output_quantity(model)
    if output not in OUTPUT_QUANTITIES:
        raise read.error("controller.model.kind", f"the model's output_quantity must be one "
                         f"of {', '.join(OUTPUT_QUANTITIES)}, got {output!r}")
    if CONTROLLERS[kind].needs_velocity:
        measured = plant.roles.measured_derivatives()
        if len(measured) < n - 1:
            raise read.error("plant.derivatives" if n > 2 else "plant.velocity",
                             f"{kind} reads the plant's derivatives y', …, y^({n - 1}) of an "
                             f"order-{n} model: name {n - 1} FMU output(s) in "
                             "plant.derivatives (plant.velocity is the first)")
    return n


def _gains(read: Reader, table: dict, model, order: int, integrals: int) -> tuple[float, ...]:
    gains, both = design_gains(read, table, model, order, integrals)
    try:
        for name, coefficients in both.items():
            require_hurwitz(coefficients, time=name)
    except ScenarioError as error:
        raise error.copy_with(source=error.source or read.source) from None
    return gains


def design_gains(read: Reader, table: dict, model, order: int,
                 integrals: int) -> tuple[tuple[float, ...], dict]:
    """The gains of a ``[controller]`` table's design, before their Hurwitz test.

    Returns
    -------
    (tuple of float, dict)
        The gains k_{n+m-1} … k_0 in physical time, and p(s)'s coefficients in each time
        (``{"normalized": …, "physical": …}``, :func:`~gpi_cosim.control.design.in_both_times`).

    Raises
    ------
    ScenarioError
        For a design that is not one, or gains that overflow or are not finite.
    """
    design = read.table(table.get("design"), "controller.design",
                        table_keys("controller.design"))
    time = read.choice(design, "time", "controller.design", "normalized",
                       ("normalized", "physical"))
    given = [k for k in ("gains", "poles", "bandwidth") if k in design]
    if len(given) > 1 or (given and any(k in design for k in ("chi", "wn", "beta"))):
        raise read.error("controller.design", "give one of (chi, wn, beta), gains, poles or "
                         "bandwidth")
    degree = order + integrals
    try:
        if given == ["bandwidth"]:  # in physical time, whatever design.time says
            bandwidth = read.number(design, "bandwidth", "controller.design", positive=True)
            time = "physical"
            own = repeated_pole_coefficients(bandwidth, degree)
        elif given:
            own = _listed_design(read, given[0], design[given[0]], order, integrals)
        else:
            own = damped_coefficients(*(read.number(design, key, "controller.design", default)
                                        for key, default in DAMPED_DEFAULTS.items()),
                                      integrals, order)
        # p(s) in both times: the margin is relative, but each rounds its own way
        both = in_both_times(own, time, model.natural_frequency)
    except (OverflowError, ArithmeticError):
        raise read.error("controller.design", "the gains overflow", "choose smaller values") \
            from None
    for name, coefficients in both.items():  # a few numbers: math, not NumPy, is quick
        if not all(map(math.isfinite, listed := coefficients.tolist())):
            raise read.error("controller.design", f"the gains {tuple(listed)} "
                             f"in {name} time are not finite", "choose smaller values")
    return tuple(both["physical"].tolist()), both


def _listed_design(read: Reader, key: str, values: Any, order: int,
                   integrals: int) -> tuple[float, ...]:
    """Gains from ``design.gains``, or from ``design.poles`` (complex ones as "-1+2j")."""
    path = f"controller.design.{key}"
    degree = order + integrals
    if not isinstance(values, list) or len(values) != degree:
        raise read.error(path, f"must be a list of {degree} values (p(s) of degree n + m = "
                         f"{order} + {integrals}), got {values!r}")
    numbers = _numbers(read, path, values, complex_ok=key == "poles")
    if key == "gains":
        return tuple(float(v) for v in numbers)
    try:
        return poles_design(numbers)
    except ValueError as error:
        raise read.error(path, f"{error}, e.g. [\"-1+2j\", \"-1-2j\", -3]") from None


def _numbers(read: Reader, path: str, values: list, complex_ok: bool) -> list:
    """The finite numbers of a TOML list; complex ones as strings ("-1+2j") if allowed."""
    numbers = []
    for value in values:
        try:
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                raise ValueError
            number = complex(value.replace(" ", "")) if isinstance(value, str) else \
                float(value)
        except (ValueError, OverflowError):
            raise read.error(path, f"{value!r} is not a number" + (
                " (complex poles as strings, e.g. \"-1+2j\")" if complex_ok else "")) \
                from None
        if not (math.isfinite(number.real) and math.isfinite(number.imag)):
            raise read.error(path, f"{value!r} is not finite")
        if not complex_ok and isinstance(number, complex):
            raise read.error(path, f"gains are real numbers, got {value!r}")
        numbers.append(number)
    return numbers


def option_keys() -> tuple[str, ...]:
    """Every registered kind's own keys, in registry order: a sweep may zip kinds with
    one shared table, so a key of another kind is allowed (validated, then unused)."""
    keys = [key for kind in CONTROLLERS.values() for key in kind.scenario_options]
    return tuple(dict.fromkeys(keys))


def _kind_options(read: Reader, table: dict, kind: str) -> dict[str, Any]:
    """The kind's ``scenario_options`` read from ``table``; given keys of other kinds
    are checked the same way and dropped."""
    values = {}
    for name, cls in CONTROLLERS.items():
        for key, option in cls.scenario_options.items():
            if name != kind and key not in table:
                continue
            if option.choices is not None:
                value = read.choice(table, key, "controller", option.default, option.choices)
            elif option.poles:
                raw = table.get(key, [])
                if not isinstance(raw, list):
                    raise read.error(f"controller.{key}", f"must be a list of poles [rad/s], "
                                     f"got {raw!r}")
                value = tuple(_numbers(read, f"controller.{key}", raw, complex_ok=True))
            elif type(option.default) is int:  # a count (disturbance_order); 2.0 is 2
                given = table.get(key)
                whole = {key: int(given)} if isinstance(given, float) and given.is_integer() \
                    else table
                value = read.integer(whole, key, "controller", option.default,
                                     minimum=1 if option.positive else None)
            else:
                value = read.number(table, key, "controller", option.default,
                                    positive=option.positive)
            if name == kind:
                values[key] = value
    return values


def _torque_limits(read: Reader, table: dict, unit: str) -> tuple[float, float]:
    """``controller.torque_limit``: symmetric (a number) or ``[low, high]``, in the
    input's SI ``unit`` (N·m, V or N)."""
    limit = table.get("torque_limit", math.inf)
    if isinstance(limit, list) and len(limit) == 2:
        limits = tuple(read.number(dict(enumerate(limit)), i, "controller.torque_limit",
                                   unit=unit) for i in range(2))
    else:
        limit = read.number(table, "torque_limit", "controller", math.inf, positive=True,
                            unit=unit)
        limits = (-limit, limit)
    if not limits[0] < limits[1]:
        raise read.error("controller.torque_limit", f"low must be below high, got {limits}")
    return limits


def read_controller(read: Reader, data: dict, plant: PlantSpec,
                    folder: Path | None) -> ControllerSpec:
    """The scenario's validated ``[controller]`` table.

    Raises
    ------
    ScenarioError
        Naming the file, the dotted key and the fix.
    """
    table = read.table(data.get("controller"), "controller", CONTROLLER_KEYS + option_keys())
    kind = read.choice(table, "kind", "controller", "gpi", tuple(CONTROLLERS))
    if CONTROLLERS[kind].needs_velocity and not plant.roles.measured_derivatives():
        raise read.error("controller.kind", f"{kind} reads the plant's velocity: set "
                         "plant.velocity (or plant.derivatives) to the FMU output(s) that "
                         "give it")
    model, mismatch = _nominal_model(read, table, plant, folder)
    order = _check_order(read, table, model, plant, kind)
    integrals = read.integer(table, "integrals", "controller",
                             CONTROLLERS[kind].default_integrals(order), range(0, 6))
    spec = ControllerSpec(
        kind=kind,
        sample_period=read.number(table, "sample_period", "controller", 1e-3, positive=True),
        integrals=integrals,
        delay=read.integer(table, "delay", "controller", 0, (0, 1)),
        torque_limits=_torque_limits(read, table, label_unit(input_quantity(model))),
        model=model,
        gains=_gains(read, table, model, order, integrals),
        options=_kind_options(read, table, kind),
        bandwidth=_bandwidth(table),
        model_mismatch=mismatch,
    )
    try:
        Controller.from_spec(spec)
    except ScenarioError as error:
        raise error.copy_with(source=error.source or read.source) from None
    except ValueError as error:  # a kind's constructor refusing its options: "key: ..."
        raise read.error("controller", str(error)) from None
    return spec


def _bandwidth(table: dict) -> float | None:
    """``controller.design.bandwidth`` [rad/s] of a ``[controller]`` table, or None."""
    design = table.get("design", {})
    bandwidth = design.get("bandwidth") if isinstance(design, dict) else None
    return float(bandwidth) if bandwidth is not None else None


def with_design(data: dict, spec: ControllerSpec, label: str) -> ControllerSpec:
    """``spec``, validated, with the design of ``data``'s ``[controller]`` table instead:
    what :func:`read_controller` gives for ``data``, without its Hurwitz and gain checks.

    For a sweep's runs that differ from ``spec``'s run only in the numbers of
    ``controller.design`` and whose Hurwitz and gain checks are done already, many
    designs at a time (:class:`gpi_cosim.batch.designs.DesignBatch`): the gains are
    those same numbers' (:func:`design_gains`, the arithmetic of :func:`read_controller`),
    the rest of the controller is ``spec``'s.

    Parameters
    ----------
    data : dict
        The run's raw scenario.
    spec : ControllerSpec
        The validated controller of a run with the same keys.
    label : str
        The scenario's name in an error (the source).
    """
    table = data["controller"]
    gains, _ = design_gains(Reader(label, key_unit, key_limit), table, spec.model,
                            model_order(spec.model), spec.integrals)
    return dataclasses.replace(spec, gains=gains, bandwidth=_bandwidth(table))
