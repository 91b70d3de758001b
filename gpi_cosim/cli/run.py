"""``gpi-cosim run SCENARIO --out DIR``: one closed loop, written as trace, metrics, figure.

``--no-plot`` skips the figure, and so the import of matplotlib; otherwise the figure is
drawn by a process forked before the loop (:mod:`gpi_cosim.cli.drawing`), which imports
matplotlib while this one runs the loop. A run of code not ours (an FMU file, a user's
model) runs in a process of its own (:mod:`gpi_cosim.batch.child_calls`), so that a
crash there is one line.

Imports: errors, folders, cli.help; cli.drawing, batch.child_calls, batch.axes, config (load,
overrides) and sim in the handlers.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

from gpi_cosim.cli.help import examples
from gpi_cosim.errors import STRICT_HELP, GpiCosimError
from gpi_cosim.folders import output_folder


def add_parser(commands) -> None:
    """Add ``run`` to the subcommands."""
    run = commands.add_parser("run", help="run one scenario", **examples(
        ("gpi-cosim run scenarios/paper_single_link.toml --out out/single_link",
         "the paper's maneuver: trace.csv, metrics.json, response.png in out/single_link"),
        ("gpi-cosim run scenarios/paper_single_link.toml --out out/h20 "
         "--set controller.sample_period=0.02", "the same with a 20 ms sample period"),
        ("gpi-cosim run scenarios/motor_arm.toml --out out/motor_arm --no-plot",
         "a system of two FMUs (an SSP-style plant), without response.png")))
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a dotted scenario key, e.g. controller.sample_period=0.02")
    run.add_argument("--no-plot", action="store_true",
                     help="skip the figure response.png (matplotlib is then not imported); "
                     "trace.csv, metrics.json and units.json are the same")
    run.add_argument("--strict", action="store_true", help=STRICT_HELP)
    add_engine_argument(run)
    run.set_defaults(handler=run_command)


def add_engine_argument(parser) -> None:
    """``--engine``: the scenario's ``simulation.engine`` for this command. Its choices are
    :data:`gpi_cosim.config.schema.ENGINES`, spelled here so that ``--help`` need not
    import the schema (and numpy); tests/test_native.py checks that they agree."""
    parser.add_argument("--engine", choices=("auto", "native", "python"), default=None,
                        help="what runs the loop: C (native), Python, or C where it can "
                        "(auto); sets simulation.engine, whose default is auto")


def scenario_with_overrides(args: argparse.Namespace):
    """``args.scenario`` loaded, with every ``--set KEY=VALUE`` (and ``--engine``) applied
    and validated."""
    from gpi_cosim.config.load import load_scenario
    from gpi_cosim.config.overrides import apply_overrides, parse_override
    from gpi_cosim.config.reader import overridden

    scenario = load_scenario(args.scenario)
    texts = list(getattr(args, "set", None) or [])
    if getattr(args, "engine", None):
        texts.append(f"simulation.engine={args.engine}")
    if not texts:
        return scenario
    data = scenario.data
    label = overridden(args.scenario, texts)
    pairs = [parse_override(text) for text in texts]
    apply_overrides(data, pairs, label)
    swept = _swept_keys(scenario) if scenario.sweep else None
    if swept is not None and swept <= {key for key, _ in pairs}:
        data.pop("sweep")  # one run of the sweep, every swept key set (a report's repeat)
    return load_scenario(data, name=scenario.name, folder=scenario.folder, label=label)


def _swept_keys(scenario) -> set[str] | None:
    """The dotted keys a scenario's ``[sweep]`` sets; None if it is not a valid one (the
    sweep then stays, and its warning)."""
    from gpi_cosim.batch.axes import sweep_factors
    from gpi_cosim.errors import GpiCosimError

    try:
        factors, _ = sweep_factors(scenario)
    except GpiCosimError:
        return None
    return {key for keys, _ in factors for key in keys}


def scenario_warnings(scenario, command: str = "run") -> list[str]:
    """What a command should say of a valid scenario that may not do what is meant.

    Parameters
    ----------
    scenario : Scenario
        The loaded scenario.
    command : str
        The command that runs it; ``run`` (and ``export``) run one loop, not a ``[sweep]``.

    Returns
    -------
    list of str
        One line each: a ``[sweep]`` that ``command`` does not run; a run that stops
        before the reference's maneuver ends (``simulation.stop_time`` <
        ``reference.t_end``), so it is judged mid-maneuver; each parameter of the
        nominal model set apart from the plant's (a deliberate model mismatch, stated).
    """
    from gpi_cosim.config.reader import file_of

    lines = [f"{scenario.source}: {line}" for line in scenario.controller.model_mismatch]
    if scenario.sweep and command in ("run", "export"):
        lines.append(f"{scenario.source}: this scenario has a sweep; `gpi-cosim sweep "
                     f"{file_of(scenario.source)}` runs it (`{command}` uses the scenario "
                     "without it)")
    stop, end = scenario.simulation.stop_time, scenario.reference.t_end
    if stop < end:
        lines.append(f"{scenario.source}: simulation.stop_time ({stop:g} s) is before "
                     f"reference.t_end ({end:g} s): the run ends mid-maneuver and is judged "
                     f"there; set simulation.stop_time >= {end:g}")
    return lines


def warn(lines: list[str]) -> None:
    """Each line as ``gpi-cosim: warning: <line>`` on stderr."""
    for line in lines:
        print(f"gpi-cosim: warning: {line}", file=sys.stderr)


def metrics_table(metrics: dict, input_unit: str = "N·m", output_unit: str = "rad") -> str:
    """The metrics as aligned ``name  value unit`` lines, the input's in ``input_unit``,
    the error's in ``output_unit`` (rad, or m for a position)."""
    from gpi_cosim.sim.metrics import METRIC_KEYS, metric_unit

    rows = [("status", metrics["status"])]
    for key in METRIC_KEYS:
        unit = metric_unit(key, input_unit, output_unit)
        value = metrics.get(key)
        rows.append((key, "n/a" if value is None or math.isnan(value) else f"{value:.4g} {unit}"))
    if metrics.get("diverged_at") is not None:
        rows.append(("diverged_at", f"{metrics['diverged_at']:.6g} s"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


#: The files a run writes; ``response.png`` unless ``--no-plot``.
RUN_FILES = ("trace.csv", "metrics.json", "units.json", "response.png")


def _publish(staging: Path, out: Path) -> None:
    """Move finished files from ``staging`` into ``out``, so failures leave nothing; a
    run's file that this run did not write (an earlier run's figure, under ``--no-plot``)
    is removed, so that what is in ``out`` is one run's."""
    out.mkdir(parents=True, exist_ok=True)
    for name in RUN_FILES:
        if not (staging / name).exists():
            (out / name).unlink(missing_ok=True)
    for item in staging.iterdir():
        shutil.move(str(item), out / item.name)


@contextlib.contextmanager
def _loop_imported():
    """Yield :func:`~gpi_cosim.sim.loop.simulate`, imported with the collector off and
    then frozen (:func:`gc.freeze`) for the block.

    The objects of the modules the loop imports (pandas, FMPy) live as long as the
    process; collections during the import, and after it, would traverse them again and
    again (0.07 s of the paper's run). :func:`gc.unfreeze` when the block ends gives a
    caller's process (``main(argv)`` in a test) its collector back as it was.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        from gpi_cosim.sim.loop import simulate
    finally:
        gc.freeze()
        if enabled:
            gc.enable()
    try:
        yield simulate
    finally:
        gc.unfreeze()


def _of_the_scenario(simulate, scenario):
    """``simulate(scenario)``; an FMU's refusal during the run (a parameter it rejects,
    an equation that fails) names the scenario and its plant key, which the FMU's own
    message does not."""
    from gpi_cosim.errors import FmuError

    try:
        return simulate(scenario)
    except FmuError as error:
        spec = scenario.plant
        if error.fix is not None or not str(error.source).endswith(".fmu"):
            raise  # an error that says what to do, or not the FMU's own (a system's)
        key = "plant.fmu" if spec.fmu else "plant.system" if spec.system else "plant.model"
        raise error.within(scenario.source, key).copy_with(
            fix="check plant.parameters, or run `gpi-cosim check` on the scenario") from None


def run_command(args: argparse.Namespace) -> int:
    """Run one scenario and write trace.csv, metrics.json, units.json and, unless
    ``--no-plot``, response.png.

    Returns
    -------
    int
        0 if the run is ``ok`` (it tracks), 1 if it is ``lost`` or ``diverged``.
    """
    from gpi_cosim.cli.drawing import figure_drawer

    out, anchor = output_folder(args.out)
    scenario = scenario_with_overrides(args)
    with figure_drawer(scenario, enabled=not args.no_plot) as draw, \
            _loop_imported() as simulate:  # the figure process is forked before the loop
        from gpi_cosim.sim.loop import runs_user_code
        from gpi_cosim.sim.result import input_unit, loop_output_unit

        if runs_user_code(scenario):  # an FMU file or a user's model: a crash is one line
            from gpi_cosim.batch.child_calls import simulate_isolated as simulate
        result = _of_the_scenario(simulate, scenario)
        warn(scenario_warnings(scenario))  # after the run: an error stays one line
        try:
            with tempfile.TemporaryDirectory(prefix=".gpi-cosim-", dir=anchor) as tmp:
                staging = Path(tmp)
                figure = draw(result, staging / "response.png") if draw else None
                result.trace.to_csv(staging / "trace.csv", index=False)
                metrics = {k: None if isinstance(v, float) and math.isnan(v) else v
                           for k, v in result.metrics.items()}  # strict JSON has no NaN
                (staging / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
                result.write_units(staging)  # units.json: each column's and metric's unit
                if figure is not None:
                    figure()  # drawn meanwhile by the figure process, or here
                _publish(staging, out)
        except OSError as error:  # e.g. the disk filled up after the check
            raise GpiCosimError(f"--out {args.out}: cannot write the results "
                                f"({error.strerror or error}); free space or name another "
                                "folder") from None
    engine = "C" if result.engine == "native" else "Python"
    print(f"{scenario.name}: {len(result.trace)} rows, h = {scenario.controller.sample_period:g}"
          f" s, loop in {engine} -> {out}/")
    print(metrics_table(result.metrics, input_unit(result.scenario),
                        loop_output_unit(result.scenario)))
    if result.verdict is not None and result.verdict.reason:
        print(f"  {result.metrics['status']}: {result.verdict.reason}")
    return 0 if result.metrics["status"] == "ok" else 1
