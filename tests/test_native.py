"""The loop in C (``simulation.engine = "native"``) records the Python loop's traces, bit
for bit, and says in one line when it cannot run.

The Python loop (``engine = "python"``) is the reference. Each case runs the same
scenario through both engines and compares every trace column as 64-bit patterns, every
metric, and the controller's state after its last sample: every controller kind, every
perturbation kind (a parameter jump, a disturbance input, sensor noise and
quantization), a computation delay, saturation, several communication steps per
sample, FMI 2.0 and 3.0, models of order 2 and 4, and a run that diverges.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

import numpy as np
import pytest
from c_library import evict_at_first_load
from paper import PAPER, SCENARIOS, paper_data

from gpi_cosim import load_scenario, simulate
from gpi_cosim.config.overrides import set_dotted
from gpi_cosim.errors import FmuError, GpiCosimError
from gpi_cosim.sim import native, native_library
from gpi_cosim.sim.loop import build_controller, open_plant

JUMP = [{"time": 0.9, "parameter": "m", "factor": 1.5}]
DISTURBANCE = {"kind": "step", "amplitude": 0.4, "start": 1.1}
SENSOR = {"noise_std": 2e-4, "seed": 3, "counts_per_revolution": 8192}

#: id -> (paper plant, dotted overrides).
CASES = {
    "gpi, FMI 2": ("single_link", {}),
    "gpi, FMI 3": ("single_link", {"plant.fmi_version": 3}),
    "gpi, jump, disturbance, sensor": ("single_link", {
        "events": JUMP, "disturbance": DISTURBANCE, "sensor": SENSOR}),
    "gpi, FMI 3, jump, sensor": ("single_link", {
        "plant.fmi_version": 3, "events": JUMP, "sensor": SENSOR}),
    "gpi, delay, saturation, 3 substeps": ("single_link", {
        "controller.delay": 1, "controller.torque_limit": 4.0, "simulation.substeps": 3}),
    "gpi, euler": ("single_link", {"controller.reconstructor": "euler"}),
    "measured velocity": ("single_link", {"controller.kind": "measured_velocity",
                                          "plant.velocity": "omega"}),
    "backward difference": ("single_link", {"controller.kind": "backward_difference"}),
    "observer": ("single_link", {"controller.kind": "observer", "sensor": SENSOR}),
    "gpi observer, pendulum": ("pendulum", {"controller.kind": "gpi_observer"}),
    "gpi, pendulum, FMI 3, disturbance": ("pendulum", {
        "plant.fmi_version": 3, "disturbance": {"kind": "sine", "amplitude": 1e-4,
                                                "frequency": 3.0}}),
    "system, Gauss-Seidel": ("motor_arm", {}),
    "system, Jacobi, FMI 3": ("motor_arm", {"plant.coupling": "jacobi",
                                            "plant.fmi_version": 3}),
    "system from an SSP": ("motor_arm_ssp", {}),
    "system, jump, disturbance, sensor, 2 substeps": ("motor_arm", {
        "events": [{"time": 0.8, "parameter": "arm.m", "factor": 1.5}],
        "plant.disturbance": "arm.T_dist",
        "disturbance": {"kind": "step", "amplitude": 0.05, "start": 1.0},
        "sensor": {"noise_std": 1e-4, "seed": 2}, "simulation.substeps": 2}),
}


def scenario(plant: str, overrides: dict, engine: str):
    """A paper scenario (``single_link``, ``pendulum``) or a file of scenarios/ by stem,
    with dotted overrides and the engine."""
    data = paper_data(plant) if plant in PAPER else \
        tomllib.loads((SCENARIOS / f"{plant}.toml").read_text())
    for key, value in {**overrides, "simulation.engine": engine}.items():
        set_dotted(data, key, value)
    return load_scenario(data, folder=SCENARIOS)  # a system's SSD beside its scenario


def same_bits(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def state(controller) -> tuple:
    return (controller.steps, controller.saturated_steps, controller._memory,
            controller.applied, controller.saturated, controller.velocity_estimate,
            controller.estimates)


def both(plant: str, overrides: dict):
    """The result and the controller's end state, by Python then by C, on one plant."""
    out = []
    python = scenario(plant, overrides, "python")
    with open_plant(python) as fmu:
        for engine in ("python", "native"):
            s = scenario(plant, overrides, engine)
            controller = build_controller(s)
            out.append((simulate(s, fmu, controller), state(controller)))
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_the_loop_in_c_records_the_python_traces_bit_for_bit(case):
    (python, python_state), (c, c_state) = both(*CASES[case])
    assert list(python.columns) == list(c.columns)
    different = [column for column in python.columns
                 if not same_bits(python.columns[column], c.columns[column])]
    assert different == []
    assert python.metrics == c.metrics and python.verdict == c.verdict
    assert python_state == c_state
    assert python.metrics["status"] != "diverged"  # every row compared
    assert (python.engine, c.engine) == ("python", "native")


def test_a_run_that_diverges_stops_at_the_same_row_in_both():
    overrides = {"simulation.divergence_limit": 0.05, "controller.design.wn": 0.3,
                 "events": [{"time": 0.5, "parameter": "m", "factor": 4.0}]}
    (python, _), (c, _) = both("single_link", overrides)
    assert python.metrics["status"] == "diverged"
    assert c.metrics == python.metrics  # those of the rows it ran, by C and by NumPy
    assert all(same_bits(python.columns[k], c.columns[k]) for k in python.columns)


def test_one_library_serves_every_design_of_a_sweep():
    """The gains are arguments: designs of one law share the compiled loop."""
    sources = {native_library.law_source(build_controller(scenario(
        "single_link", {"controller.design.wn": wn, "controller.design.beta": beta},
        "native"))) for wn in (1.0, 2.0) for beta in (1.0, 3.0)}
    assert len(sources) == 1


#: Every controller kind, by its overrides of the paper single link (or pendulum).
KIND_CASES = {
    "gpi": ("single_link", {}),
    "gpi, euler, delay": ("single_link", {"controller.reconstructor": "euler",
                                          "controller.delay": 1}),
    "measured velocity": ("single_link", {"controller.kind": "measured_velocity",
                                          "plant.velocity": "omega"}),
    "backward difference": ("single_link", {"controller.kind": "backward_difference"}),
    "observer": ("single_link", {"controller.kind": "observer"}),
    "gpi observer, pendulum": ("pendulum", {"controller.kind": "gpi_observer"}),
}


@pytest.mark.parametrize("case", list(KIND_CASES))
def test_one_library_serves_every_sample_period_and_records_the_python_bits(case):
    """The law's constants that the sample period makes (h/2, h²/2, an observer's
    discretization) are arguments, not literals: a sweep over h compiles its loop once,
    and at each h the C still records the Python loop's traces bit for bit."""
    plant, overrides = KIND_CASES[case]
    periods = (1e-3, 2e-3, 5e-3)
    controllers = [build_controller(scenario(plant, {**overrides,
                                                     "controller.sample_period": h},
                                             "native")) for h in periods]
    assert len({native_library.law_source(c) for c in controllers}) == 1
    literals = [native_library.law_literals(c) for c in controllers]
    assert len({len(values) for values in literals}) == 1 and len(set(literals)) == 3
    for h in periods[1:]:
        (python, python_state), (c, c_state) = both(plant, {
            **overrides, "controller.sample_period": h, "simulation.stop_time": 1.0})
        assert all(same_bits(python.columns[k], c.columns[k]) for k in python.columns)
        assert python.metrics == c.metrics and python_state == c_state
        assert c.engine == "native"


@pytest.mark.parametrize("plant, model", [
    ("single_link", {"kind": "single_link", "m": 0.6, "l": 0.45}),
    ("pendulum", {"kind": "inertia_wheel_pendulum", "m1": 0.022}),
    ("single_link", {"kind": "linear", "a": [24.0, -0.3], "b": 6.0, "y0": 3.14}),
])
def test_one_library_serves_every_nominal_parameter_and_records_the_python_bits(plant,
                                                                               model):
    """A built-in nominal model's parameters are arguments of the loop in C too: a
    model-mismatch sweep compiles its loop once, and the C still records the Python
    loop's traces bit for bit with the other values."""
    base = build_controller(scenario(plant, {}, "native"))
    other = scenario(plant, {"controller.model": {**model}}, "native")
    assert native_library.law_source(build_controller(other)) == \
        native_library.law_source(base) or model["kind"] == "linear"
    (python, python_state), (c, c_state) = both(plant, {"controller.model": model,
                                                        "simulation.stop_time": 1.0})
    assert all(same_bits(python.columns[k], c.columns[k]) for k in python.columns)
    assert python.metrics == c.metrics and python_state == c_state
    if model["kind"] == "linear":  # two linear models of other coefficients share one
        again = {**model, "a": [20.0, -0.1], "b": 5.0}
        assert native_library.law_source(build_controller(scenario(
            plant, {"controller.model": again}, "native"))) == \
            native_library.law_source(build_controller(other))


def test_a_users_c_terms_may_name_its_locals_v():
    """``terms`` gets the argument array under a name of ours: a user's ``c_terms()``,
    C statements setting ``jets`` from ``y``, may declare its own ``v``."""
    from gpi_cosim.models import SingleLink
    from gpi_cosim.sim.loop import simulate

    class MyLink(SingleLink):
        def c_terms(self):
            return "const double v = y;\n" + super().c_terms().replace("sin(y)", "sin(v)")

    base = scenario("single_link", {"simulation.stop_time": 0.5}, "native")
    model = base.controller.model
    mine = MyLink(**{f.name: getattr(model, f.name) for f in dataclasses.fields(model)})
    spec = dataclasses.replace(base.controller, model=mine)
    controller = build_controller(dataclasses.replace(base, controller=spec))
    native_library.compiled_loop(controller)  # it compiles
    with open_plant(base) as fmu:
        result = simulate(dataclasses.replace(base, controller=spec), fmu, controller)
    assert result.engine == "native" and result.metrics["status"] == "ok"


def test_the_cache_keeps_the_most_recently_used_libraries(tmp_path, monkeypatch):
    """A build evicts the least recently used libraries beyond KEPT; a library loaded
    from the cache counts as used."""
    import os

    monkeypatch.setattr(native_library, "library_folder", lambda: tmp_path)
    monkeypatch.setattr(native_library, "LOADED", {})
    monkeypatch.setattr(native_library, "KEPT", 4)
    for i in range(6):
        for suffix in (".so", ".lock"):
            (tmp_path / f"old{i}{suffix}").write_bytes(b"")
        os.utime(tmp_path / f"old{i}.so", (1e9 + i, 1e9 + i))
    os.utime(tmp_path / "old0.so")  # used now
    native_library.compiled_loop(build_controller(scenario("single_link", {}, "native")))
    kept = sorted(p.name for p in tmp_path.iterdir())
    built = [name for name in kept if not name.startswith("old")]
    assert len(built) == 2 and built[0].endswith(".lock") and built[1].endswith(".so")
    assert kept == sorted([*built, "old0.lock", "old0.so", "old4.lock", "old4.so",
                           "old5.lock", "old5.so"])


def test_a_library_evicted_between_its_check_and_its_load_is_built_again(tmp_path,
                                                                         monkeypatch):
    """Another process's eviction may remove the library this one just found: the load
    builds it again instead of failing."""
    monkeypatch.setattr(native_library, "library_folder", lambda: tmp_path)
    monkeypatch.setattr(native_library, "LOADED", {})
    controller = build_controller(scenario("single_link", {}, "native"))
    native_library.compiled_loop(controller)  # built into tmp_path
    monkeypatch.setattr(native_library, "LOADED", {})
    calls = evict_at_first_load(monkeypatch, native_library)
    assert native_library.compiled_loop(controller).loop_rows is not None
    assert len(calls) == 2 and Path(calls[1]).is_file()


def motor_arm(overrides: dict, engine: str, implementations=None, arm_fmu=None):
    """scenarios/motor_arm.toml with dotted overrides, each component's implementation,
    and another FMU for the arm."""
    data = tomllib.loads((SCENARIOS / "motor_arm.toml").read_text())
    for key, value in {**overrides, "simulation.engine": engine}.items():
        set_dotted(data, key, value)
    for component, implementation in zip(data["plant"]["components"], implementations or (),
                                         strict=False):
        component["implementation"] = implementation
    if arm_fmu is not None:
        del data["plant"]["components"][1]["model"]
        data["plant"]["components"][1]["fmu"] = str(arm_fmu)
    return load_scenario(data, folder=SCENARIOS)


#: Systems with Model Exchange components: the coupled group (both), or one of the two.
ME_SYSTEMS = {
    "coupled group, Gauss-Seidel": ({"plant.interface": "me"}, None),
    "coupled group, Jacobi, FMI 3": ({"plant.interface": "me", "plant.coupling": "jacobi",
                                      "plant.fmi_version": 3}, None),
    "ME motor, CS arm": ({"plant.interface": "auto"}, ["me", "cs"]),
    "CS motor, ME arm, jump, disturbance": ({
        "plant.interface": "auto", "plant.disturbance": "arm.T_dist",
        "events": [{"time": 0.8, "parameter": "arm.m", "factor": 1.5}],
        "disturbance": {"kind": "step", "amplitude": 0.05, "start": 1.0}}, ["cs", "me"]),
}


def test_an_ssp_system_of_model_exchange_fmus_runs_in_c_as_the_python_master():
    """The same system read from its SSD (motor_arm_ssp.toml), both FMUs Model Exchange."""
    short = {"plant.interface": "me", "simulation.stop_time": 1.2}
    c, python = (simulate(scenario("motor_arm_ssp", short, engine))
                 for engine in ("native", "python"))
    assert (c.engine, python.engine) == ("native", "python")
    assert np.max(np.abs(c.columns["output"] - python.columns["output"])) < 1e-7


@pytest.mark.parametrize("case", list(ME_SYSTEMS))
def test_a_system_with_model_exchange_components_runs_in_c_as_the_python_master(case):
    """The Model Exchange components integrated by CVODE from C, together when coupled
    (their connections applied at every right-hand side): within 1e-7 rad of the Python
    master's fmpy CVODE. The coupled group is one ODE, so it also meets the monolithic
    DCMotorLink (the same equations, J = 0) within 1e-7 rad (9.5e-10 rad), which the
    split CS system misses by its coupling error (4.7e-3 rad)."""
    overrides, implementations = ME_SYSTEMS[case]
    overrides = {**overrides, "simulation.stop_time": 1.2}
    c = simulate(motor_arm(overrides, "native", implementations))
    python = simulate(motor_arm(overrides, "python", implementations))
    assert (c.engine, python.engine) == ("native", "python")
    assert np.max(np.abs(c.columns["output"] - python.columns["output"])) < 1e-7
    assert np.max(np.abs(c.columns["motor.i"] - python.columns["motor.i"])) < 1e-6  # A
    assert c.metrics["status"] == python.metrics["status"]
    if implementations is None:
        twin = simulate(scenario("dc_motor_link", {"plant.parameters.J": 0.0,
                                                   "simulation.stop_time": 1.2}, "native"))
        assert np.max(np.abs(c.columns["output"] - twin.columns["output"])) < 1e-7


def test_a_failing_model_exchange_component_of_a_system_is_named(monkeypatch):
    """The arm's derivatives fail mid-run inside the coupled integration: one line, naming
    the group and the arm."""
    import ctypes

    kind = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_double),
                            ctypes.c_size_t)
    s = motor_arm({"plant.interface": "me", "simulation.stop_time": 0.5}, "native")
    with open_plant(s) as system:
        arm = system.plants["arm"]
        handles, calls = arm.native_handles, []

        def failing_after(handles=handles):
            real = handles()
            own = kind(real.functions["get_derivatives"])

            def derivatives(instance, values, count):
                calls.append(1)
                return 3 if len(calls) > 2000 else own(instance, values, count)  # fmi2Error

            _KEEP.append(kind(derivatives))
            address = ctypes.cast(_KEEP[-1], ctypes.c_void_p).value
            return dataclasses.replace(real, functions={**real.functions,
                                                        "get_derivatives": address})

        monkeypatch.setattr(arm, "native_handles", failing_after)
        with pytest.raises(FmuError) as failed:
            simulate(s, system)
    line = str(failed.value)
    assert "\n" not in line and len(calls) == 2001
    assert "integrating the model-exchange components motor, arm (component arm)" in line
    assert "SingleLinkManipulator" in line  # the arm's FMU


def test_a_system_component_with_event_indicators_runs_in_c(hard_stop):
    """An ME component with an event indicator (the hard stop, out of reach of this
    maneuver) among CS ones: CVODE watches it from C, within 1e-7 rad of the Python
    master's fmpy path (tests/test_events.py drives a lone one into its stop)."""
    runs = {engine: simulate(motor_arm({"plant.interface": "auto", "simulation.stop_time": 1.2},
                                       engine, ["cs", "me"], hard_stop[2]))
            for engine in ("native", "python")}
    assert [r.engine for r in runs.values()] == ["native", "python"]
    apart = runs["native"].columns["output"] - runs["python"].columns["output"]
    assert np.max(np.abs(apart)) < 1e-7


def test_without_a_compiler_native_fails_naming_the_fix_and_auto_runs_python(
        monkeypatch, tmp_path):
    from gpi_cosim.fmi.build import cache

    short = {"simulation.stop_time": 0.2}
    with open_plant(scenario("single_link", short, "python")) as plant:
        monkeypatch.setattr(cache, "c_compiler", lambda: None)
        monkeypatch.setattr(native_library, "LOADED", {})
        monkeypatch.setattr(native_library, "_METRICS", [])  # tried here: not for later tests
        monkeypatch.setattr(native, "_NOTED", set())
        monkeypatch.setattr(native_library, "library_folder", lambda: tmp_path)
        with pytest.raises(GpiCosimError) as refused:
            simulate(scenario("single_link", short, "native"), plant)
        line = str(refused.value)
        assert "\n" not in line and "no C compiler" in line and "install gcc" in line
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ran = simulate(scenario("single_link", short, "auto"), plant)
            simulate(scenario("single_link", short, "auto"), plant)
        notes = [str(w.message) for w in caught if w.category is native.EngineNote]
        assert len(notes) == 1 and "no C compiler" in notes[0] and "install gcc" in notes[0]
        assert ran.metrics["status"] == "ok" and ran.engine == "python"
        assert list(tmp_path.iterdir()) == []  # nothing half-built is left


@pytest.mark.parametrize("command", ["run", "sweep", "tune"])
def test_engine_choices_of_the_cli_are_the_schemas(command):
    from gpi_cosim.cli.app import build_parser
    from gpi_cosim.config.schema import ENGINES

    commands = next(a for a in build_parser()._actions if a.choices and command in a.choices)
    engine = next(a for a in commands.choices[command]._actions if a.dest == "engine")
    assert tuple(engine.choices) == ENGINES


def test_a_failed_fmi_call_gives_the_python_loops_error(monkeypatch):
    """A doStep that fails mid-run: the same one-line FmuError from both engines."""
    messages = []
    for engine, version in (("python", 2), ("native", 2), ("python", 3), ("native", 3)):
        s = scenario("single_link", {"simulation.stop_time": 0.5,
                                     "plant.fmi_version": version}, engine)
        with open_plant(s) as plant:
            handles = plant.native_handles

            def failing_after(plant=plant, handles=handles):
                real = handles()
                step = _failing_step(real.version, real.functions["step"])
                return dataclasses.replace(real, functions={**real.functions, "step": step})

            step = plant.stepper()
            monkeypatch.setattr(plant, "native_handles", failing_after)
            monkeypatch.setattr(plant, "stepper", lambda step=step: _python_failing(step))
            with pytest.raises(FmuError) as failed:
                simulate(s, plant)
        messages.append(str(failed.value))
    assert messages[0] == messages[1] and messages[2] == messages[3]
    assert "doStep at t = 0.25 s returned" in messages[0]


def test_a_failed_call_of_a_systems_component_names_it_in_both_engines(monkeypatch):
    messages = []
    for engine in ("python", "native"):
        s = scenario("motor_arm", {"simulation.stop_time": 0.5}, engine)
        with open_plant(s) as system:
            arm = system.plants["arm"]
            handles, step = arm.native_handles, arm.stepper()

            def failing_after(handles=handles):
                real = handles()
                failing = _failing_step(real.version, real.functions["step"])
                return dataclasses.replace(real, functions={**real.functions, "step": failing})

            monkeypatch.setattr(arm, "native_handles", failing_after)
            monkeypatch.setattr(arm, "stepper", lambda step=step: _python_failing(step))
            with pytest.raises(FmuError) as failed:
                simulate(s, system)
        messages.append(str(failed.value))
    assert messages[0] == messages[1]
    assert "doStep at t = 0.25 s" in messages[0] and "(component arm)" in messages[0]


#: The doStep replacement's state: C callbacks that fail from t = 0.25 s on.
_KEEP = []


def _failing_step(version: int, real: int) -> int:
    """A doStep (of FMI ``version``) that calls the FMU's own at ``real`` until 0.25 s."""
    import ctypes

    if version == 3:
        kind = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                ctypes.c_bool, *(ctypes.c_void_p,) * 4)
    else:
        kind = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                ctypes.c_int)
    own = kind(real)
    callback = kind(lambda instance, t, h, *rest: 3 if t >= 0.25 - 1e-12 else
                    own(instance, t, h, *rest))
    _KEEP.append(callback)
    return ctypes.cast(callback, ctypes.c_void_p).value


def _python_failing(step):
    return lambda t, h: 3 if t >= 0.25 - 1e-12 else step(t, h)


# --- Model Exchange: CVODE from C ------------------------------------------------------------

#: id -> (scenario, overrides): ME plants the C integrates. The flexible joint's CS twin
#: (adaptive RK4 to 1e-13 per step) is met within 1e-7 rad from plant.tolerance = 1e-13.
ME_CASES = {
    "single link, FMI 2": ("single_link", {}),
    "single link, FMI 3, jump, disturbance, sensor": ("single_link", {
        "plant.fmi_version": 3, "events": JUMP, "disturbance": DISTURBANCE, "sensor": SENSOR}),
    "single link, 3 substeps, delay": ("single_link", {"simulation.substeps": 3,
                                                       "controller.delay": 1}),
    "pendulum, gpi observer": ("pendulum", {"controller.kind": "gpi_observer"}),
    "flexible joint, order 4": ("flexible_joint", {"plant.tolerance": 1e-13}),
}


@pytest.mark.parametrize("case", list(ME_CASES))
def test_a_model_exchange_plant_in_c_agrees_with_cvode_from_python_and_the_cs_twin(case):
    name, overrides = ME_CASES[case]
    me = {**overrides, "plant.interface": "me"}
    c = simulate(scenario(name, me, "native"))
    python = simulate(scenario(name, me, "python"))
    twin = simulate(scenario(name, {**overrides, "plant.interface": "cs"}, "python"))
    assert (c.engine, python.engine) == ("native", "python")
    assert len(c.columns["time"]) == len(python.columns["time"]) == len(twin.columns["time"])
    # the same CVODE at the same tolerance (warm across the steps a torque holds, where
    # the Python path restarts): apart by its own errors
    assert np.max(np.abs(c.columns["output"] - python.columns["output"])) < 1e-7
    assert np.max(np.abs(c.columns["control"] - python.columns["control"])) < 1e-3
    assert abs(c.metrics["max_abs_error"] - twin.metrics["max_abs_error"]) < 1e-7
    assert c.metrics["status"] == twin.metrics["status"]


@pytest.fixture
def steppers(monkeypatch):
    """(right-hand sides, switched to BDF) of each ME run's stepper, as it closes."""
    seen = []
    real_close = native._close_stepper

    def counting(library, stepper):
        seen.append((stepper.rhs_calls, bool(stepper.stiff)))
        real_close(library, stepper)

    monkeypatch.setattr(native, "_close_stepper", counting)
    return seen


def test_the_integrator_stays_warm_while_the_inputs_hold(steppers):
    """CVODE is re-initialized when the torque jumps, once per sample, not at every
    communication step: with 4 steps per sample it evaluates about as many right-hand
    sides as with 1 (a restart at every step, as the Python path does, costs 2-4 times
    as many)."""
    for substeps in (1, 4):
        simulate(scenario("single_link", {"plant.interface": "me", "simulation.stop_time": 0.5,
                                          "simulation.substeps": substeps}, "native"))
    (one, _), (four, _) = steppers
    assert four < 1.3 * one, (one, four)


@pytest.mark.parametrize("inductance", [1e-5, 1e-8])
def test_a_stiff_plant_is_handed_from_adams_to_bdf(steppers, inductance):
    """The mechanical plants run on Adams (not stiff: they keep it). A stiff one moves to
    BDF once the fixed-point iteration stops converging: the DC motor and link with an
    armature L/R of 10 µs, or 10 ns, against its 1 ms samples (under the order-2 law, which
    neglects the inductance). At 10 µs Adams finishes the step where it fails to converge;
    at 10 ns it cannot finish the first step (CVODE's step budget), which BDF redoes from
    its start. Then the run costs BDF's right-hand sides (about 120 a sample at 10 µs,
    where Adams alone needs about 540) and agrees with fmpy's BDF to its tolerance."""
    simulate(scenario("single_link", {"plant.interface": "me", "simulation.stop_time": 0.1},
                      "native"))
    stiff = {"plant.interface": "me", "plant.parameters.L": inductance,
             "controller.model.order": 2, "simulation.stop_time": 0.8}
    c = simulate(scenario("dc_motor_link", stiff, "native"))
    python = simulate(scenario("dc_motor_link", stiff, "python"))
    (_, mechanical_stiff), (calls, switched) = steppers
    assert not mechanical_stiff and switched
    if inductance == 1e-5:
        assert calls / len(c.columns["time"]) < 200
    assert c.metrics["status"] == python.metrics["status"] == "ok"
    assert np.max(np.abs(c.columns["output"] - python.columns["output"])) < 1e-7


@pytest.fixture(scope="module")
def hard_stop(fmu_cache):
    from third_party_fmus import built

    return built("HardStopLink")


def simulate_with(monkeypatch, s, change):
    """``s`` simulated on a plant whose started Model Exchange handles (its
    :class:`~gpi_cosim.fmi.adapters.NativeHandles`) are ``change(handles)``."""
    with open_plant(s) as plant:
        handles = plant.native_handles

        def changed(handles=handles):
            real = handles()
            return real if real.interface != "me" or not real.instance else change(real)

        monkeypatch.setattr(plant, "native_handles", changed)
        return simulate(s, plant)


def hard_stop_link(fmu: str, final, engine: str):
    """The paper's single-link loop on HardStopLink (a stop at 4 rad) as Model Exchange."""
    data = paper_data("single_link")
    del data["plant"]["model"]
    data["plant"] |= {"fmu": fmu, "interface": "me", "input": "T", "output": "theta"}
    data["controller"]["model"] = {"kind": "single_link", "m": 0.5, "l": 0.4, "g": 9.8}
    data["reference"]["final"] = final
    data["simulation"]["engine"] = engine
    return load_scenario(data)


@pytest.mark.parametrize("version", [2, 3])
def test_state_events_are_located_from_c_as_fmpy_does(hard_stop, version, monkeypatch):
    """Driven 0.3 rad past the hard stop, the link bounces into it and is held there:
    CVODE's root finding from C locates each crossing of the event indicator, the FMU's
    event iteration reverses the velocity, and the trace stays within 1e-7 rad of fmpy's
    path; the stop is never passed. The FMU's completed integrator step is made never
    to ask for event mode (this one asks once it sees the crossing; many FMUs do not), so
    the root finding alone finds the events."""
    import ctypes

    argument = ctypes.c_int if version == 2 else ctypes.c_bool
    kind = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, argument,
                            ctypes.POINTER(argument), ctypes.POINTER(argument))
    roots = []

    def silent(real):
        own = kind(real)

        def completed(instance, no_set_state, enter, terminate):
            status = own(instance, no_set_state, enter, terminate)
            roots.append(bool(enter[0]))
            enter[0] = 0
            return status
        _KEEP.append(kind(completed))
        return ctypes.cast(_KEEP[-1], ctypes.c_void_p).value

    c = simulate_with(monkeypatch, hard_stop_link(str(hard_stop[version]), 4.3, "native"),
                      lambda real: dataclasses.replace(real, functions={
                          **real.functions,
                          "completed_step": silent(real.functions["completed_step"])}))
    python = simulate(hard_stop_link(str(hard_stop[version]), 4.3, "python"))
    assert sum(roots) > 3  # the FMU saw crossings, which the C found by its roots
    assert (c.engine, python.engine) == ("native", "python")
    theta = c.columns["output"]
    assert 4.0 - 1e-3 < theta.max() <= 4.0 + 1e-9  # at the stop, never past it
    assert np.max(np.abs(theta - python.columns["output"])) < 1e-7
    assert c.metrics["status"] == python.metrics["status"] == "lost"  # held off its target


def test_time_events_end_the_integration_there(monkeypatch):
    """An FMU that schedules a time event every 13.7 ms (off the 1 ms grid), as a Dymola
    FMU's sampled parts do: the C integrates to each one, runs the event iteration there
    (which schedules the next), and restarts; the trace stays within 1e-7 rad of fmpy's
    path on the same FMU without them."""
    import ctypes

    class EventInfo(ctypes.Structure):
        _fields_ = [(name, ctypes.c_int) for name in (
            "needed", "terminate", "nominals", "values", "time_defined")] + [
            ("next", ctypes.c_double)]

    period, now, at = 0.0137, [0.0], []
    set_time = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double)
    update = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(EventInfo))

    def scheduling(real):
        real_set, real_update = set_time(real["set_time"]), update(real["update_discrete"])

        def timed(instance, t):
            now[0] = t
            return real_set(instance, t)

        def updating(instance, info):
            status = real_update(instance, info)
            at.append(now[0])
            info[0].time_defined, info[0].next = 1, (round(now[0] / period) + 1) * period
            return status
        _KEEP.extend([set_time(timed), update(updating)])
        return {**real, "set_time": ctypes.cast(_KEEP[-2], ctypes.c_void_p).value,
                "update_discrete": ctypes.cast(_KEEP[-1], ctypes.c_void_p).value}

    c = simulate_with(monkeypatch, scenario("single_link", {"plant.interface": "me"}, "native"),
                      lambda real: dataclasses.replace(real, next_event=period,
                                                       functions=scheduling(real.functions)))
    python = simulate(scenario("single_link", {"plant.interface": "me"}, "python"))
    expected = period * np.arange(1, int(2.0 / period) + 1)
    assert len(at) == len(expected) and np.allclose(at, expected, rtol=0, atol=1e-12), at[:12]
    assert np.max(np.abs(c.columns["output"] - python.columns["output"])) < 1e-7


def test_the_cli_without_a_compiler_native_exits_2_and_auto_notes_it_once(tmp_path):
    """A fresh cache (the plants' FMUs copied, no compiled loop) and no cc on the PATH."""
    import os
    import shutil
    import subprocess
    import sys

    from gpi_cosim.fmi.build import cache_root

    cache = tmp_path / "cache"
    shutil.copytree(cache_root() / "fmus", cache / "fmus")
    bare = tmp_path / "bin"  # a PATH with no compiler on it
    bare.mkdir()
    environment = {**os.environ, "GPI_COSIM_CACHE": str(cache), "PATH": str(bare)}
    environment.pop("GPI_COSIM_TEST_CACHE", None)

    def run(engine):
        return subprocess.run(
            [sys.executable, "-m", "gpi_cosim.cli", "run",
             str(SCENARIOS / "paper_single_link.toml"), "--out", str(tmp_path / engine),
             "--no-plot", "--engine", engine],
            capture_output=True, text=True, env=environment, timeout=300)

    native_run = run("native")
    assert native_run.returncode == 2, native_run.stderr
    lines = native_run.stderr.strip().splitlines()
    assert len(lines) == 1 and "no C compiler" in lines[0] and "install gcc" in lines[0]
    assert not (tmp_path / "native").exists()
    auto = run("auto")
    assert auto.returncode == 0, auto.stderr
    notes = auto.stderr.strip().splitlines()
    assert len(notes) == 1 and "runs in Python" in notes[0] and "no C compiler" in notes[0]
    assert "loop in Python" in auto.stdout
    assert not (cache / "native").exists() or not any((cache / "native").glob("*.so"))


DEGREES = {"input": "M_in", "output": "phi_deg"}


@pytest.mark.parametrize(("name", "version", "roles"), [
    ("DegreePendulum", 2, DEGREES), ("DegreePendulum", 3, DEGREES),  # in degrees
    ("MeOnlyLink", 2, {"input": "tau_motor", "output": "q"}),        # Model Exchange only
])
def test_a_third_party_model_exchange_fmu_in_c_matches_fmpys_cvode(name, version, roles):
    """FMUs in other tools' shapes (tests/fmus/, their own names and units), in closed loop:
    the C path within 1e-6 rad of fmpy's CVODE path."""
    from third_party_fmus import built

    fmus = built(name)
    runs = {}
    for engine in ("native", "python"):
        data = {"plant": {"fmu": str(fmus[version]), "interface": "me", **roles},
                "reference": {"initial": "pi", "final": "-pi/2", "t_start": 0.4,
                              "t_end": 1.2},
                "controller": {"kind": "gpi", "sample_period": 1e-3,
                               "model": {"kind": "single_link", "m": 0.5, "l": 0.4,
                                         "g": 9.8}},
                "simulation": {"stop_time": 2.0, "engine": engine}}
        runs[engine] = simulate(load_scenario(data))
    c, python = runs["native"], runs["python"]
    assert (c.engine, python.engine) == ("native", "python")
    assert np.max(np.abs(c.columns["output"] - python.columns["output"])) < 1e-6
    assert c.metrics["status"] == python.metrics["status"] == "ok"


def test_a_step_event_is_iterated_and_the_run_goes_on(monkeypatch):
    """An FMU that asks for event mode after some integrator steps (as Dymola's do on a
    change of dynamic state selection): the C iterates its discrete states, restarts
    CVODE and goes on; the trace stays that of fmpy's path."""
    import ctypes

    kind = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_int,
                            ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int))
    asked = []

    def asking(real):
        own = kind(real)

        def completed(instance, no_set_state, enter, terminate):
            status = own(instance, no_set_state, enter, terminate)
            asked.append(1)
            if len(asked) % 50 == 0:
                enter[0] = 1
            return status
        callback = kind(completed)
        _KEEP.append(callback)
        return ctypes.cast(callback, ctypes.c_void_p).value

    c = simulate_with(monkeypatch, scenario("single_link", {"plant.interface": "me"}, "native"),
                      lambda real: dataclasses.replace(real, functions={
                          **real.functions,
                          "completed_step": asking(real.functions["completed_step"])}))
    python = simulate(scenario("single_link", {"plant.interface": "me"}, "python"))
    assert len(asked) > 1000 and c.engine == "native"
    assert np.max(np.abs(c.columns["output"] - python.columns["output"])) < 1e-7
