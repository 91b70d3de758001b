"""A value of -0.0 is its own: the caches of what is computed from numbers tell it from 0.0.

0.0 == -0.0 in Python, so a cache keyed by values (a nominal model's C terms, the loop in
C's arguments, a traced law, a run's targets, a sweep's parts) served a model or a
controller with -0.0 what was computed for its twin with 0.0, though ``atan2(s, -1)`` (π
or −π), a copied ``-c`` or an initial estimate tell them apart. Each here is computed as
it is alone, bit for bit, whatever its twin left in the caches; a NaN is found again
(:mod:`gpi_cosim.cache_keys`).
"""

from __future__ import annotations

import ctypes
import math
import struct
import weakref
from dataclasses import dataclass, replace

import numpy as np
import pytest
from c_library import compile_library
from paper import paper_data

import gpi_cosim.control.base
import gpi_cosim.sim.loop
from gpi_cosim import load_scenario, simulate
from gpi_cosim.batch.plan import plan_sweep
from gpi_cosim.cache_keys import exact_key
from gpi_cosim.control import Controller
from gpi_cosim.models import ExpressionModel
from gpi_cosim.sim import native_library
from gpi_cosim.sim.loop import build_controller


@dataclass(frozen=True)
class TiltedLink(ExpressionModel):
    """A single link whose gravity is tilted by ``atan2(s, -1)``: π for s = 0.0, −π for
    s = −0.0.

    Parameters
    ----------
    s : float
        The sign of the tilt [-].
    a : float
        Gravity over length [1/s²].
    """

    s: float = 0.0
    a: float = 24.5

    input_gain = "6.25"
    phi = ("a * sin(y + 0.001 * atan2(s, -1.0))", "-0.0 * y")
    natural_frequency = 4.95


def bits(values) -> list[int]:
    return [struct.unpack("<q", struct.pack("<d", float(v)))[0] for v in values]


def c_jets(c_terms: str, folder, name: str):
    """``jets_of(y) -> [φ_0, φ_1, φ_1']`` of the C statements ``c_terms``."""
    source = ("#include <math.h>\n#include <string.h>\n"
              "void jets_of(double y, double *out) {\n    double jets[2][3];\n"
              "    memset(jets, 0, sizeof jets);\n"
              + "".join(f"    {line}\n" for line in c_terms.splitlines()) +
              "    out[0] = jets[0][0]; out[1] = jets[1][0]; out[2] = jets[1][1];\n}\n")
    function = compile_library(source, folder, name).jets_of
    function.argtypes = (ctypes.c_double, ctypes.POINTER(ctypes.c_double))

    def jets_of(y: float) -> list[float]:
        out = (ctypes.c_double * 3)()
        function(y, out)
        return list(out)

    return jets_of


def python_jets(model, y: float) -> list[float]:
    (phi0,), (phi1, dphi1) = model.terms(y)
    return [phi0, phi1, dphi1]


def test_a_model_with_a_negative_zero_has_its_own_c_terms(tmp_path):
    plus, minus = TiltedLink(s=0.0), TiltedLink(s=-0.0)
    assert plus == minus and python_jets(plus, 0.3) != python_jets(minus, 0.3)
    for k, model in enumerate((plus, minus)):  # the twin's terms are cached first
        jets_of = c_jets(native_library.model_terms(model), tmp_path, f"terms{k}")
        for y in np.linspace(-3.0, 3.0, 61):
            assert bits(jets_of(y)) == bits(python_jets(model, y)), (model, y)


def a_scenario(engine: str = "native", **overrides):
    data = paper_data("single_link", simulation__stop_time=0.6, simulation__engine=engine)
    for key, value in overrides.items():
        data["controller"][key] = value
    return load_scenario(data)


def fresh_caches(monkeypatch) -> None:
    """Empty the caches of model terms, rendered loops, traced laws and run targets."""
    monkeypatch.setattr(native_library, "_TERMS", {})
    monkeypatch.setattr(native_library, "_SOURCES", weakref.WeakKeyDictionary())
    monkeypatch.setattr(gpi_cosim.control.base, "_PROGRAMS", {})
    monkeypatch.setattr(gpi_cosim.sim.loop, "_GRIDS", {})


@pytest.mark.parametrize("first", [0.0, -0.0])
def test_a_built_in_models_zero_is_passed_to_the_loop_in_c_with_its_sign(first, monkeypatch):
    """A built-in model's parameters are the loop in C's arguments: each model's are its
    own, whichever of the two was rendered first."""
    def literals(c: float) -> list[int]:
        return bits(native_library.law_literals(build_controller(a_scenario(
            model={"kind": "single_link", "c": c}))))

    alone = {}
    for c in (-first, first):  # by repr: a dict's keys 0.0 and -0.0 are one
        fresh_caches(monkeypatch)
        alone[repr(c)] = literals(c)
    fresh_caches(monkeypatch)
    after = {repr(c): literals(c) for c in (first, -first)}
    assert after == alone and alone["0.0"] != alone["-0.0"]


def run(scenario, model=None):
    """The trace's columns and metrics of a scenario, with ``model`` as its nominal model."""
    controller = build_controller(scenario) if model is None else \
        Controller.from_spec(replace(scenario.controller, model=model))
    result = simulate(scenario, controller=controller)
    return {name: bits(column) for name, column in result.columns.items()}, result.metrics


def test_the_loop_in_c_runs_a_negative_zero_model_as_the_python_loop(monkeypatch):
    plus, minus = TiltedLink(s=0.0), TiltedLink(s=-0.0)
    run(a_scenario("native"), plus)  # its C terms cached first
    python, c = run(a_scenario("python"), minus), run(a_scenario("native"), minus)
    assert c == python
    fresh_caches(monkeypatch)
    assert run(a_scenario("native"), minus) == python
    assert run(a_scenario("python"), plus)[0] != python[0]


def test_a_controller_of_a_negative_zero_option_traces_its_own_law(monkeypatch):
    """``observer_initial_velocity`` is a constant of the traced law: -0.0 its own."""
    def estimate(velocity: float, engine: str) -> tuple:
        scenario = a_scenario(engine, kind="observer", observer_initial_velocity=velocity)
        return run(scenario)

    fresh_caches(monkeypatch)
    alone = {engine: estimate(-0.0, engine) for engine in ("python", "native")}
    assert alone["python"] == alone["native"]
    fresh_caches(monkeypatch)
    estimate(0.0, "python")
    assert estimate(-0.0, "python") == alone["python"]
    assert estimate(-0.0, "native") == alone["native"]


def test_a_reference_from_a_negative_zero_has_its_own_targets(monkeypatch):
    def reference(initial: float) -> list[int]:
        data = paper_data("single_link", simulation__stop_time=0.6, reference__initial=initial,
                          simulation__engine="python")
        return bits(simulate(load_scenario(data)).columns["reference"][:5])

    fresh_caches(monkeypatch)
    alone = reference(-0.0)
    fresh_caches(monkeypatch)
    reference(0.0)
    assert reference(-0.0) == alone and math.copysign(1.0, struct.unpack(
        "<d", struct.pack("<q", alone[0]))[0]) == -1.0


def test_a_nan_parameter_finds_its_cached_terms(monkeypatch):
    calls = []

    @dataclass(frozen=True)
    class Counted(TiltedLink):
        def c_terms(self, number=None):
            calls.append(self)
            return super().c_terms(number)

    fresh_caches(monkeypatch)
    first, second = Counted(s=math.nan), Counted(s=float("nan"))
    assert first != second and exact_key(first) == exact_key(second)
    assert native_library.model_terms(first) == native_library.model_terms(second)
    assert len(calls) == 1 and len(native_library._TERMS) == 1


def test_a_sweep_run_of_a_negative_zero_plant_parameter_is_the_run_alone():
    """A sweep reads a run's controller once for all plants of the same parameters: a
    plant's c = -0.0 gives its runs its own nominal model, as the run alone has."""
    data = paper_data("single_link", simulation__stop_time=0.6)
    data["sweep"] = {"zip": {"plant": {"plant.parameters.c": [0.0, -0.0],
                                       "simulation.stop_time": [0.5, 0.6]}}}
    plan = plan_sweep(load_scenario(data))
    for index in range(2):
        planned = plan.scenario_of(index)
        alone = load_scenario(planned.data)
        assert exact_key(planned.controller.model) == exact_key(alone.controller.model)
    assert math.copysign(1.0, plan.scenario_of(1).controller.model.c) == -1.0


@dataclass(frozen=True)
class _Point:
    x: float
    tag: str = "p"


@pytest.mark.parametrize("value, other", [
    (_Point(0.0), _Point(-0.0)), ((0.0, "a"), (-0.0, "a")), ([1, 0.0], [1, -0.0]),
    ({"k": 0.0}, {"k": -0.0}), (1, 1.0), (True, 1), (np.float64(0.0), 0.0),
    ((_Point(1.0), (0.0,)), (_Point(1.0), (-0.0,)))], ids=str)
def test_exact_keys_differ_each_time_they_are_made(value, other):
    """The first key of a type and the next (its fields remembered, the common types
    taken by identity) tell the same values apart."""
    for _ in range(3):
        assert exact_key(value) != exact_key(other)
        assert exact_key(value) == exact_key(value) and hash(exact_key(other))
