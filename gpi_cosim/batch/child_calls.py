"""Code not ours, called in a process of its own: :class:`ChildCalls`.

An FMU file (or a system with one) and a user's ``module:Class`` model run code that may
crash the process (a segfault in ``fmi2Instantiate`` or ``fmi2DoStep``) or hang. Their
runs go to worker processes (:mod:`gpi_cosim.batch.auto`); what the command itself would
otherwise do with them goes here:

- :func:`simulate_isolated`, the loop of ``gpi-cosim run``;
- :class:`Isolated`, the plant's part of ``identify``, ``analyze``, ``export`` and
  ``report`` (identified, linearized, the export verified, a trace simulated again);
- :func:`check_isolated`, the checks before a sweep or a tune (each distinct FMU opened
  and checked against the runs' variables, :func:`~gpi_cosim.batch.run.check_plan`);
  :func:`checked_plan` chooses, here or there.

A :class:`ChildCalls` is a :class:`~gpi_cosim.batch.isolation.Child` (the protocol of the
sweeps' workers and of ``check``) that calls ``module:function(*args)`` for this process
and answers with what the call returned or raised (a :class:`GpiCosimError` stays one
line) and the warnings it raised (a non-conformant FMU read anyway), which this process
then shows as its own; ``--strict`` holds there. A crash or a hang past the timeout is
:class:`ChildFailedError`, which the callers turn into one line naming the FMU and the fix.

Imports: errors, batch.isolation; batch.run and sim.loop lazily and in the child.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback
import warnings

from gpi_cosim.batch.isolation import Child, Died, Message, TimedOut
from gpi_cosim.errors import STRICT, FmuError, GpiCosimError, ScenarioError

#: The child's program.
ENTRY = "gpi_cosim.batch.child_calls:serve"
#: The fix of a plant that crashed or hung the child.
FIX = ("run `gpi-cosim check` on the scenario: it tries each FMI call in a process of its "
       "own and says which one fails")
#: The same fix for an FMU or a system named on the command line.
FIX_FILE = FIX.replace("on the scenario", "on it")


class ChildFailedError(Exception):
    """The child died or did not answer in time; ``reason`` is one line saying which."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class ChildCalls:
    """A child process making calls for this one, started on first use and kept until
    :meth:`close` (a tune checks each design's plan in the same one, its plants open).

    Parameters
    ----------
    folder : str or None
        The scenario's folder, put on the child's ``sys.path`` (a user's model module
        beside the scenario then unpickles there).
    what : str
        How messages name the child, e.g. "the run's process".
    """

    def __init__(self, folder: str | None, what: str):
        self.folder, self.what = folder, what
        self.child: Child | None = None

    @classmethod
    def of(cls, scenario, what: str) -> ChildCalls:
        """The calls for ``scenario``'s code (its folder on the child's ``sys.path``)."""
        return cls(str(scenario.folder) if scenario.folder else None, what)

    def call(self, function: str, *args, timeout: float | None = None, **kwargs):
        """``function(*args, **kwargs)`` in the child (``"module:function"``); its value.

        Raises
        ------
        GpiCosimError
            Whatever the call raised there.
        ChildFailedError
            If the child died, or gave no answer within ``timeout`` [s] (it is killed).
        """
        if self.child is None or not self.child.alive:
            self.child = Child(ENTRY, (self.folder, STRICT.get()), what=self.what)
            self.child.start()
        self.child.send((function, args, kwargs))
        outcome = None
        try:
            outcome = self.child.receive(timeout)
        finally:  # a death, a hang or Ctrl-C: the call is abandoned, and so is the child
            if not isinstance(outcome, Message):
                self.child.kill()
                self.child = None
        if isinstance(outcome, Died | TimedOut):
            raise ChildFailedError(outcome.reason if isinstance(outcome, Died) else
                                   f"{self.what} gave no answer within "
                                   f"{outcome.seconds:g} s (a hang in the FMU?)")
        kind, value, caught = outcome.value
        for warning in caught:  # shown as this process's own, once each
            warnings.warn(warning, stacklevel=2)
        if kind == "bug":
            raise RuntimeError(f"{function} failed in {self.what}:\n{value}")
        if kind == "error":
            raise value
        return value

    def close(self) -> None:
        """End the child (it closes its plants), or kill it."""
        if self.child is not None:
            self.child.close()
            self.child = None


def serve(channel, init) -> None:
    """The child: ``init`` is (the scenario's folder, ``--strict``); then each message
    ``(function, args, kwargs)`` is answered ``(kind, value, warnings)``: ``("done", value, …)``,
    ``("error", GpiCosimError, …)`` or ``("bug", traceback text, …)``, until the parent
    closes the pipe."""
    folder, strict = init
    if folder and folder not in sys.path:
        sys.path.append(folder)
    STRICT.set(strict)
    try:
        while (message := channel.receive()) is not None:
            name, args, kwargs = message
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    answer = ("done", named(name)(*args, **kwargs))
                except GpiCosimError as error:
                    answer = ("error", error)
                except Exception:  # noqa: BLE001 - a bug of ours: its traceback, there
                    answer = ("bug", traceback.format_exc())
            channel.send((*answer, [w.message for w in caught]))
    finally:
        if _PLANTS:
            _PLANTS.pop().close()


def named(function: str):
    """The function ``"module:function"``, imported."""
    module, _, name = function.partition(":")
    return getattr(importlib.import_module(module), name)


class Isolated:
    """The calls of one command into a plant: made in one kept child process when the
    plant runs code not ours, else here (a context manager, which ends the child).

    Parameters
    ----------
    code : Scenario or path-like
        A scenario, whose calls are isolated if it runs code not ours
        (:func:`gpi_cosim.sim.loop.runs_user_code`), or an FMU or system file named on
        the command line (always isolated).
    what : str
        How messages name the child, e.g. "the identification's process".

    Examples
    --------
    >>> with Isolated(scenario, "the analysis's process") as isolated:  # doctest: +SKIP
    ...     lin = isolated("gpi_cosim.analysis.linearize:linearize_scenario", scenario, 0.0,
    ...                    during="while the plant was linearized")
    """

    def __init__(self, code, what: str):
        from gpi_cosim.sim.loop import runs_user_code

        self.code = code
        if isinstance(code, str | os.PathLike):
            self.calls: ChildCalls | None = ChildCalls(None, what)
        else:
            self.calls = ChildCalls.of(code, what) if runs_user_code(code) else None

    def __call__(self, function: str, *args, during: str, **kwargs):
        """``function(*args, **kwargs)`` (``"module:function"``), there or here.

        Raises
        ------
        FmuError, ScenarioError
            If the child dies or hangs ``during`` the call (e.g. "during the run"),
            naming the FMU file or the scenario's key and the fix; whatever the call
            raised.
        """
        if self.calls is None:
            return named(function)(*args, **kwargs)
        try:
            return self.calls.call(function, *args, **kwargs)
        except ChildFailedError as failed:
            problem = f"{failed.reason} {during}"
            if isinstance(self.code, str | os.PathLike):
                raise FmuError(problem, source=self.code, fix=FIX_FILE) from None
            raise _plant_error(self.code, problem) from None

    def __enter__(self) -> Isolated:
        return self

    def __exit__(self, *exc_info) -> None:
        if self.calls is not None:
            self.calls.close()


def simulate_isolated(scenario):
    """:func:`gpi_cosim.sim.loop.simulate` of ``scenario`` in a child process, for a run
    of code not ours (no timeout: a hang ends with Ctrl-C, as a run here).

    Raises
    ------
    FmuError, ScenarioError
        If the child dies (a crash in the FMU or the user's model), naming the FMU or
        the model.
    """
    with Isolated(scenario, "the run's process") as isolated:
        return isolated("gpi_cosim.sim.loop:simulate", scenario, during="during the run")


def check_isolated(plan, calls: ChildCalls | None = None, timeout: float | None = None):
    """:func:`~gpi_cosim.batch.run.check_plan` of ``plan`` in a child process (``calls``,
    kept by the caller, or one for this check); the plan's FMU files.

    Raises
    ------
    FmuError
        If the child dies or hangs past ``timeout`` [s] while it opens and checks the
        FMUs, naming the plant.
    """
    scenario = plan.scenario
    own = calls is None
    calls = calls or ChildCalls.of(scenario, "the check process")
    try:
        return calls.call("gpi_cosim.batch.child_calls:check_here", plan, timeout=timeout)
    except ChildFailedError as failed:
        raise _plant_error(scenario, f"{failed.reason} while its FMU was opened and "
                                     "checked") from None
    finally:
        if own:
            calls.close()


def checked_plan(plan):
    """:func:`~gpi_cosim.batch.run.check_plan` of ``plan`` here, or in a child process of
    its own for runs of code not ours (:func:`check_isolated`); the plan's FMU files."""
    from gpi_cosim.batch.run import check_plan

    return check_isolated(plan) if plan_runs_user_code(plan) else check_plan(plan)


#: The child's plants, opened by :func:`check_here` and kept for the next plans.
_PLANTS: list = []


def check_here(plan):
    """:func:`~gpi_cosim.batch.run.check_plan` on this (child) process's plants."""
    from gpi_cosim.batch.run import PlantCache, check_plan

    if not _PLANTS:
        _PLANTS.append(PlantCache())
    return check_plan(plan, _PLANTS[0])


def plan_runs_user_code(plan) -> bool:
    """Whether a plan's runs execute code not ours (:func:`gpi_cosim.sim.loop.runs_user_code`):
    its scenario's, or in a validated plan any of those of a distinct plant and nominal
    model (a tune's designs, not validated, share one plant)."""
    from gpi_cosim.sim.loop import runs_user_code

    return runs_user_code(plan.scenario) or plan.validated and any(
        runs_user_code(plan.scenario_of(index))
        for index in plan.first_runs_of(("plant", "controller")))


def _plant_error(scenario, problem: str) -> GpiCosimError:
    """The one line of code not ours that crashed or hung a child: the FMU's file and
    key, or the scenario's user model."""
    spec = scenario.plant
    if spec.fmu is not None:
        return FmuError(problem, source=spec.fmu, key="plant.fmu", fix=FIX)
    if spec.system is not None:
        return FmuError(problem, source=scenario.source, key="plant.system", fix=FIX)
    return ScenarioError(problem, source=scenario.source, key="controller.model.kind",
                         fix="run `gpi-cosim check` on the scenario, and fix the model's "
                         "module")
