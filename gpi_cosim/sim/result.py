"""The result of one closed-loop run, in the pattern of python-control's TimeResponseData.

Imports: errors, models.base (the model's figure hooks and input quantity), fmi.units
(unit labels), sim.units (the columns' and metrics' units), config (the Scenario type only),
sim.verdict (the Verdict type only). pandas is imported when the trace is first read
(:attr:`SimulationResult.trace`: a sweep that keeps no trace never builds it), and
matplotlib by :meth:`SimulationResult.plot` alone.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from gpi_cosim.errors import argument_error
from gpi_cosim.fmi.units import label_unit, output_unit
from gpi_cosim.models.base import draw_error_panel, input_quantity, output_quantity, response_style
from gpi_cosim.sim.units import UNITS_FILE, metrics_units, trace_units

if TYPE_CHECKING:
    import pandas as pd

    from gpi_cosim.config.load import Scenario
    from gpi_cosim.sim.verdict import Verdict


#: The size of ``response.png`` [in] (width, height) and its resolution [dots per inch].
FIGURE_SIZE = (7.5, 8.0)
FIGURE_DPI = 120
#: The figure's margins around its three panels [in]: room for the y tick labels and
#: label (left), the x tick labels and label (bottom), between panels for an axis's
#: offset text (1e−3), and above the panels per line of the title, at matplotlib's
#: default font sizes (10 pt, the title 12 pt).
MARGINS = {"left": 1.0, "right": 0.15, "bottom": 0.5, "top": 0.3, "gap": 0.22,
           "title_line": 0.22}


def panel_margins(size: tuple[float, float], title_lines: int = 1,
                  panels: int = 3) -> dict[str, float]:
    """``Figure.subplots_adjust``'s arguments for ``panels`` stacked panels that leave
    :data:`MARGINS` [in] around them on a figure of ``size`` [in], whatever the data.

    A layout fixed by the figure's size, instead of matplotlib's constrained layout,
    which measures every text with a draw of its own before the figure's draw.

    Parameters
    ----------
    size : tuple of float
        The figure's (width, height) [in].
    title_lines : int
        Lines of the figure's title.
    panels : int
        Panels stacked in one column, sharing their x axis.

    Returns
    -------
    dict
        ``left``, ``right``, ``bottom``, ``top`` (fractions of the figure) and
        ``hspace`` (the gap as a fraction of a panel's height).

    Examples
    --------
    >>> {k: round(v, 3) for k, v in panel_margins((7.5, 8.0)).items()}
    {'left': 0.133, 'right': 0.98, 'bottom': 0.062, 'top': 0.935, 'hspace': 0.101}
    """
    width, height = size
    top = MARGINS["top"] + MARGINS["title_line"] * title_lines
    panel = (height - top - MARGINS["bottom"] - (panels - 1) * MARGINS["gap"]) / panels
    return {"left": MARGINS["left"] / width, "right": 1 - MARGINS["right"] / width,
            "bottom": MARGINS["bottom"] / height, "top": 1 - top / height,
            "hspace": MARGINS["gap"] / panel}


def drawn_by_the_package(scenario: Scenario) -> bool:
    """Whether the scenario's figure is drawn by gpi-cosim's own code alone: its model's
    ``response_style`` hook, if it has one, is a built-in model's, which reads the trace
    as a mapping of columns; a plug-in model's hook may read it as a DataFrame
    (``len``, ``.iloc``)."""
    hook = getattr(type(scenario.controller.model), "response_style", None)
    return hook is None or getattr(hook, "__module__", "").startswith("gpi_cosim.")


def input_unit(scenario: Scenario) -> str:
    """The SI unit of the scenario's control input as labels write it: N·m, V or N."""
    return label_unit(input_quantity(scenario.controller.model))


def loop_output_unit(scenario: Scenario) -> str:
    """The SI unit of the scenario's output (its reference and error) as labels write it:
    rad, or m for a model whose ``output_quantity`` is ``"position"``."""
    return output_unit(output_quantity(scenario.controller.model))


#: The column labels of the traces built so far, by their names (an Index is immutable,
#: so traces share it; building one costs more than the rest of a small trace).
_COLUMN_LABELS: dict = {}


def trace_frame(columns: dict) -> pd.DataFrame:
    """A trace's columns as a DataFrame: one float block when every column is float64
    (built without pandas' per-column consolidation), else column by column."""
    import numpy as np
    import pandas as pd

    arrays = list(columns.values())
    if arrays and all(a.dtype == np.float64 and a.ndim == 1 for a in arrays):
        names = tuple(columns)
        labels = _COLUMN_LABELS.get(names)
        if labels is None:
            if len(_COLUMN_LABELS) >= 64:
                _COLUMN_LABELS.clear()
            labels = _COLUMN_LABELS[names] = pd.Index(names)
        return pd.DataFrame(np.column_stack(arrays), columns=labels, copy=False)
    return pd.DataFrame(columns)


@dataclass
class SimulationResult:
    """One run's trace and metrics.

    Attributes
    ----------
    columns : dict of str to ndarray
        The trace's columns, in its order (what :attr:`trace` is built from).
    trace : pandas.DataFrame
        Built from ``columns`` when first read: ``time`` [s], ``reference`` [rad],
        ``output`` [rad], ``error`` = output − reference [rad], ``control`` [the input
        after saturation, N·m, V or N: :func:`input_unit`], ``velocity_estimate``
        [rad/s] and every recorded plant variable; for a model whose output is a
        position, m and m/s in place of rad and rad/s (:func:`loop_output_unit`).
    metrics : dict
        ``iae``, ``ise``, ``itae``, ``max_abs_error``, ``final_abs_error``,
        ``peak_abs_control``, ``rms_control`` (of the part a ``diverged`` run ran),
        ``status`` (``"ok"``: it tracks; ``"lost"``: it ran to the end without
        tracking; ``"diverged"``: it stopped at the divergence limit) and ``diverged_at``
        [s, the time of the trace's last row, or None].
    scenario : Scenario
        The scenario that produced it.
    verdict : Verdict or None
        Why a run that reached its stop time is ``ok`` or ``lost``
        (:func:`gpi_cosim.sim.verdict.verdict`); None for a ``diverged`` run.
    engine : {"native", "python"}
        What ran the loop (``simulation.engine``, :mod:`gpi_cosim.sim.native`).

    The unit of every trace column and metric is :meth:`units`; ``gpi-cosim run`` writes
    it as ``units.json`` beside trace.csv and metrics.json (:meth:`write_units`), a
    sweep's saved traces as Parquet field metadata (:meth:`to_arrow`).
    """

    columns: dict
    metrics: dict
    scenario: Scenario
    verdict: Verdict | None = None
    engine: str = "python"

    @cached_property
    def trace(self) -> pd.DataFrame:
        """The trace as a DataFrame (built once, on first read)."""
        return trace_frame(self.columns)

    def to_pandas(self) -> pd.DataFrame:
        """The trace as a DataFrame."""
        return self.trace

    def units(self) -> dict[str, dict[str, str]]:
        """The unit of every trace column and of every metric, as ``units.json`` holds them.

        Returns
        -------
        dict
            ``{"trace.csv": {column: unit}, "metrics.json": {key: unit}}``
            (:mod:`gpi_cosim.sim.units`): ``control``, ``peak_abs_control`` and
            ``rms_control`` in the input's unit (:func:`input_unit`), a recorded plant
            variable in its FMU's unit, ``"-"`` where there is none.

        Raises
        ------
        ScenarioError
            If the plant's FMU can no longer be read for its variables' units.

        Examples
        --------
        >>> result.units()["metrics.json"]["iae"]  # doctest: +SKIP
        'rad·s'
        """
        unit = input_unit(self.scenario)
        return {"trace.csv": trace_units(self.scenario, list(self.columns), unit),
                "metrics.json": metrics_units(unit, loop_output_unit(self.scenario))}

    def to_arrow(self):
        """The trace as a pyarrow Table, each field's unit (:meth:`units`) in its metadata
        ``unit``: what a sweep's ``traces/<run_id>.parquet`` holds. ``pandas.read_parquet``
        reads it as :attr:`trace`."""
        import pyarrow as pa

        table = pa.Table.from_pandas(self.trace, preserve_index=False)
        units = self.units()["trace.csv"]
        schema = pa.schema([field.with_metadata({"unit": units[field.name]})
                            for field in table.schema], metadata=table.schema.metadata)
        return table.cast(schema)

    def write_units(self, folder: str | Path) -> Path:
        """Write :meth:`units` as ``folder/units.json`` (UTF-8, ``·`` and ``²`` as
        they are); the file's path."""
        import json

        path = Path(folder) / UNITS_FILE
        path.write_text(json.dumps(self.units(), indent=2, ensure_ascii=False) + "\n",
                        encoding="utf-8")
        return path

    def plot(self, path: str | Path | BinaryIO | None = None):
        """The paper's panels: angle and reference, the model's middle panel, and torque.

        The middle panel is the error θ − θ* [rad], unless the controller's nominal
        model draws its own (:func:`gpi_cosim.models.base.response_style`): the
        inertia-wheel pendulum shows θ1 and θ1*, the wheel speed with its
        flatness-based nominal, and the motor torque; the flexible joint its motor angle
        q2 and the DC motor its current i, each against its flatness nominal, and the
        input against the flatness input u*. The input is labelled with its quantity and
        unit, e.g. "voltage U [V]".

        Parameters
        ----------
        path : path-like or binary file, optional
            Where to save the figure as PNG (:data:`FIGURE_SIZE` at :data:`FIGURE_DPI`).

        Returns
        -------
        matplotlib.figure.Figure
            On an Agg canvas (``fig.canvas``), made outside pyplot: no global state,
            whatever backend the user has; matplotlib is imported here, on first use.

        Raises
        ------
        GpiCosimError
            If ``path`` is none of these, before anything is drawn.
        """
        _check_path(path)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        # the columns, which need no pandas; a plug-in's figure hook gets the DataFrame
        trace = self.columns if drawn_by_the_package(self.scenario) else self.trace
        t = trace["time"]
        style = response_style(self.scenario.controller.model, trace)
        title = self._title()
        fig = Figure(figsize=FIGURE_SIZE)
        FigureCanvasAgg(fig)  # PNG drawn by Agg, with no backend lookup at savefig
        fig.subplots_adjust(**panel_margins(FIGURE_SIZE, title.count("\n") + 1))
        axes = fig.subplots(3, 1, sharex=True)
        axes[0].plot(t, trace["output"], label=f"{style.angle} (plant)")
        axes[0].plot(t, trace["reference"], "--", label=f"{style.angle}* (reference)")
        unit = loop_output_unit(self.scenario)
        axes[0].set_ylabel(f"{style.angle} [{unit}]")
        axes[0].legend(loc="best")
        middle = style.middle_panel  # the default one in the output's symbol and unit
        middle(axes[1], trace, *((style.angle, unit) if middle is draw_error_panel else ()))
        quantity = input_quantity(self.scenario.controller.model)
        _draw_input(axes[2], trace, f"{style.input_label or quantity + ' u'} "
                    f"[{label_unit(quantity)}]")
        for ax in axes:
            ax.grid(True, alpha=0.3)
        fig.suptitle(title)
        if path is not None:
            fig.savefig(path, format="png", dpi=FIGURE_DPI)
        return fig

    def _title(self) -> str:
        """The figure's title: the scenario, the status unless ``ok`` (on a line of its
        own, so that the title fits the figure's width), and the errors in its unit."""
        m, unit = self.metrics, loop_output_unit(self.scenario)
        status = "" if m["status"] == "ok" else m["status"]
        if m.get("diverged_at") is not None:
            status += f" at t = {m['diverged_at']:.4g} s"
        errors = f"max |e| = {m['max_abs_error']:.2e} {unit}, " \
            f"final |e| = {m['final_abs_error']:.2e} {unit}"
        return f"{self.scenario.name}: {status}\n{errors}" if status else \
            f"{self.scenario.name}: {errors}"


def _check_path(path) -> None:
    """Refuse a ``path`` of :meth:`SimulationResult.plot` of a type it does not take."""
    if path is not None and not isinstance(path, (str, os.PathLike)) and \
            not callable(getattr(path, "write", None)):
        raise argument_error("SimulationResult.plot(path)", path, "a path (str or "
                             "os.PathLike), a binary file or None")


def _draw_input(axes, trace, label: str) -> None:
    """The figure's lowest panel: the applied input (and its flatness nominal, if the
    trace has it) against time, labelled ``label``."""
    t = trace["time"]
    if "control_nominal" in trace:
        axes.plot(t, trace["control"], color="C2", label="applied")
        axes.plot(t, trace["control_nominal"], "--", color="k", lw=1,
                  label="flatness nominal u*")
        axes.legend(loc="best")
    else:
        axes.plot(t, trace["control"], color="C2")
    axes.set_ylabel(label)
    axes.set_xlabel("time t [s]")
