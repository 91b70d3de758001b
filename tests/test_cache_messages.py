"""A cache folder that cannot be written ($GPI_COSIM_CACHE read-only, or under a file) is
one line naming the folder and the fix when something must be built there, and no
obstacle when everything is built already.

Each command runs in a process of its own with its own ``GPI_COSIM_CACHE``; the
read-only cases drop the capability by which root writes anywhere (``setpriv``), as a
user's account would not have it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_single_link.toml"
#: Run as a user: without the capabilities that let root write in a read-only folder.
AS_A_USER = ["setpriv", "--bounding-set=-dac_override,-dac_read_search", "--inh-caps=-all",
             "--"]


def gpi_cosim(cache: Path, *args: str, user: bool = False) -> subprocess.CompletedProcess:
    environment = {**os.environ, "GPI_COSIM_CACHE": str(cache)}
    environment.pop("GPI_COSIM_TEST_CACHE", None)
    return subprocess.run([*(AS_A_USER if user else []), sys.executable, "-m",
                           "gpi_cosim.cli", *args], capture_output=True, text=True,
                          env=environment, timeout=600, cwd=ROOT)


def only_line(result: subprocess.CompletedProcess) -> str:
    """The one error line (``fmus build`` names the cache on a line before it)."""
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and lines[-1].startswith("gpi-cosim: error: "), \
        result.stderr
    assert all(line.startswith("gpi-cosim: FMU cache: ") for line in lines[:-1])
    return lines[-1]


@pytest.mark.parametrize("command", [["run", str(PAPER), "--no-plot", "--out", "{out}"],
                                     ["inspect", str(PAPER)], ["fmus", "build"]])
def test_a_cache_under_a_file_is_one_line(tmp_path, command):
    (tmp_path / "file").write_text("not a folder")
    cache = tmp_path / "file" / "cache"
    line = only_line(gpi_cosim(cache, *(a.format(out=tmp_path / "out") for a in command)))
    assert line.startswith(f"gpi-cosim: error: {cache}") and "GPI_COSIM_CACHE" in line
    assert not (tmp_path / "out").exists()


def test_a_read_only_cache_is_one_line_and_a_built_one_is_read(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    empty.chmod(0o555)
    line = only_line(gpi_cosim(empty, "run", str(PAPER), "--no-plot", "--out",
                               str(tmp_path / "out"), user=True))
    assert f"{empty / 'fmus'}: the cache cannot be written (Permission denied)" in line
    assert "point GPI_COSIM_CACHE at a writable folder" in line
    built = tmp_path / "built"
    assert gpi_cosim(built, "run", str(PAPER), "--no-plot", "--out",
                     str(tmp_path / "first")).returncode == 0  # builds the FMU, the loop in C
    for folder, _, files in os.walk(built):
        for name in (folder, *(os.path.join(folder, f) for f in files)):
            os.chmod(name, os.stat(name).st_mode & ~0o222)
    out = tmp_path / "again"
    again = gpi_cosim(built, "run", str(PAPER), "--no-plot", "--out", str(out), user=True)
    assert again.returncode == 0, again.stderr
    assert "loop in C" in again.stdout
