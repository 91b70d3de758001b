"""The report's data: a sweep's result store, read once, and the tables drawn from it.

:func:`load_store` reads ``DIR/runs.parquet`` and ``DIR/manifest.json`` into a
:class:`Store`, labelling each run with its controller (the swept ``controller.kind``
and ``controller.integrals`` when those are axes) and its plant. The store loads the
sweep's base scenario at most once, for labels and for repeating runs
(:meth:`Store.scenario_for`). The tables: :func:`summary_table` (per controller),
:func:`winners` (sentences), :func:`worst_runs` and :func:`reproduce_command`; the
design table is :mod:`gpi_cosim.report.designs`.

Imports: errors, config (the base scenario, ``toml_value``), sim.result (the input's
unit), sim.units, sim.metrics (the metrics' labels and units), batch (the store's files,
``scenario_for``, the keys' units), fmi.units (a variable's unit), fmi.description (the
FMUs' units, on use). batch never imports report.
"""

from __future__ import annotations

import functools
import html
import json
import os
import shlex
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from gpi_cosim.batch.plan import scenario_for
from gpi_cosim.batch.store import (
    RESULT_COLUMNS,
    RETRIED,
    Status,
    keep_latest,
    read_journal,
    read_manifest,
    read_table,
    rows_table,
)
from gpi_cosim.batch.units import swept_key_unit
from gpi_cosim.config.load import load_scenario
from gpi_cosim.config.overrides import toml_value
from gpi_cosim.config.schema import Scenario
from gpi_cosim.errors import GpiCosimError
from gpi_cosim.fmi.units import declared_unit
from gpi_cosim.sim.metrics import METRIC_KEYS, METRICS, metric_unit
from gpi_cosim.sim.result import input_unit, loop_output_unit
from gpi_cosim.sim.units import NO_UNIT

#: The swept keys that tell controllers apart.
CONTROLLER_KEYS = ("controller.kind", "controller.integrals")
#: The order statuses are listed in; any other status follows, as a failure.
STATUS_ORDER = tuple(status.value for status in Status)
#: The statuses of a run that produced a trace: it tracks, it ran to the end without
#: tracking, it stopped at the divergence limit.
VERDICTS = (Status.OK.value, Status.LOST.value, Status.DIVERGED.value)


@dataclass(frozen=True)
class Progress:
    """How far a sweep got: its planned runs against the finished ones.

    Attributes
    ----------
    planned : int or None
        The runs the sweep plans (manifest.json's ``runs``; None if it does not say).
    stored : int
        Distinct finished runs: those the report shows (in runs.parquet, or journalled
        since its last compaction).
    counts : dict of str to int
        The finished runs by status, every status (known or not) listed.
    finish : str
        The command that finishes the sweep: ``gpi-cosim sweep SCENARIO_FILE --out DIR``.
    scenario_missing : bool
        Whether the scenario file that command names is gone.
    """

    planned: int | None
    stored: int
    counts: dict
    finish: str
    scenario_missing: bool = False

    @property
    def finished(self) -> int:
        """Runs finished: those the report shows."""
        return self.stored

    @property
    def missing(self) -> int:
        """Planned runs that have not finished (0 if the plan's size is unknown)."""
        return 0 if self.planned is None else max(self.planned - self.finished, 0)

    @property
    def complete(self) -> bool:
        """Whether the report shows every planned run."""
        return self.missing == 0

    @property
    def retried(self) -> int:
        """Runs of the report that the finish command runs again (timeout, killed)."""
        return sum(n for status, n in self.counts.items() if status in RETRIED)

    @property
    def not_ok(self) -> int:
        """Runs of the report that did not finish ok (any other status is a failure)."""
        return sum(n for status, n in self.counts.items() if status != "ok")

    def counts_text(self, ok: bool = True) -> str:
        """``"20 ok, 3 diverged, 2 failed, 1 timeout"``: every status with runs (without
        ``ok`` if not ``ok``), the known ones first."""
        order = sorted(self.counts, key=lambda s: (STATUS_ORDER.index(s)
                                                   if s in STATUS_ORDER else 99, s))
        return ", ".join(f"{self.counts[s]} {s}" for s in order
                         if self.counts[s] and (ok or s != "ok"))

    def finish_advice(self) -> str:
        """``"run `gpi-cosim sweep S --out DIR`"``, saying first if S must be restored."""
        restore = "restore the scenario file it names, then " if self.scenario_missing else ""
        return f"{restore}run `{self.finish}`"

    def summary(self) -> str:
        """One line: the runs and their statuses, and if incomplete, what is missing and
        the command that finishes the sweep."""
        if self.complete:
            line = f"{self.stored} runs: {self.counts_text()}"
            if self.retried:
                line += (f"; {self.retried} timed out or killed: to run them again, "
                         f"{self.finish_advice()}")
            return line
        line = (f"INCOMPLETE sweep: {self.finished} of {self.planned} planned runs "
                f"finished, {self.missing} missing; this report shows {self.stored} "
                f"({self.counts_text()})")
        return (line + f"; to finish the sweep, {self.finish_advice()} (it resumes), then "
                f"run `{self.report_again}`")

    @property
    def report_again(self) -> str:
        """The command that builds the report again: ``gpi-cosim report DIR``."""
        return shlex.join(["gpi-cosim", "report", shlex.split(self.finish)[-1]])


@dataclass
class Store:
    """A sweep's results as the report reads them.

    Attributes
    ----------
    out : Path
    runs : DataFrame
        One row per run; swept values decoded; ``controller`` and ``plant`` label
        columns added.
    manifest : dict
    keys : list of str
        The swept dotted keys.
    progress : Progress or None
        Planned against finished runs (None for a store not read from a folder).
    """

    out: Path
    runs: pd.DataFrame
    manifest: dict
    keys: list[str]
    progress: Progress | None = None
    _fmu_units: dict = field(default_factory=dict, repr=False)
    _scenario: list = field(default_factory=list, repr=False)  # [Scenario or its error]

    def subset(self, runs: pd.DataFrame) -> Store:
        """The same store restricted to ``runs``, sharing what was already read."""
        return replace(self, runs=runs)

    def color(self, controller: str) -> str:
        """The same matplotlib color for a controller in every figure."""
        names = sorted(self.runs["controller"].unique())
        return f"C{names.index(controller) % 10}"

    @property
    def axes(self) -> list[str]:
        """Swept numeric keys that take two or more values, besides the controller's."""
        axes = []
        for key in self.keys:
            if key in CONTROLLER_KEYS:
                continue
            values = self.runs[key]
            if pd.api.types.is_numeric_dtype(values) and values.nunique() > 1:
                axes.append(key)
        return axes

    @functools.cached_property
    def input_unit(self) -> str:
        """The SI unit of the loop's input (N·m, V or N): its first run's (a store per plant
        holds one plant), or the sweep scenario's; found once per store."""
        try:
            if len(self.runs):
                return input_unit(self.scenario_for(self.runs.iloc[0]))
            return input_unit(self.base_scenario())
        except Exception:  # noqa: BLE001 - a moved scenario: say what the unit is of
            return "input unit"

    @functools.cached_property
    def output_unit(self) -> str:
        """The SI unit of the loop's output (rad, or m for a position model), as
        :attr:`input_unit` finds it."""
        try:
            if len(self.runs):
                return loop_output_unit(self.scenario_for(self.runs.iloc[0]))
            return loop_output_unit(self.base_scenario())
        except Exception:  # noqa: BLE001 - a moved scenario: the angle's, as before
            return "rad"

    def metric_unit(self, metric: str) -> str:
        """The unit of ``metric`` in this sweep (the input's for the input's metrics, the
        output's for the error's)."""
        return metric_unit(metric, self.input_unit, self.output_unit)

    def unit(self, key: str) -> str:
        """The unit of a swept key (:meth:`known_unit`), else a neutral label."""
        unit = self.known_unit(key)
        if unit is not None:
            return unit
        return "as in the FMU" if key.startswith("plant.parameters.") else "as in the scenario"

    def known_unit(self, key: str) -> str | None:
        """The unit of a swept key: manifest.json's ``units`` (a sweep's since issue 20),
        else :func:`~gpi_cosim.batch.units.swept_key_unit` (the schema's, the FMU's for a
        plant parameter, the model's); None where nothing states one."""
        stated = (self.manifest.get("units") or {}).get(key)
        if isinstance(stated, str) and stated and stated != NO_UNIT:
            return stated
        model = None
        if key.startswith("controller.model."):
            try:
                model = type(self.base_scenario().controller.model)
            except Exception:  # noqa: BLE001 - a moved scenario: no unit to give
                model = None
        return swept_key_unit(key, self.input_unit, self._fmu_unit, model, self.output_unit)

    def _fmu_unit(self, name: str) -> str | None:
        """The unit the sweep's FMUs declare for variable ``name`` (``"-"`` for none), or
        None if no FMU that can still be read has it."""
        if not self._fmu_units:
            from gpi_cosim.fmi.description import read_description

            for path in self.manifest.get("fmu_paths", []):
                try:
                    md = read_description(path)
                except GpiCosimError:  # the FMU moved: a neutral label instead
                    continue
                for v in md.modelVariables:
                    unit = declared_unit(v)
                    self._fmu_units.setdefault(v.name, unit or NO_UNIT)
        # a system's component variable (motor.R) is its component FMU's R
        return self._fmu_units.get(name) or self._fmu_units.get(name.rsplit(".", 1)[-1])

    def base_scenario(self) -> Scenario:
        """The sweep's scenario file, loaded once per store (and its subsets).

        Raises
        ------
        Exception
            Whatever loading it raised (a moved file: ScenarioError), every time.
        """
        if not self._scenario:
            try:
                self._scenario.append(load_scenario(self.manifest["scenario_file"]))
            except Exception as error:  # noqa: BLE001 - kept, and raised to each caller
                self._scenario.append(error)
        if isinstance(self._scenario[0], BaseException):
            raise self._scenario[0]
        return self._scenario[0]

    def scenario_for(self, row: pd.Series) -> Scenario:
        """The validated scenario of one run: the base scenario with its swept values."""
        return scenario_for(self.base_scenario(), {k: plain(row[k]) for k in self.keys})


def load_store(out: str | Path) -> Store:
    """Read a sweep's result store for a report, and how far the sweep got.

    The report shows every finished run: those of runs.parquet and those journalled since
    its last compaction (all of them, for a sweep killed in its first 30 s), kept as the
    sweep keeps them (:func:`~gpi_cosim.batch.store.keep_latest`). Every error names a
    fix that exists: the ``gpi-cosim sweep`` command (with its ``--out``) that makes,
    resumes or rebuilds the store, or what to delete first.

    Raises
    ------
    GpiCosimError
        If ``out`` holds no sweep results, or a corrupt or empty store.
    """
    out = Path(out)
    manifest = _read_manifest(out)
    keys = manifest.get("keys", [])
    journal = read_journal(out, keys, manifest.get("column_types", {}))
    progress = _progress(out, manifest, None)
    fix = _table_fix(out, manifest, progress, bool(journal))
    runs_path = out / "runs.parquet"
    if os.path.lexists(runs_path) and not runs_path.is_file():
        raise GpiCosimError(f"{runs_path}: is not a file; {fix}")
    table = read_table(out, (*RESULT_COLUMNS, *keys), fix=fix) if runs_path.exists() else None
    runs = _with_journal(table, journal, manifest)
    if runs.empty:
        raise GpiCosimError(f"{out}: the store holds no finished run yet; "
                            f"{progress.finish_advice()} (it resumes) first")
    # A status this version does not know (or none) is shown, as a failure.
    runs["status"] = runs["status"].map(lambda v: v if isinstance(v, str) and v else "unknown")
    for key, kind in manifest.get("column_types", {}).items():
        if kind == "json" and key in runs:
            runs[key] = runs[key].map(lambda v: json.loads(v) if isinstance(v, str) else v)
    store = Store(out, runs, manifest, list(keys), _progress(out, manifest, runs))
    runs["controller"] = _controller_labels(store)
    runs["plant"] = _plant_labels(store)
    return store


def _with_journal(table, journal: list[dict], manifest: dict) -> pd.DataFrame:
    """The rows of runs.parquet (``table``, or None) with the ``journal``'s rows that it
    does not hold yet, as a DataFrame sorted by run id."""
    shown = {} if table is None else dict(zip(table.column("run_id").to_pylist(),
                                              table.column("status").to_pylist(),
                                              strict=True))
    stubs = {run_id: {"run_id": run_id, "status": status} for run_id, status in shown.items()}
    done = dict(stubs)
    for row in journal:
        keep_latest(done, row)
    newer = {run_id: row for run_id, row in done.items() if row is not stubs.get(run_id)}
    if table is not None and not newer:
        return table.to_pandas()
    if not newer:  # no runs.parquet, no journal row: an empty store
        return pd.DataFrame(columns=["run_id", "status"])
    added = rows_table(newer, manifest, manifest.get("keys", []),
                       manifest.get("column_types", {})).to_pandas()
    if table is None:
        return added
    kept = table.to_pandas()
    kept = kept[~kept["run_id"].isin(list(newer))]
    return pd.concat([kept, added[[c for c in kept.columns if c in added]]],
                     ignore_index=True).sort_values("run_id", ignore_index=True)


def _sweep_again(out: Path, scenario: str = "SCENARIO") -> str:
    """The fix for a store that cannot be read: delete it and sweep again."""
    command = shlex.join(["gpi-cosim", "sweep", scenario, "--out", str(out)])
    return (f"delete {out} and run `{command}` to sweep again (or give `gpi-cosim report` "
            "the folder of another sweep)")


def _read_manifest(out: Path) -> dict:
    """``out/manifest.json``, checked; errors name the report's fixes."""
    manifest_path = out / "manifest.json"
    if out.exists() and not out.is_dir():
        raise GpiCosimError(f"{out}: is a file, not a sweep's result folder; give "
                            "`gpi-cosim report` the folder a sweep wrote runs.parquet in")
    if not os.path.lexists(manifest_path):
        if any(os.path.lexists(out / n) for n in ("runs.parquet", "journal.jsonl")):
            raise GpiCosimError(f"{out}: holds sweep results but no manifest.json; "
                                f"{_sweep_again(out)}")
        raise GpiCosimError(f"{out}: no manifest.json (no sweep results here); run "
                            f"`gpi-cosim sweep SCENARIO --out {out}` first")
    manifest = read_manifest(out, fix=_sweep_again(out))
    keys = manifest.get("keys", [])
    kinds = {"column_types": dict, "fmu_sha256": dict, "packages": dict, "fmu_paths": list,
             "scenario": str, "scenario_file": str, "scenario_sha256": str}
    bad = [k for k, kind in kinds.items() if not isinstance(manifest.get(k, kind()), kind)]
    if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
        bad.insert(0, "keys")
    planned = manifest.get("runs", 0)
    if isinstance(planned, bool) or not isinstance(planned, int) or planned < 0:
        bad.append("runs")
    if bad:
        raise GpiCosimError(f"{manifest_path}: not a sweep manifest (bad {bad[0]}); "
                            f"{_sweep_again(out)}")
    return manifest


def _table_fix(out: Path, manifest: dict, progress: Progress, journal: bool) -> str:
    """The fix for a bad runs.parquet: rebuild it from the journal (if it holds rows), or
    sweep again."""
    if journal:
        return (f"delete {out / 'runs.parquet'}, then {progress.finish_advice()}: it "
                "rebuilds it from journal.jsonl")
    return _sweep_again(out, manifest.get("scenario_file") or "SCENARIO")


def _progress(out: Path, manifest: dict, runs: pd.DataFrame | None) -> Progress:
    """The sweep's progress: its finished ``runs`` (None: none read yet) against the
    plan."""
    counts = {} if runs is None else {str(k): int(v) for k, v in
                                     runs["status"].value_counts().items()}
    scenario_file = manifest.get("scenario_file") or "SCENARIO"
    finish = shlex.join(["gpi-cosim", "sweep", scenario_file, "--out", os.path.abspath(out)])
    return Progress(planned=manifest.get("runs"),
                    stored=0 if runs is None else runs["run_id"].nunique(), counts=counts,
                    finish=finish, scenario_missing=not Path(scenario_file).is_file())


def progress_of(store: Store) -> Progress:
    """The progress of a store's sweep, from its runs and manifest."""
    return _progress(store.out, store.manifest, store.runs)


def _base_or_none(store: Store) -> Scenario | None:
    """The base scenario, or None when its file is gone (labels then fall back)."""
    try:
        return store.base_scenario()
    except Exception:  # noqa: BLE001 - a moved scenario file costs only labels
        return None


def _plant_labels(store: Store) -> pd.Series:
    runs = store.runs
    if "plant.model" in runs:
        return runs["plant.model"].astype(str)
    if "plant.fmu" in runs:
        return runs["plant.fmu"].map(lambda p: Path(str(p)).name)
    base = _base_or_none(store)
    plant = base.plant if base is not None else None
    name = (plant.model or plant.fmu.name) if plant is not None else "plant"
    return pd.Series(name, index=runs.index)


def _controller_labels(store: Store) -> pd.Series:
    runs = store.runs
    if "controller.kind" in runs:
        label = runs["controller.kind"].astype(str)
    else:
        base = _base_or_none(store)
        label = pd.Series(base.controller.kind if base else "controller", index=runs.index)
    if "controller.integrals" in runs:
        label = label + " m=" + runs["controller.integrals"].astype(str)
    return label


def plain(value):
    """A NumPy scalar from the runs table as the Python value the scenario held."""
    return value.item() if isinstance(value, np.generic) else value


# --- tables ------------------------------------------------------------------------------

#: The verdicts every summary counts, present or not; ``timeout``, ``killed`` and any
#: status this version does not know are counted where a run has them.
COUNTED = (Status.OK.value, Status.LOST.value, Status.DIVERGED.value, Status.FAILED.value)


def verdict_columns(runs: pd.DataFrame) -> list[str]:
    """The status columns of a summary of ``runs``: :data:`COUNTED`, then every other
    status a run has (``timeout`` and ``killed`` first, unknown ones after, by name)."""
    present = set(runs["status"]) - set(COUNTED)
    return [*COUNTED, *sorted(present, key=lambda s: (STATUS_ORDER.index(s)
                                                      if s in STATUS_ORDER else 99, s))]


def summary_table(store: Store) -> pd.DataFrame:
    """Per controller: its runs, how many ended with each verdict (:func:`verdict_columns`:
    ``ok``, ``lost``, ``diverged``, ``failed``, and ``timeout`` or ``killed`` when a run
    has them), the success rate (the fraction ok), and of each metric the median over the
    ok runs and the worst over every run (:func:`worst_value`)."""
    rows = []
    statuses = verdict_columns(store.runs)
    for name, group in store.runs.groupby("controller", sort=True):
        ok = group[group["status"] == "ok"]
        row = {"controller": name, "runs": len(group),
               **{s: int((group["status"] == s).sum()) for s in statuses},
               "success_rate": len(ok) / len(group)}
        for metric in METRIC_KEYS:
            values = ok[metric].astype(float)
            row[f"{metric}_median"] = values.median() if len(values) else np.nan
            row[f"{metric}_worst"] = worst_value(group[metric], group["status"])
        rows.append(row)
    return pd.DataFrame(rows)


def worst_value(values: pd.Series, statuses: pd.Series) -> float:
    """The worst (largest) of a metric over a controller's runs: over those that reached
    their stop time (``ok`` and ``lost``, whose metrics are of the whole run), and +inf
    if a run diverged or has no result (its metric is of the part it ran, or none).

    Examples
    --------
    >>> worst_value(pd.Series([0.1, 1.3]), pd.Series(["ok", "lost"]))
    1.3
    >>> worst_value(pd.Series([0.1, 0.01]), pd.Series(["ok", "diverged"]))
    inf
    """
    whole = statuses.isin([Status.OK.value, Status.LOST.value])
    if not whole.all():
        return float("inf")
    values = values.astype(float)
    return float(values.max()) if len(values) and not values.isna().any() else np.nan


def winners(summary: pd.DataFrame, input_unit: str = "N·m",
            output_unit: str = "rad") -> list[str]:
    """Sentences naming, for each metric, the best controller: of those with the highest
    success rate, the one with the lowest median over its ``ok`` runs, so that a
    controller that tracks in fewer runs never wins on the few it kept; in ``input_unit``
    and ``output_unit``. Then each controller's success rate, with its lost and diverged
    runs."""
    sentences = []
    if len(summary) < 2:
        return ["only one controller was swept: nothing to compare"]
    for metric in METRIC_KEYS:
        column = summary[f"{metric}_median"]
        if column.isna().all():
            continue
        ranked = summary.assign(v=column).dropna(subset=["v"]).sort_values(
            ["success_rate", "v"], ascending=[False, True], kind="stable")
        best, runner = ranked.iloc[0], ranked.iloc[1] if len(ranked) > 1 else None
        text = (f"{METRICS[metric].label}: <b>{html.escape(best['controller'])}</b> "
                f"(median {best['v']:.3g} {metric_unit(metric, input_unit, output_unit)}"
                f"{_ok_share(best)}")
        if runner is not None:
            text += f"; {html.escape(runner['controller'])} {runner['v']:.3g}{_ok_share(runner)}"
        sentences.append(text + ")")
    rates = ", ".join(f"{html.escape(r['controller'])} {r['success_rate']:.0%}"
                      + _not_ok_text(r) for _, r in summary.iterrows())
    sentences.append(f"success rate: {rates}")
    return sentences


def _ok_share(row: pd.Series) -> str:
    """``", 9 of 10 runs ok"``: how many runs a summary row's median is over."""
    return f", {row['ok']} of {row['runs']} runs ok"


def _not_ok_text(row: pd.Series) -> str:
    """`` (3 lost, 1 diverged)`` for a summary row with runs not ok, else ``""``."""
    parts = [f"{row[s]} {s}" for s in (*STATUS_ORDER[1:], "unknown") if row.get(s, 0)]
    return f" ({', '.join(parts)})" if parts else ""


def reproduce_command(store: Store, row: pd.Series) -> str:
    """A ``gpi-cosim run`` command line that repeats one run of the sweep."""
    parts = ["gpi-cosim", "run", store.manifest.get("scenario_file", "SCENARIO"), "--out",
             f"out/{row['run_id']}"]
    for key in store.keys:
        parts += ["--set", f"{key}={toml_value(plain(row[key]))}"]
    return shlex.join(parts)


def worst_runs(store: Store, count: int = 5) -> pd.DataFrame:
    """The first ``count`` runs that did not end ok (those without a result first, then the
    diverged and the lost ones, the largest final |e| first), then the ``count`` ok runs
    with the largest max |e|."""
    runs = store.runs
    bad = runs[runs["status"] != "ok"]
    rank = bad["status"].map({"diverged": 1, "lost": 2}).fillna(0).to_numpy()
    final = bad["final_abs_error"].astype(float).fillna(-np.inf).to_numpy()
    bad = bad.iloc[np.lexsort((-final, rank))]
    ok = runs[runs["status"] == "ok"].sort_values("max_abs_error", ascending=False)
    return pd.concat([bad.head(count), ok.head(count)])
