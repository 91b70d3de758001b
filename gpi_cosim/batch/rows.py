"""The row schema of a sweep's result store: statuses, result columns, row checks.

:class:`Status` (the stored strings), :data:`RESULT_SCHEMA` (the result columns and
their types), :data:`FILLED_COLUMNS` (which of them hold a value for each status),
:func:`result_row`, which every executor's rows go through, and :func:`row_problem`,
which every stored row passes on reopening. :mod:`gpi_cosim.batch.store` re-exports
them.

Imports: sim.metrics.
"""

from __future__ import annotations

import json
from enum import Enum
from typing import Any

from gpi_cosim.sim.metrics import METRIC_KEYS


class Status(str, Enum):
    """How a run ended; its ``value`` is what runs.parquet and the journal hold.

    ``ok``
        It ran to the stop time and tracks: its |e| is below
        ``simulation.settle_tolerance`` over the last 10 % of the run and no longer growing
        (:func:`gpi_cosim.sim.verdict.verdict`); its metrics are filled.
    ``lost``
        It ran to the stop time without tracking; its metrics are filled, and ``error``
        says why (|e| not below the tolerance at the end, or still growing).
    ``diverged``
        The loop lost the link (``simulation.divergence_limit``): it stopped at
        ``diverged_at`` [s], the time of its last row; the metrics are of the part it ran.
    ``failed``
        It raised an error, or its FMU crashed its worker (SIGSEGV, SIGBUS, SIGFPE,
        SIGILL, SIGABRT, or an exit); ``error`` says why. Rerun with ``--retry-failed``.
    ``timeout``
        It took longer than ``--timeout`` and the sweep killed its worker; run again on
        resume (a larger ``--timeout`` may let it finish).
    ``killed``
        Its worker was killed from outside the sweep (SIGKILL or SIGTERM that the sweep
        did not send: the OOM killer, ``kill``, a job scheduler) or its Dask worker was
        lost; it says nothing about the run, which is run again on resume.
    """

    OK = "ok"
    LOST = "lost"
    DIVERGED = "diverged"
    FAILED = "failed"
    TIMEOUT = "timeout"
    KILLED = "killed"


#: Columns of runs.parquet besides the swept keys (which follow ``run_id``), and the
#: type of each: ``"str"`` or ``"float"``.
RESULT_SCHEMA = {"run_id": "str", **dict.fromkeys(METRIC_KEYS, "float"), "status": "str",
                 "error": "str", "diverged_at": "float"}
RESULT_COLUMNS = tuple(RESULT_SCHEMA)
#: The result columns, besides ``run_id`` and ``status``, that hold a value for each
#: status; the others are null. An ``ok`` run has its metrics, a ``lost`` one its metrics
#: and why it is lost, a ``diverged`` one the metrics of the part it ran and the time [s] it
#: diverged at, a ``failed``, ``timeout`` or ``killed`` one the one-line reason.
FILLED_COLUMNS = {
    Status.OK: METRIC_KEYS,
    Status.LOST: (*METRIC_KEYS, "error"),
    Status.DIVERGED: (*METRIC_KEYS, "diverged_at"),
    Status.FAILED: ("error",),
    Status.TIMEOUT: ("error",),
    Status.KILLED: ("error",),
}
#: The statuses a resumed sweep runs again; ``--retry-failed`` adds ``failed``.
RETRIED = frozenset({Status.TIMEOUT.value, Status.KILLED.value})
#: The statuses a later row of the same run may replace (never ``ok``, ``lost`` or
#: ``diverged``: those are results).
REPLACEABLE = RETRIED | {Status.FAILED.value}


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no spaces; floats as Python's shortest round-trip repr."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def result_row(run_id: str, values: dict, status: Status, metrics: dict | None = None,
               error: str | None = None, diverged_at: float | None = None) -> dict:
    """The row of one run: ``run_id``, the swept ``values``, then every result column.

    Parameters
    ----------
    run_id : str
    values : dict
        Dotted key -> value, as planned (the store converts them to their column type).
    status : Status
    metrics : dict, optional
        The run's metrics by name (``ok``, ``lost`` and ``diverged``).
    error : str, optional
        The one-line reason (``lost``, ``failed``, ``timeout`` and ``killed``).
    diverged_at : float, optional
        [s] (``diverged`` only).

    Raises
    ------
    ValueError
        If the row does not fill exactly the :data:`FILLED_COLUMNS` of ``status``.
    """
    status = Status(status)
    row = {"run_id": run_id, **values}
    for name in METRIC_KEYS:
        value = None if metrics is None else metrics.get(name)
        row[name] = None if value is None else float(value)
    row["status"] = status.value
    row["error"] = error
    row["diverged_at"] = None if diverged_at is None else float(diverged_at)
    filled = FILLED_COLUMNS[status]
    wrong = [name for name in RESULT_COLUMNS if name not in ("run_id", "status")
             and (row[name] is None) == (name in filled)]
    if wrong:
        raise ValueError(f"a {status.value} row must {'' if wrong[0] in filled else 'not '}"
                         f"hold {wrong[0]}")
    return row


def is_number(value) -> bool:
    """Whether ``value`` is an int or a float (a bool is not a number here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


#: The Python types a stored swept value of each column type may have.
_VALUE_TYPES = {"bool": (bool,), "int": (int,), "float": (int, float), "str": (str,),
                "json": (str,)}


def row_problem(row, keys, column_types: dict) -> str | None:
    """Why a stored row does not match the row schema, or None if it does.

    Parameters
    ----------
    row : object
        A journal line's JSON value or a runs.parquet row, without its ``_`` keys.
    keys : sequence of str
        The swept dotted keys; ``column_types`` gives each one's type (``"bool"``,
        ``"int"``, ``"float"``, ``"str"`` or ``"json"``).

    Returns
    -------
    str or None
        E.g. "an ok row must hold iae", naming the first column at fault.
    """
    if not isinstance(row, dict):
        return "not a JSON object"
    if not isinstance(row.get("run_id"), str) or not row["run_id"]:
        return "no run_id"
    if row.get("status") not in {status.value for status in Status}:
        return f"unknown status {row.get('status')!r}"
    for key in keys:
        value, kind = row.get(key), column_types[key]
        if not isinstance(value, _VALUE_TYPES[kind]) or \
                (kind in ("int", "float") and isinstance(value, bool)):
            return f"{key} must be a {kind} value, not {value!r}"
    unknown = [name for name in row if name not in RESULT_SCHEMA and name not in keys]
    if unknown:
        return f"unknown column {unknown[0]!r}"
    filled = FILLED_COLUMNS[Status(row["status"])]
    for name, kind in RESULT_SCHEMA.items():
        value = row.get(name)
        if name in ("run_id", "status") or value is None and name not in filled:
            continue
        if value is None or name not in filled:
            verb = "hold" if value is None else "not hold"
            return f"a{'n' if row['status'][0] in 'aeiou' else ''} {row['status']} row must " \
                   f"{verb} {name}"
        if not (is_number(value) if kind == "float" else isinstance(value, str)):
            return f"{name} must be a {kind}, not {value!r}"
    return None
