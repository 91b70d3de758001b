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

  (for a nominal model whose output is a position, m, m/s, … in place of rad, rad/s, …:
  :attr:`PlantSignals.output_si`);
- the **parameters**: the gains ``k{n+m−1} … k0`` and the input limits ``u_min``,
  ``u_max`` (tunable), the ``sample_period`` (fixed: the only step; the law's weights
  are built for it) and the smooth step's ``reference_*`` (fixed);
- the **memory**: discrete locals, ``steps`` and ``start_time`` then the controller's
  own :meth:`~gpi_cosim.control.base.Controller.memory_layout`.

Every fact about a kind comes from its class: its memory layout, its extra outputs and
its law, which :mod:`gpi_cosim.export.law_c` prints as ``model.c``.

Imports: errors, control, trajectory, fmi.units.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from gpi_cosim.control import Controller
from gpi_cosim.errors import ScenarioError
from gpi_cosim.fmi.units import UNITS
from gpi_cosim.trajectory import SmoothStep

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
    output_si : str
        The loop's SI unit of the output: ``"rad"``, or ``"m"`` for a model whose output
        is a position; its rates are this unit per s, s2, ….
    """

    output_unit: str
    input_unit: str
    derivative_units: tuple[str, ...]
    output: tuple[float, float]
    derivatives: tuple[tuple[float, float], ...]
    input: tuple[float, float]
    output_si: str = "rad"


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


#: The memory's slots before the controller's own: samples taken, and the first's time.
CLOCK = ("steps", "start_time")


def memory_names(controller: Controller) -> list[str]:
    """The FMU's discrete locals of the memory, in order: :data:`CLOCK`, then each slot
    of the controller's layout (``name`` for one value, ``name_0``, ``name_1``, … for
    more)."""
    names = list(CLOCK)
    for slot, size in controller.memory_layout():
        names += [slot] if size == 1 else [f"{slot}_{i}" for i in range(size)]
    return names


def derivative_name(i: int, base: str = "y") -> str:
    """``y``, ``dy``, ``d2y``, …: the i-th derivative of ``base``."""
    return base if i == 0 else ("d" if i == 1 else f"d{i}") + base


def _rate_unit(i: int, base: str = "rad") -> str:
    """rad, rad/s, rad/s2, … (m, m/s, … for ``base`` m): the SI unit of the output's i-th
    derivative."""
    return base if i == 0 else (f"{base}/s" if i == 1 else f"{base}/s{i}")


def _in_output_unit(unit: str, signals: PlantSignals) -> str:
    """A controller's estimate unit, which its class states for an angle (``rad/s2``), in
    the loop's output unit (``m/s2`` for a position)."""
    return signals.output_si + unit[3:] if unit.startswith("rad") else unit


def _inputs(controller: Controller, signals: PlantSignals, external: bool) -> list[Var]:
    n = controller.order
    out = [Var("y", "input", "continuous", signals.output_unit,
               "measured angle of the plant, in the plant's unit", 0.0)]
    out += [Var(derivative_name(i + 1), "input", "continuous", unit,
                f"measured derivative {i + 1} of the angle, in the plant's unit", 0.0)
            for i, unit in enumerate(signals.derivative_units)]
    if external:
        out += [Var(derivative_name(i, "y_ref"), "input", "continuous",
                    _rate_unit(i, signals.output_si),
                    f"reference y*^({i}) [SI]", 0.0) for i in range(n + 1)]
    return out


def _outputs(controller: Controller, signals: PlantSignals, inputs: list[Var]) -> list[Var]:
    knowns = tuple(v.name for v in inputs)
    # with a sample of delay, u at t_k was computed at t_(k-1): no direct feedthrough
    u_knowns = () if controller.options.delay else knowns
    out = [Var("u", "output", "discrete", signals.input_unit,
               "the plant's input, held until the next sample, in the plant's unit",
               computed=True, depends_on=u_knowns),
           Var("velocity_estimate", "output", "discrete", _rate_unit(1, signals.output_si),
               "the controller's estimate of the angle's velocity", computed=True,
               depends_on=knowns)]
    n = controller.order
    units = [_in_output_unit(unit.format(n=n), signals) for _, unit, _ in
             controller.extra_outputs]
    out += [Var(output, "output", "discrete", unit, f"{doc} [{unit}]", computed=True,
                depends_on=knowns)
            for (output, _, doc), unit in zip(controller.extra_outputs, units, strict=True)]
    return out


def _parameters(controller: Controller, reference, external: bool, quantity_unit: str,
                output_si: str = "rad") -> list[Var]:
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
                "the sample period: the only communication step (the law's weights are "
                "built for this value: re-export to change it)", controller.sample_period)]
    if not external:
        word = "angle" if output_si == "rad" else "position"
        shape = (("initial", reference.initial, output_si, f"{word} before the maneuver"),
                 ("final", reference.final, output_si, f"{word} after the maneuver"),
                 ("t_start", reference.t_start, "s", "start of the smooth step"),
                 ("t_end", reference.t_end, "s", "end of the smooth step"))
        out += [Var(f"reference_{name}", "parameter", "fixed", unit, doc, value)
                for name, value, unit, doc in shape]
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
    memory = [Var(name, "local", "discrete", None, "controller memory (model.c)", 0.0)
              for name in memory_names(controller)]
    return [*inputs, *_outputs(controller, signals, inputs),
            *_parameters(controller, reference, external, quantity_unit, signals.output_si),
            *memory]


def check_exportable(controller: Controller, reference, external: bool, signals: PlantSignals,
                     source: str) -> None:
    """Refuse what the FMU cannot compute, with one line naming the key."""
    if not external and not isinstance(reference, SmoothStep):
        raise ScenarioError(f"{source}: reference: only the smooth step is built into the "
                            "FMU; export with --external-reference")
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
