"""The result store of a sweep: a journal written run by run, compacted into Parquet.

A store is one folder ``DIR``::

    DIR/manifest.json    gpi-cosim's version, scenario sha256, FMU sha256s, package
                         versions, number of runs, every column's unit, the stated
                         nominal-model mismatch (``model_mismatch``, one line a parameter)
    DIR/journal.jsonl    one JSON line per finished run, appended and flushed as it ends;
                         it also holds ``_wall_time`` [s], ``_worker`` (pid) and
                         ``_plant_dir``, which vary between executions and so are kept
                         out of runs.parquet
    DIR/runs.parquet     the table: one row per run, sorted by run_id, compacted from the
                         journal every 30 s and at the end
    DIR/traces/          <run_id>.parquet per run, with --save-traces

``runs.parquet`` has the columns ``run_id``, one per swept dotted key (a value that is
a table or list, or an axis of mixed types, is stored as canonical JSON text), the
metrics ``iae``, ``ise``, ``itae``, ``max_abs_error``, ``final_abs_error``,
``peak_abs_control``, ``rms_control`` (null unless ``status`` is ``ok``, ``lost`` or
``diverged``: a diverged run's are of the part it ran), ``status`` (see :class:`Status`:
``ok``, ``lost``, ``diverged``, ``failed``, ``timeout`` or ``killed``), ``error`` (the
one-line reason, or null) and ``diverged_at`` [s, or null]. Each field's metadata
``unit`` states its unit (:mod:`gpi_cosim.batch.units`; ``"-"``: none), as
manifest.json's ``units`` does; readers of the data see the same columns either way.
Its content depends only on the sweep, never on the executor, the worker count or
interruptions.

A killed sweep loses at most the runs in flight: at most the last journal line is torn,
and it is dropped on reopening. Reopening the store of the same scenario resumes it;
a store of a different scenario or FMU is refused, never mixed. A resumed sweep runs
the missing runs and those stored as ``timeout`` or ``killed`` (:data:`RETRIED`), and
with ``--retry-failed`` the ``failed`` ones too; a run's latest row replaces its older
ones. A stored row that does not match the row schema (:func:`row_problem`) is dropped
on reopening, with one warning, and its run is run again; the rejected journal lines
are moved to ``DIR/journal.rejected.jsonl``.

The row schema (:class:`Status`, :data:`RESULT_SCHEMA`, :data:`FILLED_COLUMNS`,
:func:`result_row`, :func:`row_problem`) lives in :mod:`gpi_cosim.batch.rows` and is
re-exported here.

Imports: errors, folders (write_whole), batch.manifest, batch.rows, batch.units.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from gpi_cosim.batch.manifest import (  # noqa: F401 - re-exported at their old path
    FORMAT,
    PACKAGES,
    build_manifest,
    file_sha256,
    package_versions,
    refuse_another,
    scenario_sha256,
)
from gpi_cosim.batch.rows import (  # noqa: F401 - the row schema, re-exported
    FILLED_COLUMNS,
    REPLACEABLE,
    RESULT_COLUMNS,
    RESULT_SCHEMA,
    RETRIED,
    Status,
    canonical_json,
    result_row,
    row_problem,
)
from gpi_cosim.batch.units import field_metadata
from gpi_cosim.errors import GpiCosimError, ScenarioError, one_line
from gpi_cosim.folders import write_whole

COMPACT_INTERVAL = 30.0
#: A journal line's encoder (``json.dumps`` with these separators makes one per call).
_JOURNAL_LINE = json.JSONEncoder(separators=(",", ":"))
#: The row key by which a run says its files could not be written (a full disk): such a
#: row is not stored, and :meth:`ResultStore.append` ends the sweep.
WRITE_ERROR = "_write_error"


def _fix(out: Path) -> str:
    return f"pass a new --out or delete {out}"


def check_out(out: str | Path) -> Path:
    """Refuse a store folder that cannot be one: an existing file, or under a file.

    Raises
    ------
    GpiCosimError
        Naming ``out`` and the fix.
    """
    out = Path(out)
    for folder in (out, *out.parents):
        if folder.exists() and not folder.is_dir():
            where = "is a file" if folder == out else f"is under {folder}, which is a file"
            raise GpiCosimError(f"{where}, not a result folder", source=out,
                                fix="pass --out a folder (new or holding a store of this "
                                "sweep)")
        if folder.exists():
            break
    return out


def read_manifest(out: Path, fix: str | None = None) -> dict:
    """``out/manifest.json`` as a dict.

    ``fix`` is the advice errors end with (default: the sweep's, naming ``--out``), so
    that another command (``report``) can name its own.

    Raises
    ------
    GpiCosimError
        If it is unreadable, not JSON or not a JSON object.
    """
    path = out / "manifest.json"
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        detail = getattr(error, "strerror", None) or one_line(error)
        raise ScenarioError(f"unreadable ({detail})", source=path, fix=fix or _fix(out)) \
            from None
    if not isinstance(manifest, dict):
        raise ScenarioError("not a sweep manifest (a JSON object)", source=path,
                            fix=fix or _fix(out))
    return manifest


def _table_fix(out: Path) -> str:
    fix = _fix(out)
    if (out / "journal.jsonl").is_file():
        fix += (f" (or delete only {out / 'runs.parquet'}: the sweep run again rebuilds it "
                "from journal.jsonl)")
    return fix


def read_table(out: Path, columns=("run_id", "status"), fix: str | None = None):
    """``out/runs.parquet`` as a pyarrow Table with at least ``columns``.

    ``fix`` is the advice errors end with (default: the sweep's), as in read_manifest.

    Raises
    ------
    GpiCosimError
        If the file is not Parquet or lacks the columns of a sweep's runs table.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = out / "runs.parquet"
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as error:
        detail = getattr(error, "strerror", None) or one_line(error, 300)
        raise ScenarioError(f"unreadable ({detail})", source=path,
                            fix=fix or _table_fix(out)) from None
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise ScenarioError(f"not a sweep's runs table (no {missing[0]} column)",
                            source=path, fix=fix or _table_fix(out))
    return table


def journal_row(line: bytes):
    """A journal line as a stored row: its JSON value without the ``_`` keys
    (``_wall_time``, ``_worker``, ``_plant_dir``), to be checked by :func:`row_problem`.

    Raises
    ------
    ValueError
        If the line is not JSON.
    """
    row = json.loads(line)
    if isinstance(row, dict):
        row = {k: v for k, v in row.items() if not k.startswith("_")}
    return row


def read_journal(out: Path, keys, column_types: dict) -> list[dict]:
    """The valid rows of ``out/journal.jsonl``, in order, read only (a sweep may be
    writing it now): a torn last line (a sweep killed while writing it, or writing it now)
    and the rows that do not match the row schema are skipped, as the sweep skips them."""
    try:
        raw = (out / "journal.jsonl").read_bytes()
    except OSError:
        return []
    rows = []
    for line in raw[:raw.rfind(b"\n") + 1].splitlines():
        try:
            row = journal_row(line)
            valid = row_problem(row, keys, column_types) is None
        except (ValueError, KeyError, TypeError):  # not JSON; a manifest short of a key
            continue
        if valid:
            rows.append(row)
    return rows


def keep_latest(done: dict, row: dict) -> None:
    """Keep ``row`` in ``done`` (rows by run id) as a store does: a later row replaces a
    ``failed``, ``timeout`` or ``killed`` one (rows are only appended for runs still to
    do), never an ``ok``, ``lost`` or ``diverged`` one."""
    old = done.get(row["run_id"])
    if old is None or old["status"] in REPLACEABLE:
        done[row["run_id"]] = row


def rows_table(done: dict, manifest: dict, keys, column_types: dict):
    """Stored rows (by run id) as runs.parquet holds them: a pyarrow Table sorted by run
    id, one column per swept key and result, each field's unit (the manifest's
    ``units``, :func:`~gpi_cosim.batch.units.column_units`) in its metadata ``unit``."""
    import pyarrow as pa

    types = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(),
             "str": pa.string(), "json": pa.string()}
    units = manifest.get("units") or {}
    kinds = {"run_id": "str", **{k: column_types[k] for k in keys},
             **{name: kind for name, kind in RESULT_SCHEMA.items() if name != "run_id"}}
    schema = pa.schema([pa.field(name, types[kind], metadata=field_metadata(units, name))
                        for name, kind in kinds.items()])
    rows = [done[k] for k in sorted(done)]
    return pa.Table.from_pydict({f.name: [r.get(f.name) for r in rows] for f in schema},
                                schema=schema)


class ResultStore:
    """The open store of one sweep; use :meth:`open`.

    Attributes
    ----------
    out : Path
    done : dict of str to dict
        Stored rows by run id (swept values in stored form).
    """

    def __init__(self, out: Path, manifest: dict, keys, column_types: dict,
                 retry=RETRIED, run_ids=None):
        self.out = out
        self.manifest = manifest
        self.keys = tuple(keys)
        self.column_types = dict(column_types)
        self.retry = frozenset(retry)
        self.run_ids = None if run_ids is None else frozenset(run_ids)
        self.done: dict[str, dict] = {}
        #: One line per file whose rows were dropped on reopening (see :meth:`_load`).
        self.warnings: list[str] = []
        self.journal_path = out / "journal.jsonl"
        self.runs_path = out / "runs.parquet"
        self._journal = None
        self._lock = None
        self._last_compact = time.monotonic()
        self.created = False  # this invocation wrote the manifest first
        self.made_dirs: list[Path] = []  # folders this invocation created

    @classmethod
    def open(cls, out: Path, manifest: dict, keys, column_types: dict, retry=RETRIED,
             run_ids=None) -> ResultStore:
        """Open (create or resume) the store at ``out`` for the sweep of ``manifest``.

        Parameters
        ----------
        out : Path
        manifest : dict
            :func:`build_manifest` of the sweep.
        keys, column_types
            The swept keys and their column types.
        retry : set of str
            The stored statuses to run again (default :data:`RETRIED`).
        run_ids : set of str, optional
            The sweep's run ids: a stored row of another id is dropped.

        Raises
        ------
        ScenarioError
            If ``out`` holds a store of another scenario or FMU, or results without a
            manifest; or if another sweep is writing it now.
        """
        out = check_out(out)
        manifest_path = out / "manifest.json"
        fix = _fix(out)
        if manifest_path.exists():
            refuse_another(read_manifest(out), manifest, out, fix)
        elif (out / "runs.parquet").exists() or (out / "journal.jsonl").exists():
            raise ScenarioError("holds sweep results without a manifest.json", source=out,
                                fix=fix)
        made = [p for p in (out, *out.parents) if not p.exists()]
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise GpiCosimError(f"cannot create the result folder ({error.strerror or error})",
                                source=out, fix="pass --out a writable folder") from None
        store = cls(out, manifest, keys, column_types, retry, run_ids)
        store.made_dirs = made
        try:
            store._acquire()
            # Under the lock: whether this invocation is the one that creates the store.
            store.created = not manifest_path.exists()
            store._load()
            write_whole(manifest_path, json.dumps(
                {**manifest, "complete": False}, indent=2) + "\n")
            store._journal = open(store.journal_path, "ab", buffering=0)  # no buffer to lose
        except OSError as error:
            store.close()
            raise GpiCosimError(f"cannot write the result store ({error.strerror or error})",
                                source=out, fix="pass --out a writable folder") from None
        except BaseException:
            store.close()
            raise
        return store

    def _acquire(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        self._lock = open(self.out / ".lock", "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            self._lock = None
            raise ScenarioError("another sweep is writing this store now", source=self.out,
                                fix="wait for it or pass a different --out") from None
        self._remove_partials()  # left by a writer that was killed

    def _load(self) -> None:
        """Keep the stored rows that match the row schema; one warning per file of others.

        Rejected journal lines go to journal.rejected.jsonl (and out of the journal);
        runs.parquet loses its rejected rows at the next compaction.
        """
        if self.runs_path.exists():
            rejected = [problem for row in read_table(self.out).to_pylist()
                        if (problem := self._keep(row))]
            self._warn(self.runs_path, rejected)
        if not self.journal_path.is_file():
            return
        raw = self.journal_path.read_bytes()
        end = raw.rfind(b"\n") + 1  # after it: a line torn by a kill, dropped silently
        kept, rejected, problems = [], [], []
        for number, line in enumerate(raw[:end].splitlines(keepends=True), 1):
            if not line.strip():
                continue
            try:
                row = journal_row(line)
            except ValueError:
                problem = "not JSON"
            else:
                problem = self._keep(row)
            (rejected if problem else kept).append(line)
            if problem:
                problems.append(f"line {number}: {problem}")
        if rejected:
            with open(self.out / "journal.rejected.jsonl", "ab") as handle:
                handle.write(b"".join(rejected))
        if rejected or end < len(raw):
            write_whole(self.journal_path, write=lambda p: p.write_bytes(b"".join(kept)))
        self._warn(self.journal_path, problems, " (moved to journal.rejected.jsonl)")

    def _warn(self, path: Path, problems: list[str], moved: str = "") -> None:
        if problems:
            self.warnings.append(
                f"{path}: dropped {len(problems)} row{'s' if len(problems) > 1 else ''} that "
                f"do{'es' if len(problems) == 1 else ''} not match the row schema{moved}, "
                f"e.g. {problems[0]}; their runs run again")

    def _keep(self, row) -> str | None:
        """Keep a valid row, unless its run already has a final one; else why it is invalid.

        A later row replaces a ``failed``, ``timeout`` or ``killed`` one (rows are only
        appended for runs still to do), never an ``ok``, ``lost`` or ``diverged`` one.
        """
        problem = row_problem(row, self.keys, self.column_types)
        if problem is None and self.run_ids is not None and row["run_id"] not in self.run_ids:
            problem = f"run_id {row['run_id']!r} is not a run of this sweep"
        if problem is None:
            keep_latest(self.done, row)
        return problem

    def needs_run(self, run_id: str) -> bool:
        """Whether a run is still to do: never stored, or stored with a status of
        :attr:`retry` (``timeout`` and ``killed`` by default).

        A timeout says how long the run was allowed, and a kill from outside nothing at
        all about the run, so a resumed sweep (perhaps with a larger ``--timeout``, or
        more memory) tries it again.
        """
        row = self.done.get(run_id)
        return row is None or row.get("status") in self.retry

    def stored(self, row: dict) -> dict:
        """``row`` in stored form: every column, typed as its column type."""
        out = {"run_id": row["run_id"]}
        for key in self.keys:
            value, kind = row[key], self.column_types[key]
            if kind == "json":
                value = canonical_json(value)
            elif kind == "float":
                value = float(value)
            out[key] = value
        for name in RESULT_COLUMNS[1:]:
            out[name] = row.get(name)
        return out

    def append(self, row: dict) -> None:
        """Journal one finished run (written at once, whole or not at all) unless it is
        already stored.

        Raises
        ------
        GpiCosimError
            If the run's trace (:data:`WRITE_ERROR`) or its journal line could not be
            written (a full disk): one line; the journal keeps every run stored so far,
            and a resumed sweep runs this one again.
        """
        if row.get(WRITE_ERROR):
            raise self._write_failure(row[WRITE_ERROR])
        if not self.needs_run(row["run_id"]):
            return
        stored = self.stored(row)
        extra = {k: v for k, v in row.items() if k.startswith("_")}
        line = (_JOURNAL_LINE.encode({**stored, **extra}) + "\n").encode()
        fd = self._journal.fileno()
        size = os.fstat(fd).st_size
        try:
            view = memoryview(line)
            while view:
                view = view[os.write(fd, view):]
        except OSError as error:
            try:
                os.ftruncate(fd, size)  # no torn line: the journal stays as it was
            except OSError:
                pass
            raise self._write_failure(f"cannot write journal.jsonl ("
                                      f"{error.strerror or error})") from None
        self.done[row["run_id"]] = stored
        if time.monotonic() - self._last_compact > COMPACT_INTERVAL:
            self.compact()

    def table(self):
        """The stored rows as a pyarrow Table sorted by run id, each field's unit (the
        manifest's ``units``, :func:`~gpi_cosim.batch.units.column_units`) in its
        metadata ``unit``."""
        return rows_table(self.done, self.manifest, self.keys, self.column_types)

    def compact(self, complete: bool = False):
        """Write runs.parquet from every stored row; with ``complete``, mark the manifest.

        Returns
        -------
        pandas.DataFrame
            The table, sorted by run id.
        """
        import pyarrow.parquet as pq

        table = self.table()
        try:
            write_whole(self.runs_path, write=lambda partial: pq.write_table(table, partial))
            self._last_compact = time.monotonic()
            if complete:
                counts = {}
                for status in table.column("status").to_pylist():
                    counts[status] = counts.get(status, 0) + 1
                write_whole(self.out / "manifest.json", json.dumps(
                    {**self.manifest, "complete": len(self.done) >= self.manifest["runs"],
                     "counts": counts}, indent=2) + "\n")
        except OSError as error:
            raise self._write_failure(f"cannot write runs.parquet ("
                                      f"{error.strerror or error})") from None
        return table.to_pandas()

    def _write_failure(self, problem: str) -> GpiCosimError:
        """The one line for a store that cannot be written to (a full disk)."""
        return GpiCosimError(problem, source=self.out, fix=f"the {len(self.done)} runs "
                             "finished are kept in journal.jsonl: free space (or move the "
                             "folder to a disk with room) and run the same command again to "
                             "resume")

    def _remove_partials(self) -> None:
        """Remove the partial files of writers that are gone (under the store's lock, no
        other writer is running): a killed worker's trace, a failed compaction."""
        for folder in (self.out, self.out / "traces"):
            for partial in folder.glob(".*.partial") if folder.is_dir() else ():
                try:
                    partial.unlink()
                except OSError:
                    pass

    def close(self) -> None:
        """Close the journal, remove partial files and release the store."""
        if self._journal is not None:
            self._journal.close()
            self._journal = None
        if self._lock is not None:
            self._remove_partials()
            self._lock.close()
            self._lock = None

    def discard_if_empty(self) -> bool:
        """Close the store, and remove it if this invocation created it and it holds no
        row; True if removed.

        So a sweep that fails before its first run finishes leaves no store behind to
        block the re-use of ``--out``. The files go while the lock is still held.
        """
        if self._journal is not None:
            self._journal.close()
            self._journal = None
        removed = self.created and not self.done
        if removed:
            self._remove_partials()
            for name in ("manifest.json", "journal.jsonl", "runs.parquet", ".lock"):
                try:
                    (self.out / name).unlink()
                except FileNotFoundError:
                    pass
            for folder in (self.out / "traces", *self.made_dirs):
                try:
                    folder.rmdir()  # only when empty
                except OSError:
                    pass
        self.close()
        return removed


def read_runs(out: str | Path):
    """The runs table of a store, as a pandas DataFrame sorted by run id.

    Raises
    ------
    GpiCosimError
        If ``out`` has no runs.parquet, or it is not a sweep's runs table.
    """
    out = Path(out)
    path = out / "runs.parquet"
    if not path.exists():
        raise GpiCosimError("no runs.parquet", source=out,
                            fix=f"run `gpi-cosim sweep SCENARIO --out {out}` first")
    return read_table(out).to_pandas()
