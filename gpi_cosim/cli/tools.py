"""``gpi-cosim report DIR`` and ``gpi-cosim fmus build``: the small commands.

Imports: folders, cli.help, report, fmi.build.
"""

from __future__ import annotations

import argparse

from gpi_cosim.cli.help import examples
from gpi_cosim.folders import output_folder

#: Where built FMUs go, as ``fmus build --help`` says.
CACHE_NOTE = ("The cache is $GPI_COSIM_CACHE (default ~/.cache/gpi-cosim): FMUs are built "
              "there on first use, in a folder named by a hash of their sources.")


def add_parsers(commands) -> None:
    """Add ``report`` and ``fmus build`` to the subcommands."""
    report = commands.add_parser("report", help="build DIR/report.html from a sweep", **examples(
        ("gpi-cosim report out/gains", "out/gains/report.html from that sweep's runs.parquet"),
        ("gpi-cosim report results/sweep_sampling_period",
         "the report of a sweep run without --out")))
    report.add_argument("dir", help="a sweep's result folder (holding runs.parquet)")
    report.set_defaults(handler=report_command)

    fmus = commands.add_parser("fmus", help="the built-in plant FMUs", **examples(
        ("gpi-cosim fmus build", "compile every plant into the cache ($GPI_COSIM_CACHE)"),
        ("gpi-cosim fmus build --out fmus_built", "compile them into fmus_built/")))
    fmus_commands = fmus.add_subparsers(dest="fmus_command", required=True)
    build = fmus_commands.add_parser("build", help="compile the plant FMUs from C", **examples(
        ("gpi-cosim fmus build", "compile every plant into the cache ($GPI_COSIM_CACHE)"),
        ("gpi-cosim fmus build SingleLinkManipulator --out fmus_built",
         "compile one plant into fmus_built/"),
        ("gpi-cosim fmus build my_plants/SpringMass --out fmus_built",
         "compile a plant folder of your own (model.toml + model.c) into fmus_built/"),
        note=CACHE_NOTE))
    build.add_argument("plants", nargs="*", metavar="PLANT",
                       help="the plants to build (default: all; `gpi-cosim list plants`), "
                       "or plant folders of your own (holding model.toml and model.c)")
    build.add_argument("--out", help="folder for the .fmu files (default: the cache; the "
                       "current folder for a plant folder)")
    build.set_defaults(handler=fmus_build_command)


def report_command(args: argparse.Namespace) -> int:
    """Build DIR/report.html from a sweep's result store; print it and what it covers.

    The line says ``INCOMPLETE sweep``, how many runs are missing and the command that
    finishes the sweep, when the store holds fewer runs than the sweep plans.
    """
    from gpi_cosim.report import build_report, load_store
    store = load_store(args.dir)
    print(f"{build_report(store)}: {store.progress.summary()}")
    return 0


def fmus_build_command(args: argparse.Namespace) -> int:
    """Build the built-in plant FMUs into a folder (the cache by default); each plant is
    one line on stderr, each FMU file one line on stdout."""
    from pathlib import Path

    from gpi_cosim.errors import BuildError
    from gpi_cosim.fmi.build import build_fmus, build_plant

    out = output_folder(args.out)[0] if args.out is not None else None
    folders = [name for name in args.plants if (Path(name) / "model.toml").is_file()]
    names = [name for name in args.plants if name not in folders]
    for name in names:  # a path, not a plant's name: say what is wrong with it
        if Path(name).is_dir():
            raise BuildError("the folder holds no model.toml", source=name, fix="name a plant "
                             "folder (model.toml and model.c), or a built-in plant (`gpi-cosim "
                             "list plants`)")
        if "/" in name or Path(name).exists():
            raise BuildError("no such plant folder", source=name, fix="check the path, or "
                             "name a built-in plant (`gpi-cosim list plants`)")
    for folder in folders:  # a plant folder of one's own: model.toml + model.c
        for path in build_plant(Path(folder), out or Path(".")):
            print(path)
    if names or not folders:
        for path in build_fmus(out, names or None):
            print(path)
    return 0
