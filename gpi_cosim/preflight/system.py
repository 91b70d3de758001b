"""Preflight for systems of FMUs: ``gpi-cosim check`` on a scenario whose plant is a system.

Each component FMU gets every check of a lone FMU (:func:`~gpi_cosim.preflight.checks.
check_fmu`, in its check process), its results named ``component: check``; then the
whole system gets one check of its own, ``system``: it is opened as the loop opens it
(:class:`~gpi_cosim.system.master.SystemPlant`), its loop variables and perturbations are
checked, and it is stepped from the scenario's start for a few samples with its inputs
at their start values, every output read back finite. An ``.ssp`` or ``.ssd`` file named
directly (:func:`check_system_file`) gets the components' checks, each with its own
default experiment, and a ``system`` check that its structure reads.

Imports: errors, fmi.adapters, preflight.checks, preflight.inspect, preflight.results,
sim.loop, system.master.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from gpi_cosim.errors import GpiCosimError
from gpi_cosim.fmi.adapters import FMI_FAILURE
from gpi_cosim.preflight.checks import check_fmu, default_options
from gpi_cosim.preflight.inspect import describe_fmu
from gpi_cosim.preflight.results import CheckCode, CheckReport, CheckResult

#: Samples the whole system is stepped in its check.
SAMPLES = 20


def check_system(scenario, target: str, extra: dict) -> CheckReport:
    """Every component's checks, then the ``system`` check; see the module.

    Parameters
    ----------
    scenario : Scenario
        A scenario whose ``plant.system`` is set.
    target : str
        The scenario file, for the report.
    extra : dict
        Options of every component's check (``timeout``).
    """
    spec = scenario.plant
    checks, summary, fmus, _ = _component_checks(spec.system, spec.fmi_version,
                                                 spec.interface, target, extra)
    checks = [replace(c, reason="the loop's variables are the system's: matched in the "
                      "system row") if c.name.endswith(": variables") and c.status == "skip"
              else c for c in checks]  # a component alone has no loop to match
    checks.append(_whole(scenario))
    return CheckReport(target=target, fmu=", ".join(fmus), interface=spec.interface,
                       step_size=scenario.controller.sample_period, checks=tuple(checks),
                       summary=tuple(summary))


def check_system_file(path: Path, extra: dict) -> CheckReport:
    """An ``.ssp``/``.ssd`` file's components, each checked with its default experiment,
    and a ``system`` check that its structure reads (a scenario wires it into the loop).

    Parameters
    ----------
    path : Path
        The ``.ssp`` or ``.ssd`` file.
    extra : dict
        Options of every component's check (``timeout``).

    Raises
    ------
    ScenarioError
        If the file is not a readable system structure (one line naming it).
    """
    from gpi_cosim.system.ssp import read_system

    system = read_system(path)
    checks, summary, fmus, steps = _component_checks(system, 2, "auto", str(path), extra)
    checks.append(CheckResult(
        "system", "pass", f"{len(system.components)} components and "
        f"{len(system.connections)} connections read; a scenario's [plant] system = "
        f"\"{path.name}\" closes the loop on it", code=CheckCode.PASSED))
    return CheckReport(target=str(path), fmu=", ".join(fmus), interface="auto",
                       step_size=min(steps), checks=tuple(checks), summary=tuple(summary))


def _component_checks(system, fmi_version: int, interface: str, target: str,
                      extra: dict) -> tuple[list, list, list, list]:
    """Every component's checks and summary lines, named ``component: …``, the FMUs and
    the steps [s] they were checked with."""
    from gpi_cosim.system.master import component_fmu

    checks, summary, fmus, steps = [], [], [], []
    for component in system.components:
        fmu = Path(component_fmu(component, fmi_version))
        fmus.append(component.named or str(fmu))  # an .ssp's member: as the archive's
        chosen = component.implementation if interface == "auto" else interface
        options = replace(default_options(describe_fmu(fmu), **extra),
                          interface="auto" if chosen == "any" else chosen)
        report = check_fmu(fmu, options, target=target)
        checks += [replace(c, name=f"{component.path}: {c.name}") for c in report.checks]
        summary += [f"{component.path}: {line}" for line in report.summary]
        steps.append(report.step_size)
    return checks, summary, fmus, steps


def _whole(scenario) -> CheckResult:
    """The ``system`` check: open, check the loop's variables, step, read back."""
    from gpi_cosim.sim.loop import check_perturbations, open_plant

    h, start = scenario.controller.sample_period, scenario.simulation.start_time
    try:
        plant = open_plant(scenario)
        try:
            check_perturbations(plant, scenario)
            plant.start(scenario.plant.parameters, start, scenario.simulation.stop_time)
            roles = scenario.plant.roles
            read, values = plant.reader([roles.output, *roles.record])
            step = plant.stepper()
            for k in range(SAMPLES):
                t = start + k * h
                if (code := step(t, h)) >= FMI_FAILURE or (code := read()) >= FMI_FAILURE:
                    raise plant.fail(f"stepping the system at t = {t:g} s", code)
                if not all(math.isfinite(v) for v in values):
                    return CheckResult("system", "fail", f"an output is not finite after "
                                       f"{k + 1} samples", True, code=CheckCode.NOT_FINITE)
        finally:
            plant.close()
    except GpiCosimError as error:
        return CheckResult("system", "fail", error.line(), True,
                           code=CheckCode.ERROR)
    return CheckResult("system", "pass", f"{len(scenario.plant.system.components)} components "
                       f"opened, wired and stepped {SAMPLES} samples of {h:g} s",
                       code=CheckCode.PASSED)
