"""Reports of stores that are incomplete, corrupt or in the way: nothing hidden, nothing
half published, and every fix names a command and options that exist."""

import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from paper import paper_data, write_scenario

import gpi_cosim.report.html
import gpi_cosim.report.publish
from gpi_cosim.batch.sweep import SweepOptions, run_sweep
from gpi_cosim.cli import main
from gpi_cosim.cli.app import build_parser
from gpi_cosim.errors import GpiCosimError
from gpi_cosim.report import load_store, report_files
from gpi_cosim.report.publish import publish, remove_staging

SERIAL = SweepOptions(executor="serial", progress=False)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished six-run store (2 controllers × 3 sample periods) and its scenario."""
    folder = tmp_path_factory.mktemp("finished")
    data = paper_data("single_link", simulation__stop_time=0.3)
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"],
                              "controller.sample_period": [0.001, 0.002, 0.004]}}
    path = write_scenario(folder, data, "six.toml")
    run_sweep(path, folder / "store", SERIAL)
    return path, folder / "store"


def copy_store(finished, tmp_path) -> Path:
    out = tmp_path / "store"
    shutil.copytree(finished[1], out)
    return out


def snapshot(folder: Path) -> dict:
    """Every path under ``folder`` (hidden ones too): a file's bytes, or "folder"."""
    return {str(p.relative_to(folder)): "folder" if p.is_dir() else
            p.read_bytes() if p.is_file() else "other" for p in sorted(folder.rglob("*"))}


def one_line(capsys, stream="err") -> str:
    text = getattr(capsys.readouterr(), stream)
    lines = [line for line in text.replace("\r", "\n").splitlines() if line.strip()
             and not line.startswith("gpi-cosim: report: ")]  # the steps, then the error
    assert len(lines) == 1, text
    return lines[0]


def interrupt(out: Path, parquet_ids, journal_ids) -> None:
    """Make ``out`` look like a sweep stopped early: runs.parquet holds ``parquet_ids``,
    the journal ``journal_ids`` and a torn last line, the manifest is not complete."""
    table = pq.read_table(out / "runs.parquet")
    keep = pa.array([i in parquet_ids for i in table.column("run_id").to_pylist()])
    pq.write_table(table.filter(keep), out / "runs.parquet")
    lines = (out / "journal.jsonl").read_text().splitlines(keepends=True)
    kept = [line for line in lines if json.loads(line)["run_id"] in journal_ids]
    (out / "journal.jsonl").write_text("".join(kept) + lines[-1][:40])  # torn by a kill
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["complete"] = False
    del manifest["counts"]
    (out / "manifest.json").write_text(json.dumps(manifest))


def run_ids(out: Path) -> list[str]:
    return sorted(pq.read_table(out / "runs.parquet").column("run_id").to_pylist())


# --- 1. incomplete sweeps ----------------------------------------------------------------

def test_an_interrupted_sweep_says_so_and_how_to_finish_it(finished, tmp_path, capsys):
    scenario, _ = finished
    out = copy_store(finished, tmp_path)
    ids = run_ids(out)
    full = pd_read_csv_of_report(out, tmp_path)
    capsys.readouterr()
    interrupt(out, parquet_ids=ids[:2], journal_ids=ids[:3])  # 1 run only in the journal
    assert main(["report", str(out)]) == 0
    line = one_line(capsys, "out")
    finish = f"gpi-cosim sweep {scenario.resolve()} --out {out.resolve()}"
    assert line == (f"{out}/report.html: INCOMPLETE sweep: 3 of 6 planned runs finished, "
                    "3 missing; this report shows 3 (3 ok); "
                    f"to finish the sweep, run `{finish}` (it resumes), then run "
                    f"`gpi-cosim report {out.resolve()}`")
    page = (out / "report.html").read_text()
    top = page[:page.index("<h2>")]  # before the first section: at the top
    assert "<title>gpi-cosim report: paper_single_link (incomplete sweep)</title>" in top
    assert "Incomplete sweep: 3 of the 6 planned runs are missing." in top
    assert f"<code>{finish}</code>" in top and "shows the 3 finished runs (3 ok)" in top
    # the run only in the journal is shown, with the values the whole store gives it
    shown = pd_read_csv(out / "runs.csv")
    assert shown.equals(full[full["run_id"].isin(ids[:3])].reset_index(drop=True))

    # the command it names finishes the sweep, and the report is then complete
    assert main(shlex.split(finish)[1:] + ["--serial"]) == 0
    assert run_ids(out) == ids
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    assert one_line(capsys, "out") == f"{out}/report.html: 6 runs: 6 ok"
    page = (out / "report.html").read_text()
    body = page[page.index("<body>"):]
    assert "incomplete" not in body.lower() and 'class="failures"' not in body


def pd_read_csv(path):
    import pandas as pd

    return pd.read_csv(path)


def pd_read_csv_of_report(out: Path, tmp_path: Path):
    """runs.csv of the report of a copy of the store ``out`` as it is now."""
    copy = tmp_path / "whole"
    shutil.copytree(out, copy)
    assert main(["report", str(copy)]) == 0
    return pd_read_csv(copy / "runs.csv")


def test_runs_that_did_not_finish_ok_are_counted_at_the_top(finished, tmp_path, capsys):
    """Failed, timed-out and unknown statuses (a later version's, or none) are counted,
    shown as failures, and the report neither hides them nor crashes."""
    out = copy_store(finished, tmp_path)
    table = pq.read_table(out / "runs.parquet").to_pandas()
    table.loc[0, "status"], table.loc[0, "error"] = "timeout", "the run took longer"
    table.loc[1, "status"], table.loc[1, "error"] = "killed", "SIGKILL from outside"
    table.loc[2, "status"], table.loc[2, "error"] = None, "no status at all"
    table.loc[3, "status"], table.loc[3, "error"] = "failed", "the FMU crashed"
    for row in (0, 1, 2, 3):
        table.loc[row, ["iae", "max_abs_error"]] = float("nan")
    pq.write_table(pa.Table.from_pandas(table, preserve_index=False), out / "runs.parquet")
    (out / "journal.jsonl").unlink()  # whose rows of these runs are ok: they would be shown
    assert main(["report", str(out)]) == 0
    line = one_line(capsys, "out")
    assert line.startswith(f"{out}/report.html: 6 runs: 2 ok, 1 failed, 1 timeout, 1 killed, "
                           "1 unknown; 2 timed out or killed: to run them again, run "
                           "`gpi-cosim sweep ")
    assert_advice_is_real(line)
    page = (out / "report.html").read_text()
    top = page[page.index("<body>"):page.index("<h2>")]
    assert ("4 of the 6 runs shown did not finish ok: 1 failed, 1 timeout, 1 killed, "
            "1 unknown.") in top
    assert "incomplete" not in top.lower()
    box = re.search(r'<div class="failures">.*?</div>', top).group(0)
    assert_advice_is_real(re.sub(r"</?code>", "`", box))  # --retry-failed, a sweep option
    assert "--retry-failed</code>" in top
    assert page.count('<tr class="bad">') == 4
    summary = pd_read_csv(out / "summary.csv")
    assert summary["ok"].sum() == 2 and summary["runs"].sum() == 6
    # every controller's verdict counts, as the store holds them (timeout, killed shown
    # because runs have them)
    labels = {"gpi": "gpi", "observer": "observer"}
    stored = table.assign(status=table["status"].fillna("unknown"),
                          controller=table["controller.kind"].map(labels))
    counts = stored.groupby(["controller", "status"]).size()
    summary = summary.set_index("controller")
    for status in ("ok", "lost", "diverged", "failed", "timeout", "killed", "unknown"):
        for name in labels.values():
            assert summary.loc[name, status] == counts.get((name, status), 0), (name, status)
    head = page[page.index("<h3>Summary"):page.index("<h3>Designs")]
    assert all(f"<th>{s}</th>" in head for s in ("failed", "timeout", "killed"))


def test_journal_rows_the_sweep_would_reject_count_as_missing(finished, tmp_path):
    """A journal row the sweep rejects on resuming (its run runs again) is not shown; the
    valid row beside it, not yet in runs.parquet, is."""
    out = copy_store(finished, tmp_path)
    ids = run_ids(out)
    interrupt(out, parquet_ids=ids[:2], journal_ids=ids[:4])
    lines = (out / "journal.jsonl").read_text().splitlines(keepends=True)
    rows = [json.loads(line) for line in lines[:-1]]
    bad = next(row for row in rows if row["run_id"] == ids[2])
    bad["iae"] = None  # "ok" without a metric: the sweep rejects it and redoes the run
    (out / "journal.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    progress = load_store(out).progress
    assert (progress.planned, progress.stored) == (6, 3)
    assert (progress.finished, progress.missing, progress.complete) == (3, 3, False)
    assert sorted(load_store(out).runs["run_id"]) == [ids[0], ids[1], ids[3]]


@pytest.mark.parametrize("table", ["none", "empty"])
def test_a_store_not_yet_compacted_is_reported_from_its_journal(finished, tmp_path, capsys,
                                                               table):
    """A sweep killed before its first compaction (30 s) left only its journal: the
    report is the one of the whole store, table for table."""
    out = copy_store(finished, tmp_path)
    whole = pd_read_csv_of_report(out, tmp_path)
    summary = pd_read_csv(tmp_path / "whole" / "summary.csv")
    if table == "none":
        (out / "runs.parquet").unlink()
    else:
        pq.write_table(pq.read_table(out / "runs.parquet").slice(0, 0), out / "runs.parquet")
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    assert one_line(capsys, "out") == f"{out}/report.html: 6 runs: 6 ok"
    assert pd_read_csv(out / "runs.csv").equals(whole)
    assert pd_read_csv(out / "summary.csv").equals(summary)


def test_a_journal_row_replaces_a_failed_one_never_a_verdict(finished, tmp_path):
    """As a resumed sweep keeps them: a run failed in runs.parquet and ok in the journal
    since is ok; a verdict in runs.parquet stays, whatever the journal says after it."""
    out = copy_store(finished, tmp_path)
    ids = run_ids(out)
    table = pq.read_table(out / "runs.parquet").to_pandas()
    table.loc[table["run_id"] == ids[0], "status"] = "failed"
    pq.write_table(pa.Table.from_pandas(table, preserve_index=False), out / "runs.parquet")
    lines = (out / "journal.jsonl").read_text().splitlines(keepends=True)
    later = json.loads(next(line for line in lines if json.loads(line)["run_id"] == ids[1]))
    later.update(status="failed", error="a later row of a run already judged")
    (out / "journal.jsonl").write_text("".join(lines) + json.dumps(later) + "\n")
    runs = load_store(out).runs.set_index("run_id")
    assert runs.loc[ids[0], "status"] == "ok" and runs.loc[ids[1], "status"] == "ok"
    assert list(runs.index) == ids


def test_a_killed_sweep_is_reported_with_its_journal_counted(tmp_path, capsys):
    """A real sweep killed (SIGKILL) part-way: the report counts what the journal holds,
    and the command it names finishes the sweep."""
    data = paper_data("single_link", simulation__stop_time=40.0)  # ~0.2 s per run
    data["controller"]["model"] = {"m": 0.5}  # kept while the plant's m is swept: a mismatch
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"],
                              "plant.parameters.m": [0.5 + 0.01 * k for k in range(10)]}}
    scenario = write_scenario(tmp_path, data, "twenty.toml")
    out = tmp_path / "store"
    child = subprocess.Popen([sys.executable, "-m", "gpi_cosim.cli", "sweep", str(scenario),
                              "--out", str(out), "--serial"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             env=os.environ | {"TMPDIR": str(tmp_path)})  # SIGKILL: no cleanup
    journal = out / "journal.jsonl"
    while child.poll() is None and (not journal.is_file()
                                    or journal.read_bytes().count(b"\n") < 3):
        time.sleep(0.05)
    child.send_signal(signal.SIGKILL)
    child.wait()
    finished_runs = journal.read_bytes().count(b"\n")
    assert 3 <= finished_runs < 20  # killed part-way: ~0.2 s a run, polled every 0.05 s
    assert main(["report", str(out)]) in (0, 2)
    captured = capsys.readouterr()
    text = (captured.out + captured.err).strip()
    finish = f"gpi-cosim sweep {scenario.resolve()} --out {out.resolve()}"
    assert f"`{finish}`" in text, text
    # killed before its first compaction (30 s): the report is built from the journal
    assert not (out / "runs.parquet").exists()
    assert (f"INCOMPLETE sweep: {finished_runs} of 20 planned runs finished, "
            f"{20 - finished_runs} missing; this report shows {finished_runs} ") in text
    assert main(shlex.split(finish)[1:] + ["--serial"]) == 0
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    # GPI m = 1 against a heavier link than its model holds an offset that grows with the
    # mismatch: 0.107 and 0.121 rad at m = 0.58 and 0.59 kg, past 2 % of 3π/2 (0.094 rad)
    assert one_line(capsys, "out").endswith(": 20 runs: 18 ok, 2 lost")


def test_a_store_with_no_plan_size_is_not_called_incomplete(finished, tmp_path, capsys):
    out = copy_store(finished, tmp_path)
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["runs"]
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert main(["report", str(out)]) == 0
    assert one_line(capsys, "out") == f"{out}/report.html: 6 runs: 6 ok"


# --- 2. atomic publish -------------------------------------------------------------------

def test_a_report_target_that_is_a_folder_changes_nothing(finished, tmp_path, capsys,
                                                          monkeypatch):
    out = copy_store(finished, tmp_path)
    names = report_files(load_store(out))
    assert names[-1] == "report.html" and len(names) == 6
    for name in ("report.html", names[0], "runs.csv"):
        shutil.rmtree(out, ignore_errors=True)
        out = copy_store(finished, tmp_path)
        assert main(["report", str(out)]) == 0  # an earlier report, to be kept intact
        (out / name).unlink()
        (out / name).mkdir()
        (out / name / "keep.txt").write_text("mine")
        before = snapshot(out)

        def never(*args, **kwargs):
            raise AssertionError("a figure was drawn before the targets were checked")

        monkeypatch.setattr(gpi_cosim.report.html, "heatmap_figure", never)
        capsys.readouterr()
        assert main(["report", str(out)]) == 2
        line = one_line(capsys)
        assert line == (f"gpi-cosim: error: {out / name}: is a folder, where the report "
                        f"writes a file; move or delete it, then run `gpi-cosim report "
                        f"{out}` again")
        assert snapshot(out) == before
        monkeypatch.undo()


def test_a_report_whose_publish_fails_puts_the_old_one_back(finished, tmp_path, capsys,
                                                             monkeypatch):
    out = copy_store(finished, tmp_path)
    assert main(["report", str(out)]) == 0
    before = snapshot(out)
    real, calls = os.replace, []

    def flaky(source, target):  # the 7th move: 3 files moved in, the 4th set aside
        calls.append(target)
        if len(calls) == 7:
            raise OSError(5, "Input/output error")
        real(source, target)

    monkeypatch.setattr(gpi_cosim.report.publish.os, "replace", flaky)
    capsys.readouterr()
    assert main(["report", str(out)]) == 2
    line = one_line(capsys)
    assert line.startswith(f"gpi-cosim: error: {out}/") and "nothing was changed" in line
    assert_advice_is_real(line)
    assert len(calls) > 7 and snapshot(out) == before  # rolled back, byte for byte


def staged(tmp_path, names, old):
    """A folder holding ``old`` (name -> text) and a staging folder with new files."""
    folder = tmp_path / "folder"
    folder.mkdir()
    for name, text in old.items():
        (folder / name).write_text(text)
    staging = folder / ".report-test"
    staging.mkdir()
    for name in names:
        (staging / name).write_text(f"new {name}")
    return folder, staging


NAMES = ["a.png", "b.csv", "c.csv", "report.html"]


@pytest.mark.parametrize("failing_call", range(1, 8))
def test_a_move_that_fails_half_way_is_rolled_back(tmp_path, monkeypatch, failing_call):
    """Whichever move fails (setting an old file aside, or moving a new one in), the
    folder ends as it was: the moved files out, the replaced ones back."""
    folder, staging = staged(tmp_path, NAMES, {"a.png": "old a", "c.csv": "old c",
                                               "report.html": "old report"})
    before = {name: snapshot(folder)[name] for name in ("a.png", "c.csv", "report.html")}
    real, calls = os.replace, []

    def flaky(source, target):
        calls.append(target)
        if len(calls) == failing_call:
            raise OSError(28, "No space left on device")
        real(source, target)

    monkeypatch.setattr(gpi_cosim.report.publish.os, "replace", flaky)
    with pytest.raises(GpiCosimError, match=r"No space left on device\); nothing was "
                       r"changed; fix that path, then run `again` again"):
        publish(staging, folder, NAMES, "again")
    monkeypatch.undo()
    remove_staging(staging)
    assert snapshot(folder) == before  # nothing new, the old files back, no staging


def test_a_publish_that_succeeds_replaces_everything(tmp_path):
    folder, staging = staged(tmp_path, NAMES, {"a.png": "old a", "report.html": "old"})
    publish(staging, folder, NAMES, "again")
    remove_staging(staging)
    assert snapshot(folder) == {n: f"new {n}".encode() for n in NAMES}


# --- 3. every fix names an option that exists --------------------------------------------

def command_options(command: str) -> set[str]:
    """The option strings of ``gpi-cosim COMMAND`` in the real parser."""
    subparsers = next(a for a in build_parser()._actions
                      if isinstance(a, __import__("argparse")._SubParsersAction))
    return {s for a in subparsers.choices[command]._actions for s in a.option_strings}


def assert_advice_is_real(line: str, command: str = "report") -> None:
    """Every ``gpi-cosim ...`` command quoted in ``line`` parses with the real parser,
    and every option named outside one is an option of ``command``."""
    quoted = re.findall(r"`([^`]*)`", line)
    for text in quoted:
        words = shlex.split(text)
        assert words[0] == "gpi-cosim", text
        if len(words) == 2:
            assert command_options(words[1]) is not None  # a real command
            continue
        try:
            build_parser().parse_args(words[1:])
        except SystemExit:
            pytest.fail(f"the advice names a command that does not parse: {text}")
    outside = re.sub(r"`[^`]*`", "", line)
    for option in re.findall(r"(?<![\w/.-])--[a-z][\w-]*", outside):
        assert option in command_options(command), f"{option} is not a {command} option: {line}"


def write(path: Path, text: str) -> None:
    path.write_text(text)


def edit_manifest(**changes):
    def change(out):
        manifest = json.loads((out / "manifest.json").read_text())
        manifest.update(changes)
        (out / "manifest.json").write_text(json.dumps(manifest))
    return change


def empty_table(out):
    table = pq.read_table(out / "runs.parquet")
    pq.write_table(table.slice(0, 0), out / "runs.parquet")
    (out / "journal.jsonl").unlink()


def drop_column(out):
    table = pq.read_table(out / "runs.parquet")
    pq.write_table(table.drop_columns(["status"]), out / "runs.parquet")


def make_folder(name):
    def change(out):
        path = out / name
        if path.exists():
            path.unlink()
        path.mkdir()
    return change


def png_folder(out):
    make_folder(report_files(load_store(out))[0])(out)


FAULTS = {
    "no such folder": (lambda out: shutil.rmtree(out), "no manifest.json"),
    "a file": (lambda out: (shutil.rmtree(out), write(out, "x")), "is a file"),
    "manifest garbage": (lambda out: write(out / "manifest.json", "{\n"), "unreadable"),
    "manifest a list": (lambda out: write(out / "manifest.json", "[]"), "not a sweep manifest"),
    "manifest a folder": (make_folder("manifest.json"), "unreadable"),
    "manifest bad keys": (edit_manifest(keys="x"), "(bad keys)"),
    "manifest bad runs": (edit_manifest(runs=-1), "(bad runs)"),
    "no manifest": (lambda out: (out / "manifest.json").unlink(), "but no manifest.json"),
    "table garbage": (lambda out: write(out / "runs.parquet", "garbage"), "unreadable"),
    "table garbage, no journal": (lambda out: (write(out / "runs.parquet", "garbage"),
                                               (out / "journal.jsonl").unlink()), "unreadable"),
    "table without status": (drop_column, "no status column"),
    "table a folder": (make_folder("runs.parquet"), "is not a file"),
    "no table, no journal": (lambda out: ((out / "runs.parquet").unlink(),
                                          (out / "journal.jsonl").unlink()),
                             "no finished run yet"),
    "an empty table": (empty_table, "no finished run yet"),
    "report.html a folder": (make_folder("report.html"), "is a folder"),
    "a PNG a folder": (png_folder, "is a folder"),
    "summary.csv a folder": (make_folder("summary.csv"), "is a folder"),
    "runs.csv a pipe": (lambda out: os.mkfifo(out / "runs.csv"), "is not a regular file"),
}


@pytest.mark.parametrize("fault", FAULTS)
def test_every_report_error_names_a_real_fix(finished, tmp_path, capsys, fault):
    out = copy_store(finished, tmp_path)
    change, expected = FAULTS[fault]
    change(out)
    before = snapshot(out) if out.is_dir() else None
    assert main(["report", str(out)]) == 2
    line = one_line(capsys)
    assert line.startswith(f"gpi-cosim: error: {out}") and expected in line, line
    assert "; " in line  # the problem; the fix
    assert_advice_is_real(line)
    if before is not None:
        assert snapshot(out) == before  # nothing written, nothing removed


def test_the_advice_checker_catches_a_fix_the_report_lacks():
    with pytest.raises(AssertionError, match="--out is not a report option"):
        assert_advice_is_real("x: unreadable; pass a new --out or delete x")
    with pytest.raises(pytest.fail.Exception, match="does not parse"):
        assert_advice_is_real("x: run `gpi-cosim report x --metric iae`")


def test_the_incomplete_line_names_real_commands(finished, tmp_path, capsys):
    out = copy_store(finished, tmp_path)
    ids = run_ids(out)
    interrupt(out, parquet_ids=ids[:1], journal_ids=ids[:1])
    table = pq.read_table(out / "runs.parquet").to_pandas()
    table.loc[0, "status"], table.loc[0, "error"] = "timeout", "too long"
    pq.write_table(pa.Table.from_pandas(table, preserve_index=False), out / "runs.parquet")
    assert main(["report", str(out)]) == 0
    assert_advice_is_real(one_line(capsys, "out"))
    edit_manifest(scenario_file=str(tmp_path / "moved.toml"))(out)  # the scenario is gone
    assert main(["report", str(out)]) == 0
    line = one_line(capsys, "out")
    assert_advice_is_real(line)
    assert (f"restore the scenario file it names, then run `gpi-cosim sweep "
            f"{tmp_path / 'moved.toml'} --out {out.resolve()}`") in line
