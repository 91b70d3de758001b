"""Outputs carry their units: units.json beside trace.csv and metrics.json, and field
metadata in the sweep's Parquet files, checked against the registries they come from."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from paper import paper_data, write_scenario

from gpi_cosim.cli import main
from gpi_cosim.sim.metrics import METRIC_KEYS, metric_unit

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"

#: Each scenario and the unit its loop's input is in, by the plant's physics: a voltage
#: drives the motors, a torque the arms and the pendulum's wheel.
CASES = [("dc_motor_link.toml", "V"), ("motor_arm.toml", "V"),
         ("flexible_joint.toml", "N·m"), ("paper_single_link.toml", "N·m"),
         ("paper_inertia_wheel.toml", "N·m")]


def fmu_declared_units(scenario_file: Path) -> dict[str, str]:
    """Every variable's unit as the plant's FMUs declare it, read here with fmpy (a
    system's under ``component.variable``)."""
    from fmpy import read_model_description

    from gpi_cosim import load_scenario
    from gpi_cosim.fmi.build import fmu_path

    plant = load_scenario(scenario_file).plant
    parts = [(c.path + ".", c.fmu or fmu_path(c.model, plant.fmi_version))
             for c in plant.system.components] if plant.system else \
        [("", plant.fmu or fmu_path(plant.model, plant.fmi_version))]
    units = {}
    for prefix, fmu in parts:
        for v in read_model_description(str(fmu)).modelVariables:
            unit = v.unit or (v.declaredType.unit if v.declaredType else None)
            if unit:
                units[prefix + v.name] = unit
    return units


def run(tmp_path, scenario: Path, *sets: str) -> Path:
    out = tmp_path / "out"
    args = ["run", str(scenario), "--out", str(out), "--set", "simulation.stop_time=0.3"]
    for text in sets:
        args += ["--set", text]
    assert main(args) in (0, 1)  # ok, or lost after 0.3 s: either way written
    return out


@pytest.mark.parametrize(("name", "input_unit"), CASES)
def test_every_column_and_metric_of_a_run_has_its_unit(tmp_path, name, input_unit):
    out = run(tmp_path, SCENARIOS / name)
    units = json.loads((out / "units.json").read_text(encoding="utf-8"))
    trace = pd.read_csv(out / "trace.csv")  # unchanged: one header row, numbers below
    assert trace.dtypes.map(pd.api.types.is_numeric_dtype).all()
    assert list(units["trace.csv"]) == list(trace.columns)
    columns = units["trace.csv"]
    assert all(isinstance(u, str) and u and u != "-" for u in columns.values()), columns
    assert (columns["time"], columns["reference"], columns["output"], columns["error"]) == \
        ("s", "rad", "rad", "rad")
    assert columns["control"] == input_unit
    declared = fmu_declared_units(SCENARIOS / name)
    recorded = [c for c in trace.columns if c in declared and c not in
                ("time", "reference", "output", "error", "control")]
    for column in recorded:  # the trace holds a plant variable in its FMU's unit
        assert columns[column] == declared[column]
    if name == "motor_arm.toml":
        assert columns["motor.i"] == "A"  # the armature current, recorded from the system
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(units["metrics.json"]) == set(metrics)  # and metrics.json keeps its keys
    for key in METRIC_KEYS:
        assert units["metrics.json"][key] == metric_unit(key, input_unit)
    assert units["metrics.json"]["diverged_at"] == "s"


def test_perturbation_columns_have_their_units(tmp_path):
    data = paper_data("single_link")
    data["disturbance"] = {"kind": "step", "amplitude": 0.05, "start": 0.1}
    data["sensor"] = {"noise_std": 1e-4, "seed": 1}
    data["plant"]["record"] = ["omega"]
    out = run(tmp_path, write_scenario(tmp_path, data))
    columns = json.loads((out / "units.json").read_text(encoding="utf-8"))["trace.csv"]
    assert list(columns) == list(pd.read_csv(out / "trace.csv").columns)
    assert columns["disturbance"] == "N·m" and columns["measured"] == "rad"
    assert columns["omega"] == "rad/s"


def field_units(path: Path) -> dict[str, str | None]:
    schema = pq.read_schema(path)
    return {f.name: (f.metadata or {}).get(b"unit", b"").decode() or None for f in schema}


@pytest.mark.parametrize(("name", "input_unit", "stated"), [
    ("sweep_dc_motor.toml", "V", {"plant.parameters.L": "H", "controller.model.L": "H"}),
    ("sweep_flexible_joint.toml", "N·m", {"plant.parameters.K": "N.m/rad",
                                          "controller.model.K": "N.m/rad"})])
def test_the_sweeps_parquet_files_carry_units_as_field_metadata(tmp_path, name, input_unit,
                                                                 stated):
    """Each swept key's unit as its source states it: the FMU's declaration (its own
    spelling) for a plant parameter, and for a built-in model's parameter too (the
    model's docstring gives its plant's model.toml unit). The model's key is swept with
    the plant's here (a model that follows the plant needs no sweep of its own)."""
    import tomllib

    from gpi_cosim.batch.sweep import SweepOptions, run_sweep
    from gpi_cosim.config.schema import key_unit

    data = tomllib.loads((SCENARIOS / name).read_text())
    data["simulation"]["stop_time"] = 0.2
    sweep = data["sweep"]
    sweep["grid"] = {"controller.sample_period": [0.001, 0.002]}
    for table in sweep.get("zip", {}).values():  # two values of each zipped axis
        for key in table:
            table[key] = table[key][:2]
        for key in stated:
            if key.startswith("plant.parameters.") and key in table:
                table[key.replace("plant.parameters.", "controller.model.")] = table[key]
    scenario = write_scenario(tmp_path, data)
    out = tmp_path / "sweep"
    run_sweep(scenario, out, SweepOptions(executor="serial", progress=False,
                                          save_traces=True))
    units = field_units(out / "runs.parquet")
    for key in METRIC_KEYS:
        assert units[key] == metric_unit(key, input_unit)
    assert units["controller.sample_period"] == key_unit("controller.sample_period") == "s"
    assert units["diverged_at"] == "s"
    for key, unit in stated.items():
        assert units[key] == unit
    declared = fmu_declared_units(scenario)
    for key in stated:
        if key.startswith("plant.parameters."):
            assert units[key] == declared[key.removeprefix("plant.parameters.")]
    assert all(units[c] for c in units), units
    assert json.loads((out / "manifest.json").read_text())["units"] == units
    # the data read as before: pandas sees the same columns and values
    frame = pd.read_parquet(out / "runs.parquet")
    assert list(frame.columns) == list(units)
    traces = sorted((out / "traces").glob("*.parquet"))
    assert len(traces) == len(frame) >= 2
    for trace in traces:
        trace_units = field_units(trace)
        assert trace_units["control"] == input_unit and trace_units["time"] == "s"
        assert all(trace_units.values()), trace_units
        assert list(trace_units) == list(pd.read_parquet(trace).columns)


@pytest.mark.parametrize(("kinds", "unit"), [(["step"], "N·m"), (["sine"], "N·m"),
                                             (["ramp"], "N·m/s"),
                                             (["step", "ramp"], "N·m, or N·m/s for a ramp")])
def test_a_ramps_amplitude_is_a_rate(kinds, unit):
    """A ramp's amplitude is the torque's slope (N·m/s), where a step's or a sine's is a
    torque: the swept column says so, and both when the kind is swept too."""
    from gpi_cosim import load_scenario
    from gpi_cosim.batch.units import column_units

    data = paper_data("single_link")
    data["disturbance"] = {"kind": kinds[0], "amplitude": 0.1, "start": 1.0}
    keys = ["disturbance.amplitude"] + (["disturbance.kind"] if len(kinds) > 1 else [])
    assert column_units(load_scenario(data), keys)["disturbance.amplitude"] == unit
