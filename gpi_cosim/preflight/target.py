"""What ``gpi-cosim check`` checks: a lone FMU, a scenario's FMU, or a scenario's system.

:func:`check_target` tells them apart: an FMU named directly is checked with its default
experiment; a scenario's FMU with the scenario's variables, periods and start values;
a scenario's system component by component, then as a whole
(:mod:`gpi_cosim.preflight.system`).

Imports: errors, fmi.description (its warning), fmi.build (a built-in plant, on use),
preflight.checks, preflight.inspect, preflight.plugin_load, preflight.results,
preflight.system, batch.isolation.
"""

from __future__ import annotations

import warnings
import zipfile
from dataclasses import replace
from pathlib import Path

from gpi_cosim.batch.isolation import check_timeout
from gpi_cosim.errors import FmuError
from gpi_cosim.fmi.description import ModelDescriptionWarning
from gpi_cosim.preflight.checks import CheckOptions, check_fmu, default_options
from gpi_cosim.preflight.inspect import describe_fmu
from gpi_cosim.preflight.results import CheckReport
from gpi_cosim.preflight.system import check_system, check_system_file

__all__ = ["check_target"]


def _smallest_step(scenario) -> float:
    """The smallest communication step (sample_period / substeps) of a scenario's runs."""
    steps = [scenario.controller.sample_period / scenario.simulation.substeps]
    if scenario.sweep:
        from gpi_cosim.batch.plan import plan_sweep

        plan = plan_sweep(scenario, validate=True)
        steps += [s.controller.sample_period / s.simulation.substeps for s in plan.scenarios
                  if s.plant.fmu == scenario.plant.fmu and s.plant.model == scenario.plant.model]
    return min(steps)


def _check_lone_fmu(path: Path, extra: dict) -> CheckReport:
    """Check an FMU named directly, with its default experiment's step and start."""
    readable = True
    try:
        description = describe_fmu(path)
    except FmuError:
        if not (path.is_file() and zipfile.is_zipfile(path)):
            raise
        description, readable = None, False
    options = default_options(description, **extra) if readable else CheckOptions(**extra)
    return check_fmu(path, options)


def _scenario_options(scenario, extra: dict) -> CheckOptions:
    """Options from a scenario: its interface, smallest step, start values, and the
    scenario itself (its loop variables and perturbations)."""
    spec = scenario.plant
    return CheckOptions(
        interface=spec.interface,
        step_size=_smallest_step(scenario),
        start_time=scenario.simulation.start_time,
        start_values=dict(spec.parameters),
        scenario=scenario,
        source=scenario.source,
        max_unpacked_size=spec.max_unpacked_size,
        **extra,
    )


def check_target(target, timeout: float | None = None) -> CheckReport:
    """Check an FMU, or a scenario's FMU (or system: :mod:`gpi_cosim.preflight.system`)
    with the scenario's variables and periods.

    Parameters
    ----------
    target : path-like
        A ``.fmu`` file, an ``.ssp``/``.ssd`` system, or a scenario ``.toml`` file.
    timeout : float, optional
        Seconds a check may take before it counts as a hang (default 60).

    Raises
    ------
    GpiCosimError
        For an invalid scenario, a file that is not an FMU at all, a built-in plant that
        cannot be built, a timeout not a finite number of seconds in (0, 1e6]; with
        ``--strict``, an SSP file (or a system's FMU) that breaks its standard. Without,
        the ``validation`` check reports an FMU's problems (and no warning is printed).
    """
    check_timeout(timeout, "timeout")
    with warnings.catch_warnings():  # the validation check reports them, every one
        warnings.simplefilter("ignore", ModelDescriptionWarning)
        return _check_target(Path(target), {} if timeout is None else {"timeout": timeout})


def _check_target(path: Path, extra: dict) -> CheckReport:
    from gpi_cosim.fmi.build import fmu_path
    from gpi_cosim.preflight.plugin_load import load_scenario_isolated

    if path.suffix.lower() in (".ssp", ".ssd"):
        return check_system_file(path, extra)
    if path.suffix.lower() != ".toml" and not _looks_like_scenario(path):
        return _check_lone_fmu(path, extra)
    # a user's model may hang or abort the process: loaded first in one of its own
    scenario = load_scenario_isolated(path, **extra)
    spec = scenario.plant
    if spec.system is not None:
        return check_system(scenario, str(path), extra)
    fmu = spec.fmu if spec.fmu is not None else fmu_path(spec.model, spec.fmi_version)
    report = check_fmu(fmu, _scenario_options(scenario, extra), target=str(path))
    return replace(report, target=str(path),
                   summary=report.summary + scenario.controller.model_mismatch)


def _looks_like_scenario(path: Path) -> bool:
    return path.is_file() and not zipfile.is_zipfile(path) and path.suffix.lower() != ".fmu"
