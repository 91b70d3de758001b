"""A tune's journal: ``tune.json``, its settings, and ``tune.jsonl``, one line per design
finished (:class:`Evaluation`); :func:`open_journal` reads the designs a resumed tune need
not run again, once its settings are those of the tune in the folder.

A tune resumes whatever the scenario's descriptive keys
(:data:`~gpi_cosim.config.schema.DESCRIPTIVE_KEYS`: ``description``) say, as a sweep's
store does: the settings compare the scenario by ``results_sha256``
(:func:`~gpi_cosim.batch.manifest.results_sha256`), and a tune.json written before it
held that, by the whole scenario's ``scenario_sha256``. A refusal names the first
setting that differs; for the scenario, its first key that differs from the scenario of
the tune's runs (``DIR/evaluations/manifest.json``'s ``scenario_data``), where that is known.

Imports: errors, batch.store, config.overrides, config.schema.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

from gpi_cosim.batch.store import canonical_json
from gpi_cosim.config.overrides import first_difference
from gpi_cosim.config.schema import DESCRIPTIVE_KEYS
from gpi_cosim.errors import GpiCosimError


@dataclass(frozen=True)
class Evaluation:
    """One design tried: its index, values, objective (+inf if a run was not ok), status
    counts and, for a design the scenario refused, the error."""

    index: int
    values: dict
    objective: float
    counts: dict
    error: str | None = None

    def line(self) -> str:
        objective = self.objective if math.isfinite(self.objective) else None
        return json.dumps(dataclasses.asdict(self) | {"objective": objective}) + "\n"

    @classmethod
    def from_line(cls, line: str) -> Evaluation:
        record = json.loads(line)
        return cls(**(record | {"objective": math.inf if record["objective"] is None
                                else float(record["objective"])}))


def open_journal(out: Path, settings: dict, data: dict | None = None) -> dict:
    """The designs already in ``out/tune.jsonl``, by their values' canonical JSON; the
    settings written (a new tune) or checked (a resumed one: written again, with the
    scenario's new ``scenario_sha256``, where only its descriptive keys changed).
    ``data`` is the scenario's (with its set), which a refusal compares key by key.

    Raises
    ------
    GpiCosimError
        If ``out`` holds another tune: another scenario (but for its descriptive keys),
        set, parameters, objective or seed; naming the first setting that differs (for
        the scenario, its first key that differs, where the tune's store tells it).
    """
    manifest = out / "tune.json"
    if manifest.exists():
        try:
            known = json.loads(manifest.read_text())
        except (OSError, ValueError):
            known = None
        wanted = json.loads(json.dumps(settings))
        compared = _compared(known, wanted)
        if compared[0] != compared[1]:
            found = first_difference(*compared) if isinstance(known, dict) else None
            if found and found[0] in ("scenario_sha256", "results_sha256") and data:
                found = _scenario_change(out, data, found[0] == "results_sha256") or found
            was, now = ("unset" if v is None else repr(v) for v in (found or [0, 0, 0])[1:])
            said = "" if found is None else f": its {found[0]} was {was}, now {now}"
            raise GpiCosimError(f"holds a different tune (other scenario, set, parameters, "
                                f"objective or seed){said}", source=out,
                                fix="name another --out")
    if not manifest.exists() or known != wanted:
        manifest.write_text(json.dumps(settings, indent=2) + "\n")
    return _finished(out / "tune.jsonl")


def _compared(known, wanted: dict) -> tuple:
    """What must be equal of the settings ``known`` (read from tune.json) and ``wanted``:
    both but for the scenario's descriptive keys (their ``scenario_sha256``); a tune.json
    without ``results_sha256`` (written before it was kept) with the whole scenario."""
    if not isinstance(known, dict):
        return known, wanted
    if "results_sha256" not in known:
        return known, {k: v for k, v in wanted.items() if k != "results_sha256"}
    return ({k: v for k, v in known.items() if k != "scenario_sha256"},
            {k: v for k, v in wanted.items() if k != "scenario_sha256"})


def _scenario_change(out: Path, data: dict, results_only: bool) -> tuple | None:
    """The first key of ``data`` that differs from the scenario of the tune's runs
    (``out/evaluations/manifest.json``'s ``scenario_data``), with both values; but for
    the descriptive keys if ``results_only``; None where the store does not tell."""
    try:
        old = json.loads((out / "evaluations" / "manifest.json").read_text())["scenario_data"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    new = json.loads(json.dumps(data, default=str))  # as the manifest holds it
    if results_only and isinstance(old, dict):
        old, new = ({k: v for k, v in d.items() if k not in DESCRIPTIVE_KEYS}
                    for d in (old, new))
    return first_difference(old, new)


def _finished(journal: Path) -> dict:
    """The designs of ``journal`` by their values' canonical JSON; a last line cut short
    (an interrupted write) is dropped, so that its design runs again."""
    found = {}
    if journal.exists():
        text = journal.read_text()
        if text and not text.endswith("\n"):
            journal.write_text(text := text[:text.rfind("\n") + 1])
        for line in text.splitlines():
            try:
                evaluation = Evaluation.from_line(line)
            except (ValueError, KeyError, TypeError):
                continue
            found[canonical_json(evaluation.values)] = evaluation
    return found
