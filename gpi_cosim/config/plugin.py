"""A user's own nominal model, ``controller.model.kind = "package.module:Class"``.

:func:`user_model` imports the module (from ``sys.path``, else from the scenario's
folder, which is put on ``sys.path`` for the import only: the module stays in
``sys.modules`` and ``sys.path`` is left as it was), builds the class with the keys
given beside ``kind``, and reads the protocol once as the controllers will: ``order``,
``b``, ``natural_frequency`` and ``terms(0)`` (n rows, row k with φ_k and its first k
derivatives), or for a second-order model of the 0.2 protocol ``b``, ``c``,
``natural_frequency`` and ``a(0)``: each a finite number.

The user's code runs in this process. Whatever it raises at import, at construction or
when first read — ``SystemExit`` included, anything but Ctrl-C — becomes one
:class:`~gpi_cosim.errors.ScenarioError` line naming ``controller.model`` and the fix.
Code that hangs or aborts the process (``os.abort()``, a crash in native code) cannot be
caught here: when :data:`ISOLATION` holds a checker (the command line sets one, see
:mod:`gpi_cosim.preflight.plugin_load`), each distinct model is first loaded by it, in a
child process under a timeout, and only then here.

Imports: config.reader, errors.
"""

from __future__ import annotations

import contextvars
import importlib
import math
import numbers
import sys
from collections.abc import Callable
from pathlib import Path

from gpi_cosim.config.reader import Reader, parameter_unit
from gpi_cosim.errors import ScenarioError, one_line

__all__ = ["ISOLATION", "is_user_model_kind", "load_user_model", "user_model"]

#: ``checker(read, kind, parameters, folder)``, called by :func:`user_model` before it
#: runs the user's code here: it loads the model in a process of its own and raises
#: ScenarioError if that hangs or dies. None (the library's default): no such check.
ISOLATION: contextvars.ContextVar[Callable | None] = contextvars.ContextVar(
    "user_model_isolation", default=None)


def _quiet(stage: str) -> None:
    """A stage callback that says nothing."""


#: The protocol's attributes, read once after construction: of order n, and of the
#: second-order protocol of gpi-cosim 0.2 (a model without ``terms``).
PROTOCOL = ("b", "natural_frequency")
SECOND_ORDER_PROTOCOL = ("b", "c", "natural_frequency")


def is_user_model_kind(kind) -> bool:
    """Whether ``controller.model.kind`` names a user's ``module:Class``."""
    return isinstance(kind, str) and ":" in kind


def _detail(error: BaseException) -> str:
    return one_line(error, 300)


def _failure(read: Reader, key: str, message: str, error: BaseException) -> ScenarioError:
    """The one-line error for a failure of the user's code; Ctrl-C goes through."""
    if isinstance(error, KeyboardInterrupt):
        raise error
    return read.error(key, f"{message} ({_detail(error)})")


def _import(module_name: str, folder: Path | None):
    """The module, from sys.path or else from ``folder``, leaving sys.path as it was."""
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        if folder is None or str(folder) in sys.path or \
                error.name not in _prefixes(module_name):
            raise
    sys.path.append(str(folder))  # a module beside the scenario file
    try:
        return importlib.import_module(module_name)
    finally:
        if str(folder) in sys.path:
            sys.path.remove(str(folder))


def _prefixes(module_name: str) -> set[str]:
    """``a``, ``a.b``, ``a.b.c`` for ``a.b.c``: the names whose absence means "look in
    the folder" (a module that fails to import one of its own dependencies does not)."""
    parts = module_name.split(".")
    return {".".join(parts[:i]) for i in range(1, len(parts) + 1)}


def _import_class(read: Reader, kind: str, folder: Path | None) -> type:
    module_name, _, class_name = kind.partition(":")
    if not module_name or not class_name:
        raise read.error("controller.model.kind", f"{kind!r} is not of the form "
                         "package.module:Class")
    try:
        return getattr(_import(module_name, folder), class_name)
    except BaseException as error:  # noqa: BLE001 - the user's code, SystemExit included
        raise _failure(read, "controller.model.kind", f"cannot import {kind!r}; put the module "
                       "on PYTHONPATH or beside the scenario file", error) from None


def _read(stage: Callable[[str], None], model, name: str):
    stage(f"reading {name}")
    return getattr(model, name)


def _read_protocol(model, stage: Callable[[str], None] = _quiet) -> dict:
    """The values the controllers read of ``model``, by name (``terms(0)`` flattened);
    ``stage(what)`` is told what is read before it is."""
    stage("reading terms")
    if getattr(model, "terms", None) is None:
        values = {name: _read(stage, model, name) for name in SECOND_ORDER_PROTOCOL}
        stage("calling a(0)")
        values["a(0)"] = model.a(0.0)
        return values
    values = {name: _read(stage, model, name) for name in PROTOCOL}
    stage("reading order")
    order = getattr(model, "order", 2)
    stage("calling terms(0)")
    rows = model.terms(0.0)
    if isinstance(order, bool) or not isinstance(order, int) or len(rows) != order or \
            any(len(rows[k]) < k + 1 for k in range(order)):
        raise TypeError(f"terms(y) must give {order!r} rows, row k = (φ_k(y), φ_k'(y), …, "
                        "φ_k^(k)(y)) for k = 0 … order − 1")
    values.update({f"terms(0)[{k}][{j}]": rows[k][j] for k in range(order)
                   for j in range(k + 1)})
    return values


def _check_protocol(read: Reader, kind: str, model,
                    stage: Callable[[str], None] = _quiet) -> None:
    """Read the protocol once, as the controllers will (:func:`_read_protocol`)."""
    try:
        values = _read_protocol(model, stage)
        stage("reading input_quantity")
        getattr(model, "input_quantity", None)
        stage("reading output_quantity")
        getattr(model, "output_quantity", None)
    except (AttributeError, TypeError) as error:
        raise read.error("controller.model.kind", f"{kind} does not implement the nominal-"
                         "model protocol: order, input_quantity, b, natural_frequency and "
                         "terms(y), or b, c, natural_frequency and a(y) for order 2 "
                         f"({_detail(error)})") from None
    except BaseException as error:  # noqa: BLE001 - the user's code, SystemExit included
        raise _failure(read, "controller.model", f"{kind} fails when its protocol "
                       "(b, natural_frequency, terms(0) or a(0)) is read", error) from None
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or \
                not math.isfinite(value):
            raise read.error("controller.model", f"{kind}: {name} must be a finite number, "
                             f"got {value!r}")
    if values["b"] == 0:
        raise read.error("controller.model", f"{kind}: b must not be 0 (the controller "
                         "divides by the input gain)")
    if values["natural_frequency"] <= 0:
        raise read.error("controller.model", f"{kind}: natural_frequency must be > 0 "
                         f"[rad/s], got {values['natural_frequency']!r}")


def user_model(read: Reader, kind: str, parameters: dict, folder: Path | None):
    """The user's nominal model named ``kind``, built with ``parameters`` and checked.

    When :data:`ISOLATION` holds a checker, it loads the model first (in a process of its
    own, under a timeout); then :func:`load_user_model` loads it here.

    Parameters
    ----------
    read : Reader
    kind : str
        ``package.module:Class``.
    parameters : dict
        The keys of ``[controller.model]`` beside ``kind``: numbers, the class's keyword
        arguments.
    folder : Path or None
        The scenario's folder, where the module may lie.

    Raises
    ------
    ScenarioError
        For anything the user's code raises but Ctrl-C (one line), a parameter that is
        not a number, a model that does not implement the protocol, or (with a checker)
        a model whose loading hangs or ends its process.
    """
    checker = ISOLATION.get()
    if checker is not None:
        checker(read, kind, parameters, folder)
    return load_user_model(read, kind, parameters, folder)


def load_user_model(read: Reader, kind: str, parameters: dict, folder: Path | None,
                    stage: Callable[[str], None] = _quiet):
    """:func:`user_model` in this process, whatever :data:`ISOLATION` holds.

    ``stage(what)`` is told each step before it runs ("importing", "constructing",
    "reading b", "calling a(0)", ...), and ``stage("module FILE")`` the module's file
    once imported: a checker in another process names where a hang is.
    """
    stage("importing")
    cls = _import_class(read, kind, folder)
    module = sys.modules.get(getattr(cls, "__module__", ""), None)
    stage(f"module {getattr(module, '__file__', None) or kind.partition(':')[0]}")
    values = {name: read.number(parameters, name, "controller.model",
                                unit=parameter_unit(cls, name)) for name in parameters}
    stage("constructing")
    try:
        model = cls(**values)
    except BaseException as error:  # noqa: BLE001 - the user's class says why, in one line
        raise _failure(read, "controller.model", f"{kind} rejects these parameters",
                       error) from None
    _check_protocol(read, kind, model, stage)
    return model
