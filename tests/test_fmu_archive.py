"""FMU archives that must not be unpacked: unsafe member paths, bombs and lying sizes.

Each is built here from a real FMU. Opening one must fail with one ``FmuError`` line
naming the FMU file and the fix (exit status 2 from the CLI), before anything is written,
and leave no folder behind in ``$TMPDIR``. ``plant.max_unpacked_size`` [bytes] raises
the limit for a scenario, on every path that opens its plant.
"""

from __future__ import annotations

import struct
import tempfile
import zipfile

import pytest
from paper import write_scenario
from third_party_fmus import mark_compressed

from gpi_cosim import load_scenario
from gpi_cosim.cli import main
from gpi_cosim.errors import FmuError, ScenarioError
from gpi_cosim.fmi.archive import DEFAULT_MAX_UNPACKED_SIZE, extract_archive
from gpi_cosim.fmi.build import fmu_path
from gpi_cosim.fmi.plant import Plant, read_description
from gpi_cosim.sim.loop import open_plant

MIB = 1 << 20
BIG = 8 * MIB  # a member of zeros that deflates to a few kB


@pytest.fixture
def fresh_tmpdir(tmp_path, monkeypatch):
    """A fresh, empty ``$TMPDIR`` (for this process and its children)."""
    folder = tmp_path / "TMPDIR"
    folder.mkdir()
    monkeypatch.setenv("TMPDIR", str(folder))
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def with_member(target, name: str, data: bytes = b"x", source=None):
    """A copy of the built-in single-link FMU with one more member ``name``."""
    source = source or fmu_path("SingleLinkManipulator", 2)
    target.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(source) as old, \
            zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as new:
        for item in old.infolist():
            new.writestr(item, old.read(item))
        info = zipfile.ZipInfo(name)
        info.compress_type = zipfile.ZIP_DEFLATED
        new.writestr(info, data)
    return target


def lying_sizes(target, declared: int = 1000):
    """An FMU whose ``resources/big.bin`` declares ``declared`` bytes but holds ``BIG``."""
    with_member(target, "resources/big.bin", bytes(BIG))
    raw = bytearray(target.read_bytes())
    name = b"resources/big.bin"
    for signature, size_at in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        start = 0
        while (start := raw.find(signature, start)) >= 0:
            name_at = start + (30 if signature == b"PK\x03\x04" else 46)
            if raw[name_at:name_at + len(name)] == name:
                struct.pack_into("<I", raw, start + size_at, declared)
            start += 4
    target.write_bytes(bytes(raw))
    return target


UNSAFE = {
    "absolute": "/tmp/gpi-cosim-evil",
    "parent": "../gpi-cosim-evil",
    "nested-parent": "resources/../../gpi-cosim-evil",
    "backslash": "resources\\evil",
    "drive": "C:/evil",
}


@pytest.mark.parametrize("case", list(UNSAFE))
def test_an_unsafe_member_path_is_a_one_line_fmu_error(case, tmp_path, fresh_tmpdir):
    fmu = with_member(tmp_path / "src" / "evil.fmu", UNSAFE[case])
    with pytest.raises(FmuError) as raised:
        Plant(fmu)
    message = str(raised.value)
    assert "\n" not in message and str(fmu) in message
    assert repr(UNSAFE[case]) in message and "export" in message
    assert list(fresh_tmpdir.iterdir()) == []
    assert not (tmp_path / "gpi-cosim-evil").exists()


def test_members_that_unpack_beyond_the_limit_are_refused_before_writing(tmp_path,
                                                                         fresh_tmpdir):
    fmu = with_member(tmp_path / "src" / "bomb.fmu", "resources/zeros.bin", bytes(BIG))
    assert fmu.stat().st_size < MIB  # small on disk, large unpacked
    with pytest.raises(FmuError, match=r"plant\.max_unpacked_size") as raised:
        Plant(fmu, max_unpacked_size=4 * MIB)
    assert "\n" not in str(raised.value) and str(fmu) in str(raised.value)
    assert list(fresh_tmpdir.iterdir()) == []
    with pytest.raises(FmuError, match=r"plant\.max_unpacked_size"):
        read_description(fmu, max_unpacked_size=4 * MIB)  # inspect reads nothing more
    with Plant(fmu, max_unpacked_size=16 * MIB) as plant:  # a raised limit opens it
        assert plant.get(["theta"])
    assert list(fresh_tmpdir.iterdir()) == []


def test_the_default_limit_is_one_gib():
    assert DEFAULT_MAX_UNPACKED_SIZE == 1 << 30
    scenario = load_scenario({"reference": {"initial": 0.0, "final": 1.0, "t_start": 0.1,
                                            "t_end": 0.5}, "simulation": {"stop_time": 1.0}})
    assert scenario.plant.max_unpacked_size == 1 << 30


def test_sizes_that_lie_cannot_unpack_more_than_declared(tmp_path, fresh_tmpdir):
    fmu = lying_sizes(tmp_path / "src" / "liar.fmu")
    with pytest.raises(FmuError) as raised:
        extract_archive(fmu, 4 * MIB)
    message = str(raised.value)
    assert "\n" not in message and str(fmu) in message and "export" in message
    assert list(fresh_tmpdir.iterdir()) == []


def test_a_corrupt_member_is_an_fmu_error_and_leaves_nothing(tmp_path, fresh_tmpdir):
    fmu = with_member(tmp_path / "src" / "corrupt.fmu", "resources/data.bin", bytes(4096))
    raw = bytearray(fmu.read_bytes())
    at = raw.rfind(b"resources/data.bin", 0, raw.find(b"PK\x01\x02"))  # its local header
    raw[at + len(b"resources/data.bin") + 2] ^= 0xFF  # damage its deflated data
    fmu.write_bytes(bytes(raw))
    with pytest.raises(FmuError, match="cannot unpack"):
        extract_archive(fmu, DEFAULT_MAX_UNPACKED_SIZE)
    assert list(fresh_tmpdir.iterdir()) == []


@pytest.mark.parametrize("value, message", [
    (0, "must be >= 1"), (-5, "must be >= 1"), (1.5, "must be an integer"),
    ("1G", "must be an integer"),
])
def test_a_bad_limit_is_a_scenario_error(value, message):
    data = {"plant": {"max_unpacked_size": value},
            "reference": {"initial": 0.0, "final": 1.0, "t_start": 0.1, "t_end": 0.5},
            "simulation": {"stop_time": 1.0}}
    with pytest.raises(ScenarioError, match=rf"plant\.max_unpacked_size: {message}"):
        load_scenario(data)


# --- the limit reaches every path that opens the plant -----------------------------------

def bomb_scenario(folder, limit: int | None = None, sweep: bool = False):
    """A scenario beside a copy of the single-link FMU with 8 MiB of zeros inside."""
    with_member(folder / "plant.fmu", "resources/zeros.bin", bytes(BIG))
    plant = {"fmu": "plant.fmu", "input": "T", "output": "theta", "velocity": "omega"}
    if limit is not None:
        plant["max_unpacked_size"] = limit
    data = {"name": "bomb", "plant": plant,
            "reference": {"initial": 0.0, "final": 0.5, "t_start": 0.05, "t_end": 0.2},
            "controller": {"model": {"kind": "single_link"}},
            "simulation": {"stop_time": 0.3}}
    if sweep:
        data["sweep"] = {"grid": {"controller.sample_period": [0.001, 0.002]}}
    return write_scenario(folder, data, "bomb.toml")


def one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("command", ["run", "sweep", "check"])
def test_every_command_refuses_an_archive_beyond_the_scenarios_limit(
        command, tmp_path, capsys, fresh_tmpdir):
    scenario = bomb_scenario(tmp_path / "s", limit=4 * MIB, sweep=command == "sweep")
    argv = [command, str(scenario)] + ([] if command == "check" else
                                       ["--out", str(tmp_path / "out")])
    assert main(argv) == 2
    line = one_error_line(capsys)
    assert line.startswith("gpi-cosim: error: ") and "plant.max_unpacked_size" in line
    assert "plant.fmu" in line  # the scenario's key, or (check) the FMU file's name
    assert not (tmp_path / "out").exists()
    assert list(fresh_tmpdir.iterdir()) == []


@pytest.mark.parametrize("command", ["run", "sweep", "check"])
def test_a_raised_limit_reaches_every_path_that_opens_the_plant(command, tmp_path, capsys,
                                                              fresh_tmpdir, monkeypatch):
    """With the default limit lowered below the archive's size in this process, only the
    scenario's raised key lets run, the sweep's plan check and check's own reading open
    the plant (the workers and the check process start afresh, with the real default)."""
    import gpi_cosim.fmi.archive

    monkeypatch.setattr(gpi_cosim.fmi.archive, "DEFAULT_MAX_UNPACKED_SIZE", MIB)
    scenario = bomb_scenario(tmp_path / "s", limit=64 * MIB, sweep=command == "sweep")
    argv = [command, str(scenario)]
    argv += ["--out", str(tmp_path / "out")] if command != "check" else []
    argv += ["--workers", "2"] if command == "sweep" else []
    # run exits 1: the bomb's loop is lost (its link starts hanging, π from the reference)
    assert main(argv) == (1 if command == "run" else 0), capsys.readouterr().err
    assert list(fresh_tmpdir.iterdir()) == []


def test_a_sweep_worker_opens_its_plant_with_the_scenarios_limit(tmp_path, fresh_tmpdir):
    from gpi_cosim.batch.run import PlantCache

    plants = PlantCache()
    limited = load_scenario(bomb_scenario(tmp_path / "s", limit=4 * MIB))
    with pytest.raises(FmuError, match=r"plant\.max_unpacked_size"):
        plants.get(limited.plant)
    raised = load_scenario(bomb_scenario(tmp_path / "t", limit=64 * MIB))
    try:
        plants.get(raised.plant)
    finally:
        plants.close()
    assert list(fresh_tmpdir.iterdir()) == []


def test_the_check_process_opens_its_plant_with_the_scenarios_limit(tmp_path, fresh_tmpdir):
    from gpi_cosim.preflight.checks import run_checks
    from gpi_cosim.preflight.target import _scenario_options

    scenario = load_scenario(bomb_scenario(tmp_path / "s", limit=4 * MIB))
    messages = []

    class Channel:
        send = messages.append

    run_checks(Channel, {"fmu": str(scenario.plant.fmu),
                         "options": _scenario_options(scenario, {})})
    failed = [m["result"] for m in messages if "result" in m and m["result"].status == "fail"]
    assert failed and "plant.max_unpacked_size" in failed[0].reason
    assert list(fresh_tmpdir.iterdir()) == []


def test_open_plant_names_the_scenario_and_the_key(tmp_path, fresh_tmpdir):
    scenario = load_scenario(bomb_scenario(tmp_path / "s", limit=4 * MIB))
    with pytest.raises(FmuError, match=r"bomb\.toml: plant\.fmu: .*plant\.max_unpacked_size"):
        open_plant(scenario)
    assert list(fresh_tmpdir.iterdir()) == []


def test_the_cli_reports_an_unsafe_member_in_one_line(tmp_path, capsys, fresh_tmpdir):
    folder = tmp_path / "s"
    scenario = bomb_scenario(folder)
    with_member(folder / "plant.fmu", "/etc/gpi-cosim-evil")
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert "'/etc/gpi-cosim-evil'" in line and "plant.fmu" in line
    assert list(fresh_tmpdir.iterdir()) == []


def deflate64(target, member: str):
    """An FMU whose ``member`` says it is compressed with Deflate64 (method 9), as the
    zipping of Windows' Explorer writes large files."""
    with_member(target, "resources/extra.txt")
    return mark_compressed(target, member)


@pytest.mark.parametrize("member", ["modelDescription.xml",
                                    "binaries/linux64/SingleLinkManipulator.so"])
def test_a_member_zipfile_cannot_unpack_is_named_before_anything_is_read(member, tmp_path,
                                                                         fresh_tmpdir,
                                                                         capsys):
    path = deflate64(tmp_path / "windows.fmu", member)
    for opening in (read_description, Plant):
        with pytest.raises(FmuError, match=rf"member '{member}' is compressed with method "
                           r"9 \(Deflate64\).*zip the FMU's files again with Deflate") as said:
            opening(path)
        assert str(said.value.source) == str(path)
    assert not list(fresh_tmpdir.iterdir())
    assert main(["inspect", str(path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
