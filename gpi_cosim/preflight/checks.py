"""Preflight-check an FMU (``gpi-cosim check``): run it as the loop and the sweeps will.

The checks run the FMU through :class:`gpi_cosim.fmi.plant.Plant`:

=============  ===========================================================================
validation     fmpy's full validation (``fmpy.validation.validate_fmu``), in the words of
               :func:`gpi_cosim.fmi.description.validation_problems`
variables      (scenario only) the loop's variables exist, have the right causality and a
               unit convertible to SI; every perturbation kind checks its targets
               (:func:`gpi_cosim.perturbations.check_perturbations`)
step           instantiate, initialize and step at the smallest communication period
reset          start the same instance again: the trace must repeat exactly
parameters     set a tunable parameter mid-run and read it back
determinism    a fresh instance gives the same trace
leaks          100 instantiate/free cycles; the resident memory must not grow
=============  ===========================================================================

Everything that calls into the FMU runs in a check process, a
:class:`gpi_cosim.batch.isolation.Child` running :func:`run_checks`, so that a segfault
or a hang in the FMU is reported as a failed check instead of killing ``check``. The
child receives ``{"fmu", "options"}`` and sends ``{"start": name}`` before each check,
``{"interface": "cs"}`` once the FMU is open, ``{"result": CheckResult}`` after each
check and ``{"done": True}`` at the end. The parent (:func:`check_fmu`,
:func:`gpi_cosim.preflight.target.check_target`) gives each check
``CheckOptions.timeout`` seconds from its start.
Each result carries a :class:`~gpi_cosim.preflight.results.CheckCode`; the report ends
with :func:`gpi_cosim.preflight.summary.sweep_summary`.

Examples
--------
>>> report = check_fmu("SingleLinkManipulator_fmi2.fmu")                # doctest: +SKIP
>>> report.usable                                                       # doctest: +SKIP
True

Imports: errors, batch.isolation, batch.plan (plan_sweep), fmi.plant, fmi.description, fmi.roles,
fmi.archive (the archive's checks), fmi.build, models.base (the input quantity), perturbations (the
registry's checks), preflight.inspect,
preflight.plugin_load (the scenario), preflight.results, preflight.summary.
"""

from __future__ import annotations

import math
import threading
import time
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from gpi_cosim.batch.isolation import Child, Died, TimedOut
from gpi_cosim.errors import STRICT, FmuError, GpiCosimError
from gpi_cosim.fmi.roles import is_float64
from gpi_cosim.models.base import input_quantity, output_quantity
from gpi_cosim.preflight.inspect import FmuDescription, as_number, describe_fmu
from gpi_cosim.preflight.results import (
    CHECK_NAMES,
    CheckCode,
    CheckOptions,
    CheckReport,
    CheckResult,
)
from gpi_cosim.preflight.summary import sweep_summary

__all__ = ["CheckOptions", "CheckResult", "CheckReport", "check_fmu",
           "default_options", "run_checks"]

#: The check process's entry point (see :class:`gpi_cosim.batch.isolation.Child`).
_CHILD_ENTRY = "gpi_cosim.preflight.checks:run_checks"

#: Checks whose error makes the FMU unusable.
_BLOCKING = ("variables", "step", "reset", "determinism")


# ----------------------------------------------------------------------------------------
# the runtime checks (run in the check process)


def _traced_run(plant, options: CheckOptions, outputs: list[str], inputs: list[str],
                starts: list[float], set_at: tuple[int, dict] | None = None) -> list[list[float]]:
    """Start ``plant`` and step it, exciting every input; the outputs after each step.

    Each input follows ``start + A sin(2π k/steps)`` with ``A = 0.01 max(1, |start|)``,
    so the trace moves whatever the FMU's equilibrium.
    """
    from gpi_cosim.fmi.plant import FMI_FAILURE

    plant.start(dict(options.start_values), options.start_time)
    read, out = plant.reader(outputs) if outputs else (None, [])
    write, inp = plant.writer(inputs) if inputs else (None, [])
    step = plant.stepper()
    h, t0 = options.step_size, options.start_time
    amplitude = [0.01 * max(1.0, abs(s)) for s in starts]
    trace = []
    for k in range(options.steps):
        t = t0 + k * h
        if set_at is not None and k == set_at[0]:
            plant.set_parameters(set_at[1], t)
        if write is not None:
            for i, (s, a) in enumerate(zip(starts, amplitude, strict=True)):
                inp[i] = s + a * math.sin(2.0 * math.pi * k / options.steps)
            if write() >= FMI_FAILURE:
                raise plant.fail(f"writing inputs at t = {t:.6g} s", FMI_FAILURE)
        status = step(t, h)
        if status >= FMI_FAILURE:
            raise plant.fail(f"doStep at t = {t:.6g} s", status)
        if read is not None:
            if read() >= FMI_FAILURE:
                raise plant.fail(f"reading outputs at t = {t + h:.6g} s", FMI_FAILURE)
            trace.append(list(out))
    return trace


def _difference(a: list[list[float]], b: list[list[float]]) -> float:
    """Largest absolute difference of two traces (inf if their shapes differ, NaN-aware)."""
    if len(a) != len(b):
        return math.inf
    worst = 0.0
    for row_a, row_b in zip(a, b, strict=True):
        for x, y in zip(row_a, row_b, strict=True):
            if x != y and not (math.isnan(x) and math.isnan(y)):
                worst = max(worst, abs(x - y) if math.isfinite(x - y) else math.inf)
    return worst


def _rss() -> int:
    import psutil

    return psutil.Process().memory_info().rss


class _Checker:
    """The runtime checks, in order, each reported through ``emit(message)``."""

    def __init__(self, fmu: str, options: CheckOptions, emit):
        self.fmu = fmu
        self.options = options
        self.emit = emit
        self.plant = None
        self.base = None

    def result(self, name, status, reason, blocking=False, *, code: CheckCode, **data):
        self.emit({"result": CheckResult(name, status, reason, blocking, data, code=code)})

    def run(self) -> None:
        from gpi_cosim.fmi.plant import Plant

        for name in CHECK_NAMES:
            self.emit({"start": name})
            if name == "variables" and self.options.scenario is None:
                self.result(name, "skip", "no scenario: nothing to match",
                            code=CheckCode.NO_SCENARIO)
                continue
            if name != "variables" and name != "step" and self.base is None:
                self.result(name, "skip", "not run: the FMU did not step",
                            code=CheckCode.NOT_RUN)
                continue
            try:
                if name in ("variables", "step") and self.plant is None:
                    self.plant = Plant(self.fmu, interface=self.options.interface,
                                       instance_name="check",
                                       max_unpacked_size=self.options.max_unpacked_size)
                    self.emit({"interface": self.plant.interface})
                getattr(self, f"check_{name}")()
            except GpiCosimError as error:
                self.result(name, "fail", error.line(), name in _BLOCKING,
                            code=CheckCode.ERROR)
                if name in ("variables", "step"):
                    self.base = None
        if self.plant is not None:
            self.plant.close()

    # --- the checks ---------------------------------------------------------------------
    def _signals(self):
        md = self.plant.description
        floats = [v for v in md.modelVariables if is_float64(v)]  # what Float64 calls reach
        self.outputs = [v.name for v in floats if v.causality == "output"]
        self.inputs = [v.name for v in floats if v.causality == "input"]
        self.input_starts = [float(v.start) if v.start is not None else 0.0
                             for v in floats if v.causality == "input"]

    def trace(self, plant=None, set_at=None):
        return _traced_run(plant or self.plant, self.options, self.outputs, self.inputs,
                           self.input_starts, set_at)

    def check_variables(self):
        """The loop's variables, then every perturbation kind's targets (the registry)."""
        from gpi_cosim.perturbations import check_perturbations

        scenario, source = self.options.scenario, self.options.source
        roles = scenario.plant.roles
        model = scenario.controller.model
        self.plant.check_roles(roles, source, input_quantity(model), output_quantity(model))
        self.plant.check_settable(scenario.plant.parameters, source)
        check_perturbations(self.plant, scenario)
        self.result("variables", "pass", f"input {roles.input}, output {roles.output}"
                    " found, with units convertible to SI", code=CheckCode.PASSED)

    def check_step(self):
        self._signals()
        if not self.outputs:
            self.result("step", "fail", f"{self.fmu}: the FMU has no Float64 output for the "
                        "loop to measure", True, code=CheckCode.NO_OUTPUT)
            return
        begin = time.perf_counter()
        self.base = self.trace()
        elapsed = time.perf_counter() - begin
        finite = all(math.isfinite(x) for row in self.base for x in row)
        o = self.options
        span = f"{o.steps} steps of h = {o.step_size:g} s ({self.plant.interface.upper()})"
        if not finite:
            self.base = None
            self.result("step", "fail", f"{self.fmu}: an output became NaN or infinite "
                        f"within {span}", True, code=CheckCode.NOT_FINITE)
            return
        self.result("step", "pass", f"{span}: outputs finite, {elapsed / o.steps * 1e6:.0f} "
                    "µs per step", per_step=elapsed / o.steps, code=CheckCode.PASSED)

    def check_reset(self):
        log = self.plant.log.messages
        log.clear()  # if the restart's fmiXReset fails, its message is then the first
        again = self.trace()
        reset = self.plant.can_reset
        difference = _difference(self.base, again)
        if difference != 0.0:
            self.result("reset", "fail", f"the second run differs from the first by up to "
                        f"{difference:.3g}: the instance keeps state across a restart", True,
                        can_reset=reset, difference=difference, code=CheckCode.RESET_DIFFERS)
        elif not reset:
            message = log[0] if log else "fmiReset failed"
            self.result("reset", "fail", f"no reset ({message.strip()}); re-instantiating "
                        "gives the same trace", False, can_reset=False,
                        code=CheckCode.NO_RESET)
        else:
            self.result("reset", "pass", "reset, then the same run again: identical trace",
                        can_reset=True, code=CheckCode.PASSED)

    def _jump(self):
        """The scenario's first parameter jump, or None."""
        scenario = self.options.scenario
        events = scenario.events if scenario is not None else ()
        return events[0] if events else None

    def _tunable_parameter(self):
        if self._jump() is not None:
            return self._jump().parameter
        tunable = [v for v in self.plant.description.modelVariables
                   if v.causality == "parameter" and v.variability == "tunable"
                   and is_float64(v)]
        nonzero = [v for v in tunable if _readable(v.start) not in (None, 0.0)]
        chosen = (nonzero or tunable or [None])[0]
        return chosen.name if chosen is not None else None

    def _parameter_change(self, name: str) -> tuple[float, float]:
        """``(start, new)``: the parameter's value before and after the mid-run change."""
        start = self.options.start_values.get(name)
        if start is None:  # an unreadable start ("0,5") counts as none
            start = _readable(self.plant.variable(name).start) or 0.0
        new = 1.5 * start if start else 0.1
        if self._jump() is not None:
            new = self._jump().new_value(start)
        return start, new

    def check_parameters(self):
        name = self._tunable_parameter()
        if name is None:
            self.result("parameters", "skip", "the FMU has no tunable Float64 parameter",
                        code=CheckCode.NO_TUNABLE_PARAMETER)
            return
        start, new = self._parameter_change(name)
        half = self.options.steps // 2
        t = self.options.start_time + half * self.options.step_size
        try:
            changed = self.trace(set_at=(half, {name: new}))
            read_back = self.plant.get([name])[0]
        except FmuError as error:
            self.result("parameters", "fail", f"setting {name} mid-run failed: "
                        f"{error.line()}", parameter=name,
                        code=CheckCode.PARAMETER_NOT_SET)
            return
        if read_back != new:
            self.result("parameters", "fail", f"set {name} = {new:g} at t = {t:g} s, but it "
                        f"reads back {read_back:g}", parameter=name,
                        code=CheckCode.PARAMETER_NOT_READ_BACK)
            return
        before = _difference(self.base[:half], changed[:half])
        after = _difference(self.base[half:], changed[half:])
        effect = "the outputs changed after it" if after > 0 else \
            "no effect on the outputs seen"
        if before != 0.0:
            self.result("parameters", "fail", f"the run before setting {name} already "
                        f"differs by {before:.3g}", parameter=name,
                        code=CheckCode.PARAMETER_EARLY_EFFECT)
            return
        self.result("parameters", "pass", f"set {name} {start:g} -> {new:g} at t = {t:g} s, "
                    f"read back; {effect}", parameter=name, code=CheckCode.PASSED)

    def check_determinism(self):
        from gpi_cosim.fmi.plant import Plant

        self.plant.close()
        self.plant = None
        self.plant = Plant(self.fmu, interface=self.options.interface, instance_name="check",
                           max_unpacked_size=self.options.max_unpacked_size)
        difference = _difference(self.base, self.trace())
        if difference != 0.0:
            self.result("determinism", "fail", f"a fresh instance differs from the first by "
                        f"up to {difference:.3g}", False, difference=difference,
                        code=CheckCode.NOT_DETERMINISTIC)
        else:
            self.result("determinism", "pass", "a fresh instance gives the identical trace",
                        code=CheckCode.PASSED)

    def check_leaks(self):
        """Instantiate/free cycles; the per-instance growth of the resident set size is
        measured over the second half, after the allocator has settled."""
        import gc

        plant = self.plant
        plant.can_reset = False  # every start() now frees and instantiates again
        cycles = self.options.leak_cycles
        warmup = cycles // 2
        options, self.options = self.options, replace(self.options, steps=1)
        try:
            for _ in range(warmup):
                self.trace()
            gc.collect()
            before = _rss()
            for _ in range(cycles - warmup):
                self.trace()
            gc.collect()
            after = _rss()
        finally:
            self.options = options
        growth = (after - before) / max(1, cycles - warmup)
        data = {"cycles": cycles, "rss_growth_per_instance": growth,
                "rss_before": before, "rss_after": after}
        text = (f"{cycles} instantiate/free cycles: resident memory {growth / 1e3:+.1f} kB "
                f"per instance over the last {cycles - warmup} "
                f"(limit {options.leak_limit / 1e3:g} kB)")
        if growth > options.leak_limit:
            self.result("leaks", "fail", text, False, **data, code=CheckCode.LEAKS)
        else:
            self.result("leaks", "pass", text, **data, code=CheckCode.PASSED)


def run_checks(channel, init: dict) -> None:
    """The check process's entry point (:class:`gpi_cosim.batch.isolation.Child`).

    Parameters
    ----------
    channel : gpi_cosim.batch.isolation.Channel
        Where the messages go (see the module docstring).
    init : dict
        ``{"fmu": str, "options": CheckOptions}``.
    """
    _Checker(init["fmu"], init["options"], channel.send).run()
    channel.send({"done": True})


# ----------------------------------------------------------------------------------------
# the parent


@dataclass
class _Session:
    """What the parent has heard from the check process so far."""

    results: dict[str, CheckResult] = field(default_factory=dict)
    running: str | None = None
    interface: str | None = None
    #: Why the process ended early, ``(reason, code)``; None if it finished.
    failure: tuple[str, CheckCode] | None = None


def _listen(child: Child, timeout: float) -> _Session:
    """Read the check process's messages until it is done, dies or a check hangs.

    Each check may take ``timeout`` [s] from its ``{"start": name}`` message.
    """
    session = _Session()
    deadline = time.monotonic() + timeout
    while True:
        outcome = child.receive(max(0.0, deadline - time.monotonic()))
        if isinstance(outcome, TimedOut):
            session.failure = (f"no answer within {timeout:g} s: the FMU hangs",
                               CheckCode.HUNG)
            return session
        if isinstance(outcome, Died):
            if outcome.exit_code != 0:
                session.failure = (outcome.reason, CheckCode.CRASHED if outcome.signal
                                   else CheckCode.EXITED)
            return session
        message = outcome.value
        if "start" in message:
            session.running = message["start"]
            deadline = time.monotonic() + timeout
        elif "interface" in message:
            session.interface = message["interface"]
        elif "result" in message:
            session.results[message["result"].name] = message["result"]
            session.running = None
        elif message.get("done"):
            session.running = None
            return session


def _run_child(fmu: Path, options: CheckOptions) -> tuple[list[CheckResult], str | None]:
    """Run the runtime checks in a check process; a crash or hang fails the running check.

    Returns
    -------
    results : list of CheckResult
        One per name in :data:`~gpi_cosim.preflight.results.CHECK_NAMES`.
    interface : str or None
        The interface the check process opened.
    """
    child = Child(_CHILD_ENTRY, {"fmu": str(fmu), "options": options},
                  what="the check process")
    child.start()
    try:
        session = _listen(child, options.timeout)
    except BaseException:  # Ctrl-C
        child.kill()
        raise
    if session.failure is None:
        child.close()  # it has freed its FMU: let it exit
    else:
        child.kill()  # it crashed or hangs
    out = []
    for name in CHECK_NAMES:
        if name in session.results:
            out.append(session.results[name])
        elif session.failure is not None and name == session.running:
            reason, code = session.failure
            out.append(CheckResult(name, "fail", reason, True, code=code))
        elif session.failure is not None:
            out.append(CheckResult(name, "skip", "not run: the check process ended early",
                                   code=CheckCode.NOT_RUN))
        else:
            out.append(CheckResult(name, "skip", "not run", code=CheckCode.NOT_RUN))
    return out, session.interface


#: fmpy's validation compiles a grammar (lark) with the ``ast`` module, whose recursion
#: count CPython 3.11 shares between threads (python/cpython#106905): checks run in
#: threads of one process validate one at a time, else one fails with "AST constructor
#: recursion depth mismatch".
_VALIDATING = threading.Lock()


def _validation(fmu: Path, max_unpacked_size: int | None = None) -> tuple[CheckResult, bool]:
    """fmpy's validation; ``(result, readable)`` where readable means Plant can open it."""
    from gpi_cosim.fmi.description import fmu_version, read_description, validation_problems

    fmu_version(fmu, max_unpacked_size)  # FmuError before fmpy reads any of it
    with _VALIDATING:
        problems = validation_problems(fmu)
    try:
        read_description(fmu, max_unpacked_size, strict=False)
        readable = True
    except FmuError:
        with zipfile.ZipFile(fmu) as archive:  # read_description checked it is a zip
            if "modelDescription.xml" not in archive.namelist():
                raise
        readable = False
    if readable and STRICT.get():
        try:
            read_description(fmu, max_unpacked_size)
        except FmuError as error:  # readable, but it breaks the standard: refused
            return CheckResult("validation", "fail", error.line(), True,
                               code=CheckCode.INVALID_DESCRIPTION), False
    if not problems and readable:
        return CheckResult("validation", "pass", "fmpy.validation.validate_fmu: no problems",
                           code=CheckCode.PASSED), True
    shown = "; ".join(" ".join(p.split()) for p in problems[:3]) or "unreadable"
    more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
    if readable:
        return CheckResult("validation", "fail", f"{len(problems)} problem(s): {shown}{more}; "
                           "gpi-cosim can still read it", False,
                           code=CheckCode.VALIDATION_PROBLEMS), True
    return CheckResult("validation", "fail", f"invalid modelDescription.xml: {shown}{more}",
                       True, code=CheckCode.INVALID_DESCRIPTION), False


def check_fmu(fmu, options: CheckOptions | None = None, target: str | None = None) \
        -> CheckReport:
    """Preflight-check one FMU.

    Parameters
    ----------
    fmu : path-like
        The ``.fmu`` file.
    options : CheckOptions, optional
        By default: interface ``auto``, the FMU's default experiment step (else 1 ms).
    target : str, optional
        What the user named (a scenario), for the report.

    Returns
    -------
    CheckReport

    Raises
    ------
    FmuError
        If the file is missing or not an FMU at all (an invalid model description is a
        failed check instead).
    """
    fmu = Path(fmu)
    limit = options.max_unpacked_size if options is not None else None
    validation, readable = _validation(fmu, limit)
    description = describe_fmu(fmu, limit) if readable else None
    if options is None:
        options = default_options(description)
    checks = [validation]
    interface = options.interface
    if readable:
        runtime, opened = _run_child(fmu, options)
        checks += runtime
        interface = opened or interface
    else:
        checks += [CheckResult(name, "skip", "not run: the model description is invalid",
                               code=CheckCode.NOT_RUN) for name in CHECK_NAMES]
    return CheckReport(target=str(target or fmu), fmu=str(fmu), interface=interface,
                       step_size=options.step_size, checks=tuple(checks),
                       summary=tuple(sweep_summary(description, interface, checks)))


def default_options(description: FmuDescription | None, **changes) -> CheckOptions:
    """Options for an FMU alone: its default experiment's step (else 1 ms) and start."""
    experiment = description.default_experiment if description else {}
    step = experiment.get("step_size")
    start = experiment.get("start_time")
    return CheckOptions(step_size=float(step) if isinstance(step, float) and step > 0 else 1e-3,
                        start_time=float(start) if isinstance(start, float) else 0.0,
                        source=description.path if description else "", **changes)


def _readable(start) -> float | None:
    """A start value as a number, or None where it has none or is not one (a
    locale's "0,5")."""
    value = as_number(start)
    return value if isinstance(value, float) else None
