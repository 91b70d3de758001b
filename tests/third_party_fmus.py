"""Test FMUs in unfamiliar shapes, built once per FMU cache from tests/fmus/<Name>/.

Each folder is a plant in the format of ``fmus/<Plant>/`` (model.toml + model.c), built
with :func:`gpi_cosim.fmi.build.build_plant`:

================== ================================================================
DegreePendulum     angle ``phi_deg`` in deg, velocity ``phi_dot_deg`` in deg/s, torque
                   ``M_in``; FMI 2 and 3, CS and ME
Fmi3OnlyArm        FMI 3.0 only; ``angle`` [rad], ``speed`` [rpm], ``u_motor``
MeOnlyLink         Model Exchange only (FMI 2); ``q``, ``qd``, ``tau_motor``
NoResetLink        Co-Simulation without reset (fmiXReset returns fmiError); FMI 2 and 3
LinearDrive        ``J y'' = -c y' + k u`` and a belt carriage ``carriage_position`` [m]
PreflightSegfault  raises SIGSEGV in its equations once t > ``crash_time``
MillivoltMotor     the DCMotorLink plant with its voltage ``U_mV`` in mV; FMI 2, CS
FeedthroughGain    ``y = k u``, direct feedthrough, for algebraic loops; FMI 2, CS
ConstantSource     a 12 V stimulus ``y = level``, no input; FMI 2 and 3, CS and ME
SpringMass         Dymola-style ``m s'' = F − k s − d s'``: the position ``mass.s`` [m]
                   and velocity ``mass.v`` are local states, no output; input ``F`` [N];
                   directional derivatives; FMI 2 and 3, CS and ME
BoundedLink        a link whose derivatives return an error for |theta| > theta_max
MillimetreSlider   ``m x'' = -d x' + F``: ``position_mm`` [mm], ``speed_mm`` [mm/s], force
                   ``push`` [N]; FMI 2, CS and ME
================== ================================================================

Folders under tests/fmus/ that other test modules own (the sweep's crash and hang FMUs)
are built too, so that the preflight tests can check them.
"""

from __future__ import annotations

import fcntl
import io
import os
import struct
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from gpi_cosim.fmi.build import build_plant, cache_root
from gpi_cosim.fmi.build.cache import source_hash

FOLDER = Path(__file__).resolve().parent / "fmus"
OURS = ("DegreePendulum", "Fmi3OnlyArm", "MeOnlyLink", "NoResetLink", "LinearDrive",
        "PreflightSegfault", "MillivoltMotor", "FeedthroughGain", "ConstantSource",
        "SpringMass", "BoundedLink", "MillimetreSlider")


def folder_names() -> list[str]:
    """Every plant folder under tests/fmus/, sorted."""
    return sorted(p.name for p in FOLDER.iterdir() if (p / "model.toml").is_file())


def built(name: str) -> dict[int, Path]:
    """``{fmi_version: fmu}`` of ``tests/fmus/<name>/``, built once per FMU cache.

    The FMUs go to ``<cache>/test-fmus/<name>-<source hash>/`` (the cache of
    :func:`gpi_cosim.fmi.build.cache_root`, which the ``fmu_cache`` fixture shares between
    the workers of a run), under a lock: the first process builds, the others wait and
    reuse the folder. Tests read these FMUs and never write beside them.
    """
    plant_dir = FOLDER / name
    base = cache_root() / "test-fmus"
    final = base / f"{name}-{source_hash(plant_dir)}"
    if not final.is_dir():
        base.mkdir(parents=True, exist_ok=True)
        with open(base / f".{final.name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not final.is_dir():  # else another process built it while we waited
                tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}-", dir=base))
                build_plant(plant_dir, tmp)
                tmp.chmod(0o755)
                os.rename(tmp, final)
    return {int(p.stem.rsplit("_fmi", 1)[1]): p for p in sorted(final.glob("*.fmu"))}


def build_all() -> dict[str, dict[int, Path]]:
    """``{name: {fmi_version: fmu}}`` of every folder, built in parallel (see :func:`built`)."""
    names = folder_names()
    with ThreadPoolExecutor(max_workers=len(names)) as pool:
        return dict(zip(names, pool.map(built, names), strict=True))


@pytest.fixture(scope="session")
def test_fmus(fmu_cache) -> dict[str, dict[int, Path]]:
    """``{name: {fmi_version: path}}`` of the FMUs of tests/fmus/, built once."""
    return build_all()


def rewrite_zip(source: Path, target: Path, rename=None, drop=(), replace=None) -> Path:
    """Copy an FMU zip, renaming, dropping or rewriting members.

    Parameters
    ----------
    rename : callable, optional
        ``rename(name) -> new name`` for every member.
    drop : tuple of str
        Prefixes of members to leave out.
    replace : dict of str to bytes, optional
        New content of members, by name.
    """
    replace = replace or {}
    buffer = io.BytesIO()
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(buffer, "w") as new:
        for item in old.infolist():
            if any(item.filename.startswith(prefix) for prefix in drop):
                continue
            data = replace.get(item.filename, old.read(item.filename))
            name = rename(item.filename) if rename else item.filename
            new.writestr(name, data)
    target.write_bytes(buffer.getvalue())
    return target


def mark_compressed(archive: Path, member: str, method: int = 9) -> Path:
    """Say in ``archive``'s headers that ``member`` is compressed with ``method`` (9:
    Deflate64, as Windows' Explorer zips large files), which zipfile cannot unpack."""
    raw, encoded = bytearray(archive.read_bytes()), member.encode()
    for signature, method_at, name_at in ((b"PK\x03\x04", 8, 30), (b"PK\x01\x02", 10, 46)):
        start = 0
        while (start := raw.find(signature, start)) >= 0:
            if raw[start + name_at:start + name_at + len(encoded)] == encoded:
                struct.pack_into("<H", raw, start + method_at, method)
            start += 4
    archive.write_bytes(bytes(raw))
    return archive
