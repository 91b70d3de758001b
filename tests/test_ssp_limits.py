"""The SSP reader's limits: resource paths stay inside the folder or archive, archives
and documents are bounded in size and unpacked by streaming, systems in depth.

Cases are generated over forms, sizes and depths, around each limit.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
import ssp_fmus
from ssp_fmus import model_description, stub_fmu

from gpi_cosim.errors import ConformanceWarning, ScenarioError
from gpi_cosim.system.ssp import SspLimits, read_system
from gpi_cosim.system.ssp_files import DEFAULT_MAX_DEPTH, MAX_XML_DEPTH

NAMESPACES = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
              'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
              'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')
SSV = ('<?xml version="1.0" encoding="UTF-8"?>\n'
       '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
       'version="2.0" name="p"><ssv:Parameters><ssv:Parameter name="R"><ssv:Real value="7"/>'
       "</ssv:Parameter></ssv:Parameters></ssv:ParameterSet>\n")


def ssd(fmu: str = "resources/motor.fmu", binding: str = "", depth: int = 1,
        padding: int = 0) -> str:
    """An SSD: one component inside ``depth`` nested systems, ``padding`` bytes of comment."""
    component = (f'<ssd:Component name="motor" source="{fmu}">'
                 + (f'<ssd:ParameterBindings><ssd:ParameterBinding source="{binding}"/>'
                    "</ssd:ParameterBindings>" if binding else "") + "</ssd:Component>")
    opening = "".join(f'<ssd:System name="S{i}"><ssd:Elements>' for i in range(depth))
    closing = "</ssd:Elements></ssd:System>" * depth
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<ssd:SystemStructureDescription {NAMESPACES} version="2.0" name="d">'
            f"{opening}{component}{closing}</ssd:SystemStructureDescription>\n"
            + (f"<!--{'x' * (padding - 8)}-->\n" if padding else ""))


def one_line(path: Path, match: str, **options) -> str:
    with pytest.raises(ScenarioError, match=match) as error:
        read_system(path, **options)
    assert "\n" not in str(error.value)
    return str(error.value)


# --- paths -----------------------------------------------------------------------------

DEPTH = 4  # the SSD sits this many folders below tmp_path
CLIMBS = [("../" * n + "outside/x", n) for n in range(1, DEPTH + 1)] + \
    [("resources/" + "../" * (n + 1) + "outside/x", n) for n in range(1, DEPTH)] + \
    [("file:" + "../" * n + "outside/x", n) for n in (1, DEPTH)] + \
    [("%2e%2e/" * n + "outside/x", n) for n in (1, DEPTH)]
REFUSED = ["/{outside}/x", "file://{outside}/x", "file:/{outside}/x", "file://host/share/x",
           "http://example.com/x", "C:/Windows/x", "..\\outside\\x", "..\\..\\x",
           "resources/x%00.txt", "resources%5cx", "", "."]


@pytest.fixture
def deep(tmp_path):
    """``(folder of the SSD, make(name) -> a file outside it, climbing n levels)``."""
    folder = tmp_path.joinpath(*[f"level{i}" for i in range(DEPTH)])
    folder.mkdir(parents=True)

    def outside(levels: int, name: str, text: str) -> None:
        target = folder.parents[levels - 1] / "outside" / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text)
    return folder, outside


@pytest.mark.parametrize("source, levels", CLIMBS)
@pytest.mark.parametrize("role", ["fmu", "ssv"])
def test_sources_climbing_out_of_the_folder_are_refused(deep, source, levels, role):
    folder, outside = deep
    outside(levels, "x", SSV)  # it exists: only the rule can refuse it
    stub_fmu(folder / "resources" / "motor.fmu", ssp_fmus.MOTOR)
    ssd_file = folder / "s.ssd"
    ssd_file.write_text(ssd(fmu=source) if role == "fmu" else ssd(binding=source))
    one_line(ssd_file, r"s\.ssd:\d+: source .* points outside the folder")


@pytest.mark.parametrize("form", REFUSED)
def test_absolute_backslash_nul_and_url_sources_are_refused(deep, form):
    folder, outside = deep
    outside(1, "x", SSV)
    source = form.format(outside=(folder.parent / "outside").as_posix().lstrip("/"))
    (folder / "s.ssd").write_text(ssd(fmu=source))
    one_line(folder / "s.ssd", r"s\.ssd:\d+: source .*(not a relative path|backslash or a "
                               r"NUL|points outside)")


def test_a_windows_path_is_read_with_a_warning_and_refused_if_strict(tmp_path):
    """``resources\\motor.fmu`` (a path written on Windows) is resources/motor.fmu, with
    one warning; strict refuses it; the rules on climbing out still hold after."""
    stub_fmu(tmp_path / "resources" / "motor.fmu", ssp_fmus.MOTOR)
    (tmp_path / "s.ssd").write_text(ssd(fmu="resources\\motor.fmu"))
    with pytest.warns(ConformanceWarning, match=r"s\.ssd:\d+: source 'resources\\motor\.fmu' "
                      r"writes its path with backslashes.*read as 'resources/motor\.fmu'"):
        system = read_system(tmp_path / "s.ssd")
    assert system.components[0].fmu == tmp_path / "resources" / "motor.fmu"
    one_line(tmp_path / "s.ssd", "write the path with forward slashes", strict=True)


@pytest.mark.parametrize("source", ["resources/motor.fmu", "./resources/motor.fmu",
                                    "resources/../resources/motor.fmu", "file:resources/motor.fmu",
                                    "resources/motor%2Efmu", "resources//motor.fmu"])
def test_sources_inside_the_folder_are_read(tmp_path, source):
    stub_fmu(tmp_path / "resources" / "motor.fmu", ssp_fmus.MOTOR)
    (tmp_path / "s.ssd").write_text(ssd(fmu=source))
    (component,) = read_system(tmp_path / "s.ssd").components
    assert component.fmu == tmp_path / "resources" / "motor.fmu"


@pytest.mark.parametrize("drive", ["C:/x/motor.fmu", "file:C:/x/motor.fmu", "file:///d:/x",
                                   "z:motor.fmu"])
def test_drive_sources_are_refused(tmp_path, drive):
    stub_fmu(tmp_path / "resources" / "motor.fmu", ssp_fmus.MOTOR)
    (tmp_path / "s.ssd").write_text(ssd(fmu=drive))
    one_line(tmp_path / "s.ssd", r"s\.ssd:\d+: source .*(names a drive|not a relative path)")


@pytest.mark.parametrize("levels", range(1, DEPTH + 1))
@pytest.mark.parametrize("role", ["fmu", "ssv"])
def test_links_inside_the_folder_that_lead_out_of_it_are_refused(deep, levels, role):
    """A name that stays inside by its text, through a link (to a file or a folder)
    that points out of the folder, is refused as a climb is."""
    folder, outside = deep
    outside(levels, "x", SSV)
    stub_fmu(folder.parents[levels - 1] / "outside" / "motor.fmu", ssp_fmus.MOTOR)
    (folder / "resources").mkdir()
    (folder / "resources" / "out").symlink_to(folder.parents[levels - 1] / "outside")
    source = "resources/out/motor.fmu" if role == "fmu" else "resources/out/x"
    if role == "ssv":
        stub_fmu(folder / "resources" / "motor.fmu", ssp_fmus.MOTOR)
    (folder / "s.ssd").write_text(ssd(fmu=source) if role == "fmu" else ssd(binding=source))
    one_line(folder / "s.ssd", r"s\.ssd:\d+: source .* points outside the folder")


def test_an_archive_is_unpacked_once_into_a_folder_named_by_its_content(tmp_path,
                                                                         monkeypatch):
    """No unpack_dir: the FMUs go to the cache folder of the archive's sha256, so reading
    it again unpacks nothing and leaves no new folder; another archive gets its own."""
    import os
    import tempfile

    from gpi_cosim.system.ssp import unpack_cache

    archives = [bomb(tmp_path / f"a{i}.ssp", 1000 + i) for i in range(2)]
    private = tmp_path / "tmp"  # this process's $TMPDIR: other test processes share /tmp
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))

    def ours():
        return {n for n in os.listdir(tempfile.gettempdir()) if n.startswith("gpi-cosim")}

    before = ours()
    first = read_system(archives[0]).components[0].fmu
    stamp = first.stat().st_mtime_ns
    again = read_system(archives[0]).components[0].fmu
    assert again == first and again.stat().st_mtime_ns == stamp
    assert first.is_relative_to(unpack_cache(archives[0]))
    assert read_system(archives[1]).components[0].fmu.parent != first.parent
    assert ours() == before  # nothing left in $TMPDIR
    assert not list(first.parent.glob(".*.partial"))


@pytest.mark.parametrize("source", [c[0] for c in CLIMBS[:DEPTH]] + REFUSED[:3])
def test_archive_sources_stay_in_the_archive(tmp_path, source):
    archive = tmp_path / "a.ssp"
    with zipfile.ZipFile(archive, "w") as zipped:
        zipped.writestr("SystemStructure.ssd", ssd(binding=source.format(outside="tmp")))
        zipped.writestr("resources/motor.fmu", b"")
    one_line(archive, r"a\.ssp/SystemStructure\.ssd:\d+: source .*(points outside the "
                      r"archive|not a relative path)")


# --- sizes -----------------------------------------------------------------------------

LIMIT = 1 << 20  # the limit the size tests set [bytes]


def bomb(path: Path, member_size: int, ssd_text: str | None = None) -> Path:
    """An .ssp whose FMU member holds ``member_size`` zero bytes, written in chunks: the
    archive stays a few kB whatever the size."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zipped:
        zipped.writestr("SystemStructure.ssd", ssd_text or ssd())
        with zipped.open("resources/motor.fmu", "w", force_zip64=True) as member:
            chunk = bytes(1 << 16)
            for start in range(0, member_size, len(chunk)):
                member.write(chunk[:min(len(chunk), member_size - start)])
    return path


def declared(path: Path) -> int:
    with zipfile.ZipFile(path) as zipped:
        return sum(info.file_size for info in zipped.infolist())


@pytest.mark.parametrize("over", [1, 1000, LIMIT, 1000 * LIMIT])
def test_archive_members_beyond_max_unpacked_size_are_refused_unread(tmp_path, over,
                                                                   monkeypatch):
    probe = bomb(tmp_path / "probe.ssp", 0)
    member = LIMIT - declared(probe) + over  # all members: LIMIT + over bytes
    archive = bomb(tmp_path / "bomb.ssp", member)
    assert declared(archive) == LIMIT + over and archive.stat().st_size < LIMIT
    monkeypatch.setattr(zipfile.ZipFile, "open", _never)
    message = one_line(archive, r"bomb\.ssp: its members unpack to .* more than the limit of "
                                rf"1\.0 MiB \({LIMIT} bytes\); .*plant\.max_unpacked_size",
                       unpack_dir=tmp_path / "out", limits=SspLimits(max_unpacked_size=LIMIT))
    assert f"({LIMIT + over} bytes)" in message
    assert not (tmp_path / "out").exists()


def _never(*args, **kwargs):
    raise AssertionError("a member was opened")


@pytest.mark.parametrize("under", [0, 1, LIMIT // 2])
def test_archive_members_within_the_limit_are_streamed(tmp_path, under, monkeypatch):
    probe = bomb(tmp_path / "probe.ssp", 0)
    member = LIMIT - declared(probe) - under
    archive = bomb(tmp_path / "fits.ssp", member)
    monkeypatch.setattr(zipfile.ZipFile, "read", _never)  # never a whole member in memory
    system = read_system(archive, unpack_dir=tmp_path / "out",
                         limits=SspLimits(max_unpacked_size=LIMIT))
    assert system.components[0].fmu.stat().st_size == member


def test_a_member_is_never_read_whole_with_the_default_limit(tmp_path, monkeypatch):
    """The issue's case scaled down: the default limit, an FMU far larger than its .ssp."""
    archive = bomb(tmp_path / "big.ssp", 64 * LIMIT)
    assert archive.stat().st_size < LIMIT
    monkeypatch.setattr(zipfile.ZipFile, "read", _never)
    (component,) = read_system(archive, unpack_dir=tmp_path / "out").components
    assert component.fmu.stat().st_size == 64 * LIMIT


@pytest.mark.parametrize("declared_size", [0, 1, 4096, LIMIT - 1])
def test_a_member_larger_than_it_declares_is_cut_and_refused(tmp_path, declared_size):
    """The directory says ``declared_size`` bytes, the data holds LIMIT: unpacking stops at
    the declared size and the CRC check fails, in one line; nothing is left behind."""
    archive = bomb(tmp_path / "liar.ssp", LIMIT)
    data = bytearray(archive.read_bytes())
    central = data.rindex(b"PK\x01\x02")  # the FMU member's entry comes last
    assert int.from_bytes(data[central + 24:central + 28], "little") in (LIMIT, 0xFFFFFFFF)
    if data[central + 24:central + 28] == b"\xff" * 4:  # zip64: the size is in the extra
        extra = central + 46 + int.from_bytes(data[central + 28:central + 30], "little")
        at = data.index(LIMIT.to_bytes(8, "little"), extra)
        data[at:at + 8] = declared_size.to_bytes(8, "little")
    else:
        data[central + 24:central + 28] = declared_size.to_bytes(4, "little")
    archive.write_bytes(bytes(data))
    one_line(archive, r"liar\.ssp/resources/motor\.fmu: cannot unpack it into .*Bad CRC",
             unpack_dir=tmp_path / "out")
    assert not (tmp_path / "out" / "resources" / "motor.fmu").exists()


@pytest.mark.parametrize("excess", [-1000, -1, 0, 1, 1000, LIMIT])
@pytest.mark.parametrize("where", ["ssd", "ssp", "ssv"])
def test_documents_beyond_max_document_size_are_refused_before_parsing(tmp_path, excess,
                                                                       where, monkeypatch):
    size = LIMIT + excess
    stub_fmu(tmp_path / "resources" / "motor.fmu", ssp_fmus.MOTOR)
    if where == "ssv":
        text, name = SSV + f"<!--{'x' * (size - len(SSV) - 8)}-->\n", "resources/p.ssv"
        (tmp_path / "resources" / "p.ssv").write_text(text)
        (tmp_path / "s.ssd").write_text(ssd(binding="resources/p.ssv"))
    else:
        bare = len(ssd().encode())
        text, name = ssd(padding=size - bare), "s.ssd"
        (tmp_path / "s.ssd").write_text(text)
    assert len(text.encode()) == size
    path = tmp_path / "s.ssd"
    if where == "ssp":
        path, name = tmp_path / "s.ssp", "SystemStructure.ssd"
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zipped:
            zipped.writestr(name, text)
            zipped.write(tmp_path / "resources" / "motor.fmu", "resources/motor.fmu")
    limits = SspLimits(max_document_size=LIMIT)
    if excess <= 0:
        assert read_system(path, limits=limits, unpack_dir=tmp_path / "out").components
        return
    from gpi_cosim.system import ssp

    parse = ssp.parse

    def bounded(data, label):
        assert len(data) <= LIMIT, f"{label} parsed"
        return parse(data, label)
    monkeypatch.setattr(ssp, "parse", bounded)
    one_line(path, rf"{name.split('/')[-1]}: the (SSD|parameter file) is .*\({size} bytes\), "
                   rf"larger than the limit of 1\.0 MiB \({LIMIT} bytes\); raise "
                   r"plant\.max_document_size", limits=limits, unpack_dir=tmp_path / "out")


def test_the_scenario_keys_reach_the_reader(tmp_path):
    from gpi_cosim import load_scenario

    scenarios = Path(__file__).resolve().parents[1] / "scenarios"
    text = (scenarios / "motor_arm_ssp.toml").read_text()
    bomb(tmp_path / "bomb.ssp", 3 * LIMIT, (scenarios / "motor_arm.ssd").read_text())
    for key, match in (("max_unpacked_size", "members unpack to"),
                       ("max_document_size", "the SSD is")):
        scenario = tmp_path / f"{key}.toml"
        scenario.write_text(text.replace('system = "motor_arm.ssd"',
                                         f'system = "bomb.ssp"\n{key} = {LIMIT // 1024}'))
        with pytest.raises(ScenarioError, match=rf"plant\.system: .*{match}"):
            load_scenario(scenario)


# --- depth -----------------------------------------------------------------------------

@pytest.mark.parametrize("limit", [3, DEFAULT_MAX_DEPTH])
@pytest.mark.parametrize("offset", [-1, 0, 1, 2])
def test_systems_nested_around_the_depth_limit(tmp_path, limit, offset):
    depth = limit + offset
    stub_fmu(tmp_path / "resources" / "motor.fmu", ssp_fmus.MOTOR)
    (tmp_path / "s.ssd").write_text(ssd(depth=depth))
    limits = None if limit == DEFAULT_MAX_DEPTH else SspLimits(max_depth=limit)
    if offset <= 0:
        (component,) = read_system(tmp_path / "s.ssd", limits=limits).components
        assert component.path == ".".join(f"S{i}" for i in range(1, depth)) + \
            ("." if depth > 1 else "") + "motor"
        return
    one_line(tmp_path / "s.ssd", rf"s\.ssd:\d+: system 'S1(\.S\d+)*' is nested more than "
                                 rf"{limit} systems deep; flatten the hierarchy", limits=limits)


@pytest.mark.parametrize("depth", [MAX_XML_DEPTH, 2 * MAX_XML_DEPTH, 5000])
def test_xml_nested_beyond_what_the_validator_takes_is_one_line(tmp_path, depth):
    """Deeper than the schema validator (xmlschema) recurses: a RecursionError before."""
    stub_fmu(tmp_path / "resources" / "motor.fmu", ssp_fmus.MOTOR)
    (tmp_path / "s.ssd").write_text(ssd(depth=depth))
    one_line(tmp_path / "s.ssd", rf"s\.ssd:\d+: elements nested more than {MAX_XML_DEPTH} deep",
             limits=SspLimits(max_depth=10 * depth))


def test_model_description_of_the_stand_in_is_valid():
    import fmpy.validation  # noqa: F401 - the stand-ins must pass fmpy's own checks

    assert "<ModelVariables>" in model_description(ssp_fmus.MOTOR)


@pytest.mark.parametrize("source", ["../../outside/x", "/etc/passwd", "a%5Cb"])
def test_the_command_line_says_it_in_one_line(deep, capsys, source):
    from gpi_cosim.cli import main

    folder, outside = deep
    outside(2, "x", SSV)
    (folder / "s.ssd").write_text(ssd(fmu=source))
    assert main(["inspect", str(folder / "s.ssd")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gpi-cosim: error: ") and err.count("\n") == 1
    assert "Traceback" not in err and "s.ssd:" in err
