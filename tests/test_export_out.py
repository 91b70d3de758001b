"""``export --out``: any file name the file system takes gives an FMU whose
modelIdentifier is a C identifier of at most 64 characters (said in one warning line when
it differs from the stem); a name the file system refuses is one line, exit 2, nothing
written. The staging and build folders are named by the identifier, never by the stem."""

from __future__ import annotations

import re
import warnings
import zipfile
from pathlib import Path

import pytest

from gpi_cosim.cli import main
from gpi_cosim.export import MAX_IDENTIFIER, _identifier

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper_single_link.toml"
C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: Characters a file name may hold that a C identifier may not.
ODD = " -.$#%+=,;@!~^&()[]{}'éß名前\t"


def stems():
    """Stems of every length class (short, at the identifier limit, past it, near the
    file system's limit) and with every odd character, in every position."""
    out = ["c", "controller", "a" * MAX_IDENTIFIER, "b" * (MAX_IDENTIFIER + 1), "c" * 200,
           "d" * 250, "9lives", "_", "1"]
    out += [variant for ch in ODD for variant in (f"{ch}ctl", f"c{ch}tl", f"ctl{ch}", ch * 3)]
    return out


@pytest.mark.parametrize("stem", stems())
def test_the_model_identifier_is_a_short_c_identifier_drawn_from_the_stem(stem):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        name = _identifier(Path(f"{stem}.fmu"))
    assert C_IDENTIFIER.fullmatch(name) and len(name) <= MAX_IDENTIFIER, name
    if C_IDENTIFIER.fullmatch(stem) and len(stem) <= MAX_IDENTIFIER:
        assert name == stem and not caught
    else:  # said once, in one line
        assert len(caught) == 1 and "\n" not in str(caught[0].message)
        kept = re.sub(r"[^A-Za-z0-9]", "", stem)
        assert name.replace("_", "").startswith(kept[:10]) or name == "GPIController"


@pytest.mark.parametrize("stem", ["e" * 250, "my controller.v2", "9 λives"])
def test_an_export_to_a_long_or_odd_name_builds(stem, tmp_path, capsys):
    out = tmp_path / f"{stem}.fmu"
    assert main(["export", str(SCENARIO), "--out", str(out), "--no-verify"]) == 0, \
        capsys.readouterr().err
    with zipfile.ZipFile(out) as archive:
        xml = archive.read("modelDescription.xml").decode()
    identifier = re.search(r'modelIdentifier="([^"]+)"', xml).group(1)
    assert C_IDENTIFIER.fullmatch(identifier) and len(identifier) <= MAX_IDENTIFIER
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no staging left


@pytest.mark.parametrize("stem", ["f" * 252, "g" * 300, "h" * 1000, "é" * 126, "名" * 84])
def test_a_name_longer_than_the_file_system_takes_is_one_line(stem, tmp_path, capsys):
    assert len(f"{stem}.fmu".encode()) > 255
    out = tmp_path / "sub" / f"{stem}.fmu"
    assert main(["export", str(SCENARIO), "--out", str(out), "--no-verify"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "shorter" in err[0], err
    assert list(tmp_path.iterdir()) == []
