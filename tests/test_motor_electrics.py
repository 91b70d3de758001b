"""The DCMotorElectrics component: its armature circuit against scipy, its declared lack of
direct feedthrough, and, coupled by hand to SingleLinkManipulator, DCMotorLink again.

The FMUs are driven through fmpy only (FMU2Slave/FMU3Slave), the coupling is a
Gauss-Seidel loop written out here, and the reference is the monolithic DCMotorLink FMU
with no rotor inertia (J = 0: the link alone carries the inertia m l²).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gpi_cosim.errors import BuildError
from gpi_cosim.fmi.build import fmu_path, load_plant, loop_roles, source_root

VERSIONS = [2, 3]
PLANTS = ["DCMotorElectrics", "SingleLinkManipulator", "DCMotorLink"]


class Slave:
    """One Co-Simulation instance of a built-in plant through fmpy, by variable name."""

    def __init__(self, unzipped, plant, version):
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        self.md, unzip_dir = unzipped[plant, version]
        self.version = version
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.start = {v.name: float(v.start) for v in self.md.modelVariables
                      if v.start is not None}
        cls = FMU2Slave if version == 2 else FMU3Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=unzip_dir,
                       modelIdentifier=self.md.coSimulation.modelIdentifier,
                       instanceName=plant)
        self.fmu.instantiate()

    def set(self, **values):
        vrs = [self.vr[k] for k in values]
        setter = self.fmu.setReal if self.version == 2 else self.fmu.setFloat64
        setter(vrs, list(values.values()))

    def get(self, *names):
        vrs = [self.vr[k] for k in names]
        return list(self.fmu.getReal(vrs) if self.version == 2 else self.fmu.getFloat64(vrs))

    def initialize(self, **values):
        """Set ``values`` (start values) and initialize at t = 0."""
        if self.version == 2:
            self.fmu.setupExperiment(startTime=0.0)
        self.set(**values)
        if self.version == 2:
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory):
    """``{(plant, fmi_version): (model_description, unzip_dir)}`` of the three plants."""
    from fmpy import extract, read_model_description

    root = tmp_path_factory.mktemp("motor_electrics")
    out = {}
    for plant in PLANTS:
        for version in VERSIONS:
            unzip_dir = extract(str(fmu_path(plant, version)),
                                unzipdir=str(root / f"{plant}_fmi{version}"))
            out[plant, version] = (read_model_description(unzip_dir), unzip_dir)
    return out


@pytest.fixture
def slave(unzipped):
    made = []

    def make(plant, version):
        made.append(Slave(unzipped, plant, version))
        return made[-1]

    yield make
    for s in made:
        s.free()


# ---- the declaration ------------------------------------------------------------------------


@pytest.mark.parametrize("version", VERSIONS)
def test_the_torque_depends_on_the_current_alone(unzipped, version):
    """No direct feedthrough: tau = k i and i are functions of the state i, not of U or w."""
    md, _ = unzipped["DCMotorElectrics", version]
    depends = {u.variable.name: [v.name for v in u.dependencies] for u in md.outputs}
    assert depends == {"i": ["i"], "tau": ["i"]}
    units = {v.name: v.unit for v in md.modelVariables}
    assert units.items() >= {"U": "V", "w": "rad/s", "tau": "N.m", "i": "A", "R": "Ohm",
                             "L": "H", "k": "N.m/A", "i0": "A"}.items()
    causality = {v.name: v.causality for v in md.modelVariables}
    assert [n for n, c in causality.items() if c == "input"] == ["U", "w"]


def test_the_electrics_is_a_component_without_a_loop_table():
    assert load_plant(source_root() / "DCMotorElectrics").loop is None
    with pytest.raises(BuildError, match="DCMotorElectrics.*no \\[loop\\] table"):
        loop_roles("DCMotorElectrics")


TOY = """
[model]
name = "Toy"
states = ["x"]

[[variables]]
name = "x"
causality = "output"
state_start = "x0"
{x}
[[variables]]
name = "y"
causality = "output"
computed = true
{y}
[[variables]]
name = "u"
causality = "input"
start = 0.0

[[variables]]
name = "x0"
causality = "parameter"
variability = "fixed"
start = 1.0
"""


@pytest.mark.parametrize("x, y, message", [
    ("", "depends_on = ['x0']", r"variables\[1\].depends_on: give a list of distinct inputs"),
    ("", "depends_on = ['u', 'u']", r"variables\[1\].depends_on: give a list of distinct"),
    ("", "depends_on = 'x'", r"variables\[1\].depends_on: give a list"),
    ("depends_on = []", "", r"variables\[0\].depends_on: a state output depends on its own"),
])
def test_depends_on_is_checked(tmp_path, x, y, message):
    (tmp_path / "model.toml").write_text(TOY.format(x=x, y=y))
    with pytest.raises(BuildError, match=message):
        load_plant(tmp_path)


def test_depends_on_gives_the_dependencies_of_each_output(tmp_path):
    from gpi_cosim.fmi.build.codegen import generate_model_description

    (tmp_path / "model.toml").write_text(TOY.format(x="", y="depends_on = ['x', 'u']"))
    plant = load_plant(tmp_path)
    assert [(v.name, v.depends_on) for v in plant.variables[1:3]] == [("x", (1,)), ("y", (1, 3))]
    fmi2 = generate_model_description(plant, 2)
    assert '<Unknown index="2" dependencies="2"/>' in fmi2
    assert '<Unknown index="3" dependencies="2 4"/>' in fmi2
    assert '<Output valueReference="2" dependencies="1 3"/>' in \
        generate_model_description(plant, 3)
    (tmp_path / "model.toml").write_text(TOY.format(x="", y=""))  # y: every known
    assert '<Output valueReference="2"/>' in generate_model_description(load_plant(tmp_path), 3)


# ---- the electrics alone against scipy ------------------------------------------------------

# A constant voltage against a constant back-emf, from a current off the equilibrium
# (U - k w) / R: the current settles with the time constant L / R = 0.04 s.
CONSTANT = dict(U=6.0, w=4.0, i0=-1.5)


@pytest.mark.parametrize("version", VERSIONS)
def test_the_current_under_constant_voltage_and_speed_matches_scipy(slave, version):
    d = slave("DCMotorElectrics", version)
    d.initialize(**CONSTANT)
    h, n = 1e-3, 300
    got = [d.get("i", "tau")]
    for k in range(n):
        d.fmu.doStep(k * h, h)
        got.append(d.get("i", "tau"))
    current, torque = np.array(got).T
    p = d.start | CONSTANT
    t = h * np.arange(n + 1)
    sol = solve_ivp(lambda t, x: [(p["U"] - p["R"] * x[0] - p["k"] * p["w"]) / p["L"]],
                    (0.0, t[-1]), [p["i0"]], method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=t)
    assert sol.success
    settled = (p["U"] - p["k"] * p["w"]) / p["R"]
    assert abs(sol.y[0][-1] - settled) < 1e-3 * abs(p["i0"] - settled)  # 7.5 L/R: it settled
    assert np.max(np.abs(current - sol.y[0])) < 1e-8
    assert np.max(np.abs(torque - p["k"] * sol.y[0])) < 1e-8


# ---- coupled by hand to the link, against the monolithic DCMotorLink -------------------------

T_END = 0.5  # [s]
VOLTAGE = 2.0  # [V]
THETA0 = 1.0  # [rad]
GRID = 2e-3  # [s] where the traces are compared
STEPS = [4e-4, 2e-4, 1e-4]  # [s] the macro steps of the Gauss-Seidel coupling


def monolithic(slave, version):
    """theta, omega, i of DCMotorLink with J = 0 on GRID; and its parameters."""
    d = slave("DCMotorLink", version)
    d.initialize(J=0.0, theta0=THETA0, U=VOLTAGE)
    out = [d.get("theta", "omega", "i")]
    for k in range(round(T_END / GRID)):
        d.fmu.doStep(k * GRID, GRID)
        out.append(d.get("theta", "omega", "i"))
    return np.array(out), d.start


def gauss_seidel(slave, version, h, p):
    """theta, omega, i on GRID of the electrics and the link, coupled at steps of ``h``.

    Each macro step: the electrics step with the link's present speed (w = omega), then
    the link steps with the electrics' new torque (T = tau, which depends on the current
    alone, so it is known at the end of the electrics' step).
    """
    electrics = slave("DCMotorElectrics", version)
    link = slave("SingleLinkManipulator", version)
    electrics.initialize(R=p["R"], L=p["L"], k=p["k"], i0=p["i0"], U=VOLTAGE)
    link.initialize(m=p["m"], l=p["l"], g=p["g"], c=p["damping"], theta0=THETA0,
                    omega0=p["omega0"])
    every = round(GRID / h)
    out = [link.get("theta", "omega") + electrics.get("i")]
    for k in range(round(T_END / h)):
        t = k * h
        electrics.set(w=link.get("omega")[0])
        electrics.fmu.doStep(t, h)
        link.set(T=electrics.get("tau")[0])
        link.fmu.doStep(t, h)
        if (k + 1) % every == 0:
            out.append(link.get("theta", "omega") + electrics.get("i"))
    return np.array(out)


@pytest.mark.parametrize("version", VERSIONS)
def test_electrics_and_link_by_gauss_seidel_converge_to_dc_motor_link_at_order_one(
        slave, version):
    reference, p = monolithic(slave, version)
    assert np.ptp(reference[:, 0]) > 1.0  # the link swung
    errors = np.array([np.max(np.abs(gauss_seidel(slave, version, h, p) - reference), axis=0)
                       for h in STEPS])
    orders = np.log2(errors[:-1] / errors[1:])  # per halving of h, per variable
    np.testing.assert_allclose(orders, 1.0, atol=0.01)
    assert np.all(errors[-1] < [2e-4, 1e-3, 1e-3])  # at h = 1e-4: theta, omega, i
