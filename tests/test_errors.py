"""Errors carry their context as attributes, and the one line is built from them.

For generated bad inputs (unknown keys at several depths, bad values, a missing FMU, a
missing variable, non-Hurwitz gains, a bad run of a sweep) the raised error's ``source``
names the file, ``key`` the dotted scenario key and ``fix`` what to do; the CLI prints
``gpi-cosim: error: SOURCE: KEY: PROBLEM; FIX``, put together here from the attributes
alone, as its one line (exit status 2). No module re-parses error text: an AST scan of
the package refuses string surgery on a caught exception.
"""

from __future__ import annotations

import ast
import pickle
import random
import shutil
import string
from pathlib import Path

import pytest
from paper import paper_data, write_scenario

from gpi_cosim import load_scenario
from gpi_cosim.cli import main
from gpi_cosim.errors import (
    BuildError,
    FmuError,
    GpiCosimError,
    ScenarioError,
    nonconformant,
    one_line,
)

PACKAGE = Path(__file__).resolve().parents[1] / "gpi_cosim"
RNG = random.Random(21)

#: The tables whose keys the loader checks, from the top down (depth 1 to 3).
CHECKED_TABLES = ["", "plant", "reference", "controller", "controller.design", "simulation"]


def fresh_name(rng: random.Random) -> str:
    """A key name no table accepts (lowercase, 3 to 14 letters, a digit at the end)."""
    return "".join(rng.choices(string.ascii_lowercase, k=rng.randint(3, 14))) + \
        str(rng.randint(0, 9))


def assembled(error: GpiCosimError) -> str:
    """The one line from the attributes, as the errors' contract states it."""
    head = "".join(f"{part}: " for part in (error.source, error.axes, error.key) if part)
    return f"{head}{error.problem}" + (f"; {error.fix}" if error.fix else "")


def nested_set(data: dict, dotted: str, value) -> None:
    *tables, last = dotted.split(".") if dotted else [""]
    node = data
    for table in tables:
        node = node.setdefault(table, {})
    node[last] = value


def raised_by(path: Path) -> GpiCosimError:
    with pytest.raises(GpiCosimError) as raised:
        load_scenario(path)
    return raised.value


def cli_line(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --- the class -------------------------------------------------------------------------

@pytest.mark.parametrize("cls", [GpiCosimError, ScenarioError, FmuError, BuildError])
def test_attributes_make_the_line_and_survive_pickling(cls):
    for _ in range(20):
        parts = {name: fresh_name(RNG) if RNG.random() < 0.7 else None
                 for name in ("source", "key", "fix", "run", "axes")}
        error = cls(fresh_name(RNG), **parts)
        assert str(error) == error.line() == assembled(error)
        copy = pickle.loads(pickle.dumps(error))
        assert type(copy) is cls and vars(copy) == vars(error) and str(copy) == str(error)
        assert error.line(source=False) == assembled(error.copy_with(source=None))


def test_a_message_alone_still_works():
    error = ScenarioError("x.toml: plant.m: must be > 0, got -1")
    assert str(error) == "x.toml: plant.m: must be > 0, got -1"
    assert (error.source, error.key, error.fix, error.run) == (None, None, None, None)
    assert str(ScenarioError("two\n  lines")) == "two lines"  # always one line


def test_within_keeps_the_inner_error_as_its_cause():
    inner = FmuError("no such FMU file", source="arm.fmu", key=None, fix="check the path")
    outer = inner.within("a.toml", "plant.fmu")
    assert (outer.source, outer.key, outer.fix) == ("a.toml", "plant.fmu", "check the path")
    assert outer.__cause__ is inner and str(outer) == "a.toml: plant.fmu: arm.fmu: no such " \
        "FMU file; check the path"


def test_one_line_of_a_foreign_exception_names_its_type():
    assert one_line(OSError("disk\nfull")) == "OSError: disk full"
    assert one_line(ValueError("x" * 500), 40) == ("ValueError: " + "x" * 500)[:40]
    assert one_line(ScenarioError("p", source="s", key="k")) == "s: k: p"


def test_a_strict_nonconformance_carries_the_file_and_the_fix():
    with pytest.raises(FmuError) as raised:
        nonconformant("breaks rule 7", FmuError, read_anyway="read anyway", fix="fix it",
                      strict=True, source="f.fmu", key="x")
    assert (raised.value.source, raised.value.key, raised.value.fix) == ("f.fmu", "x", "fix it")


# --- generated bad scenarios ---------------------------------------------------------

@pytest.mark.parametrize("table", CHECKED_TABLES)
def test_an_unknown_key_at_any_depth_names_the_file_and_key(table, tmp_path, capsys):
    for attempt in range(3):
        name = fresh_name(RNG)
        data = paper_data("single_link")
        nested_set(data, f"{table}.{name}" if table else name, 1.0)
        (tmp_path / f"s{attempt}").mkdir()
        path = write_scenario(tmp_path / f"s{attempt}", data, f"{fresh_name(RNG)}.toml")
        error = raised_by(path)
        assert isinstance(error, ScenarioError)
        assert error.source == str(path)
        assert error.key == (f"{table}.{name}" if table else name)
        assert error.problem == "unknown key"
        assert error.fix.startswith(("did you mean", "allowed keys"))
        line = cli_line(["run", str(path), "--out", str(tmp_path / "out")], capsys)
        assert line == f"gpi-cosim: error: {assembled(error)}"


BAD_VALUES = [  # key, a generator of a bad value
    ("controller.sample_period", lambda rng: -rng.uniform(1e-6, 1.0)),
    ("controller.sample_period", lambda rng: fresh_name(rng)),
    ("simulation.stop_time", lambda rng: [rng.random()]),
    ("reference.t_start", lambda rng: rng.choice([True, "soon"])),
    ("controller.design.wn", lambda rng: fresh_name(rng)),
    ("controller.design.chi", lambda rng: rng.choice([1e200, -1e300])),
    ("controller.integrals", lambda rng: rng.randint(5, 99)),
    ("plant.fmi_version", lambda rng: rng.choice([1, 4, 30])),
    ("controller.model.m", lambda rng: fresh_name(rng)),
]


@pytest.mark.parametrize("key, bad", BAD_VALUES)
def test_a_bad_value_names_the_file_and_its_key(key, bad, tmp_path, capsys):
    data = paper_data("single_link")
    nested_set(data, key, bad(RNG))
    path = write_scenario(tmp_path, data, f"{fresh_name(RNG)}.toml")
    error = raised_by(path)
    assert (error.source, error.key) == (str(path), key)
    line = cli_line(["run", str(path), "--out", str(tmp_path / "out")], capsys)
    assert line == f"gpi-cosim: error: {assembled(error)}"


def non_hurwitz_gains(rng: random.Random, degree: int = 3) -> list[float]:
    """Coefficients of a monic polynomial of ``degree`` with a root at +a, a > 0."""
    import numpy as np

    roots = [rng.uniform(0.1, 5.0)] + [-rng.uniform(0.5, 5.0) for _ in range(degree - 1)]
    return [float(c) for c in np.poly(roots)[1:]]


@pytest.mark.parametrize("draw", range(4))
def test_non_hurwitz_gains_name_the_design_and_the_fix(draw, tmp_path, capsys):
    data = paper_data("single_link")
    data["controller"]["design"] = {"gains": non_hurwitz_gains(random.Random(draw))}
    path = write_scenario(tmp_path, data, "unstable.toml")
    error = raised_by(path)
    assert isinstance(error, ScenarioError)
    assert (error.source, error.key) == (str(path), "controller.design")
    assert "not Hurwitz" in error.problem and error.fix.startswith("choose gains or poles")
    line = cli_line(["run", str(path), "--out", str(tmp_path / "out")], capsys)
    assert line == f"gpi-cosim: error: {assembled(error)}"


def third_party(tmp_path: Path, fmu: str, **plant) -> Path:
    data = {"name": "third_party",
            "plant": {"fmu": fmu, "input": "T", "output": "theta", "velocity": "omega",
                      **plant},
            "reference": {"initial": 0.0, "final": 0.5, "t_start": 0.05, "t_end": 0.2},
            "controller": {"model": {"kind": "single_link"}},
            "simulation": {"stop_time": 0.3}}
    return write_scenario(tmp_path, data, "third_party.toml")


def test_a_missing_fmu_names_the_scenario_key_and_the_fmu(tmp_path, capsys):
    from gpi_cosim.sim.loop import open_plant

    name = f"{fresh_name(RNG)}.fmu"
    path = third_party(tmp_path, name)
    with pytest.raises(FmuError) as raised:
        open_plant(load_scenario(path))
    error = raised.value
    assert (error.source, error.key) == (str(path), "plant.fmu")
    assert error.fix.startswith("check the path")
    assert error.__cause__.source == str(tmp_path / name)  # the FMU file itself
    line = cli_line(["run", str(path), "--out", str(tmp_path / "out")], capsys)
    assert line == f"gpi-cosim: error: {assembled(error)}"


@pytest.mark.parametrize("role", ["output", "input", "velocity"])
def test_a_missing_variable_names_the_role_key_and_the_names_that_fit(role, tmp_path, capsys,
                                                                       plant_fmus):
    from gpi_cosim.fmi.build import fmu_path
    from gpi_cosim.sim.loop import check_perturbations, open_plant

    shutil.copy(fmu_path("SingleLinkManipulator", 2), tmp_path / "arm.fmu")
    wrong = fresh_name(RNG)
    path = third_party(tmp_path, "arm.fmu", **{role: wrong})
    scenario = load_scenario(path)
    plant = open_plant(scenario)
    try:
        with pytest.raises(FmuError) as raised:
            check_perturbations(plant, scenario)
    finally:
        plant.close()
    error = raised.value
    assert (error.source, error.key) == (str(path), f"plant.{role}")
    assert wrong in error.problem and "closest" in error.fix
    line = cli_line(["run", str(path), "--out", str(tmp_path / "out")], capsys)
    assert line == f"gpi-cosim: error: {assembled(error)}"


def test_a_bad_run_of_a_sweep_names_its_id_axis_and_key(tmp_path, capsys):
    from gpi_cosim.batch.plan import plan_sweep
    from gpi_cosim.batch.runs import run_id

    periods = [0.001, 0.002, -round(RNG.uniform(1e-4, 1e-2), 6), 0.004]
    data = paper_data("single_link")
    data["sweep"] = {"grid": {"controller.sample_period": periods,
                              "plant.parameters.m": [0.4, 0.6]}}
    path = write_scenario(tmp_path, data, "bad_sweep.toml")
    with pytest.raises(ScenarioError) as raised:
        plan_sweep(load_scenario(path))
    error = raised.value
    bad = {"controller.sample_period": periods[2], "plant.parameters.m": 0.4}
    assert (error.source, error.key, error.run) == (str(path), "controller.sample_period",
                                                     run_id(bad))
    assert error.axes == f'sweep.grid."controller.sample_period" = {periods[2]}'
    line = cli_line(["sweep", str(path), "--out", str(tmp_path / "out")], capsys)
    assert line == f"gpi-cosim: error: {assembled(error)}"


# --- nothing re-parses error text -----------------------------------------------------

#: String methods that take a message apart.
SURGERY = {"removeprefix", "removesuffix", "split", "rsplit", "replace", "partition",
           "rpartition", "startswith", "endswith", "find", "index", "strip", "lstrip"}


def _caught_names(tree: ast.AST) -> set[str]:
    return {node.name for node in ast.walk(tree)
            if isinstance(node, ast.ExceptHandler) and node.name}


def _is_error_text(node: ast.AST, caught: set[str]) -> bool:
    """``error``, ``str(error)`` or ``f"...{error}..."`` for a caught ``error``."""
    if isinstance(node, ast.Name):
        return node.id in caught
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and \
            node.func.id in ("str", "repr") and node.args:
        return _is_error_text(node.args[0], caught)
    if isinstance(node, ast.JoinedStr):
        return any(isinstance(v, ast.FormattedValue) and _is_error_text(v.value, caught)
                   for v in node.values)
    return False


def reparsing(source: str) -> list[int]:
    """Lines of ``source`` that take a caught exception's text apart."""
    tree = ast.parse(source)
    caught = _caught_names(tree)
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
                node.func.attr in SURGERY and _is_error_text(node.func.value, caught):
            lines.append(node.lineno)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
                node.func.attr == "removeprefix" and node.args and \
                any(isinstance(n, ast.Constant) and "<dict>" in str(n.value)
                    or isinstance(n, ast.Attribute) and n.attr == "source"
                    for n in ast.walk(node.args[0])):
            lines.append(node.lineno)
    return lines


def test_the_scan_finds_the_old_patterns():
    old = ('try:\n    f()\nexcept ValueError as error:\n'
           '    a = " ".join(str(error).split()).removeprefix("<dict>: ")\n'
           '    b = message.removeprefix(f"{scenario.source}: ")\n'
           '    c = f"{type(error).__name__}: {error}".split()\n')
    assert reparsing(old) == [4, 4, 5, 6] or sorted(set(reparsing(old))) == [4, 5, 6]


def test_no_module_reparses_error_text():
    found = {str(path.relative_to(PACKAGE)): lines for path in sorted(PACKAGE.rglob("*.py"))
             if "fmu_sources" not in path.parts and (lines := reparsing(path.read_text()))}
    assert found == {}


def test_a_wrapped_error_keeps_its_fix_whatever_copyreg_holds():
    """tblib's pickling support (installed by Dask's distributed in a process that ran a
    Dask sweep) registers exception reducers that share the state dict: a copy made by
    ``copy.copy`` then shared the inner error's attributes, and ``within`` lost the fix."""
    import copyreg

    from tblib import pickling_support

    from gpi_cosim.errors import FmuError, ScenarioError

    saved = dict(copyreg.dispatch_table)
    try:
        pickling_support.install(FmuError, ScenarioError)
        for cls in (FmuError, ScenarioError):
            try:
                raise cls("no binary for this platform", source="a.fmu", fix="export it")
            except cls as error:
                outer = error.within("scenario.toml", "plant.fmu")
                assert outer.line() == ("scenario.toml: plant.fmu: a.fmu: no binary for this "
                                        "platform; export it")
                assert error.fix == "export it"
                assert error.copy_with(fix=None).fix is None and error.fix == "export it"
    finally:
        copyreg.dispatch_table.clear()
        copyreg.dispatch_table.update(saved)
