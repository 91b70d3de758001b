"""What ``gpi-cosim check`` is asked and what it finds: the options, coded check results,
the report and its text.

:class:`CheckOptions` travel to the check process as they are. Each check returns a
:class:`CheckResult` whose :class:`CheckCode` says what happened: code (the summary, the
exit status) decides on the code, never on the human ``reason``. A :class:`CheckReport`
holds all results of one FMU and :func:`format_report` turns it into the text ``check``
prints; ``--json`` prints :meth:`CheckReport.to_dict`.

Imports: nothing of gpi_cosim at run time (plain data; config.schema for types).
"""

from __future__ import annotations

import enum
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gpi_cosim.config.schema import Scenario

__all__ = ["CHECK_NAMES", "CheckOptions", "CheckCode", "CheckResult", "CheckReport",
           "format_report"]

#: The runtime checks, in the order the check process runs them (after ``validation``).
CHECK_NAMES = ("variables", "step", "reset", "parameters", "determinism", "leaks")


@dataclass(frozen=True)
class CheckOptions:
    """How ``check`` runs an FMU.

    Attributes
    ----------
    interface : {"auto", "cs", "me"}
    step_size : float
        Communication step h [s]: the smallest a run will use.
    steps : int
        Communication steps of each trace.
    start_time : float
        [s].
    start_values : dict of str to float
        Start values and parameters by FMU name, set before initialization.
    scenario : Scenario or None
        The scenario whose FMU is checked (None for an FMU alone). Its loop variables
        (``plant.roles``) and every perturbation's targets are checked against the FMU
        (through :data:`gpi_cosim.perturbations.PERTURBATIONS`), and its first parameter
        jump is the change set mid-run (at half the trace). Without one, the first
        tunable parameter with a nonzero start is set to 1.5 times its start.
    source : str
        The scenario file (quoted in messages), or the FMU.
    leak_cycles : int
        Instantiate/free cycles of the leak check.
    leak_limit : float
        Growth of the resident set size [bytes] per instance that fails the leak check.
    timeout : float
        Seconds one check may take before it is recorded as a hang.
    max_unpacked_size : int or None
        The most bytes the FMU archive may unpack to (the scenario's
        ``plant.max_unpacked_size``); None for the default, 1 GiB.
    """

    interface: str = "auto"
    step_size: float = 1e-3
    steps: int = 200
    start_time: float = 0.0
    start_values: dict = field(default_factory=dict)
    scenario: Scenario | None = None
    source: str = ""
    leak_cycles: int = 100
    leak_limit: float = 50e3
    timeout: float = 60.0
    max_unpacked_size: int | None = None


class CheckCode(str, enum.Enum):
    """What a check found; ``--json`` prints the value as ``"code"``."""

    #: The check passed.
    PASSED = "passed"
    #: Not run: an earlier check failed, or the check process ended early.
    NOT_RUN = "not_run"
    #: ``variables`` without a scenario: nothing to match.
    NO_SCENARIO = "no_scenario"
    #: fmpy's validation found problems, but gpi-cosim can read the FMU.
    VALIDATION_PROBLEMS = "validation_problems"
    #: The model description cannot be read: nothing else runs.
    INVALID_DESCRIPTION = "invalid_description"
    #: The check raised an error (a missing variable, a failed FMI call, …).
    ERROR = "error"
    #: The FMU has no floating-point output for the loop to measure.
    NO_OUTPUT = "no_output"
    #: An output became NaN or infinite.
    NOT_FINITE = "not_finite"
    #: A signal (e.g. SIGSEGV) ended the check process.
    CRASHED = "crashed"
    #: The check process exited with a nonzero status.
    EXITED = "exited"
    #: No answer within the timeout: the FMU hangs.
    HUNG = "hung"
    #: ``fmiXReset`` fails; re-instantiating gives the same trace.
    NO_RESET = "no_reset"
    #: The run after a reset differs from the first.
    RESET_DIFFERS = "reset_differs"
    #: The FMU has no tunable floating-point parameter.
    NO_TUNABLE_PARAMETER = "no_tunable_parameter"
    #: Setting a tunable parameter mid-run failed.
    PARAMETER_NOT_SET = "parameter_not_set"
    #: A parameter set mid-run reads back another value.
    PARAMETER_NOT_READ_BACK = "parameter_not_read_back"
    #: The run differs before the parameter was set.
    PARAMETER_EARLY_EFFECT = "parameter_early_effect"
    #: A fresh instance gives another trace.
    NOT_DETERMINISTIC = "not_deterministic"
    #: The resident memory grows with every instance.
    LEAKS = "leaks"


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one check.

    Attributes
    ----------
    name : str
        ``validation`` or one of :data:`CHECK_NAMES`.
    status : {"pass", "fail", "skip"}
    reason : str
        One line, for people.
    blocking : bool
        A failure that makes the FMU unusable (``check`` exits 1).
    data : dict
        Numbers behind the reason (e.g. ``rss_growth_per_instance`` [bytes]).
    code : CheckCode
        What happened, for code (keyword only).
    """

    name: str
    status: str
    reason: str
    blocking: bool = False
    data: dict = field(default_factory=dict)
    code: CheckCode = field(kw_only=True)


@dataclass(frozen=True)
class CheckReport:
    """All checks of one FMU, and what the sweep engine can do with it.

    Attributes
    ----------
    target : str
        The FMU or scenario checked.
    fmu : str
    interface : str
        The interface checked, ``"cs"`` or ``"me"`` (``"auto"`` if it never opened).
    step_size : float
        [s].
    checks : tuple of CheckResult
    summary : tuple of str
        What the sweep engine can and cannot do with the FMU.
    """

    target: str
    fmu: str
    interface: str
    step_size: float
    checks: tuple[CheckResult, ...]
    summary: tuple[str, ...]

    @property
    def usable(self) -> bool:
        """True unless a blocking check failed."""
        return not any(c.status == "fail" and c.blocking for c in self.checks)

    def result(self, name: str) -> CheckResult | None:
        """The check called ``name``, or None."""
        return next((c for c in self.checks if c.name == name), None)

    def to_dict(self) -> dict:
        """Plain data for ``--json``; each check's ``code`` is its string value."""
        data = asdict(self)
        data["checks"] = [{**check, "code": CheckCode(check["code"]).value}
                          for check in data["checks"]]
        data["summary"] = list(data["summary"])
        data["usable"] = self.usable
        return data


def format_report(report: CheckReport) -> str:
    """The text ``gpi-cosim check`` prints for a :class:`CheckReport`."""
    lines = [f"{report.target}" + (f" (FMU {report.fmu})" if report.target != report.fmu
                                   else ""),
             f"  interface {report.interface}, h = {report.step_size:g} s"]
    width = max(len(c.name) for c in report.checks)
    for c in report.checks:
        lines.append(f"  {c.status:<4}  {c.name:<{width}}  {c.reason}")
    lines.append("what the sweep engine can do with it:")
    lines += [f"  - {line}" for line in report.summary]
    return "\n".join(lines)
