"""An exported controller FMU is a valid FMU that a plain C host runs as fmpy does.

``gpi-cosim export`` writes the scenario's discrete controller as a Co-Simulation FMU
built from generated C. Here the GPI law of the single-link manipulator and the GPI
observer of the inertia-wheel pendulum are exported once each, in FMI 2.0 and 3.0, and

- fmpy's validator finds nothing wrong with their model descriptions;
- the plain C host of ``tests/hosts`` (no libm, no Python) loads each binary and steps
  it with a constant measured angle; its ``u`` is fmpy's for the same calls, which is the
  Python controller's ``u`` at the same samples (same law, same operations);
- each binary needs nothing but libc and libm, and declares both;
- a doStep of any size but ``sample_period`` is refused, the logged error naming it.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from gpi_cosim.cli.run import scenario_with_overrides
from gpi_cosim.export import export_controller, plant_signals
from gpi_cosim.sim.loop import build_controller

ROOT = Path(__file__).resolve().parents[1]
HOSTS = Path(__file__).parent / "hosts"
#: name -> (scenario file, --set overrides): the controllers exported.
SCENARIOS = {
    "single_link_gpi": ("paper_single_link.toml", ()),
    "inertia_wheel_gpi_observer": ("paper_inertia_wheel.toml", ("controller.kind=gpi_observer",)),
}
CASES = [(name, version) for name in SCENARIOS for version in (2, 3)]
#: The constant measured angle [rad] the controllers are stepped with.
Y_MEASURED = 0.3
#: Samples stepped: 2 s at 1 ms, through both scenarios' reference maneuver start.
STEPS = 2000
#: The C host prints u after every PRINT_EVERY-th doStep.
PRINT_EVERY = 100


@dataclass(frozen=True)
class Exported:
    """One exported controller FMU and what the tests read of it."""

    path: Path
    scenario: object
    description: object
    unzip: Path
    library: Path

    @property
    def version(self) -> int:
        return int(self.description.fmiVersion[0])

    @property
    def refs(self) -> dict[str, int]:
        return {v.name: v.valueReference for v in self.description.modelVariables}

    @property
    def sample_period(self) -> float:
        """The FMU's ``sample_period`` start value [s]."""
        variable = next(v for v in self.description.modelVariables
                        if v.name == "sample_period")
        return float(variable.start)


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> dict[tuple[str, int], Exported]:
    """Every case of :data:`CASES`, exported once and unzipped."""
    folder = tmp_path_factory.mktemp("exported")
    out = {}
    for name, version in CASES:
        file, sets = SCENARIOS[name]
        args = argparse.Namespace(scenario=str(ROOT / "scenarios" / file), set=list(sets))
        scenario = scenario_with_overrides(args)
        path = export_controller(scenario, folder / f"{name}_{version}.fmu", version)
        unzip = folder / f"{name}_{version}"
        with zipfile.ZipFile(path) as archive:
            archive.extractall(unzip)
        description = fmpy.read_model_description(str(path))
        identifier = description.coSimulation.modelIdentifier
        library = next((unzip / "binaries").rglob(f"{identifier}.so"))
        out[name, version] = Exported(path, scenario, description, unzip, library)
    return out


@pytest.mark.parametrize(("name", "version"), CASES)
def test_the_exported_fmu_passes_fmpys_validation(name, version, exported):
    case = exported[name, version]
    assert case.version == version
    assert validate_fmu(str(case.path)) == []
    assert case.sample_period == case.scenario.controller.sample_period


def _slave(case: Exported, logger=None):
    """An instantiated fmpy slave of ``case``; ``logger(status, message)`` gets its log."""
    common = dict(guid=case.description.guid, unzipDirectory=str(case.unzip),
                  modelIdentifier=case.description.coSimulation.modelIdentifier,
                  instanceName="fmpy")
    if case.version == 3:
        slave = FMU3Slave(**common)
        if logger is None:
            slave.instantiate()
        else:
            slave.instantiate(logMessage=lambda env, status, category, message:
                              logger(status, message.decode()))
        return slave
    slave = FMU2Slave(**common)
    if logger is None:
        slave.instantiate()
        return slave
    from fmpy import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, instance, status, category, message: logger(status, message.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(callbacks))  # formats the variadic message
    slave.instantiate(callbacks=callbacks)  # fmpy keeps ``callbacks`` alive on the slave
    return slave


def _initialized(case: Exported, y: float, logger=None):
    """A slave with ``y`` set before initialization, initialized at t = 0, as the host."""
    slave = _slave(case, logger)
    if case.version == 3:
        slave.setFloat64([case.refs["y"]], [y])
        slave.enterInitializationMode(startTime=0.0)
    else:
        slave.setReal([case.refs["y"]], [y])
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
    slave.exitInitializationMode()
    return slave


def _fmpy_trace(case: Exported, y: float, steps: int, every: int, at_start: bool) -> list:
    """``u`` after every ``every``-th doStep(k h, h) (and before the first if ``at_start``)."""
    slave = _initialized(case, y)
    get = slave.getFloat64 if case.version == 3 else slave.getReal
    vr, h = [case.refs["u"]], case.sample_period
    try:
        out = [get(vr)[0]] if at_start else []
        for k in range(steps):
            slave.doStep(k * h, h)
            if (k + 1) % every == 0:
                out.append(get(vr)[0])
    finally:
        slave.terminate()
        slave.freeInstance()
    return out


def _hosted_trace(case: Exported, hosts, y: float, steps: int) -> list[float]:
    """``u`` after every 100th doStep, as the plain C host prints it."""
    resources = (case.unzip / "resources").as_uri() if case.version == 2 else \
        str(case.unzip / "resources") + os.sep
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    run = subprocess.run([str(hosts[case.version]), str(case.library), case.description.guid,
                          resources, str(case.refs["y"]), repr(y), str(case.refs["u"]),
                          str(steps), repr(case.sample_period)], capture_output=True,
                         text=True, env=env, timeout=60)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.split()
    assert lines[-1] == "ok"
    return [float(v) for v in lines[:-1]]


def _python_trace(case: Exported, y: float, steps: int) -> np.ndarray:
    """The Python controller's ``u`` at samples 0 … steps [plant unit], y held constant."""
    scenario = case.scenario
    controller = build_controller(scenario)
    gain, shift = plant_signals(scenario, controller).input
    h, t0 = controller.sample_period, scenario.simulation.start_time
    times = t0 + h * np.arange(steps + 1)
    targets = [np.broadcast_to(np.asarray(v, dtype=float), times.shape)
               for v in scenario.reference.evaluate(times, controller.reference_order)]
    controller.reset()
    u = [controller.step(y, None, [float(v[k]) for v in targets]) for k in range(steps + 1)]
    return np.asarray(u) * gain + shift


@pytest.mark.parametrize(("name", "version"), CASES)
def test_a_plain_c_host_runs_the_controller_as_fmpy_and_python_do(name, version, exported,
                                                                  hosts):
    case = exported[name, version]
    hosted = _hosted_trace(case, hosts, Y_MEASURED, STEPS)
    same_calls = _fmpy_trace(case, Y_MEASURED, STEPS, PRINT_EVERY, at_start=False)
    assert len(hosted) == STEPS // PRINT_EVERY
    assert hosted == pytest.approx(same_calls, rel=1e-12, abs=1e-12)
    # u read at every sample (GetReal takes no sample) is the Python controller's law
    every = np.asarray(_fmpy_trace(case, Y_MEASURED, STEPS, 1, at_start=True))
    python = _python_trace(case, Y_MEASURED, STEPS)
    assert every[0] == pytest.approx(python[0], rel=1e-12, abs=1e-12)  # the first sample
    assert every == pytest.approx(python, rel=1e-12, abs=1e-12)
    assert hosted == pytest.approx(every[PRINT_EVERY::PRINT_EVERY], rel=1e-12, abs=1e-12)
    assert np.all(np.isfinite(every)) and len(set(hosted)) == len(hosted)  # it moved


def _symbols(library: Path, which: str) -> set[str]:
    """``nm -D which`` of ``library``: its dynamic symbols, weak undefined ones left out."""
    text = subprocess.run(["nm", "-D", which, str(library)], capture_output=True, text=True,
                          check=True).stdout
    rows = [line.split() for line in text.splitlines() if line.strip()]
    return {row[-1].split("@")[0] for row in rows if len(row) >= 2 and row[-2] != "w"}


@pytest.mark.parametrize(("name", "version"), CASES)
def test_the_binary_needs_only_libc_and_libm_which_it_declares(name, version, exported):
    library = exported[name, version].library
    ldd = subprocess.run(["ldd", "-r", str(library)], capture_output=True, text=True)
    assert "undefined symbol" not in ldd.stdout + ldd.stderr
    linked = dict(re.findall(r"^\s*(lib[mc])\.so\.\d+ => (\S+)", ldd.stdout, re.M))
    assert set(linked) == {"libc", "libm"}
    provided = _symbols(Path(linked["libc"]), "--defined-only") | \
        _symbols(Path(linked["libm"]), "--defined-only")
    needed = _symbols(library, "--undefined-only")
    assert needed and needed <= provided, needed - provided
    instantiate = "fmi2Instantiate" if version == 2 else "fmi3InstantiateCoSimulation"
    assert {instantiate, f"fmi{version}DoStep"} <= _symbols(library, "--defined-only")


@pytest.mark.parametrize("factor", [2.0, 0.5])
@pytest.mark.parametrize(("name", "version"), CASES)
def test_a_step_other_than_the_sample_period_is_refused_naming_it(name, version, factor,
                                                                  exported):
    case = exported[name, version]
    log = []

    def logger(status: int, message: str) -> None:
        log.append((status, message))

    slave = _initialized(case, Y_MEASURED, logger)
    h = case.sample_period
    try:
        slave.doStep(0.0, h)  # the sample period itself is taken
        with pytest.raises(fmpy.fmi1.FMICallException):
            slave.doStep(h, factor * h)
    finally:
        slave.freeInstance()
    errors = [message for status, message in log if status >= 3]  # fmi2Error / fmi3Error
    assert errors and "sample_period" in errors[-1], log
    assert repr(h) in errors[-1] or f"{h:.17g}" in errors[-1]


@pytest.mark.parametrize(("name", "version"), CASES)
def test_another_sample_period_is_refused_before_initialization_too(name, version, exported):
    """A host may set a fixed parameter before initialization, but the law's weights are
    built for the exported period: another one is refused there, naming both, and the
    exported one itself is taken."""
    case = exported[name, version]
    log = []
    slave = _slave(case, lambda status, message: log.append((status, message)))
    put = slave.setFloat64 if version == 3 else slave.setReal
    vr, h = [case.refs["sample_period"]], case.sample_period
    try:
        put(vr, [h])  # the exported period: accepted
        with pytest.raises(fmpy.fmi1.FMICallException):
            put(vr, [2 * h])
    finally:
        slave.freeInstance()
    errors = [message for status, message in log if status >= 3]
    assert errors and f"'sample_period' = {h:.17g} s is built into this FMU" in errors[-1]
    assert f"{2 * h:.17g} s cannot be set" in errors[-1], log
