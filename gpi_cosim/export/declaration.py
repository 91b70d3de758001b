"""What an exported controller FMU declares and computes: its ``model.toml`` and ``model.c``.

The controller FMU is built like a plant (:mod:`gpi_cosim.fmi.build`): a ``model.toml``
declares every variable once, ``model.c`` holds what is particular to it, and the FMI
layer of ``fmus/common/`` does the rest. It is a *sampled* model (``model.fixed_step``):
no continuous states, Co-Simulation only, every doStep one sample period. This module
writes both files from a scenario's controller:

- the **inputs**: the measured angle ``y`` in the plant output's unit, the measured
  derivatives ``dy, d2y, …`` in theirs (``measured_velocity`` only), and with an external
  reference ``y_ref, dy_ref, …, d{n}y_ref`` [rad, rad/s, …];
- the **outputs**: the input ``u`` in the plant input's unit, depending directly on the
  inputs (a sampled controller's output at t_k is computed from y(t_k)), the velocity
  estimate [rad/s] and, for ``gpi_observer``, the disturbance estimate [rad/s^n];
- the **parameters**: the gains ``k{n+m−1} … k0`` and the input limits ``u_min``,
  ``u_max`` (tunable), the ``sample_period`` (fixed: the only step), the smooth step's
  ``reference_*`` (fixed) and the observer poles (fixed, [rad/s]);
- the **memory**: discrete locals in the layout of ``fmus/controller/gpi_controller.c``.

``model.c`` is the nominal model's ``terms`` in C (the model's ``c_terms()`` hook,
:mod:`gpi_cosim.models.base`) and a ``GpiConfig`` for the runtime
``fmus/controller/gpi_controller.c``, which computes the sample.

Imports: errors, models.base, control, trajectory, fmi.units.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from gpi_cosim.control import (
    BackwardDifferenceController,
    Controller,
    GPIController,
    GPIObserverController,
    MeasuredVelocityController,
    ObserverController,
)
from gpi_cosim.errors import ScenarioError
from gpi_cosim.fmi.units import UNITS
from gpi_cosim.models.base import c_literal
from gpi_cosim.trajectory import SMOOTH_STEP_COEFFICIENTS, SmoothStep

#: The runtime's enum of each controller class (gpi_controller.h).
KINDS = {GPIController: "GPI_KIND_GPI", MeasuredVelocityController: "GPI_KIND_MEASURED_VELOCITY",
         BackwardDifferenceController: "GPI_KIND_BACKWARD_DIFFERENCE",
         ObserverController: "GPI_KIND_OBSERVER", GPIObserverController: "GPI_KIND_GPI_OBSERVER"}
#: The runtime's largest chain (GPI_MAX_CHAIN) and reference order.
MAX_CHAIN, MAX_REFERENCE_ORDER = 10, 4
#: What stands for "no limit" in the FMU: XML and C have no portable infinity literal.
NO_LIMIT = sys.float_info.max


@dataclass(frozen=True)
class PlantSignals:
    """The plant's side of the controller FMU's signals.

    Attributes
    ----------
    output_unit, input_unit : str
        Units of the plant's angle and input, as the plant declares them.
    derivative_units : tuple of str
        Units of the measured derivatives (``measured_velocity`` only; else empty).
    output : tuple of float
        ``(scale, offset)`` of the angle to rad.
    derivatives : tuple of tuple of float
        ``(scale, offset)`` of each measured derivative to rad/s, rad/s², ….
    input : tuple of float
        ``(gain, shift)`` from the input's SI unit to the plant's.
    """

    output_unit: str
    input_unit: str
    derivative_units: tuple[str, ...]
    output: tuple[float, float]
    derivatives: tuple[tuple[float, float], ...]
    input: tuple[float, float]


@dataclass(frozen=True)
class Var:
    """One ``[[variables]]`` table of the controller's model.toml."""

    name: str
    causality: str
    variability: str
    unit: str | None
    description: str
    start: float | None = None
    computed: bool = False
    depends_on: tuple[str, ...] = ()


def _derivative_name(i: int, base: str = "y") -> str:
    """``y``, ``dy``, ``d2y``, …: the i-th derivative of ``base``."""
    return base if i == 0 else ("d" if i == 1 else f"d{i}") + base


def _rate_unit(i: int) -> str:
    """rad, rad/s, rad/s2, …: the SI unit of the angle's i-th derivative."""
    return "rad" if i == 0 else ("rad/s" if i == 1 else f"rad/s{i}")


#: The memory's single slots, first, in their order.
MEMORY_SLOTS = ("steps", "applied", "saturated", "pending", "y_previous", "e_previous",
                "start_time")


def chain_states(controller: Controller) -> int:
    """States of the controller's chain: n (GPI, observer), n + p (GPI observer), 0."""
    if isinstance(controller, GPIObserverController):
        return controller.order + controller.disturbance_order
    return controller.order if isinstance(controller, (GPIController, ObserverController)) \
        else 0


def memory_layout(controller: Controller) -> list[tuple[str, int]]:
    """The memory's parts and their sizes, in order: the one source of the runtime's
    ``GpiMemory`` offsets and of the FMU's discrete locals."""
    n, chain = controller.order, chain_states(controller)
    return [*((slot, 1) for slot in MEMORY_SLOTS), ("integral", controller.integrals),
            ("zeta", chain), ("phi_before", n), ("phi_older", n), ("history", n),
            ("observer_gain", chain)]


def memory_names(controller: Controller) -> list[str]:
    """The memory's discrete locals, in the order of :func:`memory_layout`."""
    names = []
    for part, size in memory_layout(controller):
        if part in MEMORY_SLOTS:
            names.append(part)
        else:
            first = 1 if part == "integral" else 0
            names += [f"{part}_{i + first}" for i in range(size)]
    return names


def _memory_initializer(controller: Controller) -> str:
    """The ``GpiMemory`` initializer: every part's offset, the size and the chain."""
    fields, offset = [], 0
    for part, size in memory_layout(controller):
        fields.append(f".{'integrals' if part == 'integral' else part} = {offset}")
        offset += size
    fields += [f".size = {offset}", f".chain = {chain_states(controller)}"]
    return "{" + ", ".join(fields) + "}"


def _inputs(controller: Controller, signals: PlantSignals, external: bool) -> list[Var]:
    n = controller.order
    out = [Var("y", "input", "continuous", signals.output_unit,
               "measured angle of the plant, in the plant's unit", 0.0)]
    out += [Var(_derivative_name(i + 1), "input", "continuous", unit,
                f"measured derivative {i + 1} of the angle, in the plant's unit", 0.0)
            for i, unit in enumerate(signals.derivative_units)]
    if external:
        out += [Var(_derivative_name(i, "y_ref"), "input", "continuous", _rate_unit(i),
                    f"reference y*^({i}) [SI]", 0.0) for i in range(n + 1)]
    return out


def _outputs(controller: Controller, signals: PlantSignals, inputs: list[Var]) -> list[Var]:
    knowns = tuple(v.name for v in inputs)
    out = [Var("u", "output", "discrete", signals.input_unit,
               "the plant's input, held until the next sample, in the plant's unit",
               computed=True, depends_on=knowns),
           Var("velocity_estimate", "output", "discrete", "rad/s",
               "the controller's estimate of the angle's velocity", computed=True,
               depends_on=knowns)]
    if isinstance(controller, GPIObserverController):
        out.append(Var("disturbance_estimate", "output", "discrete",
                       _rate_unit(controller.order),
                       f"estimated total disturbance [rad/s^{controller.order}]",
                       computed=True, depends_on=knowns))
    return out


def _parameters(controller: Controller, reference, external: bool, quantity_unit: str
                ) -> list[Var]:
    count = len(controller.gains)
    out = [Var(f"k{count - 1 - i}", "parameter", "tunable", None,
               f"gain on {_gain_signal(i, controller.order)} "
               f"[{gain_unit(count - 1 - i, count)}]", gain)
           for i, gain in enumerate(controller.gains)]
    low, high = controller.options.torque_limits
    out += [Var("u_min", "parameter", "tunable", quantity_unit,
                f"lower input limit (SI); -{NO_LIMIT:.4g} for none", max(low, -NO_LIMIT)),
            Var("u_max", "parameter", "tunable", quantity_unit,
                f"upper input limit (SI); {NO_LIMIT:.4g} for none", min(high, NO_LIMIT)),
            Var("sample_period", "parameter", "fixed", "s",
                "the sample period: the only communication step", controller.sample_period)]
    if not external:
        shape = (("initial", reference.initial, "rad", "angle before the maneuver"),
                 ("final", reference.final, "rad", "angle after the maneuver"),
                 ("t_start", reference.t_start, "s", "start of the smooth step"),
                 ("t_end", reference.t_end, "s", "end of the smooth step"))
        out += [Var(f"reference_{name}", "parameter", "fixed", unit, doc, value)
                for name, value, unit, doc in shape]
    poles = getattr(controller, "observer_poles", ())
    for part, values in (("re", [p.real for p in poles]), ("im", [p.imag for p in poles])):
        out += [Var(f"observer_pole_{i}_{part}", "parameter", "fixed", None,
                    f"{'real' if part == 're' else 'imaginary'} part of observer pole {i} "
                    "[rad/s]", value) for i, value in enumerate(values)]
    return out


def gain_unit(j: int, degree: int) -> str:
    """The unit of gain ``k_j`` of ``p(s) = s^N + k_{N−1} s^{N−1} + … + k_0`` (N = ``degree``).

    Every term of p(s) has the unit of s^N, so ``k_j s^j`` does: k_j is in 1/s^(N−j).

    Examples
    --------
    >>> gain_unit(2, 3), gain_unit(0, 3)
    ('1/s^1', '1/s^3')
    """
    return f"1/s^{degree - j}"


def _gain_signal(i: int, order: int) -> str:
    """What gain i of ``(k_{n+m−1}, …, k_0)`` multiplies."""
    if i < order - 1:
        return f"the error's derivative {order - 1 - i}"
    if i == order - 1:
        return "the error e"
    return f"the {i - order + 1}-fold integral of e"


def variables(controller: Controller, reference, signals: PlantSignals, external: bool,
              quantity_unit: str) -> list[Var]:
    """Every variable of the controller FMU, in value-reference order."""
    inputs = _inputs(controller, signals, external)
    memory = [Var(name, "local", "discrete", None, "controller memory (gpi_controller.c)", 0.0)
              for name in memory_names(controller)]
    return [*inputs, *_outputs(controller, signals, inputs),
            *_parameters(controller, reference, external, quantity_unit), *memory]


def check_exportable(controller: Controller, reference, external: bool, signals: PlantSignals,
                     source: str) -> None:
    """Refuse what the runtime cannot compute, with one line naming the key."""
    if type(controller) not in KINDS:
        raise ScenarioError(f"{source}: controller.kind: {type(controller).__name__} has no C "
                            f"runtime; export one of the built-in kinds")
    if max(controller.order, chain_states(controller)) > MAX_CHAIN:
        raise ScenarioError(f"{source}: controller: the exported runtime takes chains of at "
                            f"most {MAX_CHAIN} states (n, or n + p for gpi_observer)")
    if not external and not isinstance(reference, SmoothStep):
        raise ScenarioError(f"{source}: reference: only the smooth step is built into the "
                            "FMU; export with --external-reference")
    if controller.order > MAX_REFERENCE_ORDER and not external:
        raise ScenarioError(f"{source}: reference: the built-in smooth step gives y*^(n) up "
                            f"to n = {MAX_REFERENCE_ORDER}; export with --external-reference")
    for key, unit in (("plant.output", signals.output_unit), ("plant.input", signals.input_unit),
                      *(("plant.derivatives", u) for u in signals.derivative_units)):
        if unit not in UNITS:
            raise ScenarioError(f"{source}: {key}: the plant's unit {unit!r} is not one the "
                                f"controller FMU can declare ({', '.join(UNITS)}); give the "
                                "plant a variable in one of them")


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(float(value))  # a NumPy float's repr is np.float64(…)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def model_toml(name: str, description: str, fmi_version: int, declared: list[Var],
               experiment: tuple[float, float]) -> str:
    """The controller's ``model.toml`` (the format of ``fmus/<Plant>/model.toml``)."""
    lines = ["# Generated by gpi-cosim export. Do not edit.", "[model]",
             f"name = {_toml_value(name)}", f"description = {_toml_value(description)}",
             "states = []", f"fmi_versions = [{fmi_version}]", 'interfaces = ["cs"]',
             'fixed_step = "sample_period"', "can_reset = true", "",
             "[default_experiment]", f"start_time = {experiment[0]!r}",
             f"stop_time = {experiment[1]!r}", ""]
    for v in declared:
        table = {"name": v.name, "causality": v.causality, "variability": v.variability,
                 "unit": v.unit, "description": v.description,
                 "start": None if v.computed else v.start,
                 "computed": v.computed or None,
                 "depends_on": list(v.depends_on) if v.computed else None}
        lines.append("[[variables]]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()
                  if value is not None]
        lines.append("")
    return "\n".join(lines)


def _step_derivatives(order: int) -> list[str]:
    """The smooth step's polynomial derivatives 3 … order, as C initializer rows."""
    from numpy.polynomial import polynomial

    coefficients = np.asarray(SMOOTH_STEP_COEFFICIENTS, dtype=float)
    rows = []
    for j in range(3, order + 1):
        values = ", ".join(repr(float(c)) for c in polynomial.polyder(coefficients, j))
        rows.append(f"[{j}] = {{{values}}}")
    return rows


def _config(controller: Controller, signals: PlantSignals, external: bool, names: set) -> str:
    """The ``GpiConfig`` initializer of model.c."""
    n = controller.order
    rule = getattr(controller, "reconstructor", None) or \
        getattr(getattr(controller, "chain", None), "rule", "trapezoid")
    vr = {key: f"VR_{name}" if name in names else "0" for key, name in (
        ("derivatives", "dy"), ("reference", "y_ref"), ("reference_shape", "reference_initial"),
        ("poles", "observer_pole_0_re"))}
    scales = ", ".join(c_literal(s) for s, _ in signals.derivatives) or "0"
    offsets = ", ".join(c_literal(o) for _, o in signals.derivatives) or "0"
    fields = {
        "kind": KINDS[type(controller)], "order": n,
        "disturbance_order": getattr(controller, "disturbance_order", 0),
        "gain_count": len(controller.gains), "rule": f"GPI_RULE_{rule.upper()}",
        "trapezoid_errors": "true" if controller.trapezoid else "false",
        "delay": controller.options.delay, "b": c_literal(controller.model.b), "terms": "terms",
        "observer_initial_velocity": c_literal(getattr(controller, "initial_velocity", 0.0)),
        "vr_time": "VR_time", "vr_y": "VR_y", "vr_derivatives": vr["derivatives"],
        "vr_reference": vr["reference"],
        "vr_gains": f"VR_k{len(controller.gains) - 1}", "vr_limit_low": "VR_u_min",
        "vr_limit_high": "VR_u_max", "vr_period": "VR_sample_period",
        "vr_reference_shape": vr["reference_shape"], "vr_poles": vr["poles"],
        "vr_memory": "VR_steps", "memory": _memory_initializer(controller),
        "external_reference": "true" if external else "false",
        "y_scale": c_literal(signals.output[0]), "y_offset": c_literal(signals.output[1]),
        "derivative_scale": f"{{{scales}}}", "derivative_offset": f"{{{offsets}}}",
        "u_gain": c_literal(signals.input[0]), "u_shift": c_literal(signals.input[1]),
        "step_derivatives": "{" + ", ".join(_step_derivatives(n if not external else 0)) + "}",
    }
    body = "".join(f"    .{key} = {value},\n" for key, value in fields.items())
    return f"static const GpiConfig config = {{\n{body}}};\n"


def model_c(controller: Controller, signals: PlantSignals, external: bool, c_terms: str,
            declared: list[Var], source: str) -> str:
    """The controller's ``model.c``: the model's terms, the config, and the two hooks the
    FMI layer calls (``model_outputs``, ``model_sample``)."""
    names = {v.name for v in declared}
    memory = len(memory_names(controller))
    body = "".join(f"    {line}\n" for line in c_terms.strip().splitlines())
    estimate = "    v[VR_disturbance_estimate] = out[2];\n" \
        if "disturbance_estimate" in names else ""
    return f"""/* Generated by gpi-cosim export from {source.replace('*/', '* /')}. Do not edit.
 * The scenario's controller: the nominal model's terms and the runtime's configuration. */
#include <math.h>
#include <string.h>

#include "gpi_controller.h"
#include "model_gen.h"

#define MEMORY_SIZE {memory}

/* the nominal model's terms(y): jets[k][j] = d^j phi_k / dy^j */
static void terms(double y, double jets[][GPI_MAX_CHAIN + 1])
{{
    (void)y;
{body}}}

{_config(controller, signals, external, names)}
static void write_outputs(double *v, const double out[3])
{{
    v[VR_u] = out[0];
    v[VR_velocity_estimate] = out[1];
{estimate}}}

/* the outputs at this communication point, from the inputs set there; memory unchanged */
void model_outputs(double *v)
{{
    double next[MEMORY_SIZE], out[3];
    gpi_sample(&config, v, next, out);
    write_outputs(v, out);
}}

/* doStep: the sample at this communication point, taken */
void model_sample(double *v)
{{
    double next[MEMORY_SIZE], out[3];
    gpi_sample(&config, v, next, out);
    memcpy(v + VR_steps, next, sizeof next);
    write_outputs(v, out);
}}
"""
