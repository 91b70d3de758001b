"""The analysis drawn: the loop's Bode plot with its margins marked, and the pole map.

Both figures are made outside pyplot (no global state, whatever backend the user has)
and drawn by Agg. The frequency response of ``L(z) = −K(z) P(z)``, up to the Nyquist
frequency π/h, is :func:`gpi_cosim.analysis.margins.frequency_response`; the margins are
the :class:`~gpi_cosim.analysis.analyze.PointAnalysis`'s.

Imports: analysis.analyze, analysis.margins.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gpi_cosim.analysis.analyze import Analysis
from gpi_cosim.analysis.margins import frequency_response


def _figure(rows: int, cols: int, size):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(figure)
    return figure, figure.subplots(rows, cols, squeeze=False)


def bode_figure(analysis: Analysis):
    """Magnitude [dB] and phase [deg] of L against ω [rad/s], one line per point, the
    gain crossover (phase margin) and the phase crossover (gain margin) marked."""
    figure, axes = _figure(2, 1, (7.5, 6.0))
    magnitude, phase = axes[0][0], axes[1][0]
    nyquist = math.pi / analysis.sample_period
    omega = np.logspace(math.log10(nyquist) - 5, math.log10(nyquist), 2000)
    for index, (point, loop) in enumerate(zip(analysis.points, analysis.loops, strict=True)):
        response = frequency_response(loop.open_loop, loop.sample_period, omega)
        gain = 20 * np.log10(np.maximum(np.abs(response), 1e-300))
        angle = np.degrees(np.unwrap(np.angle(response)))
        colour = f"C{index}"
        label = f"{point.label}: {analysis.output} = {point.y:.4g} {analysis.output_unit}"
        magnitude.semilogx(omega, gain, color=colour, label=label)
        phase.semilogx(omega, angle, color=colour)
        if math.isfinite(point.gain_crossover) and point.gain_crossover > 0:
            magnitude.axvline(point.gain_crossover, color=colour, ls=":", lw=0.8)
            phase.axvline(point.gain_crossover, color=colour, ls=":", lw=0.8)
            phase.annotate(f"PM {point.phase_margin:.3g}°", (point.gain_crossover,
                           float(np.interp(point.gain_crossover, omega, angle))),
                           color=colour, fontsize=8, xytext=(4, 4),
                           textcoords="offset points")
        for margin, where in ((point.gain_margin, point.phase_crossover),
                              (point.lower_gain_margin, point.lower_phase_crossover)):
            if math.isfinite(where) and where > 0 and 0 < margin < math.inf:
                level = -20 * math.log10(margin)
                magnitude.plot([where], [level], "o", color=colour, ms=4)
                magnitude.annotate(f"GM {-level:+.3g} dB", (where, level), color=colour,
                                   fontsize=8, xytext=(4, -12), textcoords="offset points")
    magnitude.axhline(0.0, color="0.5", lw=0.8)
    for level in (-180.0, 180.0):
        phase.axhline(level, color="0.5", lw=0.8)
    magnitude.set_ylabel("|L| [dB]")
    phase.set_ylabel("phase of L [deg]")
    phase.set_xlabel("angular frequency ω [rad/s] (up to π/h)")
    magnitude.legend(fontsize=8)
    magnitude.set_title(f"{analysis.kind}: the loop broken at the plant input "
                        f"{analysis.input}, h = {analysis.sample_period * 1e3:g} ms",
                        fontsize=10)
    return figure


def pole_figure(analysis: Analysis):
    """The closed-loop poles in the z-plane against the unit circle, one marker per point:
    the whole circle, and beside it the poles near the circle (|z| > 0.5) enlarged."""
    figure, axes = _figure(1, 2, (10.0, 5.0))
    circle = np.linspace(0.0, 2 * math.pi, 2000)
    near = np.array([z for point in analysis.points for z in point.poles if abs(z) > 0.5],
                    dtype=complex)
    for ax in axes[0]:
        ax.plot(np.cos(circle), np.sin(circle), color="0.5", lw=0.8, label="unit circle")
        for index, (point, marker) in enumerate(zip(analysis.points, "xo+", strict=False)):
            poles = np.asarray(point.poles, dtype=complex)
            ax.plot(poles.real, poles.imag, marker, color=f"C{index}", ls="none",
                    fillstyle="none", label=f"{point.label}: ρ = {point.spectral_radius:.4f}")
        ax.set_xlabel("Re z [-]")
        ax.set_ylabel("Im z [-]")
        ax.axhline(0.0, color="0.85", lw=0.6)
        ax.axvline(0.0, color="0.85", lw=0.6)
    whole, zoom = axes[0]
    whole.set_aspect("equal", adjustable="datalim")
    whole.legend(fontsize=8, loc="lower left")
    whole.set_title(f"{analysis.kind}: closed-loop poles, h = "
                    f"{analysis.sample_period * 1e3:g} ms", fontsize=10)
    if len(near):
        span = max(float(np.ptp(near.real)), float(np.ptp(near.imag)), 1e-3)
        centre = complex(float(np.mean([near.real.min(), near.real.max()])),
                         float(np.mean([near.imag.min(), near.imag.max()])))
        zoom.set_xlim(centre.real - 0.6 * span, centre.real + 0.6 * span)
        zoom.set_ylim(centre.imag - 0.6 * span, centre.imag + 0.6 * span)
    zoom.set_title("the poles near the circle (|z| > 0.5), enlarged", fontsize=10)
    return figure


def write_figures(analysis: Analysis, folder: Path) -> list[Path]:
    """``folder/bode.png`` and ``folder/poles.png``; returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / "bode.png", folder / "poles.png"]
    for path, draw in zip(paths, (bode_figure, pole_figure), strict=True):
        draw(analysis).savefig(path, dpi=120)
    return paths
