"""The errors gpi-cosim raises.

Every error a user can cause is one of these, and its message is one line that names
the file or key at fault and says how to fix it::

    GpiCosimError            base class; the CLI prints it as one line and exits 2
    ├── ScenarioError        a bad scenario key or value (file, dotted key, the fix)
    ├── FmuError             an FMU that is missing, corrupt, for another platform,
    │                        lacks a variable, or returned an FMI error status
    └── BuildError           the plant FMUs could not be built from their C sources

FMI status codes become :class:`FmuError` at the FMI adapter in :mod:`gpi_cosim.fmi.adapters`,
never deeper.

Third-party files are often slightly non-conformant. One policy holds for FMUs and SSP
files alike (:func:`nonconformant`): a violation of the standard that does not stop the
file from being read is one :class:`ConformanceWarning` line naming the file and the rule;
with ``--strict`` (:data:`STRICT`) it is an error of the file's kind instead.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

import contextvars
import warnings


class GpiCosimError(Exception):
    """Base class of every error gpi-cosim raises on purpose."""


class ScenarioError(GpiCosimError):
    """A scenario key or value is invalid; the message names the file, key and fix."""


class FmuError(GpiCosimError):
    """An FMU cannot be used; the message names the FMU file and the fix."""


class BuildError(GpiCosimError):
    """The plant FMUs could not be built from their C sources."""


class ConformanceWarning(UserWarning):
    """A file breaks its standard, yet can be read; the message names the file and rule."""


#: Whether a violation of a standard is an error (``--strict``) rather than a warning.
STRICT: contextvars.ContextVar[bool] = contextvars.ContextVar("strict", default=False)

#: What ``--strict`` does, as every command's help says it.
STRICT_HELP = "an FMU or SSP file that breaks its standard is an error, not a warning"


def nonconformant(problem: str, error: type[GpiCosimError], *, read_anyway: str, fix: str,
                  category: type[Warning] = ConformanceWarning, strict: bool | None = None,
                  stacklevel: int = 3) -> None:
    """Warn of a violation that does not stop the file from being read, or raise.

    Parameters
    ----------
    problem : str
        The file and the rule it breaks.
    error : type
        The error raised when strict (:class:`FmuError` for an FMU, :class:`ScenarioError`
        for an SSP file).
    read_anyway : str
        The warning's ending: what gpi-cosim does instead (``"read anyway"``).
    fix : str
        The error's ending: how to fix the file.
    category : type
        The warning's class, a :class:`ConformanceWarning` by default.
    strict : bool, optional
        Raise instead of warning; :data:`STRICT` if None.
    stacklevel : int
        As for :func:`warnings.warn`, counted from the caller of this function's caller.

    Raises
    ------
    GpiCosimError
        ``error("problem; fix")``, if strict.

    Warns
    -----
    ConformanceWarning
        ``"problem; read_anyway"`` (of ``category``), if not.
    """
    if STRICT.get() if strict is None else strict:
        raise error(f"{problem}; {fix}")
    warnings.warn(category(f"{problem}; {read_anyway}"), stacklevel=stacklevel)
