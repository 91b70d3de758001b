"""What ``gpi-cosim identify`` prints and writes: a short table, JSON, a TOML model table.

- :func:`identify_json`: ``order``, ``b``, ``linearization {A, B, C, D, states}``,
  ``poles``, ``zeros`` (complex numbers as ``[re, im]``), ``models`` (a tabulated model's
  ``y`` and ``a`` are its sample points), ``notes``, and ``estimate`` for a step estimate;
- :func:`identify_text`: the same for a person, with units;
- :func:`model_toml`: a ``[controller.model]`` table a scenario can use as is, after a
  comment line saying where it came from.

Imports: analysis.identify (types only).
"""

from __future__ import annotations

import math

import numpy as np


def _complex(values) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in values]


def identify_json(found) -> dict:
    """The JSON-ready dict of an :class:`~gpi_cosim.analysis.identify.Identification`."""
    lin = found.linearization
    out = {"source": found.source, "input": found.input, "output": found.output,
           "order": found.order, "b": found.b,
           "poles": _complex(found.poles), "zeros": _complex(found.zeros),
           "models": [dict(m) for m in found.models], "notes": list(found.notes)}
    if lin is not None:
        out["linearization"] = {
            "A": lin.A.tolist(), "B": lin.B.tolist(), "C": lin.C.tolist(),
            "D": lin.D.tolist(), "states": list(lin.states), "input": lin.input,
            "output": lin.output, "input_unit": lin.input_unit,
            "output_unit": lin.output_unit, "operating_point": lin.operating_point,
            "method": lin.method}
    if found.table is not None:
        out["samples"] = {"y": found.table.y.tolist(), "a": found.table.a.tolist(),
                          "count": len(found.table.y), "accuracy": found.table.accuracy}
    if found.estimate is not None:
        estimate = found.estimate
        out["estimate"] = {"order": estimate.order, "b": estimate.b,
                           "spread": list(estimate.spread), "slopes": list(estimate.slopes),
                           "durations": list(estimate.durations),
                           "amplitudes": list(estimate.amplitudes)}
    return out


def units_of(found) -> tuple[str, str]:
    """``(output unit, input unit)`` of an identification, in SI (``"rad"``, ``"N.m"``)."""
    lin = found.linearization
    if lin is not None:
        return lin.output_unit, lin.input_unit
    model = found.models[0]
    from gpi_cosim.fmi.units import SI_UNIT

    return SI_UNIT[model["output_quantity"]], SI_UNIT[model["input_quantity"]]


def _number_list(values) -> str:
    return ", ".join(f"{v.real:.6g}" if abs(v.imag) <= 1e-12 * max(1.0, abs(v)) else
                     f"{v.real:.6g}{v.imag:+.6g}j" for v in values) or "none"


def identify_text(found) -> str:
    """A short table with units."""
    y_unit, u_unit = units_of(found)
    lin = found.linearization
    estimated = " (an estimate from input steps)" if found.estimate is not None else ""
    lines = [f"{found.source}: {found.input} → {found.output}"]
    if lin is not None:
        units = lin.point_units
        point = ", ".join(f"{k} = {v:.6g}" + (f" {units[k]}" if units.get(k) else "")
                          for k, v in lin.operating_point.items())
        lines += [f"  operating point   {point}", f"  method            {lin.method}",
                  f"  states            {', '.join(lin.states)}"]
        for name, matrix in (("A", lin.A), ("B", lin.B.T), ("C", lin.C), ("D", lin.D)):
            lines.append(f"  {name}{'ᵀ' if name == 'B' else ' '}                "
                         f"{np.array2string(matrix, precision=6, separator=', ')}"
                         .replace("\n", "\n" + " " * 20))
        lines += [f"  poles [1/s]       {_number_list(found.poles)}",
                  f"  zeros [1/s]       {_number_list(found.zeros)}"]
    lines += [f"  relative degree   n = {found.order}{estimated}",
              (f"  b (step estimate) {found.b:.10g} {y_unit}/s^{found.order} per {u_unit} "
               "(extrapolated to a step of 0 s)" if found.estimate is not None else
               f"  b = C A^(n-1) B   {found.b:.10g} {y_unit}/s^{found.order} per {u_unit}")]
    if found.estimate is not None:
        low, high = found.estimate.spread
        lines.append(f"  b spread          {low:.6g} … {high:.6g} over steps of "
                     f"{', '.join(f'{t * 1e3:g}' for t in found.estimate.durations)} ms")
    lines.append("  models (best first): " + ", ".join(m["kind"] for m in found.models))
    lines += [f"  note: {note}" for note in found.notes]
    return "\n".join(lines)


def _toml_value(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{value!r} is not finite")
        return repr(value)
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def _key_units(model: dict, y_unit: str, u_unit: str) -> dict:
    """The unit of each key of a model table, for its comments."""
    n = model.get("order", len(model.get("a", [])) if model["kind"] == "linear" else 2)
    return {"b": f"{y_unit}/s^{n} per {u_unit}", "natural_frequency": "rad/s",
            "y": y_unit, "a": f"{y_unit}/s^2" if model["kind"] == "tabulated" else
            "1/s^(n-k), a_0 first", "c": "1/s", "y0": f"{y_unit}, the operating point",
            "u0": f"{u_unit}, holding it there"}


def model_toml(model: dict, origin: str, y_unit: str, u_unit: str) -> str:
    """A TOML file holding ``[controller.model]`` = ``model``, after a comment line.

    Parameters
    ----------
    model : dict
        One of :attr:`Identification.models`.
    origin : str
        Where it came from, for the comment line.
    y_unit, u_unit : str
        The output's and the input's SI units, for the comments.
    """
    units = _key_units(model, y_unit, u_unit)
    lines = [f"# {origin}", "[controller.model]"]
    for key, value in model.items():
        comment = f"  # [{units[key]}]" if key in units else ""
        lines.append(f"{key} = {_toml_value(value)}{comment}")
    return "\n".join(lines) + "\n"
