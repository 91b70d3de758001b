"""Where a tune's runs go: one :class:`~gpi_cosim.batch.sweep.SweepSession` (its workers
and their open plants) and one result store, ``DIR/evaluations/``, for every design.

A design's runs are the set's, each with the run id ``<design index, 6 digits>-<the
set's run id>`` and the design's values as columns beside the set's
(:class:`DesignRuns`); a resumed tune finds there the runs already done, even those of
a design cut short.

Imports: batch.plan, batch.run, batch.store, batch.sweep, batch.units, config.load.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path

from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.batch.run import PlantCache, RunRequest
from gpi_cosim.batch.store import ResultStore, build_manifest, canonical_json
from gpi_cosim.batch.sweep import SweepSession, keep_finished, open_store
from gpi_cosim.batch.units import column_units
from gpi_cosim.config.load import Scenario


def design_label(scenario: Scenario, index: int, values: dict) -> str:
    """How an error names design ``index`` of a tune of ``scenario``."""
    return f"{scenario.source} (design {index}: {canonical_json(values)})"


@dataclass(frozen=True)
class DesignRuns:
    """The requests of one design's runs in the tune's store: run id
    ``<index:06d>-<run id>``, the design's values before the set's."""

    index: int
    values: dict

    def run_id(self, run_id: str) -> str:
        return f"{self.index:06d}-{run_id}"

    def __call__(self, run_id: str, values: dict, index: int) -> RunRequest:
        return RunRequest.planned(self.run_id(run_id), self.values | values, index)


@dataclass
class TuneRuns:
    """Where every design's runs go: one session (its workers and plants) and one store,
    ``DIR/evaluations/``, for the whole tune.

    Attributes
    ----------
    set_ids : list of str
        The set's run ids, in order: a design's runs are ``<index>-<set run id>``.
    batched : dict
        ``{canonical JSON of a design's values: its index}`` of the designs whose runs
        ran in the batch of the initial population (:mod:`gpi_cosim.batch.tune_batch`),
        planned and checked there.
    """

    session: SweepSession
    store: ResultStore
    out: Path
    set_ids: list = field(default_factory=list)
    batched: dict = field(default_factory=dict)
    planned: int = 0  # rows the designs tried so far hold


def open_runs(stack: contextlib.ExitStack, base: Scenario, parameters, out: Path,
              options, designs_done: int = 0, checks: PlantCache | None = None) -> TuneRuns:
    """The session and the store of a tune (the store resumed if it exists); the
    session expects the runs of the designs still to try (``designs_done`` are in the
    tune's journal), which its executor's choice weighs, and takes the plants the tune's
    checks opened (``checks``)."""
    set_plan = plan_sweep(base, progress=False)
    designs = max(1, options.max_evaluations - designs_done)
    session = stack.enter_context(SweepSession(options.sweep, set_plan.count * designs,
                                               checks))
    keys = (*[p.key for p in parameters], *set_plan.keys)
    column_types = {p.key: "float" for p in parameters} | dict(set_plan.column_types)
    manifest = build_manifest(set_plan, session.check(set_plan)) | {
        "runs": set_plan.count * options.max_evaluations,
        "shape": f"{options.max_evaluations} designs × {set_plan.shape}",
        "keys": list(keys), "column_types": column_types,
        "units": column_units(base, keys)}
    store = open_store(out / "evaluations", manifest, keys, column_types, options.sweep)
    runs = TuneRuns(session, store, out / "evaluations", set_plan.run_ids())

    def close(*exc_info) -> None:
        try:
            if exc_info[0] is None:
                store.manifest["runs"] = runs.planned
                store.compact(complete=True)
            else:
                keep_finished(store)
        finally:
            store.close()

    stack.push(close)
    return runs
