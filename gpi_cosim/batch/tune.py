"""Robust gain tuning: :func:`tune` searches a controller's design for the best worst case.

The set: the perturbation set is the scenario's ``[sweep]`` table, or a grid given as
``over = [("events[0].factor", [0.5, 1.0, 1.5]), ...]`` (``--over KEY=LOW:HIGH:N``), which
replaces it. Every design is ONE sweep over that set: the base scenario with the design's
values set as dotted overrides. The whole tune is one
:class:`~gpi_cosim.batch.sweep.SweepSession` of the same executors (auto, serial, threads,
processes, dask: workers started once, plants opened once per worker) and one store,
``DIR/evaluations/`` (:mod:`gpi_cosim.batch.tune_runs`). The designs of the initial
population run first, as one plan (:mod:`gpi_cosim.batch.tune_batch`): the same results.

The objective: a metric of :data:`gpi_cosim.sim.metrics.METRICS` (``max_abs_error``)
over the set's runs: the worst (largest) by default, or the empirical ``quantile`` q (the
value at rank ceil(q·N) of the N sorted runs, so q = 1 is the worst). A run that is not
``ok`` (lost: it does not track, however small its metric; diverged, failed, timed out)
counts as +inf, as does a design the scenario refuses (e.g. gains that overflow).

The search: over :class:`Parameter` s, by default ``controller.design.chi``, ``wn``
(and ``beta`` when the tracking polynomial has degree > 2), ``controller.observer_bandwidth`` for
``gpi_observer``, or ``controller.design.bandwidth`` for a bandwidth design; each in
[value/4, 4·value] (chi in [0.3, 2]), searched in log space (a parameter whose low
bound is <= 0 linearly). ``scipy.optimize.differential_evolution`` with a fixed seed,
``polish=False``, ``updating="immediate"``, a population of :data:`POPSIZE` per
parameter, its first member the scenario's design: the sequence of designs depends only
on the seed and the objective values, never on the budget, so the first N designs of a
tune of budget M > N are those of a tune of budget N. The budget (``max_evaluations``)
stops the search after N distinct designs, the scenario's own first (evaluation 0).
Values are rounded to :data:`DIGITS` significant digits.

Resume and outputs (in ``DIR``)
-------------------------------
``tune.json`` (the settings; a different tune in the same DIR is refused), ``tune.jsonl``
(one line per finished design: index, values, objective, status counts; on a rerun
the designs found there are not run again, so an interrupted tune continues and ends
with the same result), ``best.toml`` (the scenario with the best design written in and
the set as its ``[sweep]``), ``designs.csv`` (every design tried) and ``convergence.png``
(best objective so far vs evaluation).

Imports: errors, config (load, overrides), sim (metrics, result), control, batch (manifest,
plan, run, store, sweep, tune_batch, tune_journal, tune_runs, tune_space).
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import re
import textwrap
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

from gpi_cosim.batch.manifest import results_sha256
from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.batch.run import PlantCache
from gpi_cosim.batch.store import canonical_json, check_out, scenario_sha256
from gpi_cosim.batch.sweep import STATUSES, SweepOptions
from gpi_cosim.batch.tune_batch import PopulationKnownError, first_designs, run_first_designs
from gpi_cosim.batch.tune_journal import Evaluation, open_journal
from gpi_cosim.batch.tune_runs import DesignRuns, TuneRuns, design_label, open_runs
from gpi_cosim.batch.tune_space import (
    DIGITS,
    Parameter,
    check_counts,
    check_keys,
    parse_over,
    parse_param,
)
from gpi_cosim.config.load import Scenario, load_scenario
from gpi_cosim.config.overrides import anchored, toml_value, with_overrides
from gpi_cosim.errors import GpiCosimError, ScenarioError
from gpi_cosim.sim.metrics import METRIC_KEYS, metric_unit

__all__ = ["DIGITS", "POPSIZE", "Evaluation", "Parameter", "TuneOptions", "TuneResult",
           "parse_over", "parse_param", "tune"]

#: differential_evolution's population, per parameter searched.
POPSIZE = 8
#: What the optimizer sees for an objective of +inf.
PENALTY = 1e30
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


@dataclass(frozen=True)
class TuneOptions:
    """How to tune.

    Attributes
    ----------
    objective : str
        A metric of :data:`~gpi_cosim.sim.metrics.METRICS`.
    quantile : float or None
        Reduce by this quantile in (0, 1] instead of the worst run.
    max_evaluations : int
        The designs tried at most, the scenario's own included.
    seed : int
        differential_evolution's seed.
    parameters : tuple of Parameter or None
        The search space (None: :func:`default_parameters`).
    over : tuple of (str, list)
        A grid that replaces the scenario's ``[sweep]`` (empty: use it).
    sweep : SweepOptions
        How each evaluation's sweep runs (its own progress bar is turned off).
    progress : bool
        A tqdm bar over the evaluations on stderr, with the best value so far.
    """

    objective: str = "max_abs_error"
    quantile: float | None = None
    max_evaluations: int = 30
    seed: int = 0
    parameters: tuple[Parameter, ...] | None = None
    over: tuple[tuple[str, list], ...] = ()
    sweep: SweepOptions = field(default_factory=SweepOptions)
    progress: bool = True


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` found: every evaluation (in order), the scenario's own design
    (``evaluations[0]``) and the best one, and the output folder."""

    out: Path
    evaluations: list
    parameters: tuple

    @property
    def initial(self) -> Evaluation:
        return self.evaluations[0]

    @property
    def best(self) -> Evaluation:
        return min(self.evaluations, key=lambda e: (e.objective, e.index))


def _check_options(options: TuneOptions) -> None:
    if options.objective not in METRIC_KEYS:
        raise GpiCosimError(f"--objective {options.objective!r}: unknown metric; use one of "
                            f"{', '.join(METRIC_KEYS)}")
    q = options.quantile
    if q is not None and not (isinstance(q, (int, float)) and 0 < q <= 1):
        raise GpiCosimError(f"--quantile {q!r}: must be in (0, 1], e.g. 0.9")
    check_counts(options.seed, options.max_evaluations, options.parameters, options.over)


def _span(key: str, value: float, low: float | None = None,
          high: float | None = None) -> Parameter:
    return Parameter(key, low if low is not None else value / 4,
                     high if high is not None else value * 4)


def default_parameters(scenario: Scenario) -> tuple[Parameter, ...]:
    """The design values searched by default for the scenario's controller.

    Raises
    ------
    GpiCosimError
        For a design given as ``gains`` or ``poles`` (name them with ``--param``).
    """
    spec = scenario.controller
    design = scenario.data.get("controller", {}).get("design", {})
    if "bandwidth" in design:
        found = [_span("controller.design.bandwidth", float(design["bandwidth"]))]
    elif "gains" in design or "poles" in design:
        raise GpiCosimError("gives gains or poles", source=scenario.source,
                            key="controller.design",
                            fix="name what to search with --param KEY=LOW:HIGH")
    else:
        chi = float(design.get("chi", 0.85))
        found = [_span("controller.design.chi", chi, min(0.3, chi), max(2.0, chi)),
                 _span("controller.design.wn", float(design.get("wn", 2.0)))]
        if len(spec.gains) > 2:  # the tracking polynomial has (s + beta) factors
            found.append(_span("controller.design.beta", float(design.get("beta", 2.0))))
    if spec.kind == "gpi_observer" and "observer_poles" not in scenario.data["controller"]:
        from gpi_cosim.control import Controller

        bandwidth = Controller.from_spec(spec).observer_bandwidth
        found.append(_span("controller.observer_bandwidth", float(bandwidth)))
    return tuple(found)


def reduce_objective(values, statuses, quantile: float | None = None) -> float:
    """The worst (or the empirical ``quantile``) of a metric over runs; a run whose status
    is not ``ok`` (a lost or diverged one too), or whose value is NaN, counts as +inf.

    Examples
    --------
    >>> reduce_objective([0.1, 0.3, 0.2], ["ok"] * 3)
    0.3
    >>> reduce_objective([0.1, 0.3, 0.2, 0.01], ["ok", "ok", "ok", "lost"], 0.5)
    0.2
    """
    scores = sorted(float(v) if status == "ok" and v is not None and not math.isnan(v)
                    else math.inf for v, status in zip(values, statuses, strict=True))
    if not scores:
        return math.inf
    rank = len(scores) if quantile is None else max(1, math.ceil(quantile * len(scores) - 1e-9))
    return scores[rank - 1]


def _set_data(scenario: Scenario, over) -> dict:
    """The scenario's data with the perturbation set as its ``[sweep]`` table."""
    data = copy.deepcopy(scenario.data)
    if over:
        data["sweep"] = {"grid": {key: list(values) for key, values in over}}
    if not data.get("sweep"):
        raise GpiCosimError("no perturbation set", source=scenario.source,
                            fix="add a [sweep] table or give --over KEY=LOW:HIGH:N")
    return data


def _settings(scenario: Scenario, data: dict, parameters, options: TuneOptions) -> dict:
    return {"scenario": scenario.name, "scenario_sha256": scenario_sha256(data),
            "results_sha256": results_sha256(data),
            "parameters": [[p.key, p.low, p.high] for p in parameters],
            "objective": options.objective, "quantile": options.quantile,
            "seed": options.seed, "digits": DIGITS, "popsize": POPSIZE}


def _evaluate(data: dict, scenario: Scenario, values: dict, index: int,
              runs: TuneRuns, options: TuneOptions) -> Evaluation:
    """Run the set for one design into the tune's store and reduce it (a design of the
    initial population's batch is reduced from the rows it stored, planned and checked
    there already)."""
    design_runs = DesignRuns(index, values)
    if runs.batched.get(canonical_json(values)) == index and \
            all(design_runs.run_id(i) in runs.store.done for i in runs.set_ids):
        return _reduced(design_runs, runs, runs.set_ids, options)
    label = design_label(scenario, index, values)
    try:
        design = load_scenario(with_overrides(data, values.items(), label),
                               name=scenario.name, folder=scenario.folder, label=label)
        plan = plan_sweep(design, progress=False)
    except ScenarioError as error:
        counts = {status: 0 for status in STATUSES}
        return Evaluation(index, values, math.inf, counts, error.line())
    runs.session.check(plan)
    runs.session.run(plan, runs.store, runs.out, request=design_runs,
                     store_id=design_runs.run_id)
    return _reduced(design_runs, runs, plan.run_ids(), options)


def _reduced(design_runs: DesignRuns, runs: TuneRuns, set_ids, options: TuneOptions) \
        -> Evaluation:
    """A design's evaluation from its stored rows."""
    rows = [runs.store.done[design_runs.run_id(run_id)] for run_id in set_ids]
    statuses = [row["status"] for row in rows]
    objective = reduce_objective([row[options.objective] for row in rows], statuses,
                                 options.quantile)
    return Evaluation(design_runs.index, design_runs.values, objective,
                      {status: statuses.count(status) for status in STATUSES})


class _BudgetSpentError(Exception):
    """The budget of designs is spent."""


class _Search:
    """The objective differential_evolution calls: a design's values from the search
    point, then the journal's evaluation or a new one (journalled), the progress bar."""

    def __init__(self, scenario, data, parameters, options, out, known, bar, runs):
        self.scenario, self.data, self.parameters = scenario, data, parameters
        self.options, self.out, self.known, self.bar = options, out, known, bar
        self.runs = runs
        self.evaluations: list[Evaluation] = []
        self.seen: dict[str, Evaluation] = {}

    def values(self, x) -> dict:
        return {p.key: p.from_search(float(v)) for p, v in zip(self.parameters, x,
                                                                strict=True)}

    def evaluate(self, values: dict) -> Evaluation:
        text = canonical_json(values)
        if text in self.seen:
            return self.seen[text]
        if len(self.evaluations) >= self.options.max_evaluations:
            raise _BudgetSpentError
        index = len(self.evaluations)
        evaluation = self.known.get(text)
        if evaluation is not None:
            evaluation = replace(evaluation, index=index)
        else:
            evaluation = _evaluate(self.data, self.scenario, values, index, self.runs,
                                   self.options)
            with open(self.out / "tune.jsonl", "a") as journal:
                journal.write(evaluation.line())
        self.evaluations.append(evaluation)
        self.seen[text] = evaluation
        self.runs.planned += sum(evaluation.counts.values())
        if self.bar is not None:
            best = min(e.objective for e in self.evaluations)
            self.bar.set_postfix_str(f"best {self.options.objective} {best:.4g}")
            self.bar.update(1)
        return evaluation

    def __call__(self, x) -> float:
        objective = self.evaluate(self.values(x)).objective
        return objective if math.isfinite(objective) else PENALTY


def _search(search: _Search, start: list, seed: int) -> None:
    """differential_evolution over the parameters until it converges or the budget ends;
    the designs of its initial population run first, in one batch
    (:mod:`~gpi_cosim.batch.tune_batch`)."""
    def evolve(objective) -> None:
        from scipy.optimize import differential_evolution

        bounds = [p.bounds for p in search.parameters]
        x0 = [p.to_search(v) for p, v in zip(search.parameters, start, strict=True)]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                differential_evolution(objective, bounds, x0=x0, seed=seed, polish=False,
                                       popsize=POPSIZE, maxiter=100_000,
                                       updating="immediate", init="latinhypercube",
                                       tol=1e-8, workers=1)
        except (_BudgetSpentError, PopulationKnownError):
            pass

    run_first_designs(search, first_designs(search, evolve,
                                            POPSIZE * len(search.parameters)))
    evolve(search)


def _start(scenario: Scenario, parameters) -> dict:
    """The scenario's own values of the parameters (its design's defaults if unset)."""
    from gpi_cosim.control import Controller

    values = {}
    defaults = {f"controller.design.{k}": v for k, v in (("chi", .85), ("wn", 2.), ("beta", 2.))}
    for p in parameters:
        node = scenario.data
        try:
            for part in re.findall(r"[^.\[\]]+|\[\d+\]", p.key):
                node = node[int(part[1:-1])] if part.startswith("[") else node[part]
            value = float(node)
        except (KeyError, IndexError, TypeError, ValueError):
            value = defaults.get(p.key)
            if p.key == "controller.observer_bandwidth":
                value = getattr(Controller.from_spec(scenario.controller),
                                "observer_bandwidth", None)  # None: not an observer kind
            if value is None:
                value = math.sqrt(p.low * p.high) if p.log else (p.low + p.high) / 2
        values[p.key] = p.clip(value)
    return values


def tune(scenario: Scenario, out: str | Path, options: TuneOptions = TuneOptions()) \
        -> TuneResult:
    """Tune the scenario's design for the best objective over its perturbation set.

    Parameters
    ----------
    scenario : Scenario
        The base scenario (``--set`` already applied).
    out : path
        The tune's folder (created); a tune of the same settings there is resumed.
    options : TuneOptions

    Returns
    -------
    TuneResult
        After ``best.toml``, ``designs.csv`` and ``convergence.png`` are written.

    Raises
    ------
    GpiCosimError
        For bad options (:func:`~gpi_cosim.batch.tune_space.check_counts`), no
        perturbation set, a parameter also swept by the set, a key the scenario refuses
        or does not use (:func:`~gpi_cosim.batch.tune_space.check_keys`), or an ``out``
        that holds a different tune; nothing is written then.
    """
    _check_options(options)
    data = _set_data(scenario, options.over)
    base = load_scenario(data, name=scenario.name, folder=scenario.folder,
                         label=scenario.source)
    parameters = options.parameters or default_parameters(base)
    swept = set(plan_sweep(base, validate=False).keys)
    clash = [p.key for p in parameters if p.key in swept]
    if clash:
        raise GpiCosimError("is both tuned and swept by the set", source=scenario.source,
                            key=clash[0], fix="tune another key or drop it from the set")
    start = _start(base, parameters)
    with contextlib.ExitStack() as stack:
        checks = stack.enter_context(contextlib.closing(PlantCache()))  # the runs' too
        check_keys(data, base, parameters, start, options.over, checks)
        out = check_out(out)
        out.mkdir(parents=True, exist_ok=True)
        known = open_journal(out, _settings(base, data, parameters, options), data)
        bar = None
        if options.progress:
            from gpi_cosim.batch.progress import progress_bar

            bar = stack.enter_context(progress_bar(total=options.max_evaluations,
                                                   unit="design", desc=f"{base.name}: tune",
                                                   dynamic_ncols=True))
        runs = open_runs(stack, base, parameters, out, options, len(known), checks)
        search = _Search(base, data, parameters, options, out, known, bar, runs)
        search.evaluate(start)  # evaluation 0: the scenario's own design
        _search(search, list(start.values()), options.seed)
    result = TuneResult(out, search.evaluations, tuple(parameters))
    _write_outputs(result, base, data, options)
    return result


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _is_table_list(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _toml_table(lines: list, path: list, table: dict) -> None:
    """Append ``table`` at ``path``: its values, then its sub-tables and table lists."""
    for key, value in table.items():
        if not isinstance(value, dict) and not _is_table_list(value):
            lines.append(f"{_toml_key(key)} = {toml_value(value)}")
    for key, value in table.items():
        name = path + [_toml_key(key)]
        if isinstance(value, dict):
            lines.extend(["", f"[{'.'.join(name)}]"])
            _toml_table(lines, name, value)
        elif _is_table_list(value):
            for item in value:
                lines.extend(["", f"[[{'.'.join(name)}]]"])
                _toml_table(lines, name, item)


def scenario_toml(data: dict, header: str = "") -> str:
    """A scenario's raw data as a TOML document (``header`` as leading comment lines).

    Examples
    --------
    >>> print(scenario_toml({"name": "x", "sweep": {"grid": {"events[0].factor": [1.0]}}}))
    name = "x"
    <BLANKLINE>
    [sweep]
    <BLANKLINE>
    [sweep.grid]
    "events[0].factor" = [1.0]
    <BLANKLINE>
    """
    lines = [f"# {line}".rstrip() for text in header.splitlines()
             for line in textwrap.wrap(text, 86, subsequent_indent="  ") or [""]]
    _toml_table(lines, [], data)
    return "\n".join(lines).lstrip("\n") + "\n"


def _write_outputs(result: TuneResult, scenario: Scenario, data: dict,
                   options: TuneOptions) -> None:
    """``best.toml``, ``designs.csv`` and ``convergence.png`` in the tune's folder."""
    best, out = result.best, result.out
    reduction = "worst" if options.quantile is None else f"{options.quantile:g}-quantile"
    header = (f"{scenario.name}, tuned by gpi-cosim tune: {reduction} {options.objective} "
              f"= {best.objective:.6g} over the [sweep] set (evaluation {best.index}; the "
              f"scenario's own design: {result.initial.objective:.6g})\n"
              f"  gpi-cosim sweep {out / 'best.toml'}")
    tuned = anchored(with_overrides(data, best.values.items(), str(out / "best.toml")),
                     scenario.folder)
    (out / "best.toml").write_text(scenario_toml(tuned, header))
    _write_designs(result, out / "designs.csv")
    _plot_convergence(result, scenario, options, out / "convergence.png")


def _write_designs(result: TuneResult, path: Path) -> None:
    import csv

    keys = [p.key for p in result.parameters]
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["evaluation", *keys, "objective", *STATUSES, "error"])
        for e in result.evaluations:
            writer.writerow([e.index, *(repr(e.values[k]) for k in keys), repr(e.objective),
                             *(e.counts.get(s, 0) for s in STATUSES), e.error or ""])


_SUPERSCRIPTS = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _decade_labels(labelOnlyBase: bool):  # noqa: N803 - matplotlib's name
    """matplotlib's log-axis labels (the same ticks labelled) as plain text: a decade as
    10⁻², another tick to 3 digits (0.15). Its own are mathtext, whose parser costs about
    5 ms per new label, a third of the figure."""
    from matplotlib.ticker import LogFormatter

    class DecadeLabels(LogFormatter):
        def __call__(self, x, pos=None):
            if not super().__call__(x, pos) or not x > 0:  # a tick left unlabelled
                return ""
            exponent = round(math.log10(x))
            if math.isclose(x, 10.0 ** exponent, rel_tol=1e-9):
                return "10" + str(exponent).translate(_SUPERSCRIPTS)
            return f"{x:.3g}"

    return DecadeLabels(10, labelOnlyBase=labelOnlyBase)


def _plot_convergence(result: TuneResult, scenario: Scenario, options: TuneOptions,
                      path: Path):
    """Best objective so far vs evaluation, log y (drawn by Agg, without pyplot); the
    figure, written to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from gpi_cosim.sim.result import input_unit, loop_output_unit

    best, xs, ys = math.inf, [], []
    for e in result.evaluations:
        best = min(best, e.objective)
        if math.isfinite(best) and best > 0:
            xs.append(e.index)
            ys.append(best)
    reduction = "worst" if options.quantile is None else f"{options.quantile:g}-quantile"
    unit = metric_unit(options.objective, input_unit(scenario),
                       loop_output_unit(scenario))
    figure = Figure(figsize=(6, 4))
    FigureCanvasAgg(figure)
    axes = figure.subplots()
    # fixed margins: tight_layout would measure every tick label of the log axis (~1 s)
    figure.subplots_adjust(left=0.14, right=0.97, bottom=0.12, top=0.92)
    axes.step(xs, ys, where="post", label="best so far")
    shown = [e for e in result.evaluations if math.isfinite(e.objective) and e.objective > 0]
    axes.scatter([e.index for e in shown], [e.objective for e in shown], s=8, color="0.6",
                 label="each design")
    if ys:
        axes.set_yscale("log")
        axes.yaxis.set_major_formatter(_decade_labels(labelOnlyBase=True))
        axes.yaxis.set_minor_formatter(_decade_labels(labelOnlyBase=False))
    axes.set_xlabel("evaluation (design tried) [-]")
    axes.set_ylabel(f"best {reduction} {options.objective} so far [{unit}]")
    # at a set height: matplotlib places a title over the tick labels by measuring them (15 ms)
    axes.set_title(f"{scenario.name}: tuning convergence", y=1.0, pad=6.0)
    hidden = len(result.evaluations) - len(shown)
    if hidden:  # a design with a run not ok has no point on a log axis: say so
        axes.text(0.01, 0.01, f"{hidden} of {len(result.evaluations)} designs not shown: "
                  "objective +inf (a run of theirs was not ok, or refused)",
                  transform=axes.transAxes, fontsize=8, color="0.35", va="bottom")
    axes.legend()
    axes.grid(True, which="both", alpha=0.3)
    figure.savefig(path, dpi=100)
    return figure

