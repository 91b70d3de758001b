"""The analysis as text: the header that states the settings, and one column per point.

:func:`analysis_rows` gives the table as ``(quantity with its unit, value per point)``,
which both the command's text (:func:`analysis_text`) and the robustness report's HTML
table print; one source for both.

Imports: analysis.analyze.
"""

from __future__ import annotations

import math

from gpi_cosim.analysis.analyze import Analysis, PointAnalysis


def _number(value: float | None, digits: int = 4) -> str:
    if value is None or math.isnan(value):
        return "—"
    if math.isinf(value):
        return "inf"
    return f"{value:.{digits}g}"


def _period(value: float | None, stop: float) -> str:
    if value is None:
        return f"stable up to {stop * 1e3:.4g} ms"
    return f"{value * 1e3:.5g}"


def _gain(value: float) -> str:
    """A gain margin as a factor and in dB."""
    if math.isinf(value) or value <= 0:
        return _number(value)
    return f"{value:.4g} ({20 * math.log10(value):+.3g} dB)"


def analysis_rows(analysis: Analysis) -> list[tuple[str, list[str]]]:
    """The table's rows: the quantity with its unit, then its value at each point."""
    points: tuple[PointAnalysis, ...] = analysis.points
    unit = analysis.output_unit

    def row(label, text):
        return label, [text(p) for p in points]

    def margin(label, text):  # a margin of an unstable loop is no margin: not shown
        return label, [text(p) if p.stable else "— (unstable)" for p in points]

    return [
        row(f"operating point {analysis.output} [{unit}]", lambda p: f"{p.y:.6g}"),
        row(f"input at rest {analysis.input} [{analysis.input_unit}]",
            lambda p: f"{p.input:.6g}" + (" (at its limit)" if p.saturated else "")),
        row("spectral radius", lambda p: f"{p.spectral_radius:.6f} "
            f"({'stable' if p.stable else 'UNSTABLE'})"),
        margin("gain margin (increase)", lambda p: _gain(p.gain_margin)),
        margin("gain margin (decrease)", lambda p: _gain(p.lower_gain_margin)
               if p.lower_gain_margin > 0 else "none"),
        margin("phase margin [deg]", lambda p: _number(p.phase_margin)),
        row("gain crossover [rad/s]", lambda p: _number(p.gain_crossover)),
        margin("delay margin [ms]", lambda p: _number(p.delay_margin * 1e3)),
        margin("delay margin [samples]", lambda p: _number(p.delay_margin_samples)),
        row("largest stable h [ms]",
            lambda p: _period(p.largest_stable_period, p.scan_stop)),
    ]


def limits_text(analysis: Analysis) -> str:
    """The input's limits, and that the linearization assumes them inactive."""
    low, high = analysis.torque_limits
    if math.isinf(low) and math.isinf(high):
        return "none"
    return (f"[{low:g}, {high:g}] {analysis.input_unit}, assumed inactive (the "
            f"linearization is the unsaturated law)")


def settings_lines(analysis: Analysis) -> list[str]:
    """What the analysis assumed: the period, the delay, the saturation, the methods."""
    limits = limits_text(analysis)
    removed = sorted({name for p in analysis.points for name in p.removed_states})
    return [
        f"{analysis.kind}: h = {analysis.sample_period * 1e3:g} ms, delay "
        f"{analysis.delay} sample(s), saturation {limits}",
        f"plant {analysis.input} -> {analysis.output}: {analysis.plant_method}; its "
        f"zero-order hold exact (scipy expm)",
        f"controller: {analysis.controller_method}; model φ_k: {analysis.model_method}",
        f"controller memory in the loop: {', '.join(analysis.points[0].controller_states)}"
        + (f"; not read by anything: {', '.join(removed)}" if removed else ""),
    ]


def analysis_text(analysis: Analysis) -> str:
    """The human table: the settings, the rows, then the poles at each point."""
    rows = analysis_rows(analysis)
    labels = [p.label for p in analysis.points]
    width = max(len(label) for label, _ in rows) + 2
    columns = [max(len(label), *(len(values[i]) for _, values in rows)) + 2
               for i, label in enumerate(labels)]
    lines = [f"{analysis.scenario}", *(f"  {line}" for line in settings_lines(analysis)), ""]
    lines.append(" " * width + "".join(label.ljust(c) for label, c in
                                        zip(labels, columns, strict=True)))
    for label, values in rows:
        lines.append(label.ljust(width) + "".join(v.ljust(c) for v, c in
                                                  zip(values, columns, strict=True)))
    for point in analysis.points:
        shown = ", ".join(_complex(z) for z in point.poles)
        extra = f" ({point.equilibrium_modes} at z = 1 leave the plant at rest: an " \
            "equilibrium family, not a growing mode)" if point.equilibrium_modes else ""
        lines.append(f"poles ({point.label}, z-plane){extra}: {shown}")
    return "\n".join(line.rstrip() for line in lines) + "\n"


def _complex(z: complex) -> str:
    if abs(z.imag) < 1e-12:
        return f"{z.real:.6g}"
    return f"{z.real:.6g}{z.imag:+.6g}j"
