"""``gpi-cosim run`` of code not ours, in a process of its own: :func:`simulate_isolated`.

A run whose plant is an FMU file (or a system with one) or whose model is a user's
``module:Class`` (:func:`~gpi_cosim.sim.loop.runs_user_code`) executes code that may
crash the process: in the command's own process a segfault in the FMU would leave the
shell's "Segmentation fault" and nothing else. So the run goes to a
:class:`~gpi_cosim.batch.isolation.Child` (the protocol of the sweeps' workers and of
``check``), and a crash is one line naming the FMU and the fix. What the run gives back
is what it gives here: its result (trace, metrics, verdict), the warnings it raised (a
non-conformant FMU read anyway, shown by the command as its own) and its errors (an FMI
error status mid-run, as one line). ``--strict`` holds there too. There is no timeout,
as for a run here: a hang ends with Ctrl-C, which kills the child.

Imports: errors, batch.isolation; sim.loop in the child.
"""

from __future__ import annotations

import sys
import traceback
import warnings

from gpi_cosim.batch.isolation import Child, Died
from gpi_cosim.errors import STRICT, FmuError, GpiCosimError

#: The child's program.
ENTRY = "gpi_cosim.cli.isolated_run:serve"


def simulate_isolated(scenario):
    """:func:`gpi_cosim.sim.loop.simulate` of ``scenario`` in a child process.

    Returns
    -------
    SimulationResult

    Raises
    ------
    FmuError
        If the child dies (a crash in the FMU or the user's code), naming the plant.
    GpiCosimError
        Whatever the run raised there.
    """
    folder = str(scenario.folder) if scenario.folder else None
    child = Child(ENTRY, (folder, STRICT.get()), what="the run's process")
    child.start()
    try:
        child.send(scenario)
        outcome = child.receive(None)
    finally:
        child.kill()
    if isinstance(outcome, Died):
        spec = scenario.plant
        where = ("plant.fmu", spec.fmu) if spec.fmu is not None else \
            ("plant.system", None) if spec.system is not None else ("controller.model", None)
        raise FmuError(f"{outcome.reason} during the run", source=where[1] or scenario.source,
                       key=where[0], fix="run `gpi-cosim check` on the scenario: it tries "
                       "each FMI call in a process of its own and says which one fails")
    kind, value, caught = outcome.value
    for warning in caught:  # shown as the command's own, once each
        warnings.warn(warning, stacklevel=2)
    if kind == "bug":
        raise RuntimeError(f"the run failed in its process:\n{value}")
    if kind == "error":
        raise value
    return value


def serve(channel, init) -> None:
    """The child: ``init`` is (the scenario's folder, ``--strict``); it reads the scenario
    (a user's model module beside it importable), runs it and answers ``(kind, value,
    warnings)``: ``("done", result, …)``, ``("error", GpiCosimError, …)`` or ``("bug",
    traceback text, …)``."""
    folder, strict = init
    if folder and folder not in sys.path:
        sys.path.append(folder)
    STRICT.set(strict)
    scenario = channel.receive()
    from gpi_cosim.sim.loop import simulate

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            answer = ("done", simulate(scenario))
        except GpiCosimError as error:
            answer = ("error", error)
        except Exception:  # noqa: BLE001 - a bug of ours: its traceback for the command
            answer = ("bug", traceback.format_exc())
    channel.send((*answer, [w.message for w in caught]))
