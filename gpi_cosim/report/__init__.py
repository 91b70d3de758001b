"""The robustness report of a sweep: data, figures and one self-contained HTML file.

- :mod:`gpi_cosim.report.data`: the result store read once, the summary tables;
- :mod:`gpi_cosim.report.designs`: every controller's design, for the design table;
- :mod:`gpi_cosim.report.figures`: sensitivity, heatmap (or line) and response figures;
- :mod:`gpi_cosim.report.layout`: their grids, wrapped titles and log axes;
- :mod:`gpi_cosim.report.html`: :func:`build_report`, the page;
- :mod:`gpi_cosim.report.publish`: the files moved in all or none.

Imports: its own modules (which import errors, config, sim and batch), and
config.overrides for ``toml_value``, re-exported at its old path. batch never imports
report.
"""

from gpi_cosim.config.overrides import toml_value
from gpi_cosim.report.data import (
    CONTROLLER_KEYS,
    Progress,
    Store,
    load_store,
    progress_of,
    reproduce_command,
    summary_table,
    verdict_columns,
    winners,
    worst_runs,
)
from gpi_cosim.report.figures import (
    binned_statistics,
    heatmap_figure,
    line_figure,
    response_figure,
    sensitivity_figure,
)
from gpi_cosim.report.html import build_report, report_files

__all__ = [
    "CONTROLLER_KEYS",
    "Progress",
    "Store",
    "binned_statistics",
    "build_report",
    "heatmap_figure",
    "line_figure",
    "load_store",
    "progress_of",
    "report_files",
    "reproduce_command",
    "response_figure",
    "sensitivity_figure",
    "summary_table",
    "toml_value",
    "verdict_columns",
    "winners",
    "worst_runs",
]
