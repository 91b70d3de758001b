"""What each command imports: ``--help`` and the shell's completions none of the heavy
libraries, ``run`` no Dask, SciPy or pyplot, and ``run --no-plot`` no matplotlib; what
``--no-plot`` leaves out (response.png, and nothing else); the figure drawn on Agg.

Imports are read in a fresh interpreter (``python -X importtime``, which lists every
module a process imports), never from this test process, which has imported everything.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from paper import paper_data, write_scenario

from gpi_cosim.cli import main
from gpi_cosim.cli.app import build_parser

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
#: The libraries that only some commands need, and never to parse their arguments.
HEAVY = ("numpy", "pandas", "pyarrow", "matplotlib", "dask", "distributed", "fmpy", "scipy")


def imported(argv: list[str], env: dict | None = None, **kwargs) -> tuple[set[str], str]:
    """Every module that ``python -X importtime -m gpi_cosim.cli ARGV`` imports, and its
    stdout, on which also come argcomplete's answers (its file descriptor 8)."""
    environment = dict(os.environ, **(env or {}))
    environment["PYTHONPATH"] = os.pathsep.join([str(ROOT), environment.get("PYTHONPATH", "")])
    command = 'exec "$0" -X importtime -m gpi_cosim.cli "$@" 8>&1 9>/dev/null'
    kwargs.setdefault("cwd", ROOT)  # `-m` puts the working folder first on sys.path
    process = subprocess.run(["sh", "-c", command, sys.executable, *argv], env=environment,
                             capture_output=True, text=True, **kwargs)
    modules = {line.rpartition("|")[2].strip() for line in process.stderr.splitlines()
               if line.startswith("import time:")}
    assert "gpi_cosim.cli" in modules, process.stderr[-2000:]
    return modules, process.stdout


def heavy(modules: set[str], names=HEAVY) -> list[str]:
    return sorted({m.split(".")[0] for m in modules} & set(names))


def subcommands(parser=None, prefix=()) -> list[tuple[str, ...]]:
    """Every command path of the parser: ``()``, ``("run",)``, ``("fmus", "build")``, …"""
    parser = parser or build_parser()
    paths = [prefix]
    for action in parser._subparsers._group_actions if parser._subparsers else ():
        for name, sub in action.choices.items():
            paths += subcommands(sub, (*prefix, name))
    return paths


def test_the_parser_knows_every_command():
    """The cases below cover every command: the walk finds them all."""
    found = {path[0] for path in subcommands() if path}
    assert {"run", "sweep", "tune", "export", "report", "fmus", "inspect", "check",
            "list"} <= found
    assert ("fmus", "build") in subcommands()


def test_help_of_every_command_imports_no_heavy_library():
    """One interpreter answers every ``--help`` (and ``--version`` and a bad flag), so the
    modules it holds at the end are the union of what each of them needed."""
    cases = [[*path, "--help"] for path in subcommands()]
    cases += [["--version"], ["run", "--no-such-flag"], ["sweep", "x.toml", "--workers", "two"]]
    script = ("import sys\nfrom gpi_cosim.cli import main\n"
              f"for argv in {cases!r}:\n"
              "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
              f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r}))\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT),
                                                       os.environ.get("PYTHONPATH", "")]))
    process = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                             text=True, timeout=120, cwd=ROOT)
    assert process.returncode == 0, process.stderr[-2000:]
    assert process.stdout.splitlines()[-1] == "[]"
    modules, text = imported(["--help"])  # and through `python -m`, as the command runs
    assert heavy(modules) == [] and "run one scenario" in text


@pytest.mark.parametrize("line", ["gpi-cosim ", "gpi-cosim sw", "gpi-cosim sweep --",
                                  "gpi-cosim run scenarios/paper_single_link.toml --",
                                  "gpi-cosim tune --", "gpi-cosim list ",
                                  "gpi-cosim fmus build --"])
def test_shell_completion_imports_no_heavy_library(line):
    env = {"_ARGCOMPLETE": "1", "COMP_LINE": line, "COMP_POINT": str(len(line)),
           "_ARGCOMPLETE_IFS": "\v"}
    modules, answer = imported([], env=env, cwd=ROOT, timeout=120)
    words = answer.split("\v")
    assert "argcomplete" in modules and words != [""]  # it answered
    if line.endswith("sweep --"):
        assert "--workers" in words and "--scheduler" in words  # the executors' flags
    assert heavy(modules) == []


def run_scenarios(tmp_path: Path) -> list[Path]:
    """A CS single link, the same on ME, a system of two FMUs and a run that diverges."""
    paths = [SCENARIOS / "paper_single_link.toml", SCENARIOS / "motor_arm.toml"]
    for name, overrides in (("me", dict(plant__interface="me", simulation__stop_time=1.5)),
                            ("diverged", dict(controller__sample_period=0.1))):
        paths.append(write_scenario(tmp_path, paper_data("single_link", **overrides),
                                    name=f"{name}.toml"))
    return paths


def test_run_imports_no_dask_scipy_or_pyplot_and_no_matplotlib_without_plot(tmp_path):
    scenario = str(SCENARIOS / "paper_single_link.toml")
    plotted = imported(["run", scenario, "--out", str(tmp_path / "a")], timeout=300)[0]
    assert "gpi_cosim.sim.loop" in plotted and "matplotlib.backends.backend_agg" in plotted
    assert heavy(plotted, ("dask", "distributed", "scipy")) == []
    assert "matplotlib.pyplot" not in plotted  # no global figure state
    bare = imported(["run", scenario, "--out", str(tmp_path / "b"), "--no-plot"],
                    timeout=300)[0]
    assert "gpi_cosim.sim.loop" in bare
    assert heavy(bare, ("matplotlib", "dask", "distributed", "scipy")) == []


def test_no_plot_writes_no_figure_and_the_same_other_files(tmp_path, capsys):
    for index, scenario in enumerate(run_scenarios(tmp_path)):
        statuses, printed = [], []
        for flag in ([], ["--no-plot"]):
            out = tmp_path / f"{index}{''.join(flag)}"
            statuses.append(main(["run", str(scenario), "--out", str(out), *flag]))
            printed.append(capsys.readouterr().out.replace(str(out), "OUT"))
        plotted, bare = tmp_path / str(index), tmp_path / f"{index}--no-plot"
        files = {path.name for path in plotted.iterdir()}
        assert "response.png" in files
        assert {path.name for path in bare.iterdir()} == files - {"response.png"}
        for name in files - {"response.png"}:
            assert (bare / name).read_bytes() == (plotted / name).read_bytes(), name
        assert statuses[0] == statuses[1] and printed[0] == printed[1]
        if scenario.stem == "diverged":
            assert statuses[0] == 1
            assert json.loads((bare / "metrics.json").read_text())["status"] != "ok"


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height [px] from a PNG's IHDR chunk."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.mark.parametrize("name", ["paper_single_link", "paper_inertia_wheel", "dc_motor_link",
                                  "flexible_joint", "motor_arm"])
def test_the_figure_is_the_agg_render_saved_as_png(name, tmp_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.image import imread

    from gpi_cosim import load_scenario, simulate

    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    scenario = load_scenario(dict(scenario.data, simulation={**scenario.data["simulation"],
                                                             "stop_time": 1.3}),
                             name=scenario.name, folder=scenario.folder)
    result = simulate(scenario)
    path = tmp_path / "response.png"
    figure = result.plot(path)
    assert isinstance(figure.canvas, FigureCanvasAgg)
    width, height = (figure.get_size_inches() * 120).round().astype(int)
    assert png_size(path.read_bytes()) == (width, height)
    pixels = np.asarray(figure.canvas.buffer_rgba())  # what Agg drew at savefig
    assert np.array_equal(np.round(imread(path) * 255).astype(np.uint8), pixels)
    assert len(np.unique(pixels.reshape(-1, 4), axis=0)) > 50  # drawn, not blank
    top, middle, bottom = figure.axes
    trace = result.trace
    assert np.array_equal(top.get_lines()[0].get_ydata(), trace["output"])
    assert np.array_equal(top.get_lines()[1].get_ydata(), trace["reference"])
    assert np.array_equal(bottom.get_lines()[0].get_ydata(), trace["control"])
    for ax in (top, middle, bottom):
        assert np.array_equal(ax.get_lines()[0].get_xdata(), trace["time"])
        assert ax.get_ylabel().endswith("]")  # a unit
    assert bottom.get_xlabel() == "time t [s]"
    assert top.get_shared_x_axes().joined(top, bottom)
