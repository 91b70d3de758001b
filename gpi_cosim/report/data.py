"""The report's data: a sweep's result store, read once, and the tables drawn from it.

:func:`load_store` reads ``DIR/runs.parquet`` and ``DIR/manifest.json`` into a
:class:`Store`, labelling each run with its controller (the swept ``controller.kind``
and ``controller.integrals`` when those are axes) and its plant. The store loads the
sweep's base scenario at most once, for labels and for repeating runs
(:meth:`Store.scenario_for`). The tables: :func:`summary_table` (per controller),
:func:`winners` (sentences), :func:`worst_runs` and :func:`reproduce_command`.

Imports: errors, config (the base scenario, the keys' units, ``toml_value``), sim.metrics
(the metrics' labels and units), batch (the store's files, ``scenario_for``). batch
never imports report.
"""

from __future__ import annotations

import html
import json
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from gpi_cosim.batch.plan import scenario_for
from gpi_cosim.batch.store import RESULT_COLUMNS, read_manifest, read_runs
from gpi_cosim.config.load import load_scenario
from gpi_cosim.config.overrides import toml_value
from gpi_cosim.config.schema import Scenario, key_unit
from gpi_cosim.errors import GpiCosimError
from gpi_cosim.sim.metrics import METRIC_KEYS, METRICS

#: The swept keys that tell controllers apart.
CONTROLLER_KEYS = ("controller.kind", "controller.integrals")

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
    """

    out: Path
    runs: pd.DataFrame
    manifest: dict
    keys: list[str]
    _fmu_units: dict = field(default_factory=dict, repr=False)
    _scenario: list = field(default_factory=list, repr=False)  # [Scenario or its error]

    def subset(self, runs: pd.DataFrame) -> Store:
        """The same store restricted to ``runs``, sharing what was already read."""
        return Store(self.out, runs, self.manifest, self.keys, self._fmu_units, self._scenario)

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

    def unit(self, key: str) -> str:
        """The unit of a swept key: the schema's, the FMU's for a plant parameter."""
        unit = key_unit(key)
        if unit is not None:
            return unit
        if key.startswith("plant.parameters."):
            return self._fmu_unit(key.rsplit(".", 1)[1])
        return "as in the scenario"

    def _fmu_unit(self, name: str) -> str:
        if not self._fmu_units:
            import fmpy

            for path in self.manifest.get("fmu_paths", []):
                try:
                    md = fmpy.read_model_description(path)
                except Exception:  # noqa: BLE001 - the FMU moved: a neutral label instead
                    continue
                for v in md.modelVariables:
                    unit = v.unit or (v.declaredType.unit if v.declaredType else None)
                    self._fmu_units.setdefault(v.name, unit or "-")
        return self._fmu_units.get(name, "as in the FMU")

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
    """Read a sweep's result store for a report.

    Raises
    ------
    GpiCosimError
        If ``out`` holds no sweep results, or a corrupt or empty store.
    """
    out = Path(out)
    manifest_path = out / "manifest.json"
    if not manifest_path.exists():
        raise GpiCosimError(f"{out}: no manifest.json; run `gpi-cosim sweep SCENARIO --out "
                            f"{out}` first")
    manifest = read_manifest(out)
    keys = manifest.get("keys", [])
    kinds = {"column_types": dict, "fmu_sha256": dict, "packages": dict, "fmu_paths": list,
             "scenario": str, "scenario_file": str, "scenario_sha256": str}
    bad = [k for k, kind in kinds.items() if not isinstance(manifest.get(k, kind()), kind)]
    if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
        bad.insert(0, "keys")
    if bad:
        raise GpiCosimError(f"{manifest_path}: not a sweep manifest (bad {bad[0]}); pass a "
                            f"new --out or delete {out}")
    runs = read_runs(out)
    missing = [c for c in (*RESULT_COLUMNS, *keys) if c not in runs]
    if missing:
        raise GpiCosimError(f"{out / 'runs.parquet'}: not this sweep's runs table (no "
                            f"{missing[0]} column); pass a new --out or delete {out}")
    if runs.empty:
        raise GpiCosimError(f"{out}: the store holds no finished run yet; run `gpi-cosim "
                            f"sweep SCENARIO --out {out}` (it resumes) first")
    for key, kind in manifest.get("column_types", {}).items():
        if kind == "json" and key in runs:
            runs[key] = runs[key].map(lambda v: json.loads(v) if isinstance(v, str) else v)
    store = Store(out, runs, manifest, list(keys))
    runs["controller"] = _controller_labels(store)
    runs["plant"] = _plant_labels(store)
    return store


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

def summary_table(store: Store) -> pd.DataFrame:
    """Per controller: success rate and, over ok runs, median and worst of each metric."""
    rows = []
    for name, group in store.runs.groupby("controller", sort=True):
        ok = group[group["status"] == "ok"]
        row = {"controller": name, "runs": len(group), "ok": len(ok),
               "success_rate": len(ok) / len(group)}
        for metric in METRIC_KEYS:
            values = ok[metric].astype(float)
            row[f"{metric}_median"] = values.median() if len(values) else np.nan
            row[f"{metric}_worst"] = values.max() if len(values) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def winners(summary: pd.DataFrame) -> list[str]:
    """Sentences naming, for each metric, the controller with the lowest median."""
    sentences = []
    if len(summary) < 2:
        return ["only one controller was swept: nothing to compare"]
    for metric in METRIC_KEYS:
        column = summary[f"{metric}_median"]
        if column.isna().all():
            continue
        ranked = summary.assign(v=column).dropna(subset=["v"]).sort_values("v")
        best, runner = ranked.iloc[0], ranked.iloc[1] if len(ranked) > 1 else None
        text = (f"{METRICS[metric].label}: <b>{html.escape(best['controller'])}</b> "
                f"(median {best['v']:.3g} {METRICS[metric].unit}")
        if runner is not None:
            text += f" vs {html.escape(runner['controller'])} {runner['v']:.3g}"
        sentences.append(text + ")")
    rates = ", ".join(f"{html.escape(r.controller)} {r.success_rate:.0%}"
                      for r in summary.itertuples())
    sentences.append(f"success rate: {rates}")
    return sentences


def reproduce_command(store: Store, row: pd.Series) -> str:
    """A ``gpi-cosim run`` command line that repeats one run of the sweep."""
    parts = ["gpi-cosim", "run", store.manifest.get("scenario_file", "SCENARIO"), "--out",
             f"out/{row['run_id']}"]
    for key in store.keys:
        parts += ["--set", f"{key}={toml_value(plain(row[key]))}"]
    return shlex.join(parts)


def worst_runs(store: Store, count: int = 5) -> pd.DataFrame:
    """Every run that did not finish ok, then the ok runs with the largest max |e|."""
    runs = store.runs
    bad = runs[runs["status"] != "ok"]
    ok = runs[runs["status"] == "ok"].sort_values("max_abs_error", ascending=False)
    return pd.concat([bad.head(count), ok.head(count)])
