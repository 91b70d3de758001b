"""Our plant FMUs load and run in a plain C host, as in fmuCheck, Dymola or OMSimulator.

A host compiled here links neither libm nor Python, so a binary that uses libm without
declaring it fails to load (``undefined symbol: ceil``). Every built FMU, FMI 2 and 3,
is run by it and must give fmpy's trace; every binary must resolve all its symbols from
the libraries it declares.
"""

from __future__ import annotations

import os
import re
import subprocess
import zipfile
from pathlib import Path

import fmpy
import pytest

from gpi_cosim.fmi.build import fmu_path, load_plant, plant_names, source_root
from gpi_cosim.fmi.plant import Plant

HOSTS = Path(__file__).parent / "hosts"
CASES = [(plant, version) for plant in plant_names() for version in (2, 3)]


def _binary(plant: str, version: int, folder: Path) -> tuple[Path, Path, object]:
    """``(shared library, unzip folder, model description)`` of a built FMU."""
    fmu = fmu_path(plant, version)
    unzip = folder / f"{plant}_{version}"
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(unzip)
    description = fmpy.read_model_description(str(fmu))
    library = next((unzip / "binaries").rglob(f"{plant}.so"))
    return library, unzip, description


@pytest.mark.parametrize(("plant", "version"), CASES)
def test_a_plain_c_host_runs_the_fmu_as_fmpy_does(plant, version, hosts, tmp_path):
    library, unzip, description = _binary(plant, version, tmp_path)
    declaration = load_plant(source_root() / plant)
    state = declaration.variables[declaration.state_vrs[0]]
    start = declaration.variables[declaration.state_start_vrs[0]]
    token = description.guid
    resources = (unzip / "resources").as_uri() if version == 2 else \
        str(unzip / "resources") + os.sep
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    run = subprocess.run([str(hosts[version]), str(library), token, resources,
                          str(start.value_reference), "0.7", str(state.value_reference),
                          "1000", "0.001"], capture_output=True, text=True, env=env,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.split()
    assert lines[-1] == "ok"
    hosted = [float(v) for v in lines[:-1]]
    plant_fmu = Plant(fmu_path(plant, version), interface="cs")
    try:
        plant_fmu.start({start.name: 0.7}, 0.0, 1.0)
        read, out = plant_fmu.reader([state.name])
        step, expected = plant_fmu.stepper(), []
        for k in range(1000):
            assert step(k * 1e-3, 1e-3) == 0
            if (k + 1) % 100 == 0:
                assert read() == 0
                expected.append(out[0])
    finally:
        plant_fmu.close()
    assert len(hosted) == 10 and hosted == pytest.approx(expected, rel=1e-14, abs=1e-14)
    assert hosted[-1] != hosted[0]  # it moved


def _exported(library: Path) -> set[str]:
    text = subprocess.run(["nm", "-D", "--defined-only", str(library)], capture_output=True,
                          text=True, check=True).stdout
    return {line.split()[-1].split("@")[0] for line in text.splitlines() if line.strip()}


@pytest.mark.parametrize(("plant", "version"), CASES)
def test_every_symbol_the_binary_needs_comes_from_libc_or_libm_it_declares(plant, version,
                                                                          tmp_path):
    library, _, _ = _binary(plant, version, tmp_path)
    ldd = subprocess.run(["ldd", "-r", str(library)], capture_output=True, text=True)
    assert "undefined symbol" not in ldd.stdout + ldd.stderr
    linked = dict(re.findall(r"^\s*(lib[mc])\.so\.\d+ => (\S+)", ldd.stdout, re.M))
    assert set(linked) == {"libc", "libm"}
    provided = _exported(Path(linked["libc"])) | _exported(Path(linked["libm"]))
    text = subprocess.run(["nm", "-D", "--undefined-only", str(library)], capture_output=True,
                          text=True, check=True).stdout
    needed = {line.split()[-1].split("@")[0] for line in text.splitlines()
              if line.strip() and not line.split()[0] == "w"}
    assert needed and needed <= provided, needed - provided
    assert "sin" in needed or "ceil" in needed  # it does use libm
