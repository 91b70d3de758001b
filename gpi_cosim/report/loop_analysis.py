"""The report's analysis table: each controller's sampled loop on the nominal plant.

For every controller of a plant's runs (one per controller label, from the scenario of
its first run), :func:`analysis_frame` runs :func:`gpi_cosim.analysis.analyze.
analyze_scenario` on the nominal plant: the run's swept values without the ones that
perturb the plant (``plant.parameters.*``, parameter jumps, disturbances, the sensor)
and without its sample period (the scenario's h is analyzed, and the largest stable h
reported). The rows are :func:`gpi_cosim.analysis.table.analysis_rows`', one per
controller and operating point, after its sample period, delay and saturation.

Imports: analysis.table, batch.child_calls (analysis.analyze there or here), report.data.
"""

from __future__ import annotations

import html

import pandas as pd

from gpi_cosim.analysis.table import analysis_rows, limits_text
from gpi_cosim.batch.child_calls import Isolated
from gpi_cosim.report.data import Store, plain

#: The prefixes of the swept keys that describe the loop, not a perturbation of it.
_LOOP_KEYS = ("controller.", "plant.", "reference.", "simulation.")


def _nominal(key: str) -> bool:
    return key.startswith(_LOOP_KEYS) and not key.startswith("plant.parameters") and \
        key != "controller.sample_period"


def analysis_frame(store: Store) -> pd.DataFrame:
    """One row per controller and operating point: the analysis table's quantities.

    Raises
    ------
    Exception
        What loading the scenario, linearizing the plant or building a controller raised.
    """
    from gpi_cosim.batch.plan import scenario_for

    keys = [key for key in store.keys if _nominal(key)]
    rows = []
    for label, group in store.runs.groupby("controller", sort=True):
        first = group.iloc[0]
        scenario = scenario_for(store.base_scenario(), {k: plain(first[k]) for k in keys})
        with Isolated(scenario, "the report's process") as isolated:  # code not ours: there
            analysis = isolated("gpi_cosim.analysis.analyze:analyze_scenario", scenario,
                                during="while the plant was linearized and the loop analyzed")
        table = analysis_rows(analysis)
        for index, point in enumerate(analysis.points):
            row = {"controller": str(label), "h [ms]": f"{analysis.sample_period * 1e3:g}",
                   "delay [samples]": str(analysis.delay),
                   "saturation": limits_text(analysis), "point": point.label}
            row.update({quantity: values[index] for quantity, values in table})
            rows.append(row)
    return pd.DataFrame(rows)


def analysis_html(store: Store, table) -> str:
    """The section's HTML: the table (drawn by ``table(frame)``), or why there is none."""
    try:
        frame = analysis_frame(store)
    except Exception as error:  # noqa: BLE001 - an FMU without Model Exchange costs this table
        return (f"<p>The sampled-loop analysis needs the plant's linearization, which "
                f"failed: {html.escape(str(error))}</p>")
    return ('<div class="wide">' + table(frame) + "</div><p>The plant linearized at rest "
            "at the reference's initial and final values, its zero-order hold exact; the "
            "controller's law linearized there (saturation assumed inactive); the margins "
            "of the loop broken at the plant input (<code>gpi-cosim analyze</code>).</p>")
