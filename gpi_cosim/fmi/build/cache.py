"""Build the built-in plant FMUs from their C sources, and cache them.

Each plant is one folder ``fmus/<Plant>/`` holding ``model.toml`` (every variable declared
once, plus model-level facts; read by :mod:`gpi_cosim.fmi.build.spec`) and ``model.c`` (the
equations only). :mod:`gpi_cosim.fmi.build.codegen` turns ``model.toml`` into the C tables
and the model descriptions; together with the shared FMI layer in ``fmus/common/`` they form
source-code FMUs, which this module compiles with fmpy (CMake).

This module owns the locations (:func:`source_root`, :func:`cache_root`,
:func:`plant_names`), the source hash, the inter-process lock and the build itself.
Built FMUs are cached under ``$GPI_COSIM_CACHE`` (default ``~/.cache/gpi-cosim``) in a folder
named after a content hash of every input, so editing any source rebuilds on next use, and
parallel processes never see a half-built FMU (each builds in a temporary folder that is
renamed into place atomically). Every build says on stderr what it builds and where (one
line per plant, :func:`say`); a compiler's log is kept only when its build fails (in
``<cache>/fmus/logs/``, or in the ``out_dir`` of :func:`build_plant`) or warns (beside
the FMU, said on stderr).

Imports: errors, fmi.build.spec, fmi.build.codegen, and fmpy.

Examples
--------
>>> from gpi_cosim.fmi.build import fmu_path, plant_names
>>> plant_names()  # doctest: +NORMALIZE_WHITESPACE
['DCMotorElectrics', 'DCMotorLink', 'FlexibleJointManipulator', 'InertiaWheelPendulum',
 'SingleLinkManipulator']
>>> fmu_path("SingleLinkManipulator", fmi_version=3).name
'SingleLinkManipulator_fmi3.fmu'
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from gpi_cosim.errors import BuildError
from gpi_cosim.fmi.build.codegen import (
    generate_build_description,
    generate_c_header,
    generate_c_tables,
    generate_model_description,
)
from gpi_cosim.fmi.build.spec import FMI_VERSIONS, LoopRoles, PlantDeclaration, load_plant

__all__ = ["plant_names", "fmu_path", "build_plant", "build_fmus", "source_root", "cache_root",
           "loop_roles"]


# ----------------------------------------------------------------------------------------
# Locations


@functools.cache
def source_root() -> Path:
    """Folder holding ``common/`` and one folder per built-in plant (found once).

    Returns
    -------
    pathlib.Path
        The folder of the package ``gpi_cosim.fmu_sources`` when installed (pyproject maps
        ``fmus/`` to it), else ``<checkout>/fmus``.
    """
    import importlib.util

    try:  # installed: fmus/ is the (namespace) package gpi_cosim.fmu_sources
        spec = importlib.util.find_spec("gpi_cosim.fmu_sources")
    except (ImportError, ValueError):
        spec = None
    for location in (spec.submodule_search_locations or []) if spec else []:
        if (Path(location) / "common").is_dir():
            return Path(location)
    return Path(__file__).resolve().parents[3] / "fmus"


def cache_root() -> Path:
    """Cache folder for built FMUs: ``$GPI_COSIM_CACHE`` or ``~/.cache/gpi-cosim``."""
    env = os.environ.get("GPI_COSIM_CACHE")
    root = Path(env).expanduser() if env else Path.home() / ".cache" / "gpi-cosim"
    if root.exists() and not root.is_dir():
        raise BuildError("the FMU cache is a file", source=root,
                         fix="point GPI_COSIM_CACHE at a folder")
    return root


def writable(folder: Path) -> Path:
    """``folder``, a folder of the cache that a build is about to write in, made if needed.

    Raises
    ------
    BuildError
        One line naming the folder and the fix, if it cannot be made or written in (a
        read-only ``$GPI_COSIM_CACHE``: what is built there already is still read).
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.rmdir(tempfile.mkdtemp(prefix=".gpi-cosim-probe-", dir=folder))
    except OSError as error:
        raise BuildError(f"the cache cannot be written ({error.strerror or error})",
                         source=folder, fix="point GPI_COSIM_CACHE at a writable folder, or "
                         "make this one writable") from None
    return folder


def plant_names() -> list[str]:
    """Names of the built-in plants (folders of ``fmus/`` with a ``model.toml``), sorted."""
    return sorted(p.name for p in source_root().iterdir() if _is_plant(p))


def _is_plant(folder: Path) -> bool:
    """Whether a folder of ``fmus/`` is a built-in plant's (:func:`plant_names`)."""
    return folder.name != "common" and (folder / "model.toml").is_file()


# ----------------------------------------------------------------------------------------
# Building


def _common_dir() -> Path:
    return source_root() / "common"


def _input_files(plant_dir: Path) -> list[Path]:
    files = [p for p in sorted(Path(plant_dir).iterdir()) if p.suffix in (".toml", ".c", ".h")]
    files += [p for p in sorted(_common_dir().iterdir()) if p.suffix in (".c", ".h")]
    package = Path(__file__).resolve().parents[1]  # gpi_cosim/fmi: the generator and units
    return files + sorted((package / "build").glob("*.py")) + [package / "units.py"]


def source_hash(plant_dir: Path) -> str:
    """Hash of everything a plant's FMUs are built from (sources, generator, fmpy, platform)."""
    import fmpy

    h = hashlib.sha256()
    h.update(f"{fmpy.__version__}|{fmpy.platform_tuple}|{sys.platform}".encode())
    for path in _input_files(plant_dir):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def c_compiler() -> str | None:
    """The C compiler on the PATH (``cc``, ``gcc`` or ``clang``), or None."""
    return next(filter(None, map(shutil.which, ("cc", "gcc", "clang"))), None)


def _find_compiler() -> None:
    if c_compiler() is None:
        raise BuildError("no C compiler found on PATH: install gcc (Debian/Ubuntu: apt-get "
                         "install build-essential) and retry")
    if not shutil.which("cmake"):
        raise BuildError("cmake not found on PATH: pip install cmake (or apt-get install "
                         "cmake) and retry")


def _stage_sources(plant: PlantDeclaration, fmi_version: int, unzip_dir: Path) -> None:
    sources = unzip_dir / "sources"
    sources.mkdir(parents=True)
    (unzip_dir / "modelDescription.xml").write_text(
        generate_model_description(plant, fmi_version), encoding="utf-8")
    (sources / "model_gen.h").write_text(generate_c_header(plant), encoding="utf-8")
    (sources / "model_gen.c").write_text(generate_c_tables(plant), encoding="utf-8")
    for name in ("fmi_core.h", "fmi_core.c", f"fmi{fmi_version}.c"):
        shutil.copyfile(_common_dir() / name, sources / name)
    for path in plant.directory.iterdir():
        if path.suffix in (".c", ".h"):
            shutil.copyfile(path, sources / path.name)
    if fmi_version == 3:
        (sources / "buildDescription.xml").write_text(
            generate_build_description(plant), encoding="utf-8")


#: How a plant's binary is built, in a process of its own: fmpy's CMake build, with the C
#: math library linked at the end of the link line (``CMAKE_C_STANDARD_LIBRARIES``), so
#: that the shared library declares it and loads in any host, not only in a Python that
#: has libm loaded already (MSVC has no separate libm), and without fused multiply-adds
#: (``-ffp-contract=off``), so that C rounds as the same formulas in Python do (an
#: exported controller equals its Python twin to round-off).
_BUILD_SCRIPT = (
    "import sys\n"
    "import fmpy\n"
    "from fmpy.build import build_platform_binary\n"
    "options = {} if fmpy.system == 'windows' else {'CMAKE_C_STANDARD_LIBRARIES': '-lm',\n"
    "                                               'CMAKE_C_FLAGS': '-ffp-contract=off'}\n"
    "build_platform_binary(sys.argv[1], build_dir=sys.argv[2], all_warnings=True,\n"
    "                      cmake_options=options)\n"
)


def say(text: str) -> None:
    """One progress line on stderr, ``gpi-cosim: <text>`` (stdout is for results)."""
    print(f"gpi-cosim: {text}", file=sys.stderr, flush=True)


def _versions(plant: PlantDeclaration) -> str:
    return " and ".join(f"FMI {v}" for v in plant.fmi_versions)


def _log_summary(log_path: Path, max_lines: int = 8) -> str:
    """The compiler's error lines (else the last lines) of a build log, on one line."""
    text = log_path.read_text(encoding="utf-8", errors="replace")
    before = text.split("Traceback (most recent call last)")[0]  # drop fmpy's traceback
    lines = [line.strip() for line in (before if before.strip() else text).splitlines()
             if line.strip()]
    errors = [line for line in lines if "error" in line.lower() and "gmake" not in line
              and "make[" not in line]
    return " | ".join((errors or lines)[-max_lines:])


def _start_build(plant: PlantDeclaration, version: int, tmp: str, out_dir: Path):
    """Stage the sources of one FMI version and start compiling them in a child process.

    Returns
    -------
    tuple
        ``(version, unzip_dir, log_path, log, process)``; the caller closes ``log``.
    """
    unzip_dir = Path(tmp, f"fmi{version}", "fmu").resolve()
    build_dir = Path(tmp, f"fmi{version}", "build").resolve()
    build_dir.mkdir(parents=True)
    _stage_sources(plant, version, unzip_dir)
    log_path = Path(tmp, f"fmi{version}", "build.log")
    log = open(log_path, "w", encoding="utf-8")
    proc = subprocess.Popen(
        [sys.executable, "-c", _BUILD_SCRIPT, str(unzip_dir), str(build_dir)],
        stdout=log, stderr=subprocess.STDOUT, cwd=tmp,
    )
    return version, unzip_dir, log_path, log, proc


def _finish_builds(plant: PlantDeclaration, jobs: list, out_dir: Path) -> list[Path]:
    """Wait for the builds of ``jobs`` and zip each into ``out_dir`` atomically."""
    from fmpy.util import create_zip_archive

    results: list[Path] = []
    try:
        for version, unzip_dir, log_path, log, proc in jobs:
            code = proc.wait()
            log.close()
            kept = out_dir / f"{plant.name}_fmi{version}.log"
            if code != 0:  # keep the log the message points to, beside the FMUs
                shutil.copyfile(log_path, kept)
                raise BuildError(f"building {plant.name} (FMI {version}) failed: "
                                 f"{_log_summary(log_path)}", fix=f"full log: {kept}",
                                 log=kept)
            if "warning" in log_path.read_text(encoding="utf-8", errors="replace").lower():
                shutil.copyfile(log_path, kept)
                say(f"warning: {plant.name} (FMI {version}) compiled with warnings; "
                    f"log: {kept}")
            fmu = out_dir / f"{plant.name}_fmi{version}.fmu"
            partial = out_dir / f".{fmu.name}.{os.getpid()}.partial"
            create_zip_archive(partial, unzip_dir)
            os.replace(partial, fmu)
            results.append(fmu)
    finally:  # after a failure, stop the other builds before their folder goes
        for _, _, _, log, proc in jobs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            log.close()
    return results


def build_plant(plant_dir: Path, out_dir: Path) -> list[Path]:
    """Build every FMU a plant folder declares into ``out_dir``.

    Parameters
    ----------
    plant_dir : pathlib.Path
        Folder with ``model.toml`` and ``model.c``; it may live outside ``fmus/``
        (the shared FMI layer always comes from ``fmus/common/``).
    out_dir : pathlib.Path
        Destination; created if missing. Only a build that fails or warns leaves its log
        there, ``<Plant>_fmi<N>.log``.

    Returns
    -------
    list of pathlib.Path
        ``out_dir/<Plant>_fmi2.fmu`` and/or ``out_dir/<Plant>_fmi3.fmu``, as declared.

    Raises
    ------
    BuildError
        If model.toml is invalid, no C compiler or cmake is found, or compilation fails
        (the message holds the last compiler lines and the log path).
    """
    plant = load_plant(Path(plant_dir))
    _find_compiler()
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"gpi-cosim-{plant.name}-") as tmp:
        jobs = [_start_build(plant, version, tmp, out_dir) for version in plant.fmi_versions]
        return _finish_builds(plant, jobs, out_dir)


@contextlib.contextmanager
def _lock(path: Path):
    """Exclusive inter-process lock (POSIX flock; no-op where unavailable)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(path, "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _plant_dir(plant: str) -> Path:
    names = plant_names()
    if plant not in names:
        raise BuildError(f"unknown plant {plant!r}; available plants: {', '.join(names)}")
    return source_root() / plant


def _cached_plant(plant: str) -> Path:
    """Folder of the cached, fully built FMUs of a built-in plant, building it if needed."""
    plant_dir = _plant_dir(plant)
    base = cache_root() / "fmus"
    final = base / f"{plant}-{source_hash(plant_dir)}"
    if final.is_dir():
        return final
    writable(base)
    with _lock(base / f".{final.name}.lock"):
        if final.is_dir():  # another process finished while we waited
            return final
        declaration = load_plant(plant_dir)
        say(f"building {plant} ({_versions(declaration)}) from C into the cache {final} "
            "(first use of these sources; the cache is $GPI_COSIM_CACHE, default "
            "~/.cache/gpi-cosim)")
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}-", dir=base))
        try:
            try:
                build_plant(plant_dir, tmp)
            except BuildError as error:  # keep the logs the message points to
                logs = base / "logs"
                logs.mkdir(exist_ok=True)
                for log in tmp.glob("*.log"):
                    shutil.copy2(log, logs / log.name)
                if error.log is None or Path(error.log).parent != tmp:
                    raise
                moved = logs / Path(error.log).name
                raise error.copy_with(fix=f"full log: {moved}", log=moved) from None
            tmp.chmod(0o755)  # mkdtemp makes it private
            try:
                os.rename(tmp, final)
            except OSError:
                if not final.is_dir():
                    raise
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    return final


def fmu_path(plant: str, fmi_version: int = 2) -> Path:
    """Path of the built FMU of a built-in plant, building and caching it on first use.

    Parameters
    ----------
    plant : str
        A name from :func:`plant_names`, e.g. ``"SingleLinkManipulator"``.
    fmi_version : int
        2 or 3.

    Returns
    -------
    pathlib.Path
        ``<cache>/fmus/<plant>-<hash>/<plant>_fmi<version>.fmu``; it offers both
        Co-Simulation and Model Exchange unless model.toml says otherwise.

    Raises
    ------
    BuildError
        Unknown plant or FMI version, or the build failed.
    """
    if fmi_version not in FMI_VERSIONS:
        raise BuildError(f"FMI version {fmi_version!r} is not supported; use "
                         f"{' or '.join(map(str, FMI_VERSIONS))}")
    path = _cached_plant(plant) / f"{plant}_fmi{fmi_version}.fmu"
    if not path.is_file():
        raise BuildError(f"plant {plant!r} does not declare FMI {fmi_version} "
                         f"(model.fmi_versions in {source_root() / plant / 'model.toml'})")
    return path


def build_fmus(out_dir: Path | None = None, plants: list[str] | None = None) -> list[Path]:
    """Build the built-in plants' FMUs.

    Parameters
    ----------
    out_dir : pathlib.Path, optional
        Where to write ``<Plant>_fmi<N>.fmu``; by default the cache used by :func:`fmu_path`.
    plants : list of str, optional
        Plant names; all of :func:`plant_names` by default.

    Returns
    -------
    list of pathlib.Path
        The FMU files.

    Raises
    ------
    BuildError
        Unknown plant or failed build.
    """
    names = plant_names() if plants is None else list(plants)
    paths: list[Path] = []
    if out_dir is None:
        say(f"FMU cache: {cache_root() / 'fmus'} ($GPI_COSIM_CACHE, default ~/.cache/gpi-cosim)")
    for name in names:
        plant_dir = _plant_dir(name)
        if out_dir is None:
            cached = (cache_root() / "fmus" / f"{name}-{source_hash(plant_dir)}").is_dir()
            folder = _cached_plant(name)
            if cached:
                say(f"{name}: up to date in {folder}")
            paths += sorted(folder.glob(f"{name}_fmi*.fmu"))
        else:
            say(f"building {name} ({_versions(load_plant(plant_dir))}) from C into "
                f"{Path(out_dir).resolve()}")
            paths += build_plant(plant_dir, Path(out_dir))
    return paths


def _declaration(folder: Path) -> PlantDeclaration:
    """:func:`load_plant` of ``folder``, read again only when its model.toml changes (a
    tune validates its plant's roles for every design)."""
    stat = (folder / "model.toml").stat()
    return _read_declaration(folder, stat.st_mtime_ns, stat.st_size, stat.st_ino)


@functools.lru_cache(maxsize=64)
def _read_declaration(folder: Path, *version) -> PlantDeclaration:
    return load_plant(folder)


def loop_roles(plant: str) -> LoopRoles:
    """The ``[loop]`` table of a built-in plant: which variable plays which part.

    Parameters
    ----------
    plant : str
        A name from :func:`plant_names`, e.g. ``"SingleLinkManipulator"``.

    Returns
    -------
    LoopRoles
        Input, output, velocity, disturbance, recorded outputs and nominal model.

    Raises
    ------
    KeyError
        If ``plant`` is not a built-in plant.
    BuildError
        If its model.toml is invalid or has no ``[loop]`` table (a component such as
        ``DCMotorElectrics``).

    Examples
    --------
    >>> loop_roles("SingleLinkManipulator").nominal_model
    'single_link'
    """
    if not isinstance(plant, str) or plant in ("", ".", "..") or Path(plant).name != plant \
            or not _is_plant(folder := source_root() / plant):
        raise KeyError(plant)  # not one of plant_names()
    declaration = _declaration(folder)
    if declaration.loop is None:
        raise BuildError(f"{plant} has no "
                         "[loop] table, so it is a component of a system, not a plant of the "
                         "loop by itself (a loop plant's [loop] names its input, output and "
                         "nominal_model)", source=declaration.directory / "model.toml",
                         key="loop")
    return declaration.loop
