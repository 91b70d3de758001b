"""The layout refactor changed no behaviour: outputs are bit-identical to those saved
before it, in ``tests/data/`` (the paper scenarios' trace.csv and metrics.json from
``gpi-cosim run``, and a small sweep's runs.parquet from ``gpi-cosim sweep``).

Saved again once, on purpose, when the smooth step's integer powers became products and
the observers' gains plain-float Ackermann (issue 14: NumPy's SIMD ``pow`` and LAPACK
differ from the C library's arithmetic in the last bit on some CPUs, and the exported
controller FMU computes the same in C): every value moved by round-off only, at most
7e-12 of the sweep's table and 1.2e-12 of the traces.

The sweep's table saved again when runs gained their verdict (issue 19): the 8 runs that
end far from the reference (torque-limited, 0.077 to 2.3 rad off) became ``lost``, with
their reason in ``error``; every other value is bit-identical to the table before."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from gpi_cosim.cli import main

DATA = Path(__file__).parent / "data"
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.mark.parametrize("name", ["paper_single_link", "paper_inertia_wheel"])
def test_paper_run_is_bit_identical(name, tmp_path):
    assert main(["run", str(SCENARIOS / f"{name}.toml"), "--out", str(tmp_path)]) == 0
    saved = DATA / name
    assert json.loads((tmp_path / "metrics.json").read_text()) == \
        json.loads((saved / "metrics.json").read_text())
    # The CSV text itself: pandas writes floats as their shortest round-trip repr.
    assert (tmp_path / "trace.csv").read_text() == (saved / "trace.csv").read_text()


@pytest.fixture(scope="module")
def saved_sweep():
    return pd.read_parquet(DATA / "baseline_sweep.runs.parquet")


def test_sweep_table_is_bit_identical(tmp_path, saved_sweep):
    """By the Python loop, the reference (its Model Exchange runs integrated as saved)."""
    out = tmp_path / "sweep"
    assert main(["sweep", str(DATA / "baseline_sweep.toml"), "--out", str(out),
                 "--workers", "2", "--engine", "python"]) == 0
    got = pd.read_parquet(out / "runs.parquet")
    saved = saved_sweep
    assert list(got.columns) == list(saved.columns)
    # ok exactly where the final |e| is inside 2 % of the maneuver: 3π/2 on the single
    # link, π on the pendulum (none of these runs grows at the end)
    amplitude = got["plant.model"].map({"SingleLinkManipulator": 1.5 * math.pi,
                                        "InertiaWheelPendulum": math.pi})
    inside = got["final_abs_error"] < 0.02 * amplitude
    assert (got["status"] == inside.map({True: "ok", False: "lost"})).all()
    assert inside.sum() == 2 and got.loc[~inside, "error"].str.contains("settle_tolerance").all()
    pd.testing.assert_frame_equal(got, saved, check_exact=True)


def test_the_loop_in_c_gives_the_saved_table(tmp_path, saved_sweep):
    """By the default engine (C): the Co-Simulation runs bit for bit. The Model Exchange
    ones are integrated by another method (CVODE's Adams in C, fmpy's BDF in Python) at the
    same plant.tolerance: they agree to the integration error, here below 1e-6 rad on the
    angle's metrics and 1e-5 relative on its integrals."""
    out = tmp_path / "sweep"
    assert main(["sweep", str(DATA / "baseline_sweep.toml"), "--out", str(out),
                 "--workers", "2"]) == 0
    got = pd.read_parquet(out / "runs.parquet")
    cs = got["plant.interface"] == "cs"
    assert cs.sum() == (~cs).sum() == 5
    pd.testing.assert_frame_equal(got[cs], saved_sweep[cs], check_exact=True)
    pd.testing.assert_frame_equal(got[~cs], saved_sweep[~cs], check_exact=False, rtol=1e-5,
                                  atol=1e-6)
