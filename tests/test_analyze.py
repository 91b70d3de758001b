"""The sampled-loop analysis against an independent computation and against the real loop.

- The forward-mode Jacobian of every kind's traced law equals central differences of the
  compiled law the loop runs, at generated points (a nonlinear model, so that the
  model's own derivatives matter).
- On the linear LinearDrive FMU (``J y'' = −c y' + k u``, a carriage ``x' = R y'`` the
  angle does not see), ``analyze``'s closed-loop poles equal those of a loop written out
  here: the plant's exact ZOH (scipy ``expm``), and for gpi, observer and gpi_observer
  the law's recursion by hand (paper eq. 2.11 and NOTES.md: the reconstructor, the
  trapezoid integral of e, the discrete Luenberger / extended-state observer with its
  gain by Ackermann's formula in NumPy).
- The predicted largest stable h matches the real loop (the FMU in the loop): just
  below it the error decays, just above it grows (see :func:`growth`).
"""

from __future__ import annotations

import dataclasses
import math
import shutil

import numpy as np
import pytest
from scipy.linalg import expm
from third_party_fmus import test_fmus  # noqa: F401 (fixture)

from gpi_cosim import load_scenario, simulate
from gpi_cosim.analysis.analyze import analyze_scenario, largest_stable_period
from gpi_cosim.analysis.sampled import _LawPoint, slot_names
from gpi_cosim.codegen.derivative import evaluate_with_gradients
from gpi_cosim.control import CONTROLLERS, Controller

J, C_DAMP, K_GAIN, RADIUS = 0.01, 0.05, 1.0, 0.02  # LinearDrive's model.toml starts


def drive_scenario(fmu, folder, kind, h, wn=10.0, chi=0.85, beta=10.0, final=1.0,
                   delay=0, **simulation):
    """The LinearDrive FMU with a rigid_inertia model of its exact parameters."""
    shutil.copyfile(fmu, folder / fmu.name)
    controller = {"kind": kind, "sample_period": h, "delay": delay,
                  "model": {"kind": "rigid_inertia", "J": J, "c": C_DAMP},
                  "design": {"time": "physical", "chi": chi, "wn": wn, "beta": beta}}
    if kind == "gpi_observer":
        controller["design"] = {"time": "physical", "chi": chi, "wn": wn}
    return load_scenario({
        "name": "drive", "plant": {"fmu": fmu.name, "input": "drive_torque",
                                   "output": "shaft_angle", **simulation.pop("plant", {})},
        "reference": {"kind": "smooth_step", "initial": 0.0, "final": final,
                      "t_start": 0.0, "t_end": 1.0},
        "controller": controller, "simulation": {"stop_time": 2.0, **simulation}},
        folder=folder)


# ---------------------------------------------------------------- the hand-written loop

#: LinearDrive on (angle, speed, carriage): its A, B, and its model's φ_0 = a0 y,
#: φ_1 = a1 y and b (rigid_inertia: y'' = −(c/J) y' + (k/J) u).
DRIVE = (np.array([[0.0, 1.0, 0.0], [0.0, -C_DAMP / J, 0.0], [0.0, RADIUS, 0.0]]),
         np.array([0.0, K_GAIN / J, 0.0]), (0.0, -C_DAMP / J, K_GAIN / J))


def plant_zoh(a, b, h):
    """The exact ZOH (Φ, Γ) of x' = a x + b u."""
    n = len(a)
    block = np.zeros((n + 1, n + 1))
    block[:n, :n], block[:n, n] = a * h, b * h
    full = expm(block)
    return full[:n, :n], full[:n, n]


def ackermann(phi, poles, h):
    """L with eig(Φ − L C) = exp(p h), C = e_0: χ(Φ) O⁻¹ e_n."""
    n = len(phi)
    chi = np.real(np.poly(np.exp(np.asarray(poles, dtype=complex) * h)))
    chi_phi = sum(c * np.linalg.matrix_power(phi, n - i) for i, c in enumerate(chi))
    observability = np.array([np.linalg.matrix_power(phi, i)[0] for i in range(n)])
    return chi_phi @ np.linalg.solve(observability, np.eye(n)[:, -1])


def chain(n, h):
    return np.array([[h ** (j - i) / math.factorial(j - i) if j >= i else 0.0
                      for j in range(n)] for i in range(n)])


def hand_laws(gains, h, model, speed=5.0):
    """Each kind's sample, written out: ``law(y, memory, u_applied) -> (memory, command)``
    in deviations at a constant reference, for y'' = a1 y' + a0 y + b u (φ_0 = a0 y,
    φ_1 = a1 y, φ_1' = a1); ``u_applied`` is the input held over the last interval."""
    a0, a1, b = model

    def linearizing(y, velocity, integral):
        # v − φ_0(y) − φ_1'(y) ŷ', v = −k_{m+1} ŷ' − k_m e − k_{m−1} ∫e
        return (-gains[0] * velocity - gains[1] * y - gains[2] * integral - a0 * y
                - a1 * velocity) / b

    def gpi(y, memory, u_applied):
        zeta1, integral, y_prev = memory
        zeta1 = zeta1 + h * b * u_applied + 0.5 * h * (a0 * y_prev + a0 * y)  # trapezoid
        integral = integral + 0.5 * h * (y_prev + y)       # trapezoid ∫ e
        velocity = zeta1 + a1 * y                           # ŷ' = ζ1 + φ1(y)
        return [zeta1, integral, y], linearizing(y, velocity, integral)

    L2 = ackermann(chain(2, h), speed * np.roots([1.0, *gains[:2]]), h)

    def observer(y, memory, u_applied):
        z0, z1, integral, y_prev = memory
        innovation = y_prev - z0
        f1, f0 = a1 * y_prev, a0 * y_prev                   # hold: φ at y_k−1
        z0, z1 = (z0 + h * z1 + h * f1 + h * h / 2 * (b * u_applied + f0) + L2[0] * innovation,
                  z1 + h * (b * u_applied + f0) + L2[1] * innovation)
        integral = integral + 0.5 * h * (y_prev + y)
        return [z0, z1, integral, y], linearizing(y, z1 + a1 * y, integral)

    bandwidth = speed * np.max(np.abs(np.roots([1.0, *gains[:2]])))
    L3 = ackermann(chain(3, h), [-bandwidth] * 3, h)

    def extended(y, memory, u_applied):
        z0, z1, z2, y_prev = memory
        innovation = y_prev - z0
        f2, f1 = a1 * y_prev, a0 * y_prev + b * u_applied  # φ1(y), φ0(y) + b u; f0 = 0
        z = np.array([z0 + h * z1 + h * h / 2 * z2 + h * f2 + h * h / 2 * f1,
                      z1 + h * z2 + h * f1, z2]) + L3 * innovation
        velocity = z[1] + a1 * y
        command = (-gains[0] * velocity - gains[1] * y - a0 * y - a1 * velocity) / b \
            - z[2] / b
        return [*z, y], command

    return {"gpi": (gpi, 3), "observer": (observer, 4), "gpi_observer": (extended, 4)}


def hand_loop(kind, gains, h, plant=DRIVE, speed=5.0, delay=0):
    """The closed-loop matrix on [x; memory; u_applied (; pending)] of the loop written
    out: y_k read, the command computed, applied at once or (delay 1) one sample later."""
    a, b_plant, model = plant
    Phi, Gamma = plant_zoh(a, b_plant, h)
    law, size = hand_laws(gains, h, model, speed)[kind]
    n = len(a)

    def step(s):
        x, memory, u_applied = s[:n], s[n:n + size], s[n + size]
        memory, command = law(x[0], memory, u_applied)
        u = s[n + size + 1] if delay else command
        return [*(Phi @ x + Gamma * u), *memory, u, *([command] if delay else [])]

    total = n + size + 1 + delay
    return np.column_stack([step(column) for column in np.eye(total)])


def assert_same_poles(found, expected, tolerance=1e-9):
    """The nonzero poles agree one to one (the analysis keeps memory slots whose pole is
    0, e.g. φ_0 = 0 at the last sample, that the hand-written loop leaves out)."""
    found = [z for z in found if abs(z) > 1e-12]
    expected = [z for z in np.linalg.eigvals(expected) if abs(z) > 1e-12]
    assert len(found) == len(expected), (found, expected)
    for z in expected:
        distance = [abs(z - w) for w in found]
        i = int(np.argmin(distance))
        assert distance[i] <= tolerance, (z, found[i], distance[i])
        found.pop(i)


# ---------------------------------------------------------------------------- the tests

KINDS = ("gpi", "observer", "gpi_observer")


@pytest.mark.parametrize("kind", sorted(CONTROLLERS))
@pytest.mark.parametrize("seed", range(3))
def test_forward_mode_jacobian_is_the_compiled_laws(kind, seed, tmp_path):
    scenario = load_scenario("scenarios/paper_single_link.toml")
    spec = scenario.controller
    options = {key: option.default for key, option in CONTROLLERS[kind].scenario_options.items()}
    spec = dataclasses.replace(spec, kind=kind, options=options,
                               sample_period=[1e-3, 0.01, 0.05][seed])
    controller = Controller.from_spec(spec)
    rng = np.random.default_rng(seed)
    angle = float(rng.uniform(-3, 3))
    point = _LawPoint(controller, angle)
    memory = rng.normal(size=point.memory_size)
    memory[slot_names(point.layout).index("saturated")] = 0.0
    values, jacobian = point.evaluate(memory)
    run = controller.law_program.run[-1]
    arguments = controller._arguments()

    def law(m, y):
        reference = [y] + [0.0] * controller.reference_order
        memory_out, outputs = run(tuple(m), y, [0.0] * point.measured, reference, *arguments)
        return np.array([*memory_out, *outputs])

    np.testing.assert_array_equal(values, law(memory, angle))
    for j in range(point.memory_size):  # the memory columns, by central differences
        step = 1e-6 * max(1.0, abs(memory[j]))
        up, down = memory.copy(), memory.copy()
        up[j] += step
        down[j] -= step
        np.testing.assert_allclose(jacobian[:, j], (law(up, angle) - law(down, angle))
                                   / (2 * step), rtol=1e-5, atol=1e-5 * np.max(np.abs(
                                       jacobian)))
    # y and r[0] move together here (y = r), through the model's φ_k(y) too
    step = 1e-6
    total = jacobian[:, point.memory_size] + jacobian[:, point.memory_size + 1 + point.measured]
    np.testing.assert_allclose(total, (law(memory, angle + step) - law(memory, angle - step))
                               / (2 * step), rtol=1e-5, atol=1e-5 * np.max(np.abs(jacobian)))


def test_forward_mode_of_a_tree():
    from gpi_cosim.codegen import math_function, name, select

    x, y = name("x"), name("y")
    tree = select(x > y, math_function("sin", x) * y / (x - 3.0), -x * x)
    leaves = {"x": (0.7, np.array([1.0, 0.0])), "y": (0.2, np.array([0.0, 1.0]))}
    values, jac = evaluate_with_gradients([tree], leaves, 2)
    assert values[0] == math.sin(0.7) * 0.2 / (0.7 - 3.0)
    expected = [(math.cos(0.7) * 0.2 * (0.7 - 3.0) - math.sin(0.7) * 0.2) / (0.7 - 3.0) ** 2,
                math.sin(0.7) / (0.7 - 3.0)]
    np.testing.assert_allclose(jac[0], expected, rtol=1e-14)
    leaves["y"] = (0.9, np.array([0.0, 1.0]))  # the other branch
    np.testing.assert_allclose(evaluate_with_gradients([tree], leaves, 2)[1][0], [-1.4, 0.0])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("h", [0.002, 0.02, 0.06])
@pytest.mark.parametrize("design", [(10.0, 0.85, 10.0), (4.0, 0.6, 3.0)])
@pytest.mark.parametrize("delay", [0, 1])
def test_closed_loop_poles_match_the_loop_written_out(kind, h, design, delay,
                                                      test_fmus, tmp_path):  # noqa: F811
    wn, chi, beta = design
    scenario = drive_scenario(test_fmus["LinearDrive"][2], tmp_path, kind, h, wn, chi, beta,
                              delay=delay)
    analysis = analyze_scenario(scenario, scan=False)
    assert analysis.delay == delay
    expected = hand_loop(kind, scenario.controller.gains, h, delay=delay)
    assert len(analysis.points) == 2  # at 0 and at 1 rad: a linear plant, the same loop
    for point in analysis.points:
        assert_same_poles(list(point.poles), expected)
    # the carriage (and GPI's reconstructor offset) leave the angle at rest
    assert analysis.points[0].equilibrium_modes == (2 if kind == "gpi" else 1)


def growth(scenario, h):
    """max |e| over the last quarter of the run over max |e| over its second quarter:
    > 1 when the loop grows, < 1 when it decays (or inf when it diverged)."""
    data = dict(scenario.data)
    data["controller"] = {**data["controller"], "sample_period": h}
    result = simulate(load_scenario(data, folder=scenario.folder))
    if result.metrics["status"] == "diverged":
        return math.inf
    error = np.abs(result.trace["error"].to_numpy())
    quarter = len(error) // 4
    return float(np.max(error[3 * quarter:]) / np.max(error[quarter:2 * quarter]))


@pytest.mark.parametrize("kind", KINDS)
def test_the_largest_stable_period_is_the_real_loops(kind, test_fmus, tmp_path):  # noqa: F811
    """The run: 400 samples at the predicted limit h*, the plant started 0.1 rad off a
    constant reference (nothing else excites it). One grid step (1 % of h*) either side,
    the error's envelope changes over the 100 samples between the two quarters by a
    factor far from 1 (measured: below 0.05 and above 2 even at 0.5 %): the criterion
    (growth above or below 1) is decisive.
    """
    scenario = drive_scenario(test_fmus["LinearDrive"][2], tmp_path, kind, 0.01, final=0.0,
                              plant={"parameters": {"shaft_angle_start": 0.1}})
    analysis = analyze_scenario(scenario)
    (point,) = analysis.points
    limit = point.largest_stable_period
    assert limit is not None and 0.0 < limit
    grid_step = 0.01 * limit
    data = dict(scenario.data)
    data["simulation"] = {**data["simulation"], "stop_time": 400 * limit,
                          "divergence_limit": 1e3}
    long_run = load_scenario(data, folder=scenario.folder)
    assert growth(long_run, limit - grid_step) < 1.0
    assert growth(long_run, limit + grid_step) > 1.0


def test_largest_stable_period_brackets_the_first_crossing():
    # stable below 0.05, unstable on (0.05, 0.2), stable again above: the first crossing
    def radius(h):
        return 1.5 if 0.05 <= h < 0.2 else 0.5

    assert largest_stable_period(radius, 1.0) == pytest.approx(0.05, rel=1e-5)
    assert largest_stable_period(lambda h: 0.5, 1.0) is None
    assert largest_stable_period(lambda h: 2.0, 1.0) == 0.0


SPRING = {"m": 0.5, "k": 200.0, "d": 1.0}  # SpringMass's model.toml starts


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("h", [0.002, 0.01])
def test_poles_on_a_spring_mass_whose_position_is_a_local(kind, h, test_fmus,  # noqa: F811
                                                           tmp_path):
    """The Dymola-style SpringMass (position the local mass.s [m], force F [N]) with the
    ``linear`` model y'' = −(d/m) y' − (k/m) y + F/m (the identified model)."""
    m, k, d = SPRING["m"], SPRING["k"], SPRING["d"]
    fmu = test_fmus["SpringMass"][2]
    shutil.copyfile(fmu, tmp_path / fmu.name)
    design = {"time": "physical", "chi": 0.85, "wn": 20.0}
    if kind != "gpi_observer":
        design["beta"] = 20.0
    scenario = load_scenario({
        "name": "spring", "plant": {"fmu": fmu.name, "input": "F", "output": "mass.s"},
        "reference": {"kind": "smooth_step", "initial": 0.0, "final": 0.01, "t_start": 0.0,
                      "t_end": 0.5},
        "controller": {"kind": kind, "sample_period": h, "design": design,
                       "model": {"kind": "linear", "a": [-k / m, -d / m], "b": 1 / m,
                                 "input_quantity": "force", "output_quantity": "position"}},
        "simulation": {"stop_time": 1.0}}, folder=tmp_path)
    analysis = analyze_scenario(scenario, scan=False)
    assert (analysis.input_unit, analysis.output_unit) == ("N", "m")
    plant = (np.array([[0.0, 1.0], [-k / m, -d / m]]), np.array([0.0, 1 / m]),
             (-k / m, -d / m, 1 / m))
    expected = hand_loop(kind, scenario.controller.gains, h, plant=plant)
    for point in analysis.points:
        assert_same_poles(list(point.poles), expected)


@pytest.mark.parametrize("gain", [0.5, 3.0, 12.0])
@pytest.mark.parametrize("h", [0.01, 0.1])
def test_margins_of_a_sampled_integrator(gain, h):
    """L(z) = k h / (z − 1): |L| = k h / (2 sin(ωh/2)) and arg L = −(90° + ωh/2), so the
    gain crossover is ω = (2/h) asin(k h / 2), the phase margin 90° − ωh/2, the delay
    margin its lag over ω, and the gain margin 2 / (k h) at the Nyquist frequency."""
    from gpi_cosim.analysis.margins import margins

    found = margins((np.array([[1.0]]), np.array([[1.0]]), np.array([[gain * h]]),
                     np.array([[0.0]])), h)
    crossover = 2 / h * math.asin(gain * h / 2)
    phase = 90.0 - math.degrees(crossover * h / 2)
    assert found.gain_crossover == pytest.approx(crossover, rel=1e-10)
    assert found.phase_margin == pytest.approx(phase, rel=1e-10)
    assert found.delay_margin == pytest.approx(math.radians(phase) / crossover, rel=1e-10)
    assert found.gain_margin == pytest.approx(2 / (gain * h), rel=1e-12)
    assert found.phase_crossover == pytest.approx(math.pi / h, rel=1e-12)
    assert found.lower_gain_margin == 0.0


def radius_with_delay(loop, samples: int, equilibrium_modes: int) -> float:
    """The spectral radius of the loop with ``samples`` more unit delays at the plant
    input, the equilibrium modes (poles at 1) left out."""
    A, B, C, _ = loop.open_loop
    n = len(A)
    size = n + samples
    closed = np.zeros((size, size))
    closed[:n, :n] = A
    if samples:
        closed[:n, size - 1] = B[:, 0]                 # the plant gets the oldest input
        closed[n, :n] = -C[0]                          # u = −(C x) enters the line
        for i in range(1, samples):
            closed[n + i, n + i - 1] = 1.0
    else:
        closed[:n, :n] -= B @ C
    poles = np.linalg.eigvals(closed)
    poles = np.delete(poles, np.argsort(np.abs(poles - 1.0))[:equilibrium_modes])
    return float(np.max(np.abs(poles)))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("h", [0.002, 0.01])
def test_the_delay_margin_is_the_delay_the_loop_tolerates(kind, h):
    """On the single link at both ends: with ⌊delay margin⌋ samples of extra delay the loop
    is stable, with ⌈delay margin⌉ it is not (z^−k adds exactly the lag ωkh)."""
    from paper import paper_scenario

    integrals = {"controller__integrals": 0} if kind == "gpi_observer" else {}
    scenario = paper_scenario("single_link", controller__kind=kind,
                              controller__sample_period=h, **integrals)
    analysis = analyze_scenario(scenario, scan=False)
    for point, loop in zip(analysis.points, analysis.loops, strict=True):
        samples = point.delay_margin_samples
        assert 1.0 < samples < 100.0
        modes = point.equilibrium_modes
        assert radius_with_delay(loop, math.floor(samples), modes) < 1.0
        assert radius_with_delay(loop, math.ceil(samples), modes) > 1.0


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("h", [0.002, 0.05])
def test_the_gain_margin_is_the_gain_the_loop_tolerates(kind, h):
    """The loop gain times (1 ∓ 1e-6) × the gain margin: stable below, unstable above."""
    from paper import paper_scenario

    integrals = {"controller__integrals": 0} if kind == "gpi_observer" else {}
    scenario = paper_scenario("single_link", controller__kind=kind,
                              controller__sample_period=h, **integrals)
    analysis = analyze_scenario(scenario, scan=False)
    for point, loop in zip(analysis.points, analysis.loops, strict=True):
        A, B, C, _ = loop.open_loop
        assert 1.0 < point.gain_margin < math.inf
        for factor, stable in ((1 - 1e-6, True), (1 + 1e-6, False)):
            poles = np.linalg.eigvals(A - factor * point.gain_margin * B @ C)
            poles = np.delete(poles, np.argsort(np.abs(poles - 1.0))[:point.equilibrium_modes])
            assert (np.max(np.abs(poles)) < 1.0) == stable, (point.label, factor)


@pytest.mark.parametrize("integrals", [2, 3])
def test_an_order_3_reconstructor_is_one_equilibrium_family(integrals):
    """GPI on the DC motor + link (n = 3): its reconstructor's error is a polynomial of
    degree n − 2 = 1, a Jordan block of size 2 at z = 1 that the output does not see; the
    loop's spectral radius is that of the other poles, well inside the circle."""
    from paper import SCENARIOS

    data = load_scenario(SCENARIOS / "dc_motor_link.toml").data
    data["controller"] = {**data["controller"], "integrals": integrals}
    analysis = analyze_scenario(load_scenario(data, folder=SCENARIOS), scan=False)
    for point in analysis.points:
        poles = np.asarray(point.poles)
        assert np.sum(np.abs(poles - 1.0) <= 1e-5) == point.equilibrium_modes == 2
        assert point.stable and point.spectral_radius < 0.999
