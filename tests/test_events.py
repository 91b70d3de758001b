"""FMUs with state events are stepped correctly through their events (issue 5).

The test plant tests/fmus/HardStopLink/ is the single link with a hard stop at
``theta_stop`` (4 rad by default, beyond the hanging position pi) where the velocity
reverses, omega -> -e omega. Its one event indicator is located by the FMU's own RK4 in
Co-Simulation and by CVODE (gpi_cosim.fmi.plant's Model Exchange adapter) in Model Exchange.
The reference is an independent scipy ``solve_ivp`` with a terminal event and a restart.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from third_party_fmus import built

from gpi_cosim import load_scenario, simulate
from gpi_cosim.fmi.build import fmu_path
from gpi_cosim.fmi.plant import Plant

VERSIONS = [2, 3]
KINDS = ["cs", "me"]
H = 1e-3  # communication step [s]
T_END = 2.0
THETA0 = 1.0  # start of the free swing: falls through pi into the stop

# Tolerances per interface: the FMU's RK4 with 0.1 ms substeps / CVODE at rtol 1e-10.
ANGLE_TOL = {"cs": 1e-8, "me": 1e-5}  # rad
VELOCITY_TOL = {"cs": 1e-7, "me": 5e-5}  # rad/s
BOUNCE_TOL = {"cs": 1e-9, "me": 1e-6}  # s
RATIO_TOL = {"cs": 1e-9, "me": 1e-5}  # relative, energy ratio at the stop


@pytest.fixture(scope="module")
def hard_stop(fmu_cache):
    """``{fmi_version: path}`` of the HardStopLink FMUs, built once for this module."""
    return built("HardStopLink")


@pytest.fixture(scope="module")
def parameters(hard_stop):
    from fmpy import read_model_description

    md = read_model_description(str(hard_stop[2]))
    return {v.name: float(v.start) for v in md.modelVariables if v.start is not None}


# ---- the independent reference -------------------------------------------------------------


def rhs(p, torque=0.0):
    inertia = p["m"] * p["l"] ** 2

    def f(t, x):
        return [x[1], (p["m"] * p["g"] * p["l"] * math.sin(x[0]) - p["c"] * x[1] + torque)
                / inertia]

    return f


def reference(p, theta0, t_eval):
    """States at ``t_eval`` and the bounce times, restarting at each impact."""
    def hit(t, x):
        return p["theta_stop"] - x[0]

    hit.terminal, hit.direction = True, -1
    t0, x0, pieces, bounces = t_eval[0], [theta0, 0.0], [], []
    while True:
        sol = solve_ivp(rhs(p), (t0, t_eval[-1]), x0, method="DOP853", rtol=1e-12,
                        atol=1e-12, events=hit, dense_output=True)
        assert sol.success
        pieces.append((t0, sol.t[-1], sol.sol))
        if sol.status != 1:
            break
        t0, (theta, omega) = sol.t_events[0][0], sol.y_events[0][0]
        bounces.append(t0)
        x0 = [theta, -p["e"] * omega]
    out = np.empty((2, len(t_eval)))
    for k, t in enumerate(t_eval):
        start, end, dense = next(piece for piece in pieces if piece[0] <= t <= piece[1])
        out[:, k] = dense(t)
    return out, np.array(bounces)


# ---- running the FMU as the master does ------------------------------------------------------


def run(path, kind, values, n, h=H, t0=0.0, torque=None, names=("theta", "omega")):
    """Trace ``(len(names), n + 1)`` of the FMU through gpi_cosim.fmi.plant.Plant."""
    plant = Plant(path, interface=kind)
    try:
        plant.start(values, start_time=t0)
        read, out = plant.reader(list(names))
        write, inp = plant.writer(["T"])
        step = plant.stepper()
        trace = np.empty((n + 1, len(names)))
        for j in range(n + 1):
            assert read() < 3
            trace[j] = out
            if j == n:
                break
            if torque is not None:
                inp[0] = torque(t0 + j * h)
                assert write() < 3
            assert step(t0 + j * h, h) < 3, plant.log.last()
        return trace.T
    finally:
        plant.close()


def bounce_times_of(trace, t, p):
    """Each impact time implied by the FMU trace: from the first sample after the bounce,
    integrate back to the stop (depends on where the FMU located and applied the event)."""
    theta, omega = trace
    after = np.flatnonzero((omega[:-1] > 0) & (omega[1:] < 0)
                           & (theta[1:] > p["theta_stop"] - 0.2)) + 1

    def hit(s, x):
        return p["theta_stop"] - x[0]

    times = []
    for k in after:
        sol = solve_ivp(rhs(p), (t[k], t[k] - 2 * H), trace[:, k], method="DOP853",
                        rtol=1e-13, atol=1e-13, events=hit)
        times.append(sol.t_events[0][0])
    return np.array(times)


def energy(trace, p):
    theta, omega = trace
    return 0.5 * p["m"] * p["l"] ** 2 * omega**2 + p["m"] * p["g"] * p["l"] * np.cos(theta)


kinds_versions = pytest.mark.parametrize("version,kind",
                                         [(v, k) for v in VERSIONS for k in KINDS])


# ---- tests -------------------------------------------------------------------------------------


def test_event_indicators_are_declared(hard_stop, plant_fmus):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    for version, path in hard_stop.items():
        assert validate_fmu(str(path)) == []
        md = read_model_description(str(path))
        assert md.numberOfEventIndicators == 1
        assert not path.with_suffix(".log").exists()  # kept only when a build warns
        if version == 3:
            assert [u.variable.name for u in md.eventIndicators] == ["stop_indicator"]
    for path in plant_fmus.values():  # the built-in plants have none
        assert read_model_description(str(path)).numberOfEventIndicators == 0


@kinds_versions
def test_free_swing_into_the_stop_matches_scipy(hard_stop, parameters, version, kind):
    n = round(T_END / H)
    t = H * np.arange(n + 1)
    got = run(hard_stop[version], kind, {"theta0": THETA0}, n)
    ref, bounces = reference(parameters, THETA0, t)
    assert len(bounces) == 2  # the test really crosses events
    assert np.max(np.abs(got[0] - ref[0])) < ANGLE_TOL[kind]
    assert np.max(np.abs(got[1] - ref[1])) < VELOCITY_TOL[kind]
    found = bounce_times_of(got, t, parameters)
    assert len(found) == len(bounces)
    np.testing.assert_allclose(found, bounces, rtol=0, atol=BOUNCE_TOL[kind])


@kinds_versions
def test_kinetic_energy_at_the_stop_scales_by_e_squared(hard_stop, parameters, version, kind):
    p = parameters
    n = round(T_END / H)
    t = H * np.arange(n + 1)
    trace = run(hard_stop[version], kind, {"theta0": THETA0}, n)
    _, bounces = reference(p, THETA0, t)
    e_total = energy(trace, p)
    edges = np.concatenate([[-1.0], bounces, [T_END + 1.0]])
    plateaus = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        inside = (t > a + 2 * H) & (t < b - 2 * H)
        segment = e_total[inside]
        # energy is conserved between the bounces (c = 0)
        assert np.ptp(segment) < RATIO_TOL[kind] * abs(segment[0]) + 1e-12
        plateaus.append(segment.mean())
    potential_at_stop = p["m"] * p["g"] * p["l"] * math.cos(p["theta_stop"])
    kinetic_at_stop = np.array(plateaus) - potential_at_stop
    assert kinetic_at_stop[0] > 0.1  # a real impact
    ratios = kinetic_at_stop[1:] / kinetic_at_stop[:-1]
    np.testing.assert_allclose(ratios, p["e"] ** 2, rtol=RATIO_TOL[kind])


@kinds_versions
def test_the_stop_is_never_passed(hard_stop, parameters, version, kind):
    """Step the first impact on a 1 microsecond grid: the angle reaches the stop, never
    passes it, and the velocity is reversed right after."""
    p = parameters
    _, bounces = reference(p, THETA0, np.array([0.0, T_END]))
    t0 = math.floor((bounces[0] - 3e-3) / H) * H
    values = {"theta0": THETA0}
    h = 1e-6
    n = round(6e-3 / h)
    # the state 3 ms before the impact, then fine steps through it
    start = run(hard_stop[version], kind, values, round(t0 / H))[:, -1]
    fine = run(hard_stop[version], kind, {"theta0": start[0], "omega0": start[1]}, n, h=h,
               t0=t0)
    theta, omega = fine
    assert theta.max() <= p["theta_stop"] + 1e-9
    assert theta.max() > p["theta_stop"] - 1e-4  # it did get there
    k = int(np.argmax(theta))
    assert omega[k - 1] > 1.0 and omega[min(k + 2, n)] < -1.0
    t = t0 + h * np.arange(n + 1)
    assert abs(t[k] - bounces[0]) < 2 * h


@kinds_versions
def test_the_link_comes_to_rest_on_the_stop_and_leaves_it(hard_stop, parameters, version,
                                                          kind):
    """A torque into the stop: bounces of shrinking height (finitely many, not Zeno), then
    contact at exactly theta_stop; releasing the torque lets gravity pull it off."""
    p = parameters
    n = 3000
    trace = run(hard_stop[version], kind, {"theta0": 3.5, "e": 0.5}, n,
                torque=lambda s: 4.0 if s < 2.0 - H / 2 else 0.0,
                names=("theta", "omega", "in_contact"))
    theta, omega, contact = trace
    assert theta.max() <= p["theta_stop"]
    j = round(2.0 / H)
    assert contact[j] == 1.0 and theta[j] == p["theta_stop"] and omega[j] == 0.0
    first = int(np.argmax(contact > 0))
    assert 0.2 < first * H < 1.5
    assert np.all(contact[first:j + 1] == 1.0)
    assert contact[-1] == 0.0 and theta[-1] < p["theta_stop"] - 0.5


def test_fmi2_and_fmi3_give_identical_traces_through_events(hard_stop):
    traces = [run(hard_stop[v], "cs", {"theta0": THETA0}, 1500) for v in VERSIONS]
    np.testing.assert_allclose(traces[0], traces[1], rtol=0, atol=1e-12)


def test_without_crossings_the_event_path_is_bit_identical_to_the_plain_one(hard_stop):
    """HardStopLink with its stop out of reach steps like SingleLinkManipulator, to the bit:
    checking the indicators does not disturb normal stepping."""
    plain = run(fmu_path("SingleLinkManipulator", 2), "cs", {"theta0": THETA0}, 1000,
                torque=lambda s: 0.1 * math.sin(5 * s))
    stopped = run(hard_stop[2], "cs", {"theta0": THETA0, "theta_stop": 100.0}, 1000,
                  torque=lambda s: 0.1 * math.sin(5 * s))
    assert np.array_equal(plain, stopped)


# ---- GPI in the loop -------------------------------------------------------------------------


def scenario(folder, fmu, interface, final, name):
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(fmu, folder / fmu.name)
    final_text = f'"{final}"' if isinstance(final, str) else repr(final)
    path = folder / f"{name}.toml"
    path.write_text(f"""
name = "{name}"

[plant]
fmu = "{fmu.name}"
input = "T"
output = "theta"
interface = "{interface}"

[reference]
kind = "smooth_step"
initial = "pi"
final = {final_text}
t_start = 0.4
t_end = 1.2

[controller]
kind = "gpi"
sample_period = 1e-3

[controller.model]
kind = "single_link"
m = 0.5
l = 0.4
g = 9.8

[simulation]
stop_time = 2.0
""")
    return path


@pytest.mark.parametrize("version", VERSIONS)
def test_gpi_swings_the_me_link_clear_of_the_stop(hard_stop, tmp_path, version):
    path = scenario(tmp_path, hard_stop[version], "me", "-pi/2", "clear")
    result = simulate(load_scenario(path))
    m = result.metrics
    assert m["status"] == "ok", m
    assert m["final_abs_error"] < 1e-4, m
    assert m["max_abs_error"] < 5e-3, m


@pytest.mark.parametrize("kind", KINDS)
def test_gpi_driving_the_link_into_the_stop_holds_it_there(hard_stop, parameters, tmp_path,
                                                          kind):
    """The reference ends 0.3 rad beyond the stop (4.3 rad against theta_stop = 4 rad).

    The stop bounds the error near that gap, far inside the divergence limit (2 pi), so
    the run reaches its stop time with the link held against the stop: not diverged, but
    lost, the gap far outside its settle tolerance (2 % of the maneuver). The GPI's structural
    velocity estimate integrates the nominal model, which knows no stop: with e held
    near -gap, v = w' = -k2 w - k1 e - k0 int(e) settles on the ramp w' = -k0 e / k2,
    so the estimate winds up at that rate while the link is at rest, and the torque
    u = (v - a(theta)) / b presses the link into the stop against gravity.
    """
    p = parameters
    s = load_scenario(scenario(tmp_path, hard_stop[2], kind, 4.3, "into-the-stop"))
    result = simulate(s)
    m = result.metrics
    assert m["status"] == "lost" and result.verdict.tolerance == pytest.approx(
        0.02 * (4.3 - math.pi)), m
    t, output, error, control, estimate = (result.trace[c].to_numpy() for c in (
        "time", "output", "error", "control", "velocity_estimate"))
    assert output.max() <= p["theta_stop"] + 1e-9
    assert output.max() > p["theta_stop"] - 1e-3  # it did reach the stop
    gap = 4.3 - p["theta_stop"]
    assert gap - 1e-9 <= m["final_abs_error"] < gap + 1e-2  # held at the stop
    late = t >= 1.5
    k2, _, k0 = s.controller.gains
    wind_up = np.polyfit(t[late], estimate[late], 1)[0]  # [rad/s²]; the link is at rest
    assert wind_up == pytest.approx(-k0 * error[late].mean() / k2, rel=0.05)
    gravity = p["m"] * p["g"] * p["l"] * math.sin(p["theta_stop"])  # [N·m], pulls it off
    assert np.all(control[late] + gravity > 0.3)  # net torque into the stop
