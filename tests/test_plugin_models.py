"""A user's ``module:Class`` nominal model that misbehaves, and what loading it leaves.

Whatever the user's code raises — at import, at construction, or when its attributes
and ``a(y)`` are first read — is one ``ScenarioError`` line naming
``controller.model.kind`` (exit status 2 from the CLI), ``SystemExit`` included; only
Ctrl-C goes through. Loading leaves ``sys.path`` as it was, and the scenario still
unpickles in a fresh process (as sweep workers and the check process do).
"""

from __future__ import annotations

import json
import os
import pickle
import re
import subprocess
import sys
import time

import pytest
from paper import paper_data, write_scenario

from gpi_cosim import load_scenario
from gpi_cosim.cli import main
from gpi_cosim.errors import ScenarioError

#: A user's model of the 0.2 protocol (a, b, c), which the tests below break in one place.
GOOD = """
import math
from dataclasses import dataclass

from gpi_cosim.models.base import SecondOrder


@dataclass(frozen=True)
class Pendulum(SecondOrder):
    m: float
    l: float
    g: float
    c = 0.0

    @property
    def b(self):
        return 1.0 / (self.m * self.l * self.l)

    @property
    def natural_frequency(self):
        return math.sqrt(self.g / self.l)

    def a(self, y):
        return self.g / self.l * math.sin(y)


class Link(Pendulum):
    pass
"""

BAD = {
    "exit-at-import": "import sys\nsys.exit(0)\n",
    "base-exception-at-import": "class Odd(BaseException):\n    pass\nraise Odd('odd')\n",
    "exit-at-construction": "import sys\n\nclass Link:\n    def __init__(self, **kw):\n"
                            "        sys.exit(0)\n",
    "exit-reading-b": GOOD + "\n    @property\n    def b(self):\n        raise SystemExit(3)\n",
    "error-reading-natural-frequency": GOOD + "\n    @property\n    def natural_frequency(self):"
                                       "\n        return 1 / 0\n",
    "exit-in-a": GOOD + "\n    def a(self, y):\n        raise SystemExit(0)\n",
}
WRONG = {
    "b-not-a-number": GOOD + "\n    b = 'fast'\n",
    "a-not-a-number": GOOD + "\n    def a(self, y):\n        return None\n",
    "b-zero": GOOD + "\n    b = 0.0\n",
    "no-a": "class Link:\n    b = 1.0\n    c = 0.0\n    natural_frequency = 1.0\n"
            "    def __init__(self, **kw):\n        pass\n",
}


def unique_module() -> str:
    return f"plugin_{os.getpid()}_{time.monotonic_ns()}"  # importable nowhere else


def plugin_scenario(folder, source: str, class_name: str = "Link"):
    """A scenario beside a new module holding ``source``; returns (path, module name)."""
    module = unique_module()
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{module}.py").write_text(source)
    data = paper_data("single_link", simulation__stop_time=0.3)
    data["controller"]["model"] = {"kind": f"{module}:{class_name}", "m": 0.5, "l": 0.4,
                                   "g": 9.8} if class_name == "Link" else \
        {"kind": f"{module}:{class_name}"}
    return write_scenario(folder, data, "plugin.toml"), module


@pytest.mark.parametrize("case", list(BAD) + list(WRONG))
def test_whatever_the_users_model_raises_is_one_scenario_error(case, tmp_path):
    path, module = plugin_scenario(tmp_path, {**BAD, **WRONG}[case])
    before = list(sys.path)
    with pytest.raises(ScenarioError) as raised:
        load_scenario(path)
    message = str(raised.value)
    assert "\n" not in message and str(path) in message and "controller.model" in message
    if case in BAD:  # what the user's code raised, by name, and no hint beside the point
        assert re.search(r"\((SystemExit|Odd|ZeroDivisionError)\b", message), message
        assert "aborts the process" not in message
    assert sys.path == before


def test_a_model_named_sys_exit_is_an_error_with_exit_2(tmp_path, capsys):
    data = paper_data("single_link", simulation__stop_time=0.3)
    data["controller"]["model"] = {"kind": "sys:exit"}
    path = write_scenario(tmp_path, data, "exit.toml")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.model" in err[0] and "sys:exit" in err[0], err
    assert not (tmp_path / "out").exists()


def test_ctrl_c_in_the_users_model_is_not_swallowed(tmp_path):
    path, _ = plugin_scenario(tmp_path, "raise KeyboardInterrupt\n")
    with pytest.raises(KeyboardInterrupt):
        load_scenario(path)


def test_loading_leaves_sys_path_as_it_was_and_the_module_loaded(tmp_path):
    path, module = plugin_scenario(tmp_path, GOOD)
    before = list(sys.path)
    scenario = load_scenario(path)
    assert sys.path == before
    assert module in sys.modules
    assert type(scenario.controller.model).__module__ == module
    load_scenario(path)  # again, from sys.modules
    assert sys.path == before


def test_the_scenario_unpickles_in_a_fresh_process(tmp_path):
    """A fresh interpreter, with the scenario's folder nowhere on its path, unpickles the
    scenario (its model's module is found beside the scenario) and leaves its path too."""
    path, module = plugin_scenario(tmp_path / "s", GOOD)
    blob = tmp_path / "scenario.pickle"
    blob.write_bytes(pickle.dumps(load_scenario(path)))
    code = ("import pickle, sys; before = list(sys.path); "
            f"s = pickle.loads(open({str(blob)!r}, 'rb').read()); "
            "print(type(s.controller.model).__module__, sys.path == before)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, check=True).stdout.split()
    assert out == [module, "True"]


def test_check_survives_a_model_that_aborts_the_process(tmp_path, capsys):
    path, _ = plugin_scenario(tmp_path, "import os\nos.abort()\n")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.model.kind" in err[0] and "SIGABRT" in err[0], err


def test_check_runs_a_scenario_whose_model_lies_beside_it(tmp_path, capsys):
    """The check process unpickles the scenario, model and all, with sys.path restored."""
    path, _ = plugin_scenario(tmp_path, GOOD)
    assert main(["check", str(path)]) == 0, capsys.readouterr()
    assert "fail" not in capsys.readouterr().out.lower()


LATE = {  # the model passes validation (a(0) is read once), then fails mid-run
    "exit-later": GOOD + "\n    calls = 0\n\n    def a(self, y):\n        Link.calls += 1\n"
                  "        if Link.calls > 50:\n            raise SystemExit(0)\n"
                  "        return super().a(y)\n",
    "error-later": GOOD + "\n    calls = 0\n\n    def a(self, y):\n        Link.calls += 1\n"
                   "        if Link.calls > 50:\n            raise ValueError('bad y')\n"
                   "        return super().a(y)\n",
    "crash-later": GOOD + "\n    calls = 0\n\n    def a(self, y):\n        Link.calls += 1\n"
                   "        if Link.calls > 50:\n            import os, signal\n"
                   "            os.kill(os.getpid(), signal.SIGSEGV)\n"
                   "        return super().a(y)\n",
}


@pytest.mark.parametrize("case, shown", [("exit-later", "SystemExit"),
                                         ("error-later", "ValueError: bad y"),
                                         ("crash-later", "died of SIGSEGV")])
def test_a_model_that_fails_mid_run_is_one_line_with_exit_2(case, shown, tmp_path, capsys):
    path, _ = plugin_scenario(tmp_path, LATE[case])
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.model.kind" in err[0] and shown in err[0], err
    assert "gpi-cosim check" in err[0]
    assert not (tmp_path / "out").exists()


# A model whose loading hangs: one line within the timeout, from every command.

HANG = "__import__('threading').Event().wait()"
#: Where the user's code hangs -> (source, what the message says it was doing).
HANGS = {
    "import": (f"{HANG}\n" + GOOD, "importing"),
    "constructor": (GOOD + f"\n    def __init__(self, **kw):\n        {HANG}\n", "constructing"),
    **{name: (GOOD + f"\n    @property\n    def {name}(self):\n        {HANG}\n",
              f"reading {name}") for name in ("b", "natural_frequency", "input_quantity")},
    "a(y)": (GOOD + f"\n    def a(self, y):\n        {HANG}\n", "terms(0)"),  # terms uses a
}
SECOND_ORDER = """
class Link:
    def __init__(self, **kw):
        pass
    b = 1.0
    natural_frequency = 1.0
{body}
"""
HANGS |= {  # the second-order protocol's own members, and terms(y) of order n
    "c": (SECOND_ORDER.format(body=f"    @property\n    def c(self):\n        {HANG}\n"
                              "    def a(self, y):\n        return 0.0\n"), "reading c"),
    "a(y) of order 2": (SECOND_ORDER.format(body="    c = 0.0\n    def a(self, y):\n"
                                            f"        {HANG}\n"), "a(0)"),
    "terms(y)": (SECOND_ORDER.format(body="    order = 2\n    def terms(self, y):\n"
                                     f"        {HANG}\n"), "terms(0)"),
}


@pytest.fixture
def short_load_timeout(monkeypatch):
    """Commands without --timeout wait 2 s for a model's loading (60 s otherwise)."""
    from gpi_cosim.preflight import plugin_load

    monkeypatch.setattr(plugin_load, "DEFAULT_TIMEOUT", 2.0)


def _hang_line(capsys, module: str, doing: str) -> str:
    err = [line for line in capsys.readouterr().err.strip().splitlines()  # --serial's
           if not line.startswith("gpi-cosim: warning: --timeout bounds the checks")]
    assert len(err) == 1 and "controller.model.kind" in err[0], err
    assert module in err[0] and doing in err[0] and "fix the model's module" in err[0], err
    return err[0]


@pytest.mark.parametrize("where", list(HANGS))
def test_a_model_that_hangs_while_loading_does_not_hang_run(where, tmp_path, capsys,
                                                            short_load_timeout):
    source, doing = HANGS[where]
    path, module = plugin_scenario(tmp_path, source)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "took more than 2 s" in _hang_line(capsys, module, doing)
    assert not out.exists()


@pytest.mark.parametrize("command", ["sweep", "tune", "check", "export"])
def test_every_command_loads_a_hanging_model_under_its_timeout(command, tmp_path, capsys,
                                                              short_load_timeout):
    path, module = plugin_scenario(tmp_path, HANGS["a(y)"][0])
    text = path.read_text() + '\n[sweep.grid]\n"plant.parameters.theta0" = [3.0, 3.1]\n'
    path.write_text(text)
    out = tmp_path / ("out.fmu" if command == "export" else "out")
    flags = {"sweep": ["--serial", "--timeout", "2"], "tune": ["--serial", "--timeout", "2"],
             "check": ["--timeout", "2"], "export": []}[command]
    argv = [command, str(path), *flags] + ([] if command == "check" else ["--out", str(out)])
    assert main(argv) == 2
    _hang_line(capsys, module, "terms(0)")
    assert not out.exists()


def test_a_model_that_hangs_for_one_swept_value_is_caught_before_the_sweep(tmp_path, capsys):
    """Each distinct model is loaded once in the child: the value that hangs is found."""
    source = GOOD + f"\n    def a(self, y):\n        if self.m > 0.6:\n            {HANG}\n" \
        "        return super().a(y)\n"
    path, module = plugin_scenario(tmp_path, source)
    path.write_text(path.read_text() + '\n[sweep.grid]\n"controller.model.m" = [0.5, 0.7]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--serial", "--timeout", "2"]) == 2
    _hang_line(capsys, module, "terms(0)")
    assert not out.exists()


def test_the_checking_process_loads_each_model_once_and_passes_errors_on(tmp_path):
    from gpi_cosim.config.plugin import ISOLATION
    from gpi_cosim.preflight.plugin_load import isolated_models

    path, _ = plugin_scenario(tmp_path / "good", GOOD)
    bad, _ = plugin_scenario(tmp_path / "bad", BAD["exit-reading-b"])
    with isolated_models(5.0) as checker:
        assert ISOLATION.get() is checker
        first = load_scenario(path)
        load_scenario(path)
        assert len(checker.passed) == 1
        with pytest.raises(ScenarioError, match="controller.model") as raised:
            load_scenario(bad)
        assert "SystemExit" in str(raised.value)
    assert ISOLATION.get() is None and checker.child is None
    assert type(first.controller.model).__name__ == "Link"


def test_a_users_expression_model_exports_with_no_c_written(tmp_path, monkeypatch):
    """tests/user_models.py's CrankDrive states only its expressions; its controller FMU,
    whose C terms are rendered from them, closes the same loop as its Python twin."""
    from pathlib import Path

    from gpi_cosim.export import export_controller
    from gpi_cosim.export.fmu_controller import compare_loops

    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    from user_models import CrankDrive

    assert "c_terms" not in vars(CrankDrive) and "terms" not in vars(CrankDrive)
    # DCMotorLink's motor and link, in the crank's names: the model is the plant
    crank = {"J": 0.01, "M": 0.5, "r": 0.4, "R": 1.0, "L": 0.04, "k": 0.5, "d": 0.0, "g": 9.8}
    data = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" /
                         "dc_motor_link.toml").data
    data["controller"]["model"] = {"kind": "user_models:CrankDrive", **crank}
    data["simulation"]["stop_time"] = 2.0
    case = load_scenario(data)
    fmu = export_controller(case, tmp_path / "crank.fmu")
    assert compare_loops(case, fmu)["output"] == 0.0


def test_by_default_a_sweep_runs_a_users_model_in_a_worker(tmp_path, capsys):
    """Its code may hang or abort the process mid-run: the default executor runs every run
    in a worker process, where --timeout holds and a crash is one run's."""
    path, _ = plugin_scenario(tmp_path, GOOD)
    path.write_text(path.read_text() + '\n[sweep.grid]\n"controller.model.m" = [0.5, 0.6]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "gpi-cosim: 2 runs: 1 worker process (the runs execute code not ours" in err
    rows = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(row["status"] == "ok" for row in rows)
    assert all(row["_worker"] != os.getpid() for row in rows)
