"""A run's verdict on the FMU loops: ok only if it tracks, lost or diverged otherwise.

The expected verdicts come from physics the loop must obey, not from gpi_cosim's own
output: GPI with one integral holds a step disturbance torque d at the offset k2·b·d/k0
(b the model's input gain), and a ramp disturbance r·t at a ramp of slope k2·b·r/k0, which
two integrals hold at a constant offset instead. The default tolerance is 2 % of the
maneuver's amplitude: 3π/2 on the single link, π on the pendulum.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from paper import SCENARIOS, paper_data, paper_scenario

from gpi_cosim import load_scenario, simulate
from gpi_cosim.batch.plan import plan_sweep, scenario_for
from gpi_cosim.batch.sweep import SweepOptions, run_sweep
from gpi_cosim.batch.tune import reduce_objective

SERIAL = SweepOptions(executor="serial", progress=False)
#: The maneuver's amplitude [rad], the run's end [s] and a disturbance start after the
#: maneuver has settled [s], per paper plant.
PLANTS = {"single_link": (1.5 * math.pi, 4.0, 1.5), "pendulum": (math.pi, 6.0, 2.5)}


def offset_gain(s) -> float:
    """k2·|b|/k0 [rad per N·m]: GPI m = 1's offset per unit of step disturbance torque."""
    k2, _, k0 = s.controller.gains
    return k2 * abs(s.controller.model.b) / k0


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("ratio", [0.25, 0.8, 1.25, 3.0])  # predicted offset / tolerance
def test_gpi_m1_under_a_step_torque_is_ok_exactly_while_its_offset_is_inside_tolerance(
        plant, ratio):
    amplitude, stop, start = PLANTS[plant]
    tolerance = 0.02 * amplitude
    d = ratio * tolerance / offset_gain(paper_scenario(plant))
    disturbance = {"kind": "step", "amplitude": d, "start": start}
    result = simulate(paper_scenario(plant, disturbance=disturbance,
                                     simulation__stop_time=stop))
    m = result.metrics
    assert m["final_abs_error"] == pytest.approx(ratio * tolerance, rel=1e-4)
    assert m["status"] == ("ok" if ratio < 1 else "lost"), result.verdict
    assert result.verdict.tolerance == pytest.approx(tolerance)
    # two integrals remove the offset: ok whatever the torque
    second = simulate(paper_scenario(plant, disturbance=disturbance, controller__integrals=2,
                                     simulation__stop_time=stop)).metrics
    assert second["status"] == "ok" and second["final_abs_error"] < tolerance / 10


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("fraction", [0.3, 0.6])  # predicted final |e| / tolerance: small
def test_an_error_still_growing_at_the_end_is_lost_though_inside_tolerance(plant, fraction):
    amplitude, stop, start = PLANTS[plant]
    start = stop - 1.6  # a ramp torque over the last 1.6 s of the run
    tolerance = 0.02 * amplitude
    slope = fraction * tolerance / 1.6  # rad/s
    r = slope / offset_gain(paper_scenario(plant))  # N·m/s
    disturbance = {"kind": "ramp", "amplitude": r, "start": start}
    result = simulate(paper_scenario(plant, disturbance=disturbance,
                                     simulation__stop_time=stop))
    trace = result.trace.set_index("time")["error"].abs()
    late = trace.loc[stop - 0.4:]
    measured = np.polyfit(late.index, late.to_numpy(), 1)[0]
    assert measured == pytest.approx(slope, rel=0.02)  # GPI m = 1 follows the ramp
    assert result.metrics["final_abs_error"] < tolerance
    assert result.metrics["status"] == "lost" and "still growing" in result.verdict.reason
    # two integrals hold the ramp at a constant offset: ok
    held = simulate(paper_scenario(plant, disturbance=disturbance, controller__integrals=2,
                                   simulation__stop_time=stop))
    assert held.metrics["status"] == "ok", held.verdict


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("factor", [0.3, 3.0])  # the tolerance against the final |e|
def test_simulation_settle_tolerance_sets_the_bound(plant, factor):
    amplitude, stop, start = PLANTS[plant]
    disturbance = {"kind": "step", "amplitude": 0.05 / offset_gain(paper_scenario(plant)),
                   "start": start}  # a 0.05 rad offset
    s = paper_scenario(plant, disturbance=disturbance, simulation__stop_time=stop,
                       simulation__settle_tolerance=0.05 * factor)
    result = simulate(s)
    assert result.verdict.tolerance == 0.05 * factor
    assert result.metrics["status"] == ("ok" if factor > 1 else "lost")


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("version, interface", [(2, "cs"), (3, "me")])
def test_the_paper_loops_track(plant, version, interface):
    m = simulate(paper_scenario(plant, plant__fmi_version=version,
                                plant__interface=interface)).metrics
    assert m["status"] == "ok" and m["diverged_at"] is None, m


def study_runs(**wanted):
    """The robustness study's runs whose swept values include ``wanted`` (dotted keys)."""
    base = load_scenario(SCENARIOS / "robustness_paper.toml")
    plan = plan_sweep(base, progress=False)
    for run in plan.runs:
        if all(run.values[key] == value for key, value in wanted.items()):
            yield run.values, scenario_for(base, run.values)


@pytest.mark.parametrize("factor, expected", [(1.0, "ok"), (1.5, "lost"), (2.0, "lost")])
def test_the_study_pendulum_under_gpi_m1_is_lost_after_a_heavier_wheel(factor, expected):
    (values, s), = study_runs(**{"plant.model": "InertiaWheelPendulum",
                                 "controller.kind": "gpi", "controller.integrals": 1,
                                 "controller.sample_period": 0.001,
                                 "events[0].factor": factor})
    m = simulate(s).metrics
    assert m["status"] == expected, (values, m)
    if expected == "lost":  # 0.098 and 1.66 rad off, against 2 % of π = 0.063 rad
        assert m["final_abs_error"] > 0.02 * math.pi


@pytest.mark.parametrize("kind, integrals", [("gpi", 2), ("observer", 1),
                                             ("backward_difference", 1)])
@pytest.mark.parametrize("plant", ["SingleLinkManipulator", "InertiaWheelPendulum"])
def test_the_study_loops_that_remove_offsets_track_every_mass(kind, integrals, plant):
    for values, s in study_runs(**{"plant.model": plant, "controller.kind": kind,
                                   "controller.integrals": integrals,
                                   "controller.sample_period": 0.001}):
        m = simulate(s).metrics
        assert m["status"] == "ok", (values, m)


@pytest.mark.parametrize("limit", [0.3, 0.6, 1.2])
def test_a_diverged_run_keeps_the_metrics_of_the_part_it_ran(limit):
    (_, s), = study_runs(**{"plant.model": "InertiaWheelPendulum", "controller.kind": "gpi",
                            "controller.integrals": 1, "controller.sample_period": 0.005,
                            "events[0].factor": 2.0})
    s = scenario_for(s, {"simulation.divergence_limit": limit})
    result = simulate(s)
    m, trace = result.metrics, result.trace
    t, e, u = (trace[c].to_numpy() for c in ("time", "error", "control"))
    assert m["status"] == "diverged" and result.verdict is None
    assert m["diverged_at"] == t[-1] < s.simulation.stop_time  # the crossing row is the last
    assert abs(e[-1]) > limit >= np.max(np.abs(e[:-1]))
    assert m["max_abs_error"] == np.max(np.abs(e)) > limit
    assert m["final_abs_error"] == abs(e[-1])
    assert m["peak_abs_control"] == np.max(np.abs(u))
    iae = np.sum((np.abs(e[1:]) + np.abs(e[:-1])) / 2 * np.diff(t))  # trapezoids by hand
    assert m["iae"] == pytest.approx(iae, rel=1e-12)


def test_a_sweep_stores_lost_and_diverged_runs_with_their_metrics(tmp_path):
    data = paper_data("single_link", simulation__stop_time=4.0)
    d = 0.0942 * 3 / offset_gain(load_scenario(data))  # three tolerances of offset
    data["disturbance"] = {"kind": "step", "amplitude": d, "start": 1.5}
    data["sweep"] = {"grid": {"controller.sample_period": [1e-3, 0.15],
                              "controller.integrals": [1, 2]}}
    summary = run_sweep(load_scenario(data, name="verdicts"), tmp_path / "s", SERIAL)
    assert summary.counts["lost"] == 1 and summary.counts["ok"] == 1
    assert summary.counts["diverged"] == 2
    frame = pd.read_parquet(tmp_path / "s" / "runs.parquet")
    lost = frame[frame.status == "lost"].iloc[0]
    assert lost["controller.integrals"] == 1 and "settle_tolerance" in lost["error"]
    assert lost["final_abs_error"] == pytest.approx(3 * 0.0942, rel=1e-3)
    diverged = frame[frame.status == "diverged"]
    assert diverged[["iae", "max_abs_error", "peak_abs_control", "diverged_at"]].notna().all().all()
    assert (diverged["max_abs_error"] > 2 * math.pi).all()  # the default limit, one turn
    assert frame[frame.status != "lost"]["error"].isna().all()


@pytest.mark.parametrize("seed", range(6))
def test_a_lost_or_diverged_run_never_wins_the_tune_objective(seed):
    rng = np.random.default_rng(seed)
    values = rng.random(12)
    statuses = rng.choice(["ok", "lost", "diverged"], 12, p=[0.6, 0.3, 0.1])
    statuses[int(np.argmin(values))] = "lost"  # the smallest value is a lost run's
    for quantile in (None, 0.25, 0.5, 1.0):
        objective = reduce_objective(values.tolist(), statuses.tolist(), quantile)
        ok = values[statuses == "ok"]
        assert objective == math.inf or objective in ok
    assert reduce_objective(values.tolist(), statuses.tolist()) == math.inf  # worst case
    ranked = sorted(v for v, s in zip(values, statuses, strict=True) if s == "ok")
    assert ranked  # the seeds give ok runs
    quantile = (len(ranked) - 0.5) / 12
    assert reduce_objective(values.tolist(), statuses.tolist(), quantile) == ranked[-1]


@pytest.mark.parametrize("rows", [2, 10, 500])
def test_a_run_that_diverged_on_a_not_a_number_keeps_the_metrics_before_it(rows):
    from gpi_cosim.errors import FmuError
    from gpi_cosim.sim.loop import judge

    s = paper_scenario("single_link")
    t = np.arange(rows) * 1e-3
    e, u = np.linspace(0.0, 1.0, rows), np.full(rows, 2.0)
    e[-1] = math.nan  # the plant's output was NaN at the crossing sample
    trace = pd.DataFrame({"time": t, "error": e, "control": u})
    metrics, verdict = judge(s, trace, "diverged", float(t[-1]))
    assert verdict is None and metrics["diverged_at"] == t[-1]
    assert metrics["max_abs_error"] == metrics["final_abs_error"] == e[-2]
    assert metrics["iae"] == pytest.approx(e[-2] * t[-2] / 2)  # a ramp's triangle
    assert metrics["rms_control"] == pytest.approx(2.0)
    with pytest.raises(FmuError, match="not a finite number at t = 0 s"):
        judge(s, trace.iloc[:1].assign(error=math.nan), "diverged", 0.0)


def test_a_limit_cycle_is_lost_though_its_final_sample_is_inside_tolerance():
    """The DC motor link sampled at 115 ms, beyond its largest stable period (analyze:
    about 106 ms), settles into a limit cycle against its 12 V limit: |e| swings to about
    0.3-0.4 rad for good. Every stop time is lost, by the peak |e| over the last 10 % of
    the run (computed here from the trace), also those whose final sample happens to fall
    near a zero crossing, inside the tolerance."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scenarios" / "dc_motor_link.toml"
    data = load_scenario(path).data
    data["controller"]["sample_period"] = 0.115
    finals_inside = 0
    for stop in (40.0, 45.0, 50.0, 55.0, 60.0):
        data["simulation"]["stop_time"] = stop
        result = simulate(load_scenario(data, folder=path.parent))
        t, e = result.trace["time"].to_numpy(), np.abs(result.trace["error"].to_numpy())
        tolerance = result.verdict.tolerance
        window = e[t > t[-1] - 0.1 * (t[-1] - t[0])]
        assert window.max() > 2 * tolerance, stop
        assert result.metrics["status"] == "lost", stop
        if e[-1] < tolerance:
            finals_inside += 1
            assert "over the last 10% of the run" in result.verdict.reason
    assert finals_inside >= 1  # the case a final-sample test called ok
