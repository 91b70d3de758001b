"""The tutorial "From an FMU to a controller" (docs/tutorials/identify.md), run as written.

Its command block runs in a scratch folder (the repository named by ``REPO``, the
``gpi-cosim`` of this interpreter), and what it writes is checked against the spring-mass
plant's physics: b = 1/m, a = (−k/m, −d/m), the step tracked, the sampled loop stable,
the tuned design better over its set, the exported controller the same loop. The page's
identify and run outputs must be what the commands print.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from gpi_cosim.fmi.build import load_plant

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "tutorials" / "identify.md"
PLANT = {v.name: float(v.start) for v in load_plant(ROOT / "tests" / "fmus" / "SpringMass")
         .variables if v.causality == "parameter" and v.start is not None}


def blocks(kind: str) -> list[str]:
    """The page's fenced blocks of ``kind`` (bash, text, toml), in order."""
    return re.findall(rf"^```{kind}\n(.*?)^```", PAGE.read_text(), re.S | re.M)


@pytest.fixture(scope="module")
def tutorial(tmp_path_factory):
    """The command block's folder and everything it printed."""
    script = blocks("bash")[0]
    first = script.splitlines()[0]
    assert first == "REPO=$PWD && mkdir -p spring && cd spring"  # run from the repo root
    folder = tmp_path_factory.mktemp("tutorial")
    shell = (f'gpi-cosim() {{ "{sys.executable}" -m gpi_cosim.cli "$@"; }}\n'
             f"set -euo pipefail\n" + script.replace("REPO=$PWD", f"REPO={ROOT}", 1))
    done = subprocess.run(["bash", "-c", shell], cwd=folder, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return folder / "spring", done.stdout + done.stderr


def test_the_identified_model_is_the_spring_mass(tutorial):
    spring, _ = tutorial
    m, k, d = PLANT["m"], PLANT["k"], PLANT["d"]
    model = tomllib.loads((spring / "model.toml").read_text())["controller"]["model"]
    assert model["kind"] == "linear" and model["output_quantity"] == "position"
    assert model["b"] == pytest.approx(1 / m, rel=1e-8)
    assert model["a"] == pytest.approx([-k / m, -d / m], rel=1e-8)
    assert model["natural_frequency"] == pytest.approx((k / m) ** 0.5, rel=1e-8)


def test_the_run_tracks_the_local_position(tutorial):
    spring, _ = tutorial
    metrics = json.loads((spring / "out" / "run" / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["final_abs_error"] < 1e-6
    scenario = tomllib.loads((spring / "spring_mass.toml").read_text())
    final = scenario["reference"]["final"]
    assert metrics["peak_abs_control"] >= PLANT["k"] * final  # at least the spring's force


def test_the_analysis_is_stable_and_the_tune_improves(tutorial):
    spring, output = tutorial
    analysis = json.loads((spring / "out" / "analyze" / "analysis.json").read_text())
    for name in ("bode.png", "poles.png"):
        assert (spring / "out" / "analyze" / name).stat().st_size > 0
    points = analysis["points"]
    assert [p["label"] for p in points] == ["initial", "final"]
    for point in points:  # a linear plant: the same loop at both ends, and stable
        assert point["stable"] and point["spectral_radius"] < 1
        assert point["largest_stable_period"] > analysis["sample_period"]
    assert points[1]["input"] == pytest.approx(PLANT["k"] * 0.05, rel=1e-9)  # k s at rest
    scenario_line, best_line = re.findall(r"(?:scenario's design|best \(design \d+\)): .*: "
                                          r"([0-9.e+-]+) m", output)
    assert float(best_line) <= float(scenario_line)
    assert "max |Δy| = 0 m, max |Δu| = 0 N (same loop)" in output
    assert (spring / "out" / "controller.fmu").stat().st_size > 0


@pytest.mark.parametrize("heading", ["plants/SpringMass_fmi2.fmu: F → mass.s",
                                     "spring_mass: 1501 rows"])
def test_the_pages_outputs_are_what_the_commands_print(tutorial, heading):
    _, output = tutorial
    block = next(b for b in blocks("text") if heading in b)
    printed = {" ".join(line.split()) for line in output.splitlines()}
    for line in block.splitlines():
        assert " ".join(line.split()) in printed, line
