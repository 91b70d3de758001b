"""Release 0.3: the 0.1 module paths are gone, and the changelog says where each went.

The renames are read from ``docs/changelog.md``'s table (its one list): every old path
now fails with Python's own ``ModuleNotFoundError`` and every new one imports; the
changelog's newest section is the package's version, read from ``gpi_cosim/version.py``.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

import gpi_cosim

ROOT = Path(__file__).resolve().parents[1]
CHANGELOG = (ROOT / "docs" / "changelog.md").read_text(encoding="utf-8")
RENAMES = re.findall(r"^\s*\| `(gpi_cosim[\w.]*)` \| `(gpi_cosim[\w.]*)` \|$", CHANGELOG, re.M)


def test_the_changelog_lists_the_renames_once():
    olds = [old for old, _ in RENAMES]
    assert len(olds) >= 10 and len(set(olds)) == len(olds)


@pytest.mark.parametrize("old, new", RENAMES)
def test_an_old_path_fails_as_python_says_and_the_new_one_imports(old, new):
    # a fresh interpreter: this one may hold modules of other tests under any name
    code = (f"import importlib\ntry:\n    importlib.import_module({old!r})\n"
            "except ModuleNotFoundError as error:\n    print('missing', error.name)\n")
    out = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                         text=True, cwd=ROOT, check=True).stdout.split()
    assert out == ["missing", old]
    importlib.import_module(new)


def test_the_newest_section_is_this_version():
    newest = re.search(r"^## (\S+)", CHANGELOG, re.M).group(1)
    assert newest == gpi_cosim.__version__
    assert gpi_cosim.__version__ == re.search(
        r'__version__ = "([^"]+)"', (ROOT / "gpi_cosim" / "version.py").read_text()).group(1)
