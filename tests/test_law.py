"""Each controller's law is written once: its generated Python and C are that law.

- Run directly on floats, the law (``Controller.law``) gives the bits of its generated
  Python phases, for every kind, order 1–4, every reconstructor rule, with delay,
  saturation and integrals, on sampled memories and inputs.
- Its generated C phases (``gpi_cosim/export/law_c.py``), compiled with the FMUs' flags,
  give the same bits again; and so on every other CPython found on the machine (pyenv's
  3.10, 3.12, 3.13), through the stdlib-only ``tests/law_driver.py``: from 3.12 the
  built-in ``sum`` is compensated, so a law that used it would differ there.
- The docs' worked example (``docs/examples/filtered_difference.py``) is a new kind with
  one module and one registry line: it runs, and exports to an FMU whose loop is the
  Python loop to the last bit.
- ``fmus/controller/`` holds no arithmetic and no constant: nothing is written twice.
"""

from __future__ import annotations

import importlib.util
import json
import os
import random
import re
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from c_library import compile_library

from gpi_cosim.control import CONTROLLERS, ControllerOptions
from gpi_cosim.control.law import LawInputs, Memory
from gpi_cosim.export.law_c import law_functions

ROOT = Path(__file__).resolve().parents[1]
DRIVER = Path(__file__).with_name("law_driver.py")


@dataclass(frozen=True)
class StubModel:
    """A nominal model of order n whose terms the test supplies (``terms`` is unused)."""

    order: int
    b: float
    input_quantity: str = "torque"
    natural_frequency: float = 1.0

    def terms(self, y):
        raise AssertionError("the test gives the jets")


def _gains(count: int, rng: random.Random) -> tuple[float, ...]:
    """The coefficients of ∏ (s + p_i), stable poles, largest first."""
    poly = [1.0]
    for _ in range(count):
        p = rng.uniform(2.0, 30.0)
        poly = [a + p * b for a, b in zip(poly + [0.0], [0.0] + poly, strict=True)]
    return tuple(poly[1:])


def controllers():
    """(id, controller) for every kind over orders, rules, integrals and delay."""
    rng = random.Random(21)
    out = []
    for kind, cls in CONTROLLERS.items():
        for order in (1, 2, 3, 4):
            if kind == "backward_difference" and order == 1:
                continue
            for variant in range(3):
                integrals = variant % 3 if kind != "gpi_observer" else 0
                model = StubModel(order, rng.choice((-1.0, 1.0)) * rng.uniform(0.5, 50.0))
                gains = _gains(order + integrals, rng)
                options = ControllerOptions(rng.choice((1e-3, 5e-4, 2e-3)),
                                            delay=variant == 1, bandwidth=10.0)
                extra = {}
                if kind == "gpi":
                    extra["reconstructor"] = ("trapezoid", "quadratic", "hold", "euler")[
                        (order + variant) % 4]
                if kind == "gpi_observer":
                    extra["disturbance_order"] = 1.0 + variant % 2
                if kind == "observer":
                    extra["initial_velocity"] = rng.uniform(-1, 1)
                controller = cls(model, gains, options, **extra)
                out.append((f"{kind}-n{order}-{variant}", controller))
    return out


CONTROLLER_CASES = controllers()


def sampled_cases(controller, rng: random.Random, count: int = 40) -> list[dict]:
    """Memories and inputs for every phase, with saturation held and not."""
    n, size = controller.order, sum(size for _, size in controller.memory_layout())
    measured, gains = controller.law_inputs()
    saturated = [i for i, name in enumerate(_names(controller)) if name == "saturated"][0]
    cases = []
    for k in range(count):
        m = [rng.uniform(-2, 2) * 10 ** rng.randint(-2, 2) for _ in range(size)]
        m[saturated] = float(k % 3 == 0)
        command_scale = rng.uniform(0.1, 100)
        cases.append({
            "phase": k % len(controller.law_program.phases), "m": m,
            "y": rng.uniform(-3, 3), "d": [rng.uniform(-5, 5) for _ in range(measured)],
            "r": [rng.uniform(-3, 3) for _ in range(controller.reference_order + 1)],
            "g": list(controller.gains), "low": -command_scale, "high": command_scale,
            "jets": [[rng.uniform(-10, 10) for _ in range(j + 1)] for j in range(n)]})
    return cases


def _names(controller) -> list[str]:
    return [name for name, size in controller.memory_layout() for _ in range(size)]


def _bits(values) -> list[int]:
    return [struct.unpack("<q", struct.pack("<d", float(v)))[0] for v in values]


@pytest.mark.parametrize(("label", "controller"), CONTROLLER_CASES,
                         ids=[label for label, _ in CONTROLLER_CASES])
def test_the_generated_python_is_the_law_on_floats(label, controller):
    rng = random.Random(label)
    for case in sampled_cases(controller, rng):
        memory = Memory(controller.memory_layout(), case["m"])
        inputs = LawInputs(case["y"], case["d"], case["r"], case["g"], case["low"],
                           case["high"], controller.model.b, controller.constants, case["jets"])
        direct = controller.law(memory, inputs, case["phase"])
        generated_memory, generated = controller.law_program.run[case["phase"]](
            tuple(case["m"]), case["y"], tuple(case["d"]), tuple(case["r"]), tuple(case["g"]),
            case["low"], case["high"], controller.model.b, controller.constants,
            lambda y, rows=case["jets"]: rows)
        assert _bits(generated) == _bits(direct), (label, case["phase"])
        assert _bits(generated_memory) == _bits(memory.flat()), (label, case["phase"])


def _harness(controller) -> str:
    """The law's C phases with the gains and limits in v, and a stub terms."""
    n, count = controller.order, len(controller.gains)
    defines = "".join(f"#define VR_k{count - 1 - i} {2 + i}\n" for i in range(count))
    phases = len(controller.law_program.phases)
    cases = "".join(f"    case {k}: phase_{k}(m, y, d, r, v, next, out); break;\n"
                    for k in range(phases))
    return ("#include <math.h>\n#include <string.h>\n#define VR_u_min 0\n#define VR_u_max 1\n"
            + defines + law_functions(controller, "", terms=False) +
            f"\nstatic double stub[{n}][{n + 1}];\n"
            f"static void terms(double y, double jets[][{n + 1}], const double *gpi_cosim_v)\n"
            "{\n    (void)y;\n    (void)gpi_cosim_v;\n    memcpy(jets, stub, sizeof stub);\n}\n"
            "void set_jets(const double *values) { memcpy(stub, values, sizeof stub); }\n"
            "void run(int phase, const double *m, double y, const double *d, const double *r,"
            " const double *v, double *next, double *out)\n{\n    switch (phase) {\n"
            f"{cases}    }}\n}}\n")


@pytest.fixture(scope="module")
def law_cases(tmp_path_factory) -> Path:
    """Every controller's phases as Python and as a C library, with sampled inputs."""
    folder = tmp_path_factory.mktemp("laws")
    controllers = []
    for i, (label, controller) in enumerate(CONTROLLER_CASES):
        library = folder / f"liblaw{i}.so"
        compile_library(_harness(controller), folder, f"law{i}")
        controllers.append({
            "name": label, "library": str(library), "order": controller.order,
            "sources": controller.law_program.sources, "b": controller.model.b,
            "L": list(controller.constants),
            "cases": sampled_cases(controller, random.Random(label))})
    path = folder / "cases.json"
    path.write_text(json.dumps(controllers), encoding="utf-8")
    return path


def _run_driver(python: str, cases: Path) -> dict:
    done = subprocess.run([python, str(DRIVER), str(cases)], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": ""})
    assert done.stdout.strip(), done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_generated_c_is_the_generated_python(law_cases):
    result = _run_driver(sys.executable, law_cases)
    assert result["difference"] is None, result
    assert result["compared"] == 40 * len(CONTROLLER_CASES)


def other_interpreters() -> list[str]:
    """CPython 3.10–3.13 other than this one: pyenv's versions, and python3.X on PATH."""
    found = {}
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    candidates = sorted(pyenv.glob("3.1[0-3]*/bin/python3")) if pyenv.is_dir() else []
    candidates += [Path(p) for minor in (10, 11, 12, 13)
                   if (p := shutil.which(f"python3.{minor}"))]
    for path in candidates:
        version = re.search(r"3\.1[0-3]", str(path.resolve())) or re.search(r"3\.1[0-3]",
                                                                          path.name)
        key = version.group(0) if version else str(path)
        if key != f"{sys.version_info[0]}.{sys.version_info[1]}":
            found.setdefault(key, str(path))
    return [found[key] for key in sorted(found)]


@pytest.mark.parametrize("python", other_interpreters() or ["none found"])
def test_the_law_keeps_its_bits_on_every_other_python(python, law_cases):
    if python == "none found":
        pytest.skip("no other CPython 3.10-3.13 on this machine (pyenv or python3.X)")
    result = _run_driver(python, law_cases)
    assert result["difference"] is None, result
    assert result["compared"] == 40 * len(CONTROLLER_CASES)


SUMMING = """#include <string.h>
static double stub[1][2];
void set_jets(const double *values) { memcpy(stub, values, sizeof stub); }
void run(int phase, const double *m, double y, const double *d, const double *r,
         const double *v, double *next, double *out)
{
    (void)phase; (void)y; (void)d; (void)r; (void)v;
    next[0] = m[0];
    out[0] = ((m[0] + m[1]) + m[2]) + m[3];
}
"""


def test_the_check_catches_the_builtin_sum(tmp_path):
    """The check can fail, on the issue's defect: a law whose Python adds with the built-in
    ``sum`` (compensated from 3.12) against a C loop differs on 3.12 and later only."""
    compile_library(SUMMING, tmp_path, "summing")
    source = ("def sample(m, y, d, r, g, low, high, b, L, terms):\n"
              "    return (m[0],), (sum(m[:4]),)\n")
    case = {"phase": 0, "m": [1e16, 1.0, -1e16, 1.0], "y": 0.0, "d": [], "r": [0.0],
            "g": [], "low": -1.0, "high": 1.0, "jets": [[0.0]]}
    cases = tmp_path / "summing.json"
    cases.write_text(json.dumps([{"name": "summing", "library": str(tmp_path / "libsumming.so"),
                                  "order": 1, "sources": [source], "b": 1.0, "L": [],
                                  "cases": [case]}]), encoding="utf-8")
    for python in [sys.executable, *other_interpreters()]:
        result = _run_driver(python, cases)
        compensated = tuple(map(int, result["python"].split(".")[:2])) >= (3, 12)
        assert (result["difference"] is not None) == compensated, result


# --- a new kind: one module and one registry line --------------------------------------------

def _docs_example():
    path = ROOT / "docs" / "examples" / "filtered_difference.py"
    spec = importlib.util.spec_from_file_location("filtered_difference", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.FilteredDifferenceController


def test_the_docs_new_kind_runs_and_exports_the_same_loop(monkeypatch, tmp_path):
    from gpi_cosim.config.load import load_scenario
    from gpi_cosim.export import export_controller
    from gpi_cosim.export.fmu_controller import compare_loops
    from gpi_cosim.sim.loop import simulate

    monkeypatch.setitem(CONTROLLERS, "filtered_difference", _docs_example())
    base = load_scenario(ROOT / "scenarios" / "paper_single_link.toml")
    data = base.data
    data["controller"] |= {"kind": "filtered_difference", "filter_time": 0.002}
    data["events"] = [{"time": 0.8, "parameter": "m", "factor": 1.3}]
    case = load_scenario(data, name=base.name, folder=base.folder, label="filtered.toml")
    python = simulate(case)
    assert python.metrics["status"] in ("ok", "lost")  # it ran the whole maneuver
    assert python.metrics["max_abs_error"] < 0.5
    fmu = export_controller(case, tmp_path / "filtered.fmu", 3)
    difference = compare_loops(case, fmu)
    assert difference["rows"] == len(python.trace)
    assert difference["output"] == 0.0 and difference["control"] == 0.0


# --- nothing written twice ----------------------------------------------------------------------

def _code(path: Path) -> str:
    """C without comments, strings, preprocessor lines."""
    text = re.sub(r"/\*.*?\*/", " ", path.read_text(encoding="utf-8"), flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    text = re.sub(r'"[^"\n]*"', '""', text)
    return "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))


@pytest.mark.parametrize("path", sorted((ROOT / "fmus" / "controller").glob("*.[ch]")),
                         ids=lambda p: p.name)
def test_the_controller_wrapper_has_no_arithmetic_and_no_constant(path):
    code = _code(path)
    assert not re.search(r"[-+/%]", code), f"{path.name}: arithmetic in the FMI wrapper"
    declarations = re.sub(r"\b(const\s+)?(double|int|char|void|unsigned)\s*\*", " ", code)
    assert "*" not in declarations, f"{path.name}: a product in the FMI wrapper"
    assert not re.search(r"\b\d", code), f"{path.name}: a numeric constant in the wrapper"


def test_the_scan_would_find_arithmetic(tmp_path):
    """The scan above can fail: a wrapper with one product and one literal is caught."""
    bad = tmp_path / "bad.c"
    bad.write_text("/* x * 2 */\nvoid f(double *v) { v[0] = v[1] * 2.0; }\n")
    code = _code(bad)
    assert "*" in re.sub(r"\b(const\s+)?(double|int|char|void|unsigned)\s*\*", " ", code)
    assert re.search(r"\b\d", code)
