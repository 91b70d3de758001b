"""C source compiled into a shared library for a test, with the flags the FMUs use.

The exported controller FMU is built by fmpy's CMake with ``-ffp-contract=off``
(:mod:`gpi_cosim.fmi.build.cache`); tests that compare generated C with generated
Python to the last bit compile with the same flag and optimization.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

#: The compiler's flags: the FMUs' (Release, no fused multiply-adds), position-independent.
FLAGS = ("-O3", "-ffp-contract=off", "-shared", "-fPIC", "-std=c99")


def compiler() -> str:
    """The C compiler on the path (``cc`` or ``gcc``)."""
    found = shutil.which("cc") or shutil.which("gcc")
    if found is None:  # the README's install needs one for the FMUs anyway
        raise RuntimeError("no C compiler (cc or gcc) on the PATH")
    return found


def compile_library(source: str, folder: Path, name: str = "generated") -> ctypes.CDLL:
    """``source`` (C99, ``<math.h>`` available) as a loaded shared library."""
    c_file, library = folder / f"{name}.c", folder / f"lib{name}.so"
    c_file.write_text(source, encoding="utf-8")
    subprocess.run([compiler(), *FLAGS, str(c_file), "-o", str(library), "-lm"], check=True,
                   capture_output=True, text=True)
    return ctypes.CDLL(str(library))


def evict_at_first_load(monkeypatch, module) -> list:
    """Make ``module.ctypes.CDLL`` fail once, the library deleted first, as when another
    process's cache eviction removes it between its check and its load; the paths loaded
    (or tried), in order."""
    real, calls = ctypes.CDLL, []

    def evicted_first(path, *args, **kwargs):
        calls.append(path)
        if len(calls) == 1:
            Path(path).unlink()
            raise OSError(f"{path}: cannot open shared object file")
        return real(path, *args, **kwargs)

    monkeypatch.setattr(module.ctypes, "CDLL", evicted_first)
    return calls
