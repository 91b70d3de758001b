"""A sweep store's ``manifest.json``: what its results depend on
(:func:`build_manifest`), and the refusal of a store of another sweep
(:func:`refuse_another`), which names the first key of the scenario that differs.

A store is resumed by a sweep whose runs give its results: the same scenario but for its
descriptive keys (:data:`~gpi_cosim.config.schema.DESCRIPTIVE_KEYS`: ``description``),
and the same FMU builds (:func:`results_sha256`).

Imports: errors, version, batch.units, config.schema and config.overrides (on use).
"""

from __future__ import annotations

import hashlib
import json
import platform
from importlib import metadata
from pathlib import Path

from gpi_cosim.batch.units import column_units
from gpi_cosim.errors import FmuError, ScenarioError
from gpi_cosim.version import __version__

#: Packages whose versions the manifest records.
PACKAGES = ("gpi-cosim", "fmpy", "numpy", "scipy", "pandas", "pyarrow", "dask", "distributed")
#: The store's format version.
FORMAT = 1


def file_sha256(path: Path) -> str:
    """The sha256 of a file's bytes, in hex.

    Raises
    ------
    FmuError
        If the file is missing or unreadable.
    """
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    except OSError as error:
        raise FmuError(f"cannot be read ({error.strerror or error})", source=path,
                       fix="check plant.fmu (relative to the scenario file)") from None
    return digest.hexdigest()


def scenario_sha256(data: dict) -> str:
    """The sha256 of a scenario's raw data (its ``[sweep]`` table included)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def results_sha256(data: dict) -> str:
    """The sha256 of what a sweep's results depend on in a scenario's raw data: the data
    without its descriptive keys (:data:`~gpi_cosim.config.schema.DESCRIPTIVE_KEYS`),
    hashed as :func:`scenario_sha256` hashes it. Two scenarios of the same runs, told
    apart only by their ``description``, have the same."""
    return scenario_sha256(_without_descriptive_keys(data))


def _without_descriptive_keys(data):
    from gpi_cosim.config.schema import DESCRIPTIVE_KEYS

    if not isinstance(data, dict):
        return data
    return {key: value for key, value in data.items() if key not in DESCRIPTIVE_KEYS}


def _same_results(old: dict, manifest: dict) -> bool:
    """Whether the store's manifest ``old`` is of a scenario whose runs give the results
    of ``manifest``'s: their ``scenario_data`` hash alike without the descriptive keys
    (the same scenario, for a store whose manifest holds no ``scenario_data``)."""
    if isinstance(old.get("scenario_data"), dict):
        return results_sha256(old["scenario_data"]) == \
            results_sha256(manifest["scenario_data"])
    return old.get("scenario_sha256") == manifest["scenario_sha256"]


def package_versions() -> dict[str, str]:
    """Versions of python and of the packages a sweep's results depend on."""
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        if name == "gpi-cosim":  # the code that runs, not an installed copy's metadata
            versions[name] = __version__
            continue
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def build_manifest(plan, fmus: list[Path]) -> dict:
    """The manifest of a sweep plan whose runs use the FMU files ``fmus``."""
    scenario = plan.scenario
    return {
        "format": FORMAT,
        "gpi_cosim_version": __version__,
        "scenario": scenario.name,
        "scenario_file": str(Path(scenario.source).resolve())
        if Path(scenario.source).is_file() else scenario.source,
        "scenario_sha256": scenario_sha256(scenario.data),
        "scenario_data": json.loads(json.dumps(scenario.data, default=str)),  # what differs
        "fmu_sha256": {path.name: file_sha256(path) for path in fmus},
        "fmu_paths": [str(path) for path in fmus],
        "packages": package_versions(),
        "runs": plan.count,  # the plan's count, which the report's banner plans
        "shape": plan.shape,
        "keys": list(plan.keys),
        "column_types": dict(plan.column_types),
        "units": column_units(scenario, plan.keys),
        "model_mismatch": list(scenario.controller.model_mismatch),
    }


def refuse_another(old: dict, manifest: dict, out: Path, fix: str) -> None:
    """ScenarioError if the store's manifest ``old`` is of another scenario (but for its
    descriptive keys: :func:`results_sha256`) or FMU build."""
    if not _same_results(old, manifest):
        raise ScenarioError("holds the sweep of a different scenario "
                            f"({old.get('scenario_file', '?')}{_changed(old, manifest)})",
                            source=out, fix=fix)
    if old.get("fmu_sha256") != manifest["fmu_sha256"]:
        was, now = old.get("fmu_sha256", {}), manifest["fmu_sha256"]
        names = sorted(n for n in {**was, **now} if was.get(n) != now.get(n))
        raise ScenarioError(f"was swept with a different build of {', '.join(names)}",
                            source=out, fix=fix)


def _changed(old: dict, manifest: dict) -> str:
    """``; its KEY was A, now B`` of two manifests' scenarios ("" for an older store)."""
    from gpi_cosim.config.overrides import first_difference

    found = first_difference(_without_descriptive_keys(old.get("scenario_data")),
                             _without_descriptive_keys(manifest["scenario_data"])) \
        if "scenario_data" in old else None
    was, now = ("unset" if v is None else repr(v) for v in (found or (None, None, None))[1:])
    return f"; its {found[0]} was {was}, now {now}" if found else ""
