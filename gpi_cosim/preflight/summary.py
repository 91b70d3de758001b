"""What the sweep engine can and cannot do with an FMU, from its check results.

:func:`sweep_summary` reads the results' :class:`~gpi_cosim.preflight.results.CheckCode`
and status (never their text) and the FMU's capability flags, and returns the lines
that end ``gpi-cosim check``'s report.

Imports: preflight.results, preflight.inspect.
"""

from __future__ import annotations

from gpi_cosim.preflight.inspect import FmuDescription
from gpi_cosim.preflight.results import CheckCode, CheckResult

__all__ = ["sweep_summary"]

#: Codes of a check during which the FMU took the check process down with it.
_FATAL = frozenset({CheckCode.CRASHED, CheckCode.HUNG})


def _fatal_lines(fatal: list[CheckResult]) -> list[str]:
    """A line for each check during which the FMU crashed or hung."""
    lines = []
    for c in fatal:
        if c.code == CheckCode.HUNG:
            lines.append(f"hangs during the {c.name} check: sweep it only with --timeout, "
                         "which kills and records hung runs")
        else:
            lines.append(f"crashes the process during the {c.name} check: only the process "
                         "executor (the default) survives it, recording such runs as failed; "
                         "never use --serial")
    return lines


def _reset_lines(reset: CheckResult | None, fatal: list[CheckResult]) -> list[str]:
    if reset is None:
        return []
    if reset.status == "pass":
        return ["reset works: a sweep worker keeps one instance and resets it between runs"]
    if reset.status == "fail" and reset.code == CheckCode.NO_RESET:
        return ["no reset: the sweep re-instantiates each run (slower, same results)"]
    if reset.status == "fail" and reset.blocking and reset not in fatal:
        return ["reset does not restore the initial state: results after the first run "
                "of a worker would be wrong"]
    return []


def _parameter_lines(parameters: CheckResult | None, fatal: list[CheckResult]) -> list[str]:
    if parameters is None:
        return []
    if parameters.status == "pass":
        return [f"tunable parameters can jump mid-run ({parameters.data.get('parameter')}"
                "): parameter events and their sweeps work"]
    if parameters.status == "fail" and parameters not in fatal:
        return ["tunable parameters cannot be changed mid-run: no [[events]]; sweep them "
                "as start values (plant.parameters) instead"]
    if parameters.status == "skip" and parameters.code == CheckCode.NO_TUNABLE_PARAMETER:
        return ["no tunable parameters: no [[events]]; sweep start values "
                "(plant.parameters) instead"]
    return []


def _repeatability_lines(determinism: CheckResult | None, leaks: CheckResult | None,
                         fatal: list[CheckResult]) -> list[str]:
    lines = []
    if determinism and determinism.status == "pass":
        lines.append("deterministic: a run repeats exactly, so sweep results are reproducible")
    elif determinism and determinism.status == "fail" and determinism not in fatal:
        lines.append("not deterministic: repeated runs differ, so sweep results are not "
                     "reproducible")
    if leaks and leaks.status == "fail" and leaks not in fatal:
        lines.append(f"leaks about {leaks.data['rss_growth_per_instance'] / 1e3:.0f} kB per "
                     "instance: long sweeps should restart their workers now and then")
    return lines


def _flag_lines(description: FmuDescription | None, interface: str) -> list[str]:
    """What the capability flags of the checked interface mean for a sweep."""
    if description is None:
        return []
    part = description.interface(interface) if interface in ("cs", "me") else None
    flags = part.flags if part else {}
    lines = []
    if flags.get("canBeInstantiatedOnlyOncePerProcess"):
        lines.append("one instance per process: each sweep worker process holds one plant")
    if flags.get("needsExecutionTool"):
        lines.append("needs its execution tool: install it on every sweep worker")
    if interface == "cs" and flags.get("canHandleVariableCommunicationStepSize") is False:
        lines.append("fixed communication step: keep sample_period/substeps equal to the "
                     "FMU's step")
    return lines


def sweep_summary(description: FmuDescription | None, interface: str,
                  checks: list[CheckResult]) -> list[str]:
    """What the sweep engine can and cannot do, from the checks and the flags.

    Parameters
    ----------
    description : FmuDescription or None
        None when the model description is unreadable.
    interface : {"cs", "me", "auto"}
        The interface checked.
    checks : list of CheckResult

    Returns
    -------
    list of str
        One line each; the last says whether the FMU is usable.
    """
    by = {c.name: c for c in checks}
    fatal = [c for c in checks if c.status == "fail" and c.code in _FATAL]
    lines = _fatal_lines(fatal)
    if interface == "me":
        lines.append("Model Exchange: runs are integrated by CVODE on the controller's grid "
                     "(from C by the native engine, events located there too; through fmpy "
                     "with simulation.engine = \"python\")")
    elif interface == "cs":
        lines.append("Co-Simulation: the FMU's own solver steps it")
    lines += _reset_lines(by.get("reset"), fatal)
    lines += _parameter_lines(by.get("parameters"), fatal)
    lines += _repeatability_lines(by.get("determinism"), by.get("leaks"), fatal)
    lines += _flag_lines(description, interface)
    blocking = [c.name for c in checks if c.status == "fail" and c.blocking]
    if blocking:
        lines.append(f"NOT usable: {', '.join(blocking)} failed")
    else:
        lines.append("usable in the loop and in sweeps")
    return lines
