"""Shared fixtures and the suite's parallel setup.

The suite runs in parallel: ``addopts`` in pyproject.toml holds ``-n auto --dist loadfile``
(pytest-xdist, one worker per CPU, each test file on one worker so that its module
fixtures are set up once). To debug in one process, run ``python -m pytest -n 0 ...`` (or
``-p no:xdist``, which also drops the ``-n`` option: then give ``-o addopts=""``).

The plant FMUs are built once per test run into a cache folder that every worker shares:
``<pytest's base temp>/gpi-cosim-cache`` (the workers' temp folders share that parent), or
``$GPI_COSIM_TEST_CACHE`` when set, a folder kept across runs. The cache is keyed by a hash
of every source and locked while building (:mod:`gpi_cosim.fmi.build.cache`, and
:func:`third_party_fmus.built` for the FMUs of ``tests/fmus/``), so the first worker that
needs an FMU builds it and the others wait for it and reuse it.

The headless Chromium test needs Debian's chromium; when it is missing and the test is
collected, :mod:`browser` starts installing it in the background at collection, so the
install overlaps the other tests instead of adding to the wall time.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import fmpy
import pytest

#: The plain C hosts' sources.
HOSTS = Path(__file__).parent / "hosts"


def pytest_collection_finish(session):
    """Start installing Chromium in the background if a collected test needs it."""
    if not session.config.option.collectonly and any(
            item.get_closest_marker("chromium") for item in session.items):
        import browser

        browser.start_install()


def shared_folder(tmp_path_factory, name: str) -> Path:
    """``name`` under the temp folder that every worker of this run shares (under xdist,
    the parent of the workers' own base temps; else pytest's base temp)."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent
    folder = base / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@pytest.fixture(scope="session", autouse=True)
def fmu_cache(tmp_path_factory):
    """Point ``GPI_COSIM_CACHE`` at a folder for the run; yield that folder.

    Autouse, so every ``fmu_path`` call in any test builds into (and reuses) this cache,
    never the user's ``~/.cache/gpi-cosim``. The folder is fresh for each run and shared
    by its workers; ``$GPI_COSIM_TEST_CACHE``, when set, names a folder kept across runs
    instead (the cache is keyed by a hash of every source and locked while building, so
    workers, sessions and checkouts may share it).
    """
    shared = os.environ.get("GPI_COSIM_TEST_CACHE")
    if shared:
        folder = Path(shared)
        folder.mkdir(parents=True, exist_ok=True)
    else:
        folder = shared_folder(tmp_path_factory, "gpi-cosim-cache")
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
