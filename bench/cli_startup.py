"""Wall time of ``gpi-cosim --help`` and ``gpi-cosim run``, against baselines of the same run.

Each command runs as a subprocess (``python -m gpi_cosim.cli``, as the console script
does), best of ``--repeats``, on a warm cache: the plant's FMU built and the package's
bytecode compiled before the first timing. Beside the best wall time [s] it prints the
best CPU time [s] (user + sys of the child), which a loaded machine inflates less.
The baselines, measured in the same run:

- ``python -c pass``: the interpreter's own start-up;
- the imports that ``run`` cannot avoid: ``import pandas, fmpy`` (the trace is a
  DataFrame; the plant an FMPy FMU), and with ``matplotlib.figure`` for the figure;
- the bare loop: ``gpi_cosim.simulate(scenario)`` in this process, best of the repeats,
  after a first run; beside it the figure alone, ``result.plot(png)`` (Agg, savefig);
- ``run`` with its figure drawn in its own process after the loop, as on a system
  without ``fork`` (:func:`gpi_cosim.cli.drawing.can_fork` false), against ``run``,
  whose figure process imports matplotlib while the loop's libraries are imported.

Ratios: ``--help`` ÷ start-up, ``run`` ÷ the bare loop, and the CPU time of ``run``
minus that of the imports it cannot avoid (what gpi-cosim itself adds); what the figure
adds to ``run --no-plot``, with and without the figure process. The goals of issue 23
are ``run`` under 1.0 s and ``--help`` under 0.3 s of wall time. The figure process
needs a second core: on a machine whose other jobs keep both busy, wall times approach
the in-process ones, and CPU times are the fairer comparison.

Usage: python bench/cli_startup.py [--repeats N] [--scenario TOML]
"""

from __future__ import annotations

import argparse
import compileall
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Issue 23's goals [s of wall time].
GOALS = {"run": 1.0, "--help": 0.3}
#: ``run`` with the figure drawn in its own process: no figure process is forked.
IN_PROCESS = ("import sys\nimport gpi_cosim.cli.drawing as drawing\n"
              "drawing.can_fork = lambda: False\nfrom gpi_cosim.cli import main\n"
              "sys.exit(main(sys.argv[1:]))\n")


def timed(argv: list[str], env: dict, repeats: int, **kwargs) -> tuple[float, float]:
    """The best wall time [s] of ``argv`` as a subprocess, and its best CPU time [s] (each
    the least of the repeats)."""
    wall_best = cpu_best = float("inf")
    for _ in range(repeats):
        before = os.times()
        start = time.perf_counter()
        subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL, cwd=ROOT,
                       **kwargs)  # cwd: `-m` puts it first on sys.path
        wall = time.perf_counter() - start
        after = os.times()
        cpu = (after.children_user - before.children_user
               + after.children_system - before.children_system)
        wall_best, cpu_best = min(wall_best, wall), min(cpu_best, cpu)
    return wall_best, cpu_best


def best_time(call, repeats: int) -> float:
    """The best wall time [s] of ``call()`` in this process, after a first call."""
    call()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - start)
    return best


def in_process(scenario: Path, folder: Path, repeats: int) -> tuple[float, float]:
    """The bare loop, ``simulate(scenario)``, and its figure, ``result.plot(png)``
    (drawn on Agg and saved), each in this process: best wall times [s]. The package is
    this checkout's, as in the subprocesses."""
    sys.path.insert(0, str(ROOT))
    import gpi_cosim

    loaded = gpi_cosim.load_scenario(scenario)
    result = gpi_cosim.simulate(loaded)
    return (best_time(lambda: gpi_cosim.simulate(loaded), repeats),
            best_time(lambda: result.plot(folder / "response.png"), repeats))


def completion(env: dict, repeats: int) -> tuple[float, float]:
    """``gpi-cosim sweep --<TAB>``: argcomplete answers on file descriptor 8 (the shell's
    ``exec`` adds no process: the timed one is Python's)."""
    line = "gpi-cosim sweep --"
    shell = dict(env, _ARGCOMPLETE="1", COMP_LINE=line, COMP_POINT=str(len(line)),
                 _ARGCOMPLETE_IFS="\v")
    command = 'exec "$0" -m gpi_cosim.cli 8>/dev/null 9>/dev/null'
    return timed(["sh", "-c", command, sys.executable], shell, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs of each command")
    parser.add_argument("--scenario", type=Path,
                        default=ROOT / "scenarios" / "paper_single_link.toml")
    args = parser.parse_args()

    compileall.compile_dir(ROOT / "gpi_cosim", quiet=1)  # warm: bytecode compiled
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    python, cli = sys.executable, [sys.executable, "-m", "gpi_cosim.cli"]
    with tempfile.TemporaryDirectory(prefix="gpi-cosim-bench-") as tmp:
        run = [*cli, "run", str(args.scenario), "--out", str(Path(tmp) / "out")]
        subprocess.run(run, env=env, check=True, capture_output=True, cwd=ROOT)  # FMU built
        rows = {
            "python -c pass": timed([python, "-c", "pass"], env, args.repeats),
            "import pandas, fmpy": timed([python, "-c", "import pandas, fmpy"], env,
                                         args.repeats),
            "  + matplotlib.figure": timed(
                [python, "-c", "import pandas, fmpy, matplotlib.figure"], env, args.repeats),
            "gpi-cosim --help": timed([*cli, "--help"], env, args.repeats),
            "completion (sweep --)": completion(env, args.repeats),
            "gpi-cosim run --no-plot": timed([*run, "--no-plot"], env, args.repeats),
            "gpi-cosim run": timed(run, env, args.repeats),
            "  figure in-process": timed([python, "-c", IN_PROCESS, *run[3:]], env,
                                         args.repeats),
        }
        loop, figure_alone = in_process(args.scenario, Path(tmp), args.repeats)

    print(f"{args.scenario.name}, best of {args.repeats} (wall s, cpu s):")
    for name, (wall, cpu) in rows.items():
        print(f"  {name:<26} {wall:7.3f}  {cpu:7.3f}")
    print(f"  {'bare loop (simulate)':<26} {loop:7.3f}")
    print(f"  {'result.plot (Agg, savefig)':<26} {figure_alone:7.3f}")
    start = rows["python -c pass"]
    help_wall, help_cpu = rows["gpi-cosim --help"]
    print(f"--help ÷ python start-up: {help_wall / start[0]:.2f} wall, "
          f"{help_cpu / start[1]:.2f} cpu (goal {GOALS['--help']} s of wall: "
          f"{'met' if help_wall < GOALS['--help'] else 'not met'})")
    for name, floor in (("gpi-cosim run --no-plot", "import pandas, fmpy"),
                        ("gpi-cosim run", "  + matplotlib.figure")):
        wall, cpu = rows[name]
        print(f"{name.removeprefix('gpi-cosim ')} ÷ bare loop: {wall / loop:.1f}; beyond the "
              f"imports it cannot avoid: {cpu - rows[floor][1]:.3f} s cpu "
              f"(goal {GOALS['run']} s of wall: {'met' if wall < GOALS['run'] else 'not met'})")
    bare = rows["gpi-cosim run --no-plot"]
    for name, how in (("gpi-cosim run", "by the figure process"),
                      ("  figure in-process", "in run's own process")):
        wall, cpu = (a - b for a, b in zip(rows[name], bare, strict=True))
        print(f"the figure (import matplotlib, first draw, savefig) {how} adds {wall:.3f} s "
              f"wall, {cpu:.3f} s cpu to run --no-plot")
    print(f"the figure drawn again in one process: {figure_alone:.3f} s wall")


if __name__ == "__main__":
    main()
