"""The errors gpi-cosim raises.

Every error a user can cause is one of these, and it names the file or key at fault and
says how to fix it::

    GpiCosimError            base class; the CLI prints it as one line and exits 2
    ├── ScenarioError        a bad scenario key or value (file, dotted key, the fix)
    ├── FmuError             an FMU that is missing, corrupt, for another platform, of
    │                        an unsupported FMI version, lacks a variable, or returned
    │                        an FMI error status
    └── BuildError           the plant FMUs could not be built from their C sources

An error carries its context as attributes, set by the code that raises it: ``source``
(the file), ``key`` (the dotted scenario key or the FMU variable), ``problem`` (what is
wrong), ``fix`` (what to do) and, for a run of a sweep, ``run`` (its id) and ``axes``
(its swept values, as the sweep file writes them). Nothing parses the message: code that
needs a part reads the attribute. ``str(error)`` is the one line the CLI prints,
built from the attributes alone (:meth:`GpiCosimError.line`)::

    SOURCE: [AXES: ]KEY: PROBLEM; FIX

``ScenarioError("message")`` still works: the message is the problem, and the other
attributes are None.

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
import reprlib
import warnings


def _collapsed(text: object) -> str:
    return " ".join(str(text).split())


class GpiCosimError(Exception):
    """Base class of every error gpi-cosim raises on purpose.

    Parameters
    ----------
    problem : str
        What is wrong (``"must be > 0, got -1"``); for an error raised without the
        other attributes, the whole message.
    source : str or path-like, optional
        The file at fault (a scenario, an FMU, an SSP file; ``"<dict>"`` for a scenario
        given as a dict).
    key : str, optional
        The dotted scenario key (``"controller.design.wn"``) or the FMU variable.
    fix : str, optional
        What to do, when the problem does not say it already (a ``"must be ..."``
        problem states its own fix).
    run : str, optional
        The id of the sweep's run that failed (12 hex digits).
    axes : str, optional
        That run's swept values, as the sweep file writes them
        (``sweep.grid."controller.sample_period" = 0.001``).

    Examples
    --------
    >>> error = ScenarioError("unknown key", source="a.toml", key="plant.modle",
    ...                       fix="did you mean 'model'?")
    >>> str(error)
    "a.toml: plant.modle: unknown key; did you mean 'model'?"
    >>> error.key
    'plant.modle'
    >>> str(ScenarioError("a message as before"))
    'a message as before'
    >>> str(FmuError("no such FMU file", source="arm.fmu", fix="check the path")
    ...     .within("a.toml", "plant.fmu"))
    'a.toml: plant.fmu: arm.fmu: no such FMU file; check the path'
    """

    def __init__(self, problem: str = "", *, source=None, key: str | None = None,
                 fix: str | None = None, run: str | None = None, axes: str | None = None):
        super().__init__(problem)
        self.problem = str(problem)
        self.source = None if source is None else str(source)
        self.key = key
        self.fix = fix
        self.run = run
        self.axes = axes

    def line(self, source: bool = True) -> str:
        """The error as one line, from its attributes: ``SOURCE: [AXES: ]KEY: PROBLEM; FIX``.

        Parameters
        ----------
        source : bool
            Begin with the source (when it has one); False leaves it out, for a caller
            that names the file itself.
        """
        parts = [self.source if source else None, self.axes, self.key]
        head = "".join(f"{part}: " for part in parts if part)
        tail = f"; {self.fix}" if self.fix else ""
        return _collapsed(f"{head}{self.problem}{tail}")

    def __str__(self) -> str:
        return self.line()

    def within(self, source=None, key: str | None = None) -> GpiCosimError:
        """This error as one of an outer file and key that lead to it (a scenario's
        ``plant.fmu`` naming the FMU at fault), of this error's class.

        The outer error's problem is this error's line without its fix, its fix is this
        error's, and this error is its ``__cause__`` (with every attribute of its own):
        raise it ``from`` this error.
        """
        outer = type(self)(self.copy_with(fix=None).line(), source=source, key=key,
                           fix=self.fix, run=self.run)
        outer.__cause__ = self
        return outer

    def copy_with(self, **attributes) -> GpiCosimError:
        """A copy of this error (of its class) with some attributes changed.

        Parameters
        ----------
        **attributes
            Any of ``problem``, ``source``, ``key``, ``fix``, ``run``, ``axes`` (and a
            subclass's own, such as :class:`BuildError`'s ``log``).
        """
        unknown = set(attributes) - set(vars(self))
        if unknown:
            raise TypeError(f"no error attribute {', '.join(sorted(unknown))}")
        # Not copy.copy: a library may register exception reducers with copyreg (tblib,
        # which Dask's distributed installs, reduces to a shared state dict), and the
        # "copy" would then share this error's attributes.
        new = type(self).__new__(type(self))
        new.__dict__.update(vars(self))
        if "source" in attributes and attributes["source"] is not None:
            attributes["source"] = str(attributes["source"])
        new.__dict__.update(attributes)
        new.args = (new.problem,)
        new.__cause__ = self.__cause__
        return new


class ScenarioError(GpiCosimError):
    """A scenario key or value is invalid; it names the file, key and fix."""


class FmuError(GpiCosimError):
    """An FMU cannot be used; it names the FMU file and the fix."""


class BuildError(GpiCosimError):
    """The plant FMUs could not be built from their C sources.

    Parameters
    ----------
    log : path-like, optional
        The compiler's log, when a compilation failed (the fix names it too); the other
        parameters are :class:`GpiCosimError`'s.
    """

    def __init__(self, problem: str = "", *, log=None, **attributes):
        super().__init__(problem, **attributes)
        self.log = log


def one_line(error: BaseException, limit: int | None = None) -> str:
    """Any exception as one line: one of ours as :meth:`GpiCosimError.line` gives it,
    another prefixed by its type (``"OSError: [Errno 28] No space left on device"``).

    Parameters
    ----------
    error : BaseException
        The exception.
    limit : int, optional
        The most characters kept of another exception's line (a foreign message may be
        long); no limit if None.
    """
    if isinstance(error, GpiCosimError):
        return error.line()
    return _collapsed(f"{type(error).__name__}: {error}")[:limit]


#: How :func:`argument_error` shows what a function got: shortened, on one line.
_SHOWN = reprlib.Repr()
_SHOWN.maxstring = _SHOWN.maxother = 40


def argument_error(call: str, value, takes: str, error: type[GpiCosimError] = GpiCosimError,
                   fix: str | None = None) -> GpiCosimError:
    """The error of a public function given an argument of a type it does not take, as
    one line naming the argument, what it got and what it takes.

    Parameters
    ----------
    call : str
        The function and its argument, ``"load_scenario(source)"``: the error's ``key``.
    value : object
        What the argument got; the message shows it shortened, with its type.
    takes : str
        What the argument takes, as the message says it after "must be".
    error : type
        The error's class: :class:`ScenarioError` for a scenario (or its file), else
        :class:`GpiCosimError`.
    fix : str, optional
        What to do, when "must be ..." does not say it.

    Examples
    --------
    >>> str(argument_error("load_scenario(source)", 123, "a path or a dict", ScenarioError))
    'load_scenario(source): must be a path or a dict, got 123 (int)'
    """
    return error(f"must be {takes}, got {_SHOWN.repr(value)} ({type(value).__name__})",
                 key=call, fix=fix)


class ConformanceWarning(UserWarning):
    """A file breaks its standard, yet can be read; the message names the file and rule."""


#: Whether a violation of a standard is an error (``--strict``) rather than a warning.
STRICT: contextvars.ContextVar[bool] = contextvars.ContextVar("strict", default=False)

#: What ``--strict`` does, as every command's help says it.
STRICT_HELP = ("an FMU or SSP file that breaks its standard, or holds what gpi-cosim skips, "
               "is an error, not a warning")


def nonconformant(problem: str, error: type[GpiCosimError], *, read_anyway: str, fix: str,
                  category: type[Warning] = ConformanceWarning, strict: bool | None = None,
                  stacklevel: int = 3, source=None, key: str | None = None) -> None:
    """Warn of a violation that does not stop the file from being read, or raise.

    Parameters
    ----------
    problem : str
        The rule the file breaks (and the file, unless ``source`` names it).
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
    source, key : optional
        The file and the key or element at fault, as the error's attributes.

    Raises
    ------
    GpiCosimError
        ``error(problem, source=source, key=key, fix=fix)``, if strict.

    Warns
    -----
    ConformanceWarning
        ``"source: key: problem; read_anyway"`` (of ``category``), if not.
    """
    found = error(problem, source=source, key=key, fix=fix)
    if STRICT.get() if strict is None else strict:
        raise found
    warnings.warn(category(found.copy_with(fix=read_anyway).line()), stacklevel=stacklevel)
