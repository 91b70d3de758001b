"""The nominal models ``gpi-cosim identify`` proposes, and loops whose output is a position.

- ``tabulated``: its Chebyshev interpolant of generated sine tables against the sine and
  its derivative, a polynomial table reproduced exactly, the clipping outside the table;
- every kind's ``y^(n) = Σ d^k/dt^k φ_k(y) + b u`` against its own equation, and its
  ``c_terms()`` against its Python ``terms`` to the last bit;
- the loops on ``tests/fmus/LinearDrive`` (``J y'' = −c y' + k u``, a belt carriage
  ``x = r y`` [m]): the three kinds track the shaft angle, the carriage's position is a
  loop of its own, and a linear or tabulated model of the drive is ``rigid_inertia``'s
  loop to the last bit (the same doubles by another statement);
- the exported controller closes the same loop, for every kind that accepts each model;
- a bad table, and an output of the other quantity, are one line naming the key.

The drive's values are read from its model.toml, the one source.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import random
import re
import shutil
import struct
import zipfile

import numpy as np
import pytest
from c_library import compile_library
from paper import paper_data
from paper import write_scenario as write_toml
from third_party_fmus import FOLDER, test_fmus  # noqa: F401 (fixture)

from gpi_cosim import load_scenario, simulate
from gpi_cosim.cli import main
from gpi_cosim.codegen.render import c_number
from gpi_cosim.control import CONTROLLERS
from gpi_cosim.errors import ScenarioError
from gpi_cosim.export import export_controller
from gpi_cosim.export.fmu_controller import compare_loops
from gpi_cosim.fmi.build import load_plant
from gpi_cosim.fmi.units import UnitError, conversion
from gpi_cosim.models import Chain, Linear, Tabulated

SIDE = 6  # the C array's side in this test
DRIVE = {v.name: float(v.start) for v in load_plant(FOLDER / "LinearDrive").variables
         if v.causality == "parameter" and v.start is not None}
J, C, K, R = DRIVE["J"], DRIVE["c"], DRIVE["k"], DRIVE["pulley_radius"]


def lobatto(low: float, high: float, count: int) -> np.ndarray:
    """Chebyshev points of the second kind on [low, high], ends included, increasing."""
    return (low + high) / 2 - (high - low) / 2 * np.cos(np.arange(count) * math.pi /
                                                        (count - 1))


def sine_tables(seed: int, count: int = 6):
    """``(model, f, f')``: generated ``A sin(w y + p)`` tables on generated ranges."""
    rng = random.Random(seed)
    cases = [(-math.pi, math.pi, 1.0, 0.0, 1.0)]
    cases += [(low, low + rng.uniform(0.5, 2 * math.pi), rng.uniform(0.3, 2.0),
               rng.uniform(-3, 3), rng.uniform(0.1, 30)) for low in
              (rng.uniform(-4, 0) for _ in range(count))]
    for low, high, w, p, amplitude in cases:
        y = lobatto(low, high, 41)
        model = Tabulated(y=list(y), a=list(amplitude * np.sin(w * y + p)), b=1.0, c=0.0)
        yield model, (lambda v, a=amplitude, w=w, p=p: a * math.sin(w * v + p)), \
            (lambda v, a=amplitude, w=w, p=p: a * w * math.cos(w * v + p)), amplitude


@pytest.mark.parametrize("case", range(7))
def test_the_tabulated_interpolant_of_a_sine_is_the_sine_and_its_slope_the_cosine(case):
    model, f, slope, amplitude = list(sine_tables(seed=3))[case]
    for y in np.linspace(model.y[0], model.y[-1], 3001):
        assert abs(model.a_at(float(y)) - f(y)) <= 1e-10 * amplitude
        assert abs(model.slope_at(float(y)) - slope(y)) <= 1e-10 * amplitude


def test_a_table_of_a_polynomial_is_the_polynomial_at_any_sample_points():
    """Degree len − 1 through the samples is exact interpolation: a polynomial of that
    degree, sampled anywhere (not at Chebyshev points), comes back with its derivative."""
    rng = random.Random(8)
    for count in (3, 4, 6, 8):
        coefficients = [rng.uniform(-2, 2) for _ in range(count)]
        polynomial = np.polynomial.Polynomial(coefficients)
        y = np.sort(np.array([rng.uniform(-1.5, 1.5) for _ in range(count)]))
        model = Tabulated(y=list(y), a=list(polynomial(y)), b=2.0, c=0.1)
        for v in np.linspace(y[0], y[-1], 301):
            assert model.a_at(float(v)) == pytest.approx(polynomial(v), abs=1e-9)
            assert model.slope_at(float(v)) == pytest.approx(polynomial.deriv()(v), abs=1e-8)


@pytest.mark.parametrize("case", range(7))
def test_outside_the_table_a_holds_its_end_value_and_its_slope_is_zero(case):
    model = list(sine_tables(seed=4))[case][0]
    first, last = model.a_at(model.y[0]), model.a_at(model.y[-1])
    span = model.y[-1] - model.y[0]
    for distance in (1e-12, 1e-3, 0.5 * span, 10 * span, 1e300):
        assert model.a_at(model.y[0] - distance) == first
        assert model.a_at(model.y[-1] + distance) == last
        assert model.slope_at(model.y[0] - distance) == 0.0
        assert model.slope_at(model.y[-1] + distance) == 0.0
    assert model.terms(model.y[-1] + 1.0)[0] == (last,)


def test_the_tabulated_single_link_is_the_single_link():
    """The paper's a(y) = (g/l) sin y tabulated: a, a' and ω0 = √(g/l) of the built-in."""
    from gpi_cosim.models import SingleLink

    link = SingleLink()
    y = lobatto(-math.pi, math.pi, 33)
    model = Tabulated(y=list(y), a=[link.terms(v)[0][0] for v in y], b=link.b,
                      c=link.damping_rate)
    assert model.natural_frequency == pytest.approx(link.natural_frequency, rel=1e-12)
    weight = link.g / link.l
    for v in np.linspace(-math.pi, math.pi, 1001):
        assert model.a_at(float(v)) == pytest.approx(weight * math.sin(v), abs=1e-10 * weight)
        assert model.slope_at(float(v)) == pytest.approx(weight * math.cos(v),
                                                         abs=1e-10 * weight)


def test_the_paper_loop_on_the_tabulated_single_link_is_the_paper_loop():
    """The built-in single link's a(y) at 33 Chebyshev points, c and b: GPI on that table
    reproduces the paper loop's max |e| (identify's acceptance asks 1 %)."""
    from gpi_cosim.models import SingleLink

    link = SingleLink()
    y = lobatto(-math.pi, math.pi, 33)
    table = {"kind": "tabulated", "y": list(y), "a": [link.terms(v)[0][0] for v in y],
             "c": link.damping_rate, "b": link.b}
    paper = simulate(load_scenario(paper_data("single_link")))
    tabulated = simulate(load_scenario(paper_data("single_link", controller__model=table)))
    assert tabulated.metrics["status"] == paper.metrics["status"] == "ok"
    assert tabulated.metrics["max_abs_error"] == pytest.approx(paper.metrics["max_abs_error"],
                                                               rel=1e-9)


def generated_models(seed: int) -> list:
    """Chains and linear models of orders 1 to 5 (zero, negative and positive a_k, either
    quantity, about y = 0 or an operating point), and tables of 3 to 40 generated
    samples."""
    rng = random.Random(seed)
    models = []
    for order in range(1, 6):
        b = rng.choice([-1, 1]) * 10 ** rng.uniform(-2, 3)
        models.append(Chain(order=order, b=b, output_quantity=rng.choice(["angle",
                                                                            "position"])))
        a = [rng.choice([0.0, rng.uniform(-50, 50)]) for _ in range(order)]
        models.append(Linear(a=a, b=b, input_quantity="force", output_quantity="position"))
        models.append(Linear(a=a, b=b, y0=rng.uniform(-4, 4),  # about an operating point
                             u0=rng.choice([0.0, rng.uniform(-2, 2)])))
    for count in (3, 5, 12, 40):
        low = rng.uniform(-3, 0)
        y = sorted({low + rng.uniform(0, 4) for _ in range(count - 1)} | {low})
        models.append(Tabulated(y=y, a=[rng.uniform(-20, 20) for _ in y],
                                b=rng.uniform(0.5, 30), c=rng.uniform(-1, 1)))
    return models


MODELS_UNDER_TEST = generated_models(seed=12)
IDS = [f"{type(m).__name__}-{m.order}-{i}" for i, m in enumerate(MODELS_UNDER_TEST)]


def own_rate(model, y: float, rates: list[float], u: float) -> float:
    """y^(n) from the model's own equation, written here: b u for a chain,
    a_0 (y − y0) + Σ_{k≥1} a_k y^(k) + b (u − u0) for a linear model, a(y) − c y' + b u for
    a table."""
    if isinstance(model, Chain):
        return model.b * u
    if isinstance(model, Linear):
        return sum(a * x for a, x in zip(model.a, [y - model.y0, *rates], strict=True)) \
            + model.b * (u - model.u0)
    return model.a_at(y) - model.c * rates[0] + model.b * u


@pytest.mark.parametrize("model", MODELS_UNDER_TEST, ids=IDS)
def test_the_terms_state_the_models_equation(model):
    """Each φ_k here is affine in y (its jet is (φ, φ', 0, …)), so d^k/dt^k φ_k(y) is
    φ_k' y^(k) for k ≥ 1: Σ_k d^k/dt^k φ_k + b u is the model's equation."""
    rng = random.Random(2)
    for _ in range(200):
        y, rates = rng.uniform(-4, 4), [rng.uniform(-10, 10) for _ in range(model.order - 1)]
        u = rng.uniform(-5, 5)
        jets = model.terms(y)
        assert [len(row) for row in jets] == list(range(1, model.order + 1))
        assert all(value == 0.0 for row in jets for value in row[2:])
        rate = jets[0][0] + sum(jets[k][1] * rates[k - 1] for k in range(1, model.order)) \
            + model.b * u
        assert rate == pytest.approx(own_rate(model, y, rates, u), rel=1e-12, abs=1e-12)


def bits(x: float) -> int:
    return struct.unpack("<q", struct.pack("<d", x))[0]


@pytest.mark.parametrize("model", MODELS_UNDER_TEST, ids=IDS)
def test_the_c_terms_are_the_python_terms_to_the_last_bit(model, tmp_path):
    source = ("#include <math.h>\n#include <string.h>\n"
              "void jets_of(double y, double *out) {\n"
              f"    double jets[{SIDE}][{SIDE}];\n    memset(jets, 0, sizeof jets);\n"
              + "".join(f"    {line}\n" for line in model.c_terms().splitlines()) +
              "    memcpy(out, jets, sizeof jets);\n}\n")
    jets_of = compile_library(source, tmp_path, "terms").jets_of
    jets_of.argtypes = (ctypes.c_double, ctypes.POINTER(ctypes.c_double))
    out = (ctypes.c_double * (SIDE * SIDE))()
    rng = random.Random(11)
    differ = []
    for y in [0.0, -0.0, 1e-300, -7.5, 7.5, 1e300] + [rng.uniform(-5, 5) for _ in range(3000)]:
        jets_of(y, out)
        for k, row in enumerate(model.terms(y)):
            differ += [(y, k, j) for j, value in enumerate(row)
                       if bits(out[k * SIDE + j]) != bits(value)]
    assert differ == []


def test_the_default_natural_frequencies():
    """ω0 = |a_0|^(1/n), the geometric mean of the open-loop poles' magnitudes: a_0 is
    in 1/s^n (n = 3: 1/s³, so the cube root, not the square root, is a rate)."""
    assert Linear(a=[-400.0, -2.0], b=2.0).natural_frequency == 20.0
    third = Linear(a=[-8000.0, 0.0, -3.0], b=1.0)
    assert third.natural_frequency == pytest.approx(20.0, rel=1e-15)
    poles = np.roots([1.0, 3.0, 0.0, 8000.0])  # s³ − a_2 s² − a_1 s − a_0
    assert np.prod(np.abs(poles)) ** (1 / 3) == pytest.approx(third.natural_frequency)
    assert Linear(a=[0.0, -5.0], b=2.0).natural_frequency == 1.0
    assert Linear(a=[0.0], b=2.0, natural_frequency=3.0).natural_frequency == 3.0
    assert Chain(order=3, b=1.0).natural_frequency == 1.0
    flat = Tabulated(y=[0.0, 1.0, 2.0], a=[4.0, 4.0, 4.0], b=1.0, c=0.0)
    assert flat.natural_frequency == 1.0


def test_a_model_built_from_numpy_arrays_is_the_model_of_the_lists():
    """identify builds its proposals from arrays: the same model as a scenario's lists."""
    y = lobatto(-1.0, 1.0, 7)
    from_arrays = Tabulated(y=y, a=np.sin(y), b=np.float64(2.0), c=0.0)
    assert from_arrays == Tabulated(y=list(y), a=list(np.sin(y)), b=2.0, c=0.0)
    assert all(type(v) is float for v in from_arrays.y + from_arrays.a)
    assert Linear(a=np.array([-4.0, -1.0]), b=1.0) == Linear(a=[-4.0, -1.0], b=1.0)


def test_a_model_survives_pickling_as_a_sweep_sends_it():
    import pickle

    for model in MODELS_UNDER_TEST:
        copy = pickle.loads(pickle.dumps(model))
        assert copy == model and copy.terms(0.3) == model.terms(0.3)
        assert copy.c_terms() == model.c_terms()


# --- the scenario's [controller.model] table ---------------------------------------------

BAD_TABLES = [
    ({"kind": "chain", "order": 2, "b": 0.0}, "controller.model.b", "must not be 0"),
    ({"kind": "chain", "order": 0, "b": 1.0}, "controller.model.order", ">= 1"),
    ({"kind": "chain", "b": 1.0}, "controller.model.order", "required"),
    ({"kind": "chain", "order": 2.5, "b": 1.0}, "controller.model.order", "integer"),
    ({"kind": "chain", "order": 2, "b": "big"}, "controller.model.b", "number"),
    ({"kind": "linear", "a": [], "b": 1.0}, "controller.model.a", "at least one"),
    ({"kind": "linear", "a": -4.0, "b": 1.0}, "controller.model.a", "list of numbers"),
    ({"kind": "linear", "a": [1.0, "x"], "b": 1.0}, "controller.model.a", "'x'"),
    ({"kind": "linear", "a": [1.0, math.inf], "b": 1.0}, "controller.model.a", "finite"),
    ({"kind": "linear", "a": [1.0], "b": math.nan}, "controller.model.b", "finite"),
    ({"kind": "linear", "b": 1.0}, "controller.model.a", "required"),
    ({"kind": "tabulated", "y": [0.0, 2.0, 1.0], "a": [0.0] * 3, "b": 1.0, "c": 0.0},
     "controller.model.y[2]", "strictly increasing"),
    ({"kind": "tabulated", "y": [0.0, 1.0, 1.0], "a": [0.0] * 3, "b": 1.0, "c": 0.0},
     "controller.model.y[2]", "strictly increasing"),
    ({"kind": "tabulated", "y": [0.0, 1.0, 2.0], "a": [0.0] * 2, "b": 1.0, "c": 0.0},
     "controller.model.a", "one value per sample point"),
    ({"kind": "tabulated", "y": [0.0, 1.0], "a": [0.0] * 2, "b": 1.0, "c": 0.0},
     "controller.model.y", "at least 3"),
    ({"kind": "tabulated", "y": [0.0, 1.0, 2.0], "a": [0.0] * 3, "b": 1.0},
     "controller.model.c", "required"),
    ({"kind": "chain", "order": 2, "b": 1.0, "output_quantity": "speed"},
     "controller.model.output_quantity", "'angle', 'position'"),
    ({"kind": "linear", "a": [0.0], "b": 1.0, "input_quantity": "current"},
     "controller.model.input_quantity", "'torque', 'voltage', 'force'"),
    ({"kind": "linear", "a": [0.0], "b": 1.0, "natural_frequency": -1.0},
     "controller.model.natural_frequency", "> 0"),
    ({"kind": "linear", "a": [0.0], "b": 1.0, "slope": 1.0}, "controller.model.slope",
     "unknown key"),
]


@pytest.mark.parametrize(("table", "key", "problem"), BAD_TABLES,
                         ids=[f"{t['kind']}-{k}-{p}" for t, k, p in BAD_TABLES])
def test_a_bad_table_is_one_line_naming_its_key(table, key, problem):
    with pytest.raises(ScenarioError) as raised:
        load_scenario(paper_data("single_link", controller__model=table))
    message = str(raised.value)
    assert "\n" not in message and f"{key}:" in message and problem in message, message


def test_the_tables_read_as_the_agreed_keys_say():
    data = paper_data("single_link", controller__model={
        "kind": "tabulated", "y": [-1, 0, 1], "a": [1, 0, -1], "c": 0.5, "b": 25,
        "input_quantity": "voltage", "output_quantity": "position", "natural_frequency": 7})
    model = load_scenario(data).controller.model
    assert model == Tabulated(y=(-1.0, 0.0, 1.0), a=(1.0, 0.0, -1.0), b=25.0, c=0.5,
                              input_quantity="voltage", output_quantity="position",
                              natural_frequency=7.0)
    assert model.order == 2 and isinstance(model.y[0], float)


# --- loops on the linear drive -----------------------------------------------------------

STEP = {"kind": "smooth_step", "initial": 0.0, "final": 1.0, "t_start": 0.2, "t_end": 1.0}
DESIGN = {"time": "physical", "chi": 0.85, "wn": 10.0, "beta": 10.0}
STOP_TIME = 4.0  # s: the chain's observer has its disturbance estimate settled by then
#: The drive seen from its shaft angle [rad], and from its carriage [m] (x = r y).
ANGLE_MODELS = {
    "linear": {"kind": "linear", "a": [0.0, -C / J], "b": K / J},
    "chain": {"kind": "chain", "order": 2, "b": K / J},
    "tabulated": {"kind": "tabulated", "y": list(lobatto(-2.0, 2.0, 9)), "a": [0.0] * 9,
                  "c": C / J, "b": K / J},
}
POSITION_MODELS = {
    "linear": {"kind": "linear", "a": [0.0, -C / J], "b": R * K / J,
               "output_quantity": "position"},
    "chain": {"kind": "chain", "order": 2, "b": R * K / J, "output_quantity": "position"},
}


def drive(fmu, model: dict, kind: str = "gpi", output: str = "shaft_angle",
          final: float = 1.0, **plant_keys):
    """The linear drive's scenario (a dict: the FMU by its absolute path)."""
    plant = {"fmu": str(fmu), "input": "drive_torque", "output": output, **plant_keys}
    if output == "shaft_angle":
        plant["velocity"] = "shaft_speed"
    return {"name": "drive", "plant": plant, "reference": {**STEP, "final": final},
            "controller": {"kind": kind, "sample_period": 1e-3, "model": model,
                           "design": DESIGN},
            "simulation": {"stop_time": STOP_TIME}}


@pytest.mark.parametrize(("model", "kind"), [("linear", "gpi"), ("chain", "gpi_observer"),
                                             ("tabulated", "gpi"), ("linear", "observer")])
def test_the_drive_tracks_its_shaft_angle(model, kind, test_fmus):  # noqa: F811
    result = simulate(load_scenario(drive(test_fmus["LinearDrive"][2], ANGLE_MODELS[model],
                                          kind)))
    assert result.metrics["status"] == "ok"
    assert result.metrics["final_abs_error"] < 1e-6


@pytest.mark.parametrize("model", ["linear", "tabulated"])
def test_a_model_of_the_drive_is_rigid_inertias_loop_to_the_last_bit(model, test_fmus):  # noqa: F811
    """φ_1 = (−c/J) y, b = k/J and φ_0 = 0: the doubles rigid_inertia computes."""
    fmu = test_fmus["LinearDrive"][2]
    rigid = simulate(load_scenario(drive(fmu, {"kind": "rigid_inertia", "J": J, "c": C,
                                               "k": K})))
    ours = simulate(load_scenario(drive(fmu, ANGLE_MODELS[model])))
    assert (ours.trace["output"].to_numpy() == rigid.trace["output"].to_numpy()).all()
    assert (ours.trace["control"].to_numpy() == rigid.trace["control"].to_numpy()).all()


@pytest.mark.parametrize(("model", "kind"), [("linear", "gpi"), ("chain", "gpi_observer"),
                                             ("linear", "observer")])
def test_the_carriage_position_is_a_loop_of_its_own(model, kind, test_fmus):  # noqa: F811
    """x'' = −(c/J) x' + (r k/J) u, in m: a 0.1 m step tracked to a micrometre."""
    result = simulate(load_scenario(drive(test_fmus["LinearDrive"][2], POSITION_MODELS[model],
                                          kind, output="carriage_position", final=0.1,
                                          record=["shaft_angle"])))
    trace = result.trace
    assert result.metrics["status"] == "ok" and result.metrics["final_abs_error"] < 1e-6
    assert trace["reference"].iloc[-1] == 0.1
    assert np.allclose(trace["output"], R * trace["shaft_angle"], rtol=1e-6, atol=1e-9)


def test_a_position_loops_verdict_and_swept_keys_are_in_metres(test_fmus):  # noqa: F811
    """The default settle band is 2 % of the step or 1 mm (not the angle's 0.01, a fifth
    of a 5 cm step), and a sweep's reference and limit columns are in m, not rad."""
    from gpi_cosim.batch.units import column_units
    from gpi_cosim.sim.loop import settle_tolerance

    for final, band in ((0.05, 1e-3), (0.1, 2e-3), (0.0, 1e-3)):
        scenario = load_scenario(drive(test_fmus["LinearDrive"][2], POSITION_MODELS["linear"],
                                       output="carriage_position", final=final))
        assert settle_tolerance(scenario) == pytest.approx(band, rel=1e-12)
    keys = ("reference.final", "simulation.divergence_limit", "controller.sample_period")
    assert [column_units(scenario, keys)[k] for k in keys] == ["m", "m", "s"]
    angle = load_scenario(drive(test_fmus["LinearDrive"][2], ANGLE_MODELS["linear"], final=0.0))
    assert settle_tolerance(angle) == 0.01
    assert column_units(angle, keys)["reference.final"] == "rad"
    # a run that misses the band says so in metres
    moving = load_scenario(drive(test_fmus["LinearDrive"][2], POSITION_MODELS["linear"],
                                 output="carriage_position", final=0.1))
    lost = dataclasses.replace(moving, simulation=dataclasses.replace(
        moving.simulation, settle_tolerance=1e-15))
    reason = simulate(lost).verdict.reason
    assert reason.startswith("final |e| = ") and reason.endswith(" m is not below "
                                                                 "settle_tolerance = 1e-15 m")


def test_a_position_runs_units_and_figure_are_in_metres(test_fmus, tmp_path):  # noqa: F811
    shutil.copyfile(test_fmus["LinearDrive"][2], tmp_path / "drive.fmu")
    data = drive("drive.fmu", POSITION_MODELS["linear"], output="carriage_position",
                 final=0.1)
    scenario = write_toml(tmp_path, data, "drive.toml")
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 0
    units = json.loads((tmp_path / "out" / "units.json").read_text())
    assert {k: units["trace.csv"][k] for k in ("reference", "output", "error",
                                                "velocity_estimate", "control")} == \
        {"reference": "m", "output": "m", "error": "m", "velocity_estimate": "m/s",
         "control": "N·m"}
    assert units["metrics.json"]["iae"] == "m·s" and units["metrics.json"]["ise"] == "m²·s"
    assert units["metrics.json"]["max_abs_error"] == "m"
    assert (tmp_path / "out" / "response.png").stat().st_size > 0


SLIDER = {v.name: float(v.start) for v in load_plant(FOLDER / "MillimetreSlider").variables
          if v.causality == "parameter" and v.start is not None}


def slider(fmu, kind: str) -> dict:
    """The millimetre slider (m x'' = −d x' + F, x in mm) moved 20 mm: a loop in m, N."""
    mass, damping = SLIDER["mass"], SLIDER["d"]
    model = {"kind": "chain", "order": 2, "b": 1 / mass} if kind == "gpi_observer" else \
        {"kind": "linear", "a": [0.0, -damping / mass], "b": 1 / mass}
    return {"name": "slider",
            "plant": {"fmu": str(fmu), "input": "push", "output": "position_mm",
                      "velocity": "speed_mm", "record": ["speed_mm"]},
            "reference": {**STEP, "final": 0.02},
            "controller": {"kind": kind, "sample_period": 1e-3, "design": DESIGN,
                           "model": {**model, "input_quantity": "force",
                                     "output_quantity": "position"}},
            "simulation": {"stop_time": STOP_TIME}}


@pytest.mark.parametrize("kind", ["gpi", "measured_velocity", "gpi_observer", "observer"])
def test_a_slider_in_millimetres_is_a_loop_in_metres(kind, test_fmus):  # noqa: F811
    """The FMU's mm and mm/s are the loop's m and m/s: the measured speed is the velocity
    estimate × 1000 exactly, and GPI's estimate, rebuilt from the position in m, matches
    it (a loop that took mm for m would rebuild a speed 1000 times too small)."""
    result = simulate(load_scenario(slider(test_fmus["MillimetreSlider"][2], kind)))
    trace = result.trace
    assert result.metrics["status"] == "ok" and result.metrics["final_abs_error"] < 1e-6
    measured = 1e-3 * trace["speed_mm"]
    if kind == "measured_velocity":
        assert (trace["velocity_estimate"] == measured).all()
    elif kind == "gpi":
        assert np.max(np.abs(trace["velocity_estimate"] - measured)) < 1e-9
    assert result.units()["trace.csv"]["speed_mm"] == "mm/s"
    assert result.units()["trace.csv"]["control"] == "N"


def test_position_units_convert_to_metres():
    assert conversion("mm", {}, "position") == (1e-3, 0.0)
    assert conversion("cm", {}, "position") == (1e-2, 0.0)
    assert conversion("mm/s", {}, "velocity") == (1e-3, 0.0)
    assert conversion("m/s2", {}, "acceleration") == (1.0, 0.0)
    for unit, quantity in (("deg", "position"), ("m", "angle"), ("rad/s", "velocity"),
                           ("mm", "angular velocity")):
        with pytest.raises(UnitError):
            conversion(unit, {}, quantity)


def run_cli_error(scenario, tmp_path, capfd) -> str:
    code = main(["run", str(scenario), "--out", str(tmp_path / "out")])
    captured = capfd.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2 and len(lines) == 1, captured.err
    assert not (tmp_path / "out").exists()
    return lines[0]


@pytest.mark.parametrize(("output", "model", "fix"), [
    ("carriage_position", {"kind": "rigid_inertia", "J": J, "c": C}, "position"),
    ("carriage_position", {"kind": "chain", "order": 2, "b": 1.0}, "position"),
    ("shaft_angle", POSITION_MODELS["linear"], "angle"),
], ids=["position-output-angle-built-in", "position-output-angle-chain",
        "angle-output-position-model"])
def test_an_output_of_the_other_quantity_is_one_line_naming_the_fix(output, model, fix,
                                                                    test_fmus, tmp_path,  # noqa: F811
                                                                    capfd):
    shutil.copyfile(test_fmus["LinearDrive"][2], tmp_path / "drive.fmu")
    data = drive("drive.fmu", model, output=output)
    data["plant"].pop("velocity", None)
    line = run_cli_error(write_toml(tmp_path, data, "drive.toml"), tmp_path, capfd)
    assert line.startswith("gpi-cosim: error: ") and "plant.output" in line and output in line
    assert f'output_quantity = "{fix}"' in line


def test_a_velocity_of_the_other_quantity_is_refused(test_fmus, tmp_path, capfd):  # noqa: F811
    shutil.copyfile(test_fmus["LinearDrive"][2], tmp_path / "drive.fmu")
    data = drive("drive.fmu", POSITION_MODELS["linear"], output="carriage_position",
                 final=0.1)
    data["plant"]["velocity"] = "shaft_speed"
    line = run_cli_error(write_toml(tmp_path, data, "drive.toml"), tmp_path, capfd)
    assert "plant.velocity" in line and "'rad/s'" in line and "m/s" in line


# --- exported, the one way ----------------------------------------------------------------

#: A table whose a(y) the loop feels, and whose range the step leaves (clipped at 0.6 rad).
EXPORT_TABLE = {"kind": "tabulated", "y": list(lobatto(-0.5, 0.6, 9)),
                "a": list(0.3 * np.sin(lobatto(-0.5, 0.6, 9))), "c": C / J, "b": K / J}
EXPORT_CASES = [(model, kind, "shaft_angle") for model in ("chain", "linear", "tabulated")
                for kind in CONTROLLERS] + \
    [("linear", kind, "carriage_position") for kind in ("gpi", "observer", "gpi_observer",
                                                        "backward_difference")] + \
    [("chain", "gpi_observer", "carriage_position")]


@pytest.mark.parametrize(("model", "kind", "output"), EXPORT_CASES,
                         ids=[f"{m}-{k}-{o}" for m, k, o in EXPORT_CASES])
def test_the_exported_controller_closes_the_same_loop(model, kind, output, test_fmus,  # noqa: F811
                                                      tmp_path):
    if output == "shaft_angle":
        table = EXPORT_TABLE if model == "tabulated" else ANGLE_MODELS[model]
        final = 1.0
    else:
        table, final = POSITION_MODELS[model], 0.1
    case = load_scenario(drive(test_fmus["LinearDrive"][2], table, kind, output, final))
    fmu = export_controller(case, tmp_path / "controller.fmu", 2)
    difference = compare_loops(case, fmu)
    assert difference["rows"] == round(STOP_TIME / 1e-3) + 1
    assert difference["output"] == 0.0 and difference["control"] == 0.0
    assert difference["velocity_estimate"] == 0.0


@pytest.mark.parametrize("kind", ["gpi", "measured_velocity", "gpi_observer"])
def test_the_slider_exports_with_its_millimetres(kind, test_fmus, tmp_path):  # noqa: F811
    from gpi_cosim.fmi.description import read_description

    case = load_scenario(slider(test_fmus["MillimetreSlider"][2], kind))
    fmu = export_controller(case, tmp_path / "slider.fmu", 2)
    units = {v.name: v.unit for v in read_description(fmu).modelVariables}
    assert units["y"] == "mm" and units["u"] == "N" and units["velocity_estimate"] == "m/s"
    assert units["reference_final"] == "m"
    if kind == "measured_velocity":
        assert units["dy"] == "mm/s"
    if kind == "gpi_observer":
        assert units["disturbance_estimate"] == "m/s2"
    difference = compare_loops(case, fmu)
    assert difference["output"] == 0.0 and difference["control"] == 0.0


def test_the_table_and_the_coefficients_are_literals_of_the_generated_c(test_fmus, tmp_path):  # noqa: F811
    fmu = test_fmus["LinearDrive"][2]
    for name, table in (("tabulated", EXPORT_TABLE), ("linear", ANGLE_MODELS["linear"])):
        case = load_scenario(drive(fmu, table))
        out = export_controller(case, tmp_path / f"{name}.fmu", 3)
        with zipfile.ZipFile(out) as archive:
            source = archive.read("sources/model.c").decode()
        model = case.controller.model
        if name == "tabulated":
            literals = [*model._series, model.y[0], model.y[-1], -model.c]
        else:
            literals = list(model.a)
        assert all(c_number(value) in source for value in literals)
        assert compare_loops(case, out)["output"] == 0.0


def test_a_position_sweeps_report_states_metres(test_fmus, tmp_path):  # noqa: F811
    """The report of a position loop: its worst runs, winners and axes in m, never rad."""
    shutil.copyfile(test_fmus["LinearDrive"][2], tmp_path / "drive.fmu")
    data = drive("drive.fmu", POSITION_MODELS["linear"], output="carriage_position",
                 final=0.1)
    data["simulation"]["stop_time"] = 1.5
    data["sweep"] = {"grid": {"controller.kind": ["gpi", "observer"],
                              "reference.final": [0.05, 0.1]}}
    scenario = write_toml(tmp_path, data, "drive.toml")
    assert main(["sweep", str(scenario), "--out", str(tmp_path / "s"), "--serial",
                 "--report"]) == 0
    page = (tmp_path / "s" / "report.html").read_text()
    assert "max |e| = " in page
    criterion = "at least 0.01 rad or 1 mm"  # the legend names both floors
    assert criterion in page and not re.search(r"\d rad\b", page.replace(criterion, ""))
    assert re.search(r"max \|e\| = [0-9.e+-]+ m,", page)
