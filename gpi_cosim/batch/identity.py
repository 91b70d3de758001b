"""The runs' ids checked unique: in memory when the plan keeps them, else in bounded memory.

A run id is 48 bits of a sha256, so two runs with different values may share one
(:data:`~gpi_cosim.batch.runs.RUN_LIMIT`), and the store, which keys rows by id, would
then lose one of them. :func:`first_shared_id` finds the first run, in run order,
whose id an earlier run has. Given every id (the 8 bytes a run a sweep keeps for its
journal), it sorts them. Given only a way to stream them (a dry run keeps none), it
makes two passes of bounded memory: a filter of :data:`FILTER_BITS` bits (16 MiB),
indexed by each id's low bits, marks the ids whose bit an earlier id set (every
repeated id, and about n²/2²⁸ others); if there are any, the second pass recounts
exactly those, with the runs that hold them.

Imports: nothing of the package (numpy).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

#: Bits of the first pass's filter (a fixed 16 MiB, whatever the plan's size).
FILTER_BITS = 1 << 27
#: A plan of at most this many runs is checked in one pass, its ids in memory.
DIRECT_IDS = 1 << 16

#: ``(runs, ids)``: numpy int64 arrays, the ids of those runs.
Chunks = Iterator[tuple[np.ndarray, np.ndarray]]


def first_shared_id(chunks: Callable[[], Chunks], count: int,
                    identifiers: np.ndarray | None = None,
                    advance: Callable[[int], object] | None = None) -> tuple[int, int, int] | None:
    """``(earlier, later, id)``: the first run ``later`` whose id run ``earlier`` has too.

    Parameters
    ----------
    chunks : callable
        ``chunks()`` streams every run's id once, as ``(runs, ids)`` arrays in any order
        (:meth:`gpi_cosim.batch.runs.RunList.identifier_chunks`); called once or twice.
    count : int
        The number of runs.
    identifiers : numpy.ndarray, optional
        Every run's id in run order, if the caller holds them (then ``chunks`` is unused).
    advance : callable, optional
        ``advance(n)`` after each n ids of the first pass.

    Returns
    -------
    tuple of int, or None
        None when every id is unique.
    """
    if identifiers is None and count <= DIRECT_IDS:
        runs, ids = map(np.concatenate, zip(*_advancing(chunks(), advance), strict=True))
        return _first_repeat(runs, ids)
    if identifiers is not None:
        return _first_repeat(np.arange(len(identifiers)), np.asarray(identifiers, np.int64))
    suspects = _filtered(_advancing(chunks(), advance))
    if not suspects.size:
        return None
    found = [(runs[hits], ids[hits]) for runs, ids in chunks()
             for hits in [np.isin(ids, suspects)]]
    return _first_repeat(*map(np.concatenate, zip(*found, strict=True)))


def _advancing(chunks: Chunks, advance: Callable[[int], object] | None) -> Chunks:
    for runs, ids in chunks:
        yield runs, ids
        if advance is not None:
            advance(len(ids))


def _filtered(chunks: Chunks) -> np.ndarray:
    """The distinct ids whose filter bit an earlier id (or one of the same chunk) set."""
    bitmap = np.zeros(FILTER_BITS // 8, dtype=np.uint8)
    suspects = [np.empty(0, np.int64)]
    for _, block in chunks:
        slots = block & (FILTER_BITS - 1)
        byte, bit = slots >> 3, (1 << (slots & 7)).astype(np.uint8)
        marked = (bitmap[byte] & bit) != 0
        _, first = np.unique(slots, return_index=True)
        repeated = np.ones(len(slots), dtype=bool)
        repeated[first] = False
        suspects.append(block[marked | repeated])
        np.bitwise_or.at(bitmap, byte, bit)
    return np.unique(np.concatenate(suspects))


def _first_repeat(runs: np.ndarray, ids: np.ndarray) -> tuple[int, int, int] | None:
    """Of runs ``runs`` with ids ``ids``: the first run whose id an earlier one has."""
    order = np.argsort(runs, kind="stable")
    runs, ids = runs[order], ids[order]
    unique, first = np.unique(ids, return_index=True)
    if len(unique) == len(ids):
        return None
    later = np.ones(len(ids), dtype=bool)
    later[first] = False
    position = int(np.flatnonzero(later)[0])
    shared = ids[position]
    earlier = int(runs[np.flatnonzero(ids == shared)[0]])
    return earlier, int(runs[position]), int(shared)
