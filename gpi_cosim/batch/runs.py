"""The runs of a sweep plan, made when read: their ids and values, and their scenarios.

A plan of 10⁶ runs must not hold 10⁶ scenarios, nor validate each from scratch (about
1 ms each). Three pieces make a run only when it is read:

- :class:`RunList`, the runs of a product of factors (each a list of value rows) as a
  sequence: run ``i`` is the mixed-radix digits of ``i``, one level per factor, the
  last factor fastest (:func:`itertools.product` order). Its id is the sha256 of the
  canonical JSON of its values, joined from fragments made once per factor level.
- :class:`PartMemo`, which validates a run part by part
  (:data:`gpi_cosim.config.load.PARTS`): a part is read again only for a new
  combination of the levels of the factors whose keys lie under its tables (and of the
  parts it reads); the run's data is the base data with only the swept paths copied
  (:func:`gpi_cosim.config.overrides.with_overrides`). The scenario is equal to
  :func:`~gpi_cosim.load_scenario` of the base data with the run's values set. Once the
  plan has checked its swept designs in batches, a run is its template's scenario with
  its design's gains (:meth:`PartMemo.scenario`), not read and checked again.
- :class:`OnDemand`, a sequence whose items are built when read, and a thread-safe
  feed of them (:meth:`OnDemand.get_nowait`), for the executors' queues.

Imports: cache_keys, config (controller, load, overrides), batch.store.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import queue
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

from gpi_cosim.batch.store import canonical_json
from gpi_cosim.cache_keys import exact_key
from gpi_cosim.config.controller import with_design
from gpi_cosim.config.load import PARTS, Scenario, shared_roles, validate_data
from gpi_cosim.config.overrides import with_overrides

#: A factor of the product: its keys and one tuple of values per level.
Factor = tuple[list[str], list[tuple]]
#: Entries a part's memo keeps before it starts afresh (a bound on memory).
MEMO_LIMIT = 50_000
#: How the runs' scenarios name their source, as ``load_scenario`` of a dict does.
RUN_LABEL = "<dict>"
#: The most runs a sweep may have. A run id is 48 bits (12 hex digits), so n runs
#: share an id with probability about n²/2⁴⁹: 0.2 % at 10⁶, 16 % at 10⁷ and certainly
#: beyond (about 1800 pairs at 10⁹). A larger plan is counted, listed and refused.
RUN_LIMIT = 10_000_000
#: Run ids per chunk that :meth:`RunList.identifier_chunks` yields, about.
ID_BLOCK = 1 << 16


@dataclass(frozen=True)
class Run:
    """One run of a sweep.

    Attributes
    ----------
    run_id : str
        12 hex digits of the sha256 of :func:`canonical_json` of ``values``.
    index : int
        Position in the expansion order.
    values : dict
        Dotted key -> value, in the order of the axes.
    """

    run_id: str
    index: int
    values: dict


def run_id(values: dict) -> str:
    """The stable id of a run: 12 hex digits of the sha256 of its canonical JSON."""
    return hashlib.sha256(canonical_json(values).encode()).hexdigest()[:12]


class RunList(Sequence):
    """The runs of the product of ``factors``, each made when read.

    Parameters
    ----------
    factors : list of Factor
        Every value must be plain data (checked by the plan before).
    """

    def __init__(self, factors: list[Factor]):
        self.factors = factors
        self.sizes = tuple(len(rows) for _, rows in factors)
        self.strides = tuple(math.prod(self.sizes[f + 1:]) for f in range(len(factors)))
        self._length = math.prod(self.sizes)
        keys = sorted((key, f, j) for f, (names, _) in enumerate(factors)
                      for j, key in enumerate(names))
        # canonical_json of the values: '{' + sorted '"key":value' joined by ',' + '}'
        self._order = tuple((f, j) for _, f, j in keys)

    @property
    def count(self) -> int:
        """The number of runs: the product of the factors' sizes (any size; ``len``
        stops at ``sys.maxsize``)."""
        return self._length

    def __len__(self) -> int:
        return self._length

    @functools.cached_property
    def _fragments(self) -> list:
        """Each factor level's ``"key":value`` texts, made when an id is first asked."""
        return [[tuple(f"{json.dumps(key)}:{canonical_json(value)}"
                       for key, value in zip(names, row, strict=True))
                 for row in rows] for names, rows in self.factors]

    def levels(self, index: int) -> tuple[int, ...]:
        """Run ``index`` as one level per factor."""
        return tuple(index // stride % size for stride, size in zip(self.strides, self.sizes,
                                                                    strict=True))

    def all_levels(self) -> Iterator[tuple[int, ...]]:
        """Every run's levels, in order."""
        return itertools.product(*(range(size) for size in self.sizes))

    def identifier(self, levels: tuple[int, ...]) -> str:
        """The run id of ``levels``: :func:`run_id` of its values, without building them."""
        text = ",".join(self._fragments[f][levels[f]][j] for f, j in self._order)
        return hashlib.sha256(f"{{{text}}}".encode()).hexdigest()[:12]

    def all_identifiers(self, advance: Callable[[int], Any] | None = None):
        """Every run's id as a 48-bit integer (a numpy int64 array), in run order;
        ``advance(n)`` after n more (8 bytes a run: for
        :meth:`~gpi_cosim.batch.plan.SweepPlan.run_ids`)."""
        import numpy as np

        identifiers = np.empty(self._length, dtype=np.int64)
        for runs, ids in self.identifier_chunks():
            identifiers[runs] = ids
            if advance is not None:
                advance(len(ids))
        return identifiers

    def identifier_chunks(self) -> Iterator[tuple[Any, Any]]:
        """Every run's id as a 48-bit integer, in chunks ``(runs, ids)`` of numpy int64
        arrays (about :data:`ID_BLOCK` runs each, in no promised order).

        When each factor's keys are adjacent in sorted order (one key per grid axis
        always is), the canonical JSON is hashed factor by factor, each prefix once;
        otherwise run by run. Only the current prefixes and one chunk are held.
        """
        import numpy as np

        runs: list[int] = []
        digests: list[bytes] = []
        def chunk():
            # the first 6 of each digest's 32 bytes: its first 8, big-endian, >> 16
            words = np.frombuffer(b"".join(digests), dtype=">u8").reshape(-1, 4)[:, 0]
            return np.array(runs, dtype=np.int64), (words >> np.uint64(16)).astype(np.int64)

        for start, stride, block in self._digest_blocks():
            runs.extend(range(start, start + stride * len(block), stride))
            digests.extend(block)
            if len(digests) >= ID_BLOCK:
                yield chunk()
                runs, digests = [], []
        if digests:
            yield chunk()

    def _digest_blocks(self) -> Iterator[tuple[int, int, list[bytes]]]:
        """Every run's sha256 digest, in blocks ``(start, stride, digests)``: those of
        runs ``start, start + stride, …``."""
        groups = [(f, [j for _, j in items])
                  for f, items in itertools.groupby(self._order, key=lambda pair: pair[0])]
        if len({f for f, _ in groups}) < len(groups):
            yield from self._digests_run_by_run()
            return
        pieces = [[(("," if depth else "") + ",".join(self._fragments[f][level][j]
                                                      for j in keys)
                    + ("}" if depth == len(groups) - 1 else "")).encode()
                   for level in range(self.sizes[f])]
                  for depth, (f, keys) in enumerate(groups)]
        strides = [self.strides[f] for f, _ in groups]
        last = len(groups) - 1

        def walk(depth: int, prefix, start: int):
            if depth == last:
                stride, copy = strides[depth], prefix.copy
                for first in range(0, len(pieces[depth]), ID_BLOCK):
                    block = []
                    append = block.append
                    for piece in pieces[depth][first:first + ID_BLOCK]:
                        digest = copy()
                        digest.update(piece)
                        append(digest.digest())
                    yield start + first * stride, stride, block
                return
            for level, piece in enumerate(pieces[depth]):
                digest = prefix.copy()
                digest.update(piece)
                yield from walk(depth + 1, digest, start + level * strides[depth])

        yield from walk(0, hashlib.sha256(b"{"), 0)

    def _digests_run_by_run(self) -> Iterator[tuple[int, int, list[bytes]]]:
        fragments, order, sha256 = self._fragments, self._order, hashlib.sha256
        block, start = [], 0
        for levels in self.all_levels():
            text = ",".join([fragments[f][levels[f]][j] for f, j in order])
            block.append(sha256(f"{{{text}}}".encode()).digest())
            if len(block) == ID_BLOCK:
                yield start, 1, block
                start, block = start + ID_BLOCK, []
        if block:
            yield start, 1, block

    def values(self, levels: tuple[int, ...]) -> dict:
        """Dotted key -> value of ``levels``, in the order of the axes."""
        values = {}
        for (names, rows), level in zip(self.factors, levels, strict=True):
            values.update(zip(names, rows[level], strict=True))
        return values

    def run(self, index: int, levels: tuple[int, ...] | None = None) -> Run:
        levels = self.levels(index) if levels is None else levels
        return Run(self.identifier(levels), index, self.values(levels))

    def __getitem__(self, index):
        if isinstance(index, slice):
            return tuple(self.run(i) for i in range(*index.indices(self._length)))
        if index < 0:
            index += self._length
        if not 0 <= index < self._length:
            raise IndexError(f"run {index} of {self._length}")
        return self.run(index)

    def __iter__(self) -> Iterator[Run]:
        for index, levels in enumerate(self.all_levels()):
            yield self.run(index, levels)


def top_key(key: str) -> str:
    """The top-level table of a dotted key: ``events`` for ``events[0].factor``."""
    return key.split(".")[0].split("[")[0]


class PartMemo:
    """The validated parts of a plan's runs, each read once per distinct input.

    A part's entry is found by the levels of the factors whose keys lie under its
    tables, and of those that touch the parts it reads (fast), then by its tables'
    levels and what it reads of the other parts (:attr:`ScenarioPart.inputs`), so that,
    for instance, the controller is read once for all plants with the same roles.

    Parameters
    ----------
    base : Scenario
        The sweep's scenario; ``data`` is its raw data without ``[sweep]``.
    data : dict
    runs : RunList
    """

    def __init__(self, base: Scenario, data: dict, runs: RunList):
        self.base, self.data, self.runs = base, data, runs
        owner = {table: part.name for part in PARTS for table in part.tables}
        own: dict[str, set] = {part.name: set() for part in PARTS}
        for f, (names, _) in enumerate(runs.factors):
            for key in names:
                if top_key(key) in owner:
                    own[owner[top_key(key)]].add(f)
        closure: dict[str, set] = {}
        for part in PARTS:  # the parts it reads come before it
            closure[part.name] = set(own[part.name]).union(*(closure[r] for r in part.reads))
        self.own = {name: tuple(sorted(factors)) for name, factors in own.items()}
        self.closure = {name: tuple(sorted(factors)) for name, factors in closure.items()}
        self.by_levels: dict[str, dict] = {part.name: {} for part in PARTS}
        self.by_inputs: dict[str, dict] = {part.name: {} for part in PARTS}
        self.roles: dict = {}  # the built-in plants' roles, read once for the plan
        #: Each part's last inputs and their exact key (a run's parts are often the last
        #: run's objects: a Monte Carlo draw's simulation part).
        self.input_keys: dict[str, tuple[Any, Any]] = {}
        #: The design factors whose every combination the plan has checked in batches
        #: (:class:`~gpi_cosim.batch.designs.DesignBatch`), once it has: a run is then its
        #: template's scenario with its design (:meth:`scenario`), not read again.
        self.checked_designs: frozenset[int] = frozenset()
        self.templates: dict[tuple[int, ...], tuple[Scenario, dict]] = {}

    def __getstate__(self) -> dict:
        """What rebuilds the memo elsewhere (a worker process): the base scenario and
        data, the runs and the checked designs; not the parts read so far."""
        return {"base": self.base, "data": self.data, "runs": self.runs,
                "checked_designs": self.checked_designs}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["base"], state["data"], state["runs"])
        self.checked_designs = state["checked_designs"]

    def scenario_of(self, index: int) -> Scenario:
        """Run ``index``'s validated scenario (:meth:`scenario`)."""
        return self.scenario(self.runs.levels(index))[0]

    def template_of(self, levels: tuple[int, ...]) -> tuple[int, ...] | None:
        """The levels of a run's template (its checked design factors at level 0), or
        None for a run that is its own template or where the designs are not checked."""
        if not self.checked_designs:
            return None
        template = tuple(0 if f in self.checked_designs else level
                         for f, level in enumerate(levels))
        return None if template == levels else template

    def template_built(self, index: int) -> bool | None:
        """Whether run ``index``'s template is built, so that its scenario is the
        template's with another design (:meth:`scenario`: arithmetic on checked numbers,
        reading nothing and running no plug-in code); None for a run without a template
        (its own, or where the designs are not checked in batches)."""
        template = self.template_of(self.runs.levels(index))
        return None if template is None else template in self.templates

    def known(self, levels: tuple[int, ...]) -> dict | None:
        """``{part: key}`` of a run whose every part is in the memo, else None."""
        keys = {}
        for part in PARTS:
            key = tuple(levels[f] for f in self.closure[part.name])
            if key not in self.by_levels[part.name]:
                return None
            keys[part.name] = key
        return keys

    def scenario(self, levels: tuple[int, ...]) -> tuple[Scenario, dict]:
        """The validated scenario of a run and its ``{part: key}``.

        Once the plan has checked its swept designs (:attr:`checked_designs`), a run that
        differs from its template (the run with those factors at level 0) only in them
        is its template's scenario with its data and its design's controller
        (:func:`~gpi_cosim.config.controller.with_design`): no other part reads the
        design (:mod:`gpi_cosim.batch.designs`), and the checks are done.

        Raises
        ------
        ScenarioError
            As :func:`~gpi_cosim.load_scenario` of the run's data (naming ``<dict>``).
        """
        template = self.template_of(levels)
        if template is not None:
            found = self.templates.get(template)
            if found is None:
                found = _bounded(self.templates)[template] = self.scenario(template)
            scenario, keys = found
            data = with_overrides(self.data, self.runs.values(levels).items(),
                                  self.base.source)
            return replace(scenario, data=data, controller=with_design(
                data, scenario.controller, RUN_LABEL)), keys
        keys: dict[str, tuple] = {}

        def cache(part, parts: dict, read_part: Callable[[], Any]) -> Any:
            key = keys[part.name] = tuple(levels[f] for f in self.closure[part.name])
            found = self.by_levels[part.name]
            if key not in found:
                inputs = (tuple(levels[f] for f in self.own[part.name]),
                          self._exact_inputs(part.name, part.inputs(parts)))
                shared = self.by_inputs[part.name]
                if inputs not in shared:
                    _bounded(shared)[inputs] = read_part()
                _bounded(found)[key] = shared[inputs]
            return found[key]

        values = self.runs.values(levels)
        data = with_overrides(self.data, values.items(), self.base.source)
        with shared_roles(self.roles):
            scenario = validate_data(data, self.base.name, self.base.folder, RUN_LABEL, cache)
        if self.checked_designs and self.template_of(levels) is None:
            _bounded(self.templates)[levels] = scenario, keys  # the template of its designs
        return scenario, keys

    def _exact_inputs(self, part: str, inputs) -> Any:
        """:func:`~gpi_cosim.cache_keys.exact_key` of a part's inputs (a plant parameter of
        -0.0 is not 0.0's), kept for the same object."""
        last = self.input_keys.get(part)
        if last is None or last[0] is not inputs:
            last = self.input_keys[part] = inputs, exact_key(inputs)
        return last[1]


def _bounded(memo: dict) -> dict:
    if len(memo) >= MEMO_LIMIT:
        memo.clear()
    return memo


class OnDemand(Sequence):
    """A sequence whose items are built when read: ``build(key)`` for each of ``keys``.

    :meth:`get_nowait` hands the items out once each, in order, to any number of
    threads (as :class:`queue.SimpleQueue` does), building one at a time.
    """

    def __init__(self, keys: Sequence, build: Callable[[Any], Any]):
        self.keys, self.build = keys, build
        self._next = 0
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self.keys)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self.build(key) for key in self.keys[index]]
        return self.build(self.keys[index])

    def __iter__(self) -> Iterator:
        for key in self.keys:
            yield self.build(key)

    def get_nowait(self) -> Any:
        """The next item not yet handed out.

        Raises
        ------
        queue.Empty
            When every item has been handed out.
        """
        with self._lock:
            if self._next >= len(self.keys):
                raise queue.Empty
            key = self.keys[self._next]
            self._next += 1
            return self.build(key)
