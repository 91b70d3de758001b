"""The plant FMUs against physics, against an independent scipy model, and under misuse.

The FMUs are driven through fmpy only (FMU2Slave/FMU2Model/FMU3Slave/FMU3Model).
"""

from __future__ import annotations

import math
from ctypes import POINTER, byref, c_double

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy.integrate import solve_ivp

from gpi_cosim.errors import BuildError
from gpi_cosim.fmi.build import (
    build_plant,
    fmu_path,
    load_plant,
    loop_roles,
    plant_names,
    source_root,
)
from gpi_cosim.fmi.units import UnitError, conversion
from gpi_cosim.models import MODELS

PLANTS = ["SingleLinkManipulator", "InertiaWheelPendulum", "DCMotorLink",
          "FlexibleJointManipulator"]
# Built-in components: plants of a system, not of the loop by themselves (no [loop] table,
# no angle); tests/test_motor_electrics.py covers them.
COMPONENTS = ["DCMotorElectrics"]
VERSIONS = [2, 3]
KINDS = ["cs", "me"]

# Per plant: the measured angle, its start parameter, the control input (a torque, or the
# motor's voltage), a mass to change, a constant, the states and their start parameters.
ANGLE = {"SingleLinkManipulator": "theta", "InertiaWheelPendulum": "theta1",
         "DCMotorLink": "theta", "FlexibleJointManipulator": "q1"}
ANGLE_START = {"SingleLinkManipulator": "theta0", "InertiaWheelPendulum": "theta1_0",
               "DCMotorLink": "theta0", "FlexibleJointManipulator": "q1_0"}
INPUT = {"SingleLinkManipulator": "T", "InertiaWheelPendulum": "tau", "DCMotorLink": "U",
         "FlexibleJointManipulator": "tau"}
MASS = {"SingleLinkManipulator": "m", "InertiaWheelPendulum": "m2", "DCMotorLink": "m",
        "FlexibleJointManipulator": "m"}
CONSTANT = {"SingleLinkManipulator": "theta_upright", "InertiaWheelPendulum": "theta1_upright",
            "DCMotorLink": "theta_upright", "FlexibleJointManipulator": "q1_upright"}
STATES = {
    "SingleLinkManipulator": ["theta", "omega"],
    "InertiaWheelPendulum": ["theta1", "omega1", "theta2", "omega2"],
    "DCMotorLink": ["theta", "omega", "i"],
    "FlexibleJointManipulator": ["q1", "w1", "q2", "w2"],
}
STATE_START = {
    "SingleLinkManipulator": ["theta0", "omega0"],
    "InertiaWheelPendulum": ["theta1_0", "omega1_0", "theta2_0", "omega2_0"],
    "DCMotorLink": ["theta0", "omega0", "i0"],
    "FlexibleJointManipulator": ["q1_0", "w1_0", "q2_0", "w2_0"],
}
# The start of a free swing from 1 rad; the flexible joint's motor starts with the link,
# its spring relaxed.
SWING = {plant: {ANGLE_START[plant]: 1.0} for plant in PLANTS}
SWING["FlexibleJointManipulator"]["q2_0"] = 1.0
# At rest upright (every state 0), the input drives this state's derivative alone.
DRIVEN = {"SingleLinkManipulator": 1, "InertiaWheelPendulum": 1, "DCMotorLink": 2,
          "FlexibleJointManipulator": 3}
UPRIGHT = {plant: {name: 0.0 for name in STATE_START[plant]} for plant in PLANTS}


# ---- the models, written independently of fmus/*/model.c ----------------------------------


def single_link_rhs(p):
    def f(t, x):
        theta, omega = x
        torque = p["m"] * p["g"] * p["l"] * math.sin(theta) - p["c"] * omega + p["T"] + p["T_dist"]
        return [omega, torque / (p["m"] * p["l"] ** 2)]

    return f


def pendulum_rhs(p):
    d11 = p["m1"] * p["lc1"] ** 2 + p["m2"] * p["l1"] ** 2 + p["I1"] + p["I2"]
    m_bar = p["m1"] * p["lc1"] + p["m2"] * p["l1"]
    mass = np.array([[d11, p["I2"]], [p["I2"], p["I2"]]])

    def f(t, x):
        q1, w1, q2, w2 = x
        rhs = [m_bar * p["g"] * math.sin(q1) - p["c1"] * w1 + p["tau_dist"],
               p["tau"] - p["c2"] * w2]
        a1, a2 = np.linalg.solve(mass, rhs)
        return [w1, a1, w2, a2]

    return f


def dc_motor_rhs(p):
    """(J + m l²) θ'' = m g l sin θ − b ω + k i + τ_d;  L i' = U − R i − k ω."""
    def f(t, x):
        theta, omega, current = x
        torque = (p["m"] * p["g"] * p["l"] * math.sin(theta) - p["damping"] * omega
                  + p["k"] * current + p["tau_dist"])
        return [omega, torque / (p["J"] + p["m"] * p["l"] ** 2),
                (p["U"] - p["R"] * current - p["k"] * omega) / p["L"]]

    return f


def flexible_joint_rhs(p):
    """Spong: I q1'' − m g l sin q1 + K (q1 − q2) = τ_d;  J q2'' − K (q1 − q2) = τ."""
    # diag(I, J) q'' = -S q + gravity(q1) + inputs, with the spring's stiffness matrix S
    inertia = np.array([p["I"], p["J"]])
    stiffness = p["K"] * np.array([[1.0, -1.0], [-1.0, 1.0]])

    def f(t, x):
        q = np.array([x[0], x[2]])
        generalized = (-stiffness @ q
                       + [p["m"] * p["g"] * p["l"] * math.sin(q[0]) + p["tau_dist"], p["tau"]])
        a1, a2 = generalized / inertia
        return [x[1], a1, x[3], a2]

    return f


RHS = {"SingleLinkManipulator": single_link_rhs, "InertiaWheelPendulum": pendulum_rhs,
       "DCMotorLink": dc_motor_rhs, "FlexibleJointManipulator": flexible_joint_rhs}


def start_values(model_description):
    return {v.name: float(v.start) for v in model_description.modelVariables
            if v.start is not None}


def reference_solution(plant, model_description, overrides, t_eval):
    """DOP853 solution of the plant from the FMU's start values with ``overrides``."""
    p = start_values(model_description) | overrides
    x0 = [p[name] for name in STATE_START[plant]]
    sol = solve_ivp(RHS[plant](p), (t_eval[0], t_eval[-1]), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12, t_eval=t_eval)
    assert sol.success
    return sol.y


# ---- driving an FMU through fmpy ---------------------------------------------------------


class Driver:
    """One FMU instance through fmpy's classes, with its log messages captured."""

    def __init__(self, extracted, plant, version, kind):
        from fmpy.fmi2 import FMU2Model, FMU2Slave
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        self.md, unzip_dir = extracted[plant, version]
        self.version, self.kind = version, kind
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        cls = {(2, "cs"): FMU2Slave, (2, "me"): FMU2Model,
               (3, "cs"): FMU3Slave, (3, "me"): FMU3Model}[version, kind]
        interface = self.md.coSimulation if kind == "cs" else self.md.modelExchange
        self.fmu = cls(guid=self.md.guid, unzipDirectory=unzip_dir,
                       modelIdentifier=interface.modelIdentifier, instanceName="test")
        self.instantiate()

    def instantiate(self):
        if self.version == 2:
            from fmpy.fmi2 import (
                calloc,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
                free,
            )
            from fmpy.logging import addLoggerProxy

            def log2(env, name, status, category, message):
                self.messages.append((status, message.decode()))

            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(log2)
            self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(self._callbacks))
            self.fmu.instantiate(callbacks=self._callbacks)
        else:
            def log3(env, status, category, message):
                self.messages.append((status, message.decode()))

            self.fmu.instantiate(logMessage=log3)

    def set(self, **values):
        vrs = [self.vr[k] for k in values]
        if self.version == 2:
            self.fmu.setReal(vrs, list(values.values()))
        else:
            self.fmu.setFloat64(vrs, list(values.values()))

    def get(self, *names):
        vrs = [self.vr[k] for k in names]
        return self.fmu.getReal(vrs) if self.version == 2 else self.fmu.getFloat64(vrs)

    def initialize(self, start_time=0.0, **values):
        if self.version == 2:
            self.fmu.setupExperiment(startTime=start_time)
        if values:
            self.set(**values)
        if self.version == 2:
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=start_time)
        self.fmu.exitInitializationMode()
        if self.kind == "me":
            if self.version == 2:
                self.fmu.newDiscreteStates()
            else:
                self.fmu.updateDiscreteStates()
            self.fmu.enterContinuousTimeMode()

    def step(self, t, h):
        return self.fmu.doStep(t, h)

    def derivatives(self, n):
        dx = np.zeros(n)
        ptr = dx.ctypes.data_as(POINTER(c_double))
        if self.version == 2:
            self.fmu.getDerivatives(ptr, n)
        else:
            self.fmu.getContinuousStateDerivatives(ptr, n)
        return dx

    def errors(self):
        return [m for s, m in self.messages if s >= 3]

    def free(self):
        self.fmu.freeInstance()


@pytest.fixture
def driver(extracted_fmus):
    made = []

    def make(plant, version, kind="cs"):
        d = Driver(extracted_fmus, plant, version, kind)
        made.append(d)
        return d

    yield make
    for d in made:
        d.free()


def run_cs(d, names, h, t_end, t0=0.0):
    n = round((t_end - t0) / h)
    out = [d.get(*names)]
    for k in range(n):
        d.step(t0 + k * h, h)
        out.append(d.get(*names))
    return np.array(out).T, t0 + h * np.arange(n + 1)


plants_versions = pytest.mark.parametrize(
    "plant,version", [(p, v) for p in PLANTS for v in VERSIONS])
built_versions = pytest.mark.parametrize(
    "plant,version", [(p, v) for p in PLANTS + COMPONENTS for v in VERSIONS])


# ---- tests ---------------------------------------------------------------------------------


def test_plant_names_lists_the_built_in_plants():
    assert sorted(PLANTS + COMPONENTS) == plant_names()


@built_versions
def test_fmu_validates(plant_fmus, plant, version):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(plant_fmus[plant, version])) == []


@built_versions
def test_build_has_no_compiler_warnings(plant_fmus, plant, version):
    # a build that warns keeps its log beside the FMU (one that does not, none)
    assert not plant_fmus[plant, version].with_suffix(".log").exists()


# SI base-unit exponents of every unit the plants declare, written out here by hand.
SI_EXPONENTS = {
    "s": {"s": 1}, "kg": {"kg": 1}, "m": {"m": 1}, "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "rad/s3": {"rad": 1, "s": -3},
    "kg.m2": {"kg": 1, "m": 2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "A": {"A": 1}, "A/s": {"A": 1, "s": -1}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2}, "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
}
# Units the new plants must declare.
DECLARED_UNITS = {
    "DCMotorLink": {"theta": "rad", "omega": "rad/s", "i": "A", "der(i)": "A/s", "U": "V",
                    "tau_dist": "N.m", "J": "kg.m2", "damping": "N.m.s/rad", "R": "Ohm",
                    "L": "H", "k": "N.m/A", "i0": "A"},
    "FlexibleJointManipulator": {"q1": "rad", "w2": "rad/s", "der(w2)": "rad/s2",
                                 "tau": "N.m", "tau_dist": "N.m", "I": "kg.m2",
                                 "J": "kg.m2", "K": "N.m/rad"},
    "DCMotorElectrics": {"i": "A", "der(i)": "A/s", "U": "V", "w": "rad/s", "tau": "N.m",
                         "R": "Ohm", "L": "H", "k": "N.m/A", "i0": "A"},
}


@built_versions
def test_model_description_units_are_defined_in_si(extracted_fmus, plant, version):
    md, _ = extracted_fmus[plant, version]
    definitions = {u.name: u for u in md.unitDefinitions}
    units = {v.name: v.unit for v in md.modelVariables}
    assert set(units.values()) - {None} == set(definitions)
    for name, unit in definitions.items():
        base = unit.baseUnit
        exponents = {k: getattr(base, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                     if getattr(base, k)}
        assert (exponents, base.factor, base.offset) == (SI_EXPONENTS[name], 1.0, 0.0), name
    assert units.items() >= DECLARED_UNITS.get(plant, {}).items()
    if plant in ANGLE:
        angle = next(v for v in md.modelVariables if v.name == ANGLE[plant])
        assert angle.displayUnit == "deg"


def test_voltage_and_force_units_convert_to_si():
    assert conversion("mV", {}, "voltage") == (1e-3, 0.0)
    assert conversion("V", {}, "voltage") == (1.0, 0.0)
    assert conversion("N", {}, "force") == (1.0, 0.0)
    with pytest.raises(UnitError, match="'A' .* is not a voltage unit like V"):
        conversion("A", {}, "voltage")
    with pytest.raises(UnitError, match="'N.m' .* is not a force unit like N"):
        conversion("N.m", {}, "force")
    for spelling in ("N.m", "Nm", "N*m"):  # exporters' spellings of the newton metre
        assert conversion(spelling, {}, "torque") == (1.0, 0.0)
    with pytest.raises(UnitError):  # not the nanometre, whatever its case
        conversion("Nm", {}, "position")


def test_fmu_path_reuses_the_cache_and_names_unknown_plants(plant_fmus):
    path = fmu_path("SingleLinkManipulator", 2)
    assert path == plant_fmus["SingleLinkManipulator", 2]
    with pytest.raises(BuildError, match="NoSuchPlant.*SingleLinkManipulator"):
        fmu_path("NoSuchPlant")


@plants_versions
def test_cs_free_swing_matches_scipy(driver, plant, version):
    d = driver(plant, version, "cs")
    d.initialize(**SWING[plant])
    got, t = run_cs(d, STATES[plant], 1e-3, 2.0)
    ref = reference_solution(plant, d.md, SWING[plant], t)
    assert np.max(np.abs(got[0] - ref[0])) < 1e-8
    assert np.max(np.abs(got - ref)) < 1e-7


@plants_versions
def test_me_free_swing_with_cvode_matches_scipy(plant_fmus, extracted_fmus, plant, version):
    from fmpy import simulate_fmu

    md, unzip_dir = extracted_fmus[plant, version]
    result = simulate_fmu(unzip_dir, fmi_type="ModelExchange", stop_time=2.0,
                          output_interval=0.01, relative_tolerance=1e-10,
                          start_values=SWING[plant], output=STATES[plant])
    ref = reference_solution(plant, md, SWING[plant], result["time"])
    assert np.max(np.abs(result[ANGLE[plant]] - ref[0])) < 1e-6


@pytest.mark.parametrize("version", VERSIONS)
def test_single_link_energy_is_conserved(driver, version):
    d = driver("SingleLinkManipulator", version, "cs")
    d.initialize(theta0=1.0)
    (theta, omega), _ = run_cs(d, ["theta", "omega"], 1e-3, 2.0)
    m, l, g = d.get("m", "l", "g")
    energy = 0.5 * m * l**2 * omega**2 + m * g * l * np.cos(theta)
    assert np.max(np.abs(energy - energy[0])) / abs(energy[0]) < 1e-9
    assert np.ptp(theta) > 1.0  # it really swung


@pytest.mark.parametrize("version", VERSIONS)
def test_flexible_joint_energy_is_conserved(driver, version):
    d = driver("FlexibleJointManipulator", version, "cs")
    d.initialize(q1_0=1.0, q2_0=1.2, w2_0=-2.0)
    (q1, w1, q2, w2), _ = run_cs(d, ["q1", "w1", "q2", "w2"], 1e-3, 3.0)
    inertia, rotor, stiffness, m, l, g = d.get("I", "J", "K", "m", "l", "g")
    energy = (0.5 * inertia * w1**2 + 0.5 * rotor * w2**2 + 0.5 * stiffness * (q1 - q2) ** 2
              + m * g * l * np.cos(q1))
    assert np.max(np.abs(energy - energy[0])) / abs(energy[0]) < 1e-9
    assert np.ptp(q1) > 1.0 and np.ptp(q1 - q2) > 0.1  # it swung and the spring worked


# A forced response from a state off every equilibrium: constant input and disturbance,
# friction in the motor.
FORCED = {
    "DCMotorLink": dict(theta0=2.5, omega0=-1.0, i0=0.3, U=1.5, tau_dist=0.05, damping=0.02),
    "FlexibleJointManipulator": dict(q1_0=2.8, w1_0=0.5, q2_0=3.0, w2_0=-1.0, tau=0.2,
                                     tau_dist=0.05),
}


def integrate_me(d, t_eval):
    """DOP853 (rtol = atol = 1e-12) on the ME FMU's own derivatives, from its states."""
    n = len(d.md.derivatives)
    x = np.zeros(n)
    dx = np.zeros(n)
    x_ptr, dx_ptr = (a.ctypes.data_as(POINTER(c_double)) for a in (x, dx))
    d.fmu.getContinuousStates(x_ptr, n)
    get_derivatives = (d.fmu.getDerivatives if d.version == 2
                       else d.fmu.getContinuousStateDerivatives)

    def f(t, state):
        d.fmu.setTime(t)
        x[:] = state
        d.fmu.setContinuousStates(x_ptr, n)
        get_derivatives(dx_ptr, n)
        return dx.copy()

    sol = solve_ivp(f, (t_eval[0], t_eval[-1]), x.copy(), method="DOP853", rtol=1e-12,
                    atol=1e-12, t_eval=t_eval)
    assert sol.success
    return sol.y


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("plant", list(FORCED))
def test_forced_response_matches_scipy(driver, plant, version, kind):
    d = driver(plant, version, kind)
    d.initialize(**FORCED[plant])
    if kind == "cs":
        got, t = run_cs(d, STATES[plant], 1e-3, 2.0)
    else:
        assert [u.variable.derivative.name for u in d.md.derivatives] == STATES[plant]
        t = np.linspace(0.0, 2.0, 201)
        got = integrate_me(d, t)
    ref = reference_solution(plant, d.md, FORCED[plant], t)
    assert np.ptp(ref[0]) > 0.5  # it moved
    assert np.max(np.abs(got - ref)) < 1e-8


def predicted_acceleration(plant, d, overrides):
    p = start_values(d.md) | overrides
    x = d.get(*STATES[plant])
    return np.array(RHS[plant](p)(0.0, x))


@plants_versions
def test_constant_input_gives_the_predicted_acceleration(driver, plant, version):
    torque = 2e-3 if plant == "InertiaWheelPendulum" else 0.3  # or the motor's voltage
    values = UPRIGHT[plant] | {INPUT[plant]: torque}
    me = driver(plant, version, "me")
    me.initialize(**values)
    dx = me.derivatives(len(STATES[plant]))
    expected = predicted_acceleration(plant, me, values)
    np.testing.assert_allclose(dx, expected, rtol=1e-13, atol=0)
    # by hand, at the upright equilibrium
    p = start_values(me.md)
    if plant == "SingleLinkManipulator":
        assert dx[1] == pytest.approx(torque / (p["m"] * p["l"] ** 2), rel=1e-14)
    elif plant == "InertiaWheelPendulum":
        d11 = p["m1"] * p["lc1"] ** 2 + p["m2"] * p["l1"] ** 2 + p["I1"] + p["I2"]
        assert dx[1] == pytest.approx(-torque / (d11 - p["I2"]), rel=1e-13)
        assert dx[3] == pytest.approx(torque * d11 / (p["I2"] * (d11 - p["I2"])), rel=1e-13)
    elif plant == "DCMotorLink":  # no current yet: the voltage drives the current alone
        assert list(dx) == [0.0, 0.0, pytest.approx(torque / p["L"], rel=1e-14)]
    else:  # the spring is relaxed: the torque drives the motor alone
        assert list(dx) == [0.0, 0.0, 0.0, pytest.approx(torque / p["J"], rel=1e-14)]
    # CS: the change of the driven state over a tiny step is its derivative * h
    cs = driver(plant, version, "cs")
    cs.initialize(**values)
    h = 1e-8
    cs.step(0.0, h)
    driven = cs.get(STATES[plant][DRIVEN[plant]])[0]
    assert driven == pytest.approx(expected[DRIVEN[plant]] * h, rel=1e-6)


@plants_versions
def test_changing_a_mass_between_steps_changes_the_acceleration(driver, plant, version):
    d = driver(plant, version, "cs")
    # in the single link gravity does not depend on m: only the torque term T/(m l²) does
    torque = 0.3 if plant == "SingleLinkManipulator" else 1e-3
    values = {ANGLE_START[plant]: 1.0, INPUT[plant]: torque}
    d.initialize(**values)
    der = f"der({STATES[plant][1]})"
    d.step(0.0, 1e-3)
    before = d.get(der)[0]
    np.testing.assert_allclose(before, predicted_acceleration(plant, d, values)[1], rtol=1e-13)
    new_mass = 2.0 * d.get(MASS[plant])[0]
    d.set(**{MASS[plant]: new_mass})
    after = d.get(der)[0]
    expected = predicted_acceleration(plant, d, values | {MASS[plant]: new_mass})[1]
    np.testing.assert_allclose(after, expected, rtol=1e-13)
    assert abs(after - before) > 1e-3 * abs(before)
    # and the next step integrates with the new mass
    d.step(1e-3, 1e-3)
    assert d.get("time")[0] == 2e-3


@pytest.mark.parametrize("kind", KINDS)
@plants_versions
def test_reset_restores_start_values(driver, plant, version, kind):
    d = driver(plant, version, kind)
    starts = start_values(d.md)
    d.initialize(**{ANGLE_START[plant]: 0.5, INPUT[plant]: 1e-3, MASS[plant]: 1.0})
    if kind == "cs":
        d.step(0.0, 0.01)
    else:
        d.fmu.setTime(0.01)
    d.fmu.reset()
    d.initialize()
    names = STATES[plant] + [INPUT[plant], MASS[plant]]
    expected = [starts[name] for name in STATE_START[plant]]
    expected += [starts[INPUT[plant]], starts[MASS[plant]]]
    assert list(d.get(*names)) == expected
    assert d.get("time")[0] == 0.0


@pytest.mark.parametrize("version", VERSIONS)
def test_instantiate_step_free_does_not_leak(extracted_fmus, version):
    import psutil

    d = Driver(extracted_fmus, "SingleLinkManipulator", version, "cs")
    fmu = d.fmu
    free_raw = fmu.fmi2FreeInstance if version == 2 else fmu.fmi3FreeInstance
    fmu.freeInstance = lambda: None  # keep the library loaded between cycles

    def cycle():
        d.initialize()
        d.step(0.0, 1e-3)
        free_raw(fmu.component)
        d.instantiate()

    for _ in range(200):
        cycle()
    rss = psutil.Process().memory_info().rss
    for _ in range(1000):
        cycle()
    growth = psutil.Process().memory_info().rss - rss
    free_raw(fmu.component)
    fmu.freeLibrary()
    assert growth < 1 << 20, f"RSS grew by {growth} bytes over 1000 cycles"


MISUSE = ["unknown_vr_get", "unknown_vr_set", "set_constant", "step_before_init",
          "negative_step", "zero_step", "fixed_after_init", "set_output"]


@pytest.mark.parametrize("case", MISUSE)
@plants_versions
def test_misuse_returns_error_and_logs(driver, plant, version, case):
    d = driver(plant, version, "cs")
    if case != "step_before_init":
        d.initialize()
    bad_vr = len(d.md.modelVariables) + 7
    setter = d.fmu.setReal if version == 2 else d.fmu.setFloat64
    getter = d.fmu.getReal if version == 2 else d.fmu.getFloat64
    calls = {
        "unknown_vr_get": (lambda: getter([bad_vr]), "unknown value reference"),
        "unknown_vr_set": (lambda: setter([bad_vr], [1.0]), "unknown value reference"),
        "set_constant": (lambda: d.set(**{CONSTANT[plant]: 1.0}), "constant"),
        "step_before_init": (lambda: d.step(0.0, 1e-3), "not initialized"),
        "negative_step": (lambda: d.step(0.0, -1e-3), "positive"),
        "zero_step": (lambda: d.step(0.0, 0.0), "positive"),
        "fixed_after_init": (lambda: d.set(**{ANGLE_START[plant]: 0.1}), "fixed parameter"),
        "set_output": (lambda: d.set(**{ANGLE[plant]: 0.1}), "cannot be set"),
    }
    call, text = calls[case]
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == 3
    assert any(text in m for m in d.errors()), d.messages
    # the instance survives and still works
    if case == "step_before_init":
        d.initialize()
    d.step(0.0, 1e-3)
    assert d.get("time")[0] == 1e-3


@pytest.mark.parametrize("version", VERSIONS)
def test_null_instance_is_an_error_not_a_crash(driver, version):
    d = driver("SingleLinkManipulator", version, "cs")
    raw_step = d.fmu.fmi2DoStep if version == 2 else d.fmu.fmi3DoStep
    with pytest.raises(FMICallException):
        if version == 2:
            raw_step(None, 0.0, 1e-3, 1)
        else:
            raw_step(None, 0.0, 1e-3, True, None, None, None, None)


@pytest.mark.parametrize("plant", PLANTS)
def test_fmi2_and_fmi3_give_identical_traces(driver, plant):
    traces = []
    for version in VERSIONS:
        d = driver(plant, version, "cs")
        d.initialize(**{INPUT[plant]: 2e-3, ANGLE_START[plant]: 2.0})
        traces.append(run_cs(d, STATES[plant], 1e-3, 1.0)[0])
    np.testing.assert_allclose(traces[0], traces[1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("version", VERSIONS)
def test_odd_step_ends_exactly_on_time(driver, version):
    plant = "SingleLinkManipulator"
    d = driver(plant, version, "cs")
    d.initialize(theta0=1.0)
    h = 0.7e-3
    for k in range(1000):
        t = k * h
        d.step(t, h)
        assert d.get("time")[0] == t + h
    ref = reference_solution(plant, d.md, {"theta0": 1.0}, [0.0, 1000 * h])
    assert abs(d.get("theta")[0] - ref[0][-1]) < 1e-8


# ---- building plants from outside fmus/ -------------------------------------------------

TOY_TOML = """
[model]
name = "ToyDecay"
description = "x' = -k x, a third-party-style FMU without reset"
states = ["x"]
fmi_versions = [3]
interfaces = ["cs"]
can_reset = false

[[variables]]
name = "x"
causality = "output"
unit = "m"
state_start = "x0"

[[variables]]
name = "k"
causality = "parameter"
start = 2.0

[[variables]]
name = "x0"
causality = "parameter"
variability = "fixed"
unit = "m"
start = 1.0
"""

TOY_C = """
#include "model_gen.h"
void model_derivatives(const double *v, double *dx) { dx[STATE_x] = -v[VR_k] * v[VR_x]; }
"""


def test_build_plant_outside_fmus_without_reset(tmp_path, fmu_cache):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    from fmpy.validation import validate_fmu

    plant_dir = tmp_path / "ToyDecay"
    plant_dir.mkdir()
    (plant_dir / "model.toml").write_text(TOY_TOML)
    (plant_dir / "model.c").write_text(TOY_C)
    paths = build_plant(plant_dir, tmp_path / "out")
    assert [p.name for p in paths] == ["ToyDecay_fmi3.fmu"]
    assert validate_fmu(str(paths[0])) == []
    md = read_model_description(paths[0])
    assert md.modelExchange is None
    unzip_dir = extract(str(paths[0]), unzipdir=str(tmp_path / "x"))
    messages = []
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzip_dir, modelIdentifier="ToyDecay",
                    instanceName="toy")
    fmu.instantiate(logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 0.5)
    assert fmu.getFloat64([1])[0] == pytest.approx(math.exp(-1.0), rel=1e-12)
    with pytest.raises(FMICallException):
        fmu.reset()
    assert any("reset not supported" in m for m in messages)
    fmu.freeInstance()


def test_build_errors_are_build_errors(tmp_path, monkeypatch):
    plant_dir = tmp_path / "Broken"
    plant_dir.mkdir()
    (plant_dir / "model.toml").write_text(TOY_TOML.replace("ToyDecay", "Broken"))
    (plant_dir / "model.c").write_text(TOY_C.replace("-v[VR_k]", "-v[VR_nope]"))
    with pytest.raises(BuildError, match="VR_nope.*full log: .*Broken_fmi3.log"):
        build_plant(plant_dir, tmp_path / "out")
    (plant_dir / "model.toml").write_text(TOY_TOML.replace('unit = "m"', 'unit = "furlong"'))
    with pytest.raises(BuildError, match=r"model.toml: variables\[0\].unit"):
        build_plant(plant_dir, tmp_path / "out")
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    (plant_dir / "model.toml").write_text(TOY_TOML)
    with pytest.raises(BuildError, match="no C compiler found on PATH"):
        build_plant(plant_dir, tmp_path / "out")


@pytest.mark.parametrize("plant", PLANTS)
def test_the_loop_table_names_variables_fit_for_their_part(plant):
    roles = loop_roles(plant)
    by_name = {v.name: v for v in load_plant(source_root() / plant).variables}
    assert (roles.output, roles.input) == (ANGLE[plant], INPUT[plant])
    assert by_name[roles.input].causality == by_name[roles.disturbance].causality == "input"
    assert {by_name[name].causality for name in (roles.output, roles.velocity, *roles.record)} \
        == {"output"}
    assert (by_name[roles.output].unit, by_name[roles.velocity].unit) == ("rad", "rad/s")
    assert roles.nominal_model in MODELS


def test_the_loop_table_is_optional_and_checked(tmp_path):
    with pytest.raises(KeyError):
        loop_roles("NoSuchPlant")
    plant_dir = tmp_path / "ToyDecay"
    plant_dir.mkdir()
    (plant_dir / "model.toml").write_text(TOY_TOML)
    assert load_plant(plant_dir).loop is None
    loop = '\n[loop]\ninput = "k"\noutput = "y"\nnominal_model = "single_link"\n'
    (plant_dir / "model.toml").write_text(TOY_TOML + loop)
    with pytest.raises(BuildError, match=r"model.toml: loop.output: 'y' is not declared"):
        load_plant(plant_dir)
    (plant_dir / "model.toml").write_text(TOY_TOML + loop.replace('"y"', '"x"'))
    assert load_plant(plant_dir).loop.output == "x"


STIFF = {"DCMotorLink": dict(L=1e-3), "FlexibleJointManipulator": dict(K=1000.0)}


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("plant", list(STIFF))
def test_the_cs_solver_meets_its_tolerance_on_a_faster_plant(driver, plant, version):
    """An electrical pole at R/L = 1000 rad/s, a spring mode at 250 rad/s: the substeps halve
    until the error per doStep meets solver_tolerance; with it off, the fixed substeps miss."""
    errors = {}
    for tolerance in (None, 0.0):
        d = driver(plant, version, "cs")
        overrides = FORCED[plant] | STIFF[plant]
        if tolerance is not None:
            overrides = overrides | {"solver_tolerance": tolerance}
        d.initialize(**overrides)
        got, t = run_cs(d, STATES[plant], 1e-3, 2.0)
        errors[tolerance] = np.max(np.abs(got - reference_solution(plant, d.md, overrides, t)))
    assert errors[None] < 1e-8 < errors[0.0]
