"""Loading a user's plug-in model first in a process of its own, under a timeout.

A ``controller.model.kind = "package.module:Class"`` runs the user's code when the
scenario loads: the import, the constructor and the protocol read once
(:func:`gpi_cosim.config.plugin.load_user_model`). Whatever it raises is a one-line error
already, but code that hangs (in ``a(y)``, a property, the import) or aborts the process
(``os.abort()``, a crash in native code) would take the command with it.

:class:`ModelChecker` therefore loads each distinct model (kind, parameters, folder)
first in a :class:`~gpi_cosim.batch.isolation.Child`, the one child-process protocol that
sweeps and ``gpi-cosim check`` use, with the same timeout: one long-lived child per
command, asked once per distinct model. If it answers, the model loads here too; if it
hangs past the timeout or dies, the load ends with one line naming
``controller.model.kind``, the module, the step it was in and the fix.
:func:`isolated_models` puts a checker in :data:`gpi_cosim.config.plugin.ISOLATION` for
a block; the command line does so around every command.

Imports: errors, batch.isolation, batch.run (the default timeout), config (load, plugin).
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

from gpi_cosim.batch.isolation import Child, Died, Message
from gpi_cosim.batch.run import DEFAULT_TIMEOUT
from gpi_cosim.config.plugin import ISOLATION
from gpi_cosim.errors import ScenarioError

__all__ = ["ModelChecker", "isolated_models", "load_scenario_isolated"]

#: Seconds the checking process may take to start, before the user's code runs [s].
STARTUP_TIMEOUT = 120.0
#: The checking process's entry point (see :class:`gpi_cosim.batch.isolation.Child`).
_CHILD_ENTRY = "gpi_cosim.preflight.plugin_load:check_in_child"


def check_in_child(channel, init) -> None:
    """The checking process: ``("ready",)`` once its own imports are done, then for each
    ``(read, kind, parameters, folder)`` it receives, load the model, telling each stage,
    and answer ``("ok",)`` or ``("error", text)``."""
    import gpi_cosim.config.load  # noqa: F401 - what a user's model imports, before "ready"
    from gpi_cosim.config.plugin import load_user_model
    from gpi_cosim.errors import GpiCosimError

    def stage(what: str) -> None:
        channel.send(("stage", what))

    channel.send(("ready",))
    while (request := channel.receive()) is not None:
        try:
            load_user_model(*request, stage=stage)
            channel.send(("ok",))
        except GpiCosimError as error:
            channel.send(("error", str(error)))
        except KeyboardInterrupt:  # raised by the user's code itself
            channel.send(("interrupt",))


class ModelChecker:
    """Loads each distinct user model once in a child process under ``timeout`` [s].

    Parameters
    ----------
    timeout : float
        Seconds the import, construction and protocol read together may take.
    """

    def __init__(self, timeout: float = DEFAULT_TIMEOUT):
        self.timeout = timeout
        self.child: Child | None = None
        self.passed: set[tuple] = set()

    def __call__(self, read, kind: str, parameters: dict, folder: Path | None) -> None:
        """Load the model in the child; return when it loads or raises ScenarioError."""
        key = (kind, json.dumps(parameters, sort_keys=True, default=repr), str(folder))
        if key in self.passed:
            return
        if self.child is None or not self.child.alive:
            self._start(read)
        self.child.send((read, kind, parameters, folder))
        stage, module = "importing", kind.partition(":")[0]
        deadline = time.monotonic() + self.timeout
        while True:
            answer = self.child.receive(max(0.0, deadline - time.monotonic()))
            if not isinstance(answer, Message):
                self._end()
                raise self._failure(read, kind, module, stage, answer)
            what, *rest = answer.value
            if what == "stage" and rest[0].startswith("module "):
                module = rest[0].removeprefix("module ")
            elif what == "stage":
                stage = rest[0]
            elif what == "ok":
                self.passed.add(key)
                return
            elif what == "interrupt":
                raise KeyboardInterrupt
            else:
                raise ScenarioError(rest[0])

    def _start(self, read) -> None:
        """Start the child and wait until it is ready: its own start-up is not counted
        in the timeout (it may take seconds on a loaded machine)."""
        self.child = Child(_CHILD_ENTRY, None, what="the process loading the user's model")
        self.child.start()
        answer = self.child.receive(max(self.timeout, STARTUP_TIMEOUT))
        if not (isinstance(answer, Message) and answer.value == ("ready",)):
            self._end()
            how = answer.reason if isinstance(answer, Died) else "it did not answer"
            raise read.error("controller.model.kind", "the process that loads the user's "
                             f"model first could not start ({how})", "run `gpi-cosim check` "
                             "on the scenario")

    def _failure(self, read, kind: str, module: str, stage: str, answer) -> ScenarioError:
        where = f"{kind} (module {module})"
        if isinstance(answer, Died):
            how = f"died of {answer.signal}" if answer.signal else answer.reason
            return read.error("controller.model.kind", f"loading {where} ended the process "
                              f"while {stage} ({how})", "fix the model's module: gpi-cosim "
                              "run would end the same way")
        return read.error("controller.model.kind", f"loading {where} took more than "
                          f"{self.timeout:g} s: it hangs while {stage}", "fix the model's "
                          "module so that the import, the constructor, b, "
                          "natural_frequency and terms(y) or a(y) return")

    def _end(self) -> None:
        if self.child is not None:
            self.child.kill()
            self.child = None

    def close(self) -> None:
        """Let the child finish (it reads end of file), else kill it."""
        if self.child is not None:
            self.child.close(grace=2.0)
            self.child = None


@contextlib.contextmanager
def isolated_models(timeout: float | None = None):
    """A block in which every user model is loaded first by a :class:`ModelChecker`.

    Parameters
    ----------
    timeout : float, optional
        [s]; :data:`gpi_cosim.batch.run.DEFAULT_TIMEOUT` (60 s) by default, as
        ``gpi-cosim check`` and a sweep's runs.
    """
    checker = ModelChecker(DEFAULT_TIMEOUT if timeout is None else timeout)
    token = ISOLATION.set(checker)
    try:
        yield checker
    finally:
        ISOLATION.reset(token)
        checker.close()


def load_scenario_isolated(path, timeout: float = DEFAULT_TIMEOUT):
    """The scenario at ``path``, its user model (if any) loaded first in a child process.

    Raises
    ------
    GpiCosimError
        What :func:`~gpi_cosim.config.load.load_scenario` raises; ScenarioError naming
        ``controller.model.kind`` if the user's model ended or hung the loading process.
    """
    from gpi_cosim.config.load import load_scenario

    with isolated_models(timeout):
        return load_scenario(Path(path))
