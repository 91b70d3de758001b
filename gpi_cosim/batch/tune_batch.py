"""A tune's first designs in one batch: differential evolution's initial population.

``differential_evolution`` asks for its designs one at a time, and each design's runs
(the set's, a few) would run alone: on 2 cores 4 runs of 3 ms keep two threads busy
for 6 ms, then wait for the next design's plan. But the initial population does not
depend on the objective (its members are drawn from the seed, the first is the
scenario's design), and it is most of a tune: 8 members per tuned parameter, 24 of the
default 30 designs for three parameters. So its designs are found first, by the same
call with an objective that only records what it is asked (:func:`first_designs`), and
all their runs go to the executor as one plan (:func:`run_first_designs`): the set's
``[sweep]`` table with one more zip group, the designs. Their rows are stored under
each design's own run ids, ``<index>-<set run id>``, so the search, asking for the same
designs in the same order, finds them done and reduces them
(:attr:`~gpi_cosim.batch.tune_runs.TuneRuns.batched`); the journal, the store and
every output are those of the tune without the batch, bit for bit.

Imports: batch.plan, batch.runs, batch.store, batch.tune_runs, config, errors.
"""

from __future__ import annotations

import copy

from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.batch.runs import run_id
from gpi_cosim.batch.store import canonical_json
from gpi_cosim.batch.tune_runs import DesignRuns, design_label
from gpi_cosim.config.load import load_scenario
from gpi_cosim.config.overrides import with_overrides
from gpi_cosim.errors import ScenarioError

#: The zip group of the batch's designs in its ``[sweep]`` table.
GROUP = "tuned_designs"


class PopulationKnownError(Exception):
    """The designs of the initial population are known (:func:`first_designs`)."""


def first_designs(search, evolve, members: int) -> list[tuple[int, dict]]:
    """The designs the search will ask for first and does not know yet, with the
    evaluation index each will get.

    ``evolve(objective)`` runs the search's ``differential_evolution`` call on
    ``objective``; here it records the designs asked for (returning 0), as
    :meth:`~gpi_cosim.batch.tune._Search.evaluate` would number them (a design asked
    for again keeps its index; one in the journal is numbered but not run), until the
    ``members`` of the initial population have been asked for or the budget is spent:
    beyond them a design depends on the objective's values.
    """
    seen, designs = set(search.seen), []
    index, asked = len(search.evaluations), 0

    def record(x) -> float:
        nonlocal index, asked
        values = search.values(x)
        text = canonical_json(values)
        if text not in seen and index < search.options.max_evaluations:
            seen.add(text)
            if text not in search.known:
                designs.append((index, values))
            index += 1
        asked += 1
        if asked >= members or index >= search.options.max_evaluations:
            raise PopulationKnownError
        return 0.0

    evolve(record)
    return designs


def run_first_designs(search, designs: list[tuple[int, dict]]) -> None:
    """Run the runs of ``designs`` (:func:`first_designs`) as one plan into the tune's
    store; each design is then in :attr:`TuneRuns.batched`.

    A design the scenario refuses is left out (its evaluation says why, as without the
    batch); if the batch's plan is refused as a whole, nothing runs here and each design
    runs on its own when the search asks for it.
    """
    runs, scenario = search.runs, search.scenario
    valid = []
    for index, values in designs:
        label = design_label(scenario, index, values)
        try:
            load_scenario(with_overrides(search.data, values.items(), label),
                          name=scenario.name, folder=scenario.folder, label=label)
        except ScenarioError:
            continue
        valid.append((index, values))
    if len(valid) < 2:
        return
    data = copy.deepcopy(search.data)
    keys = [p.key for p in search.parameters]
    zipped = data["sweep"].setdefault("zip", {})
    zipped[GROUP] = {key: [values[key] for _, values in valid] for key in keys}
    try:
        plan = plan_sweep(load_scenario(data, name=scenario.name, folder=scenario.folder,
                                        label=scenario.source), progress=False)
    except ScenarioError:
        return
    index_of = {canonical_json(values): index for index, values in valid}
    planned = {}  # the batch's run id -> (the design's runs, the set's run id and values)
    for run in plan.runs:
        design = {key: run.values[key] for key in keys}
        rest = {key: value for key, value in run.values.items() if key not in design}
        planned[run.run_id] = DesignRuns(index_of[canonical_json(design)], design), \
            run_id(rest), rest

    def request(plan_id: str, values: dict, index: int):
        design_runs, set_id, rest = planned[plan_id]
        return design_runs(set_id, rest, index)

    runs.session.check(plan)
    runs.session.run(plan, runs.store, runs.out, request=request,
                     store_id=lambda plan_id: planned[plan_id][0].run_id(planned[plan_id][1]))
    runs.batched.update({canonical_json(values): index for index, values in valid})
