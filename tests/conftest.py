"""Shared fixtures. The plant FMUs are built once per session into a temporary cache."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import fmpy
import pytest

#: The plain C hosts' sources.
HOSTS = Path(__file__).parent / "hosts"


@pytest.fixture(scope="session", autouse=True)
def fmu_cache(tmp_path_factory):
    """Point ``GPI_COSIM_CACHE`` at a fresh folder for the session; yield that folder.

    Autouse, so every ``fmu_path`` call in any test builds into (and reuses) this cache,
    never the user's ``~/.cache/gpi-cosim``. ``$GPI_COSIM_TEST_CACHE``, when set, names a
    folder kept across sessions instead (the cache is keyed by a hash of every source and
    locked while building, so sessions and checkouts may share it).
    """
    shared = os.environ.get("GPI_COSIM_TEST_CACHE")
    folder = Path(shared) if shared else tmp_path_factory.mktemp("gpi-cosim-cache")
    folder.mkdir(parents=True, exist_ok=True)
    old = os.environ.get("GPI_COSIM_CACHE")
    os.environ["GPI_COSIM_CACHE"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("GPI_COSIM_CACHE", None)
    else:
        os.environ["GPI_COSIM_CACHE"] = old


@pytest.fixture(scope="session")
def plant_fmus(fmu_cache):
    """``{(plant, fmi_version): path}`` of every built-in plant FMU, built once."""
    from gpi_cosim.fmi.build import fmu_path, plant_names

    return {(p, v): fmu_path(p, v) for p in plant_names() for v in (2, 3)}


@pytest.fixture(scope="session")
def extracted_fmus(plant_fmus, tmp_path_factory):
    """``{(plant, fmi_version): (model_description, unzip_dir)}``, extracted once."""
    from fmpy import extract, read_model_description

    root = tmp_path_factory.mktemp("extracted")
    out = {}
    for (plant, version), path in plant_fmus.items():
        unzip_dir = extract(str(path), unzipdir=str(root / f"{plant}_fmi{version}"))
        out[plant, version] = (read_model_description(unzip_dir), unzip_dir)
    return out


@pytest.fixture(scope="session")
def hosts(tmp_path_factory):
    """``{2: path, 3: path}``: the plain C hosts of ``tests/hosts/`` (FMI 2 and 3),
    compiled without libm, for tests that load FMUs as fmuCheck or Dymola do."""
    folder = tmp_path_factory.mktemp("hosts")
    headers = Path(fmpy.__file__).parent / "c-code"
    built = {}
    for version in (2, 3):
        out = folder / f"fmi{version}_host"
        subprocess.run([shutil.which("cc") or "gcc", "-std=c99", "-Wall", "-Werror",
                        f"-I{headers}", str(HOSTS / f"fmi{version}_host.c"), "-o", str(out),
                        "-ldl"], check=True, capture_output=True, text=True)
        assert "libm" not in subprocess.run(["ldd", str(out)], capture_output=True,
                                            text=True).stdout
        built[version] = out
    return built
