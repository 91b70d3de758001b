"""Loading a scenario that names a user's plug-in model, first in a process of its own.

A ``controller.model.kind = "package.module:Class"`` runs the user's code when the
scenario loads. Whatever it raises is a one-line error already
(:mod:`gpi_cosim.config.plugin`), but code that aborts the process (``os.abort()``, a
crash in native code) takes the process with it. ``gpi-cosim check`` therefore loads
such a scenario in a :class:`~gpi_cosim.batch.isolation.Child` first: if that process
dies, the check ends with one line naming ``controller.model.kind`` and how it died;
if it loads, the scenario is loaded here too.

Imports: errors, batch.isolation, config.load.
"""

from __future__ import annotations

from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from gpi_cosim.batch.isolation import Child, Died, TimedOut
from gpi_cosim.errors import GpiCosimError, ScenarioError

__all__ = ["load_scenario_isolated", "names_user_model"]

#: The loading process's entry point (see :class:`gpi_cosim.batch.isolation.Child`).
_CHILD_ENTRY = "gpi_cosim.preflight.plugin_load:load_in_child"


def names_user_model(path: Path) -> bool:
    """Whether a scenario file names a ``module:Class`` model (or sweeps one)."""
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # load_scenario reports it
    controller = data.get("controller")
    model = controller.get("model") if isinstance(controller, dict) else None
    kind = model.get("kind") if isinstance(model, dict) else None
    return (isinstance(kind, str) and ":" in kind) or "controller.model.kind" in text


def load_in_child(channel, init: str) -> None:
    """The loading process: load the scenario ``init`` and answer ``"loaded"``, whether
    it loads or raises (the parent loads it again, and reports the error itself)."""
    from gpi_cosim.config.load import load_scenario

    try:
        load_scenario(init)
    except GpiCosimError:
        pass
    channel.send("loaded")


def load_scenario_isolated(path, timeout: float = 60.0):
    """The scenario at ``path``, loaded first in a child process if it names a user model.

    Raises
    ------
    GpiCosimError
        What :func:`~gpi_cosim.config.load.load_scenario` raises; ScenarioError if the
        user's model ended or hung the loading process.
    """
    from gpi_cosim.config.load import load_scenario

    path = Path(path)
    if names_user_model(path):
        child = Child(_CHILD_ENTRY, str(path), what="the process loading the scenario")
        child.start()
        try:
            answer = child.receive(timeout)
        finally:
            child.kill()
        if isinstance(answer, Died):
            how = f"died of {answer.signal}" if answer.signal else answer.reason
            raise ScenarioError(f"{path}: controller.model.kind: loading the user's model "
                                f"ended the process ({how}); fix the model's module: "
                                "gpi-cosim run would end the same way")
        if isinstance(answer, TimedOut):
            raise ScenarioError(f"{path}: controller.model.kind: loading the user's model "
                                f"took more than {timeout:g} s; fix the model's module")
    return load_scenario(path)
