"""Cost of one Model Exchange sample, native and Python, against the CS twin's sample.

For the paper's single link (2 s) and the flexible joint (4 s) at h = 1 ms, the same
closed loop on each plant's FMU three ways, measured alternately in one run, best of
``--repeat`` (each run's set-up and trace included, the plant started outside the timer):

- the CS twin: the Co-Simulation FMU (its own RK4), by the native engine, and by the
  Python loop (the CS sample of the issue's "today": 18× for Python ME);
- native ME: the Model Exchange FMU integrated by CVODE from C (``engine = "native"``:
  Adams, BDF if the plant is stiff);
- Python ME: the same FMU integrated by fmpy's CVODE (BDF), called back into Python at
  every right-hand side (``engine = "python"``, the path before the native engine).

It prints each per sample, the ratios ÷ the CS twin by the same engine (issue 24's goal
for native ME: at most 3) and ÷ the CS twin by the Python loop, and max |e| of each ME
run against the CS twin's (goal: within 1e-7 rad). The single link and the DC motor and
link run at the default ``plant.tolerance`` (1e-11); the flexible joint at 1e-13, where
its twin's RK4 (itself adaptive to 1e-13 a step) is met within 1e-7 rad (at the default
CVODE is 3e-6 rad from it by Adams, 9e-6 rad by BDF, fmpy's too).

Then a system: ``motor_arm.toml`` (3 s) with both FMUs Model Exchange, one ODE, native and
Python, against its Co-Simulation run by the native engine. Last, the test FMUs in other
tools' shapes (``tests/fmus``: DegreePendulum in degrees, FMI 2 and 3; MeOnlyLink, Model
Exchange only, in its own names; HardStopLink, with an event indicator that CVODE
watches), closed by the paper's law: native ME ÷ fmpy's CVODE
path (issue 24's goal for a third-party ME FMU: at least 5 times faster, within 1e-6 rad).

Run: ``python bench/me_step.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpi_cosim import load_scenario  # noqa: E402
from gpi_cosim.sim.loop import (  # noqa: E402
    LoopOptions,
    build_controller,
    judge,
    open_plant,
    run_loop,
)

ROOT = Path(__file__).resolve().parents[1]
#: (scenario file, plant.tolerance of its ME runs): the default, or for the flexible joint
#: the loosest that meets the CS twin within 1e-7 rad.
CASES = (("paper_single_link", 1e-11), ("flexible_joint", 1e-13), ("dc_motor_link", 1e-11))
#: label -> (interface, engine).
WAYS = {"CS twin": ("cs", "native"), "CS twin, Python": ("cs", "python"),
        "native ME": ("me", "native"), "Python ME": ("me", "python")}


def one_run(plant, scenario) -> tuple[float, float]:
    """(seconds of the loop, its max |e| [rad]) for one run on a started plant."""
    sim = scenario.simulation
    options = LoopOptions(sim.start_time, sim.stop_time, scenario.controller.sample_period,
                          sim.substeps, sim.divergence_limit, sim.engine)
    controller = build_controller(scenario)
    plant.start(scenario.plant.parameters, sim.start_time, sim.stop_time)
    start = time.perf_counter()
    outcome = run_loop(plant, controller, scenario.reference, options, scenario.plant.roles)
    elapsed = time.perf_counter() - start
    metrics, _ = judge(scenario, outcome.columns, outcome.status, outcome.diverged_at)
    return elapsed, metrics["max_abs_error"]


def measure(name: str, tolerance: float, repeat: int) -> None:
    base = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    scenarios = {}
    for label, (interface, engine) in WAYS.items():
        plant = replace(base.plant, interface=interface,
                        tolerance=tolerance if interface == "me" else base.plant.tolerance)
        scenarios[label] = replace(base, plant=plant,
                                   simulation=replace(base.simulation, engine=engine))
    samples = LoopOptions(base.simulation.start_time, base.simulation.stop_time,
                          base.controller.sample_period).samples + 1
    plants = {label: open_plant(s) for label, s in scenarios.items()}
    try:
        best = {label: float("inf") for label in WAYS}
        errors = {}
        for r in range(repeat):
            for label, scenario in scenarios.items():
                if label == "Python ME" and r >= max(1, repeat // 5):
                    continue  # 20× slower: a few runs are enough for its best
                elapsed, errors[label] = one_run(plants[label], scenario)
                best[label] = min(best[label], elapsed / samples)
    finally:
        for plant in plants.values():
            plant.close()
    twin = best["CS twin"]
    print(f"{name} ({samples} samples of {base.controller.sample_period * 1e3:g} ms; ME at "
          f"plant.tolerance = {tolerance:g}), best of {repeat}:")
    for label in WAYS:
        drift = "" if label.startswith("CS twin") else \
            f"   max |e| − the twin's: {abs(errors[label] - errors['CS twin']):.1e} rad"
        print(f"  {label:<15} {best[label] * 1e6:8.2f} µs/sample  {best[label] / twin:6.2f}× "
              f"the CS twin{drift}")
    python_twin = best["CS twin, Python"]
    print(f"  native ME ÷ CS twin: {best['native ME'] / twin:.2f} by the same engine (goal "
          f"<= 3), {best['native ME'] / python_twin:.2f} by the Python loop; Python ME ÷ "
          f"CS twin by the Python loop: {best['Python ME'] / python_twin:.1f} (the issue's "
          f"18); Python ME ÷ native ME: {best['Python ME'] / best['native ME']:.1f}")


def best_of(scenario, repeat: int) -> tuple[float, float]:
    """(the best seconds of its loop, its max |e| [rad]) of ``repeat`` runs of a scenario
    on one plant (a fifth as many by the Python engine, 20 to 100 times slower)."""
    plant = open_plant(scenario)
    try:
        runs = [one_run(plant, scenario) for _ in range(
            repeat if scenario.simulation.engine == "native" else max(1, repeat // 5))]
    finally:
        plant.close()
    return min(elapsed for elapsed, _ in runs), runs[-1][1]


def measure_system(repeat: int) -> None:
    """The coupled ME system, native and Python, ÷ its CS run (native)."""
    base = load_scenario(ROOT / "scenarios" / "motor_arm.toml")
    ways = {"CS system": ("cs", "native"), "native ME": ("me", "native"),
            "Python ME": ("me", "python")}
    best, errors = {}, {}
    for label, (interface, engine) in ways.items():
        best[label], errors[label] = best_of(
            replace(base, plant=replace(base.plant, interface=interface),
                    simulation=replace(base.simulation, engine=engine)), repeat)
    print(f"motor_arm (two FMUs), one run, best of {repeat}:")
    for label in ways:
        print(f"  {label:<10} {best[label] * 1e3:8.1f} ms  {best[label] / best['CS system']:5.2f}× "
              f"the CS system   max |e| {errors[label]:.4e} rad")
    print(f"  Python ME ÷ native ME: {best['Python ME'] / best['native ME']:.1f}; max |e| apart "
          f"{abs(errors['Python ME'] - errors['native ME']):.1e} rad")


#: (test FMU, FMI version, its input and output): as tests/test_native.py runs them.
SHAPES = (("DegreePendulum", 2, {"input": "M_in", "output": "phi_deg"}),
          ("DegreePendulum", 3, {"input": "M_in", "output": "phi_deg"}),
          ("MeOnlyLink", 2, {"input": "tau_motor", "output": "q"}),
          ("HardStopLink", 2, {"input": "T", "output": "theta"}))  # an event indicator


def measure_shapes(repeat: int) -> None:
    """The test FMUs in other tools' shapes: native ME ÷ Python ME, and how far apart."""
    sys.path.insert(0, str(ROOT / "tests"))
    from third_party_fmus import built

    print(f"test FMUs in other tools' shapes (2 s, 1 ms samples), best of {repeat}:")
    for name, version, roles in SHAPES:
        best, outputs = {}, {}
        for engine in ("native", "python"):
            best[engine], outputs[engine] = best_of(load_scenario({
                "plant": {"fmu": str(built(name)[version]), "interface": "me", **roles},
                "reference": {"initial": "pi", "final": "-pi/2", "t_start": 0.4,
                              "t_end": 1.2},
                "controller": {"kind": "gpi", "sample_period": 1e-3,
                               "model": {"kind": "single_link", "m": 0.5, "l": 0.4, "g": 9.8}},
                "simulation": {"stop_time": 2.0, "engine": engine}}), repeat)
        print(f"  {name} FMI {version}: native {best['native'] * 1e3:6.1f} ms, Python "
              f"{best['python'] * 1e3:7.1f} ms: {best['python'] / best['native']:5.1f}×"
              " (goal >= 5);"
              f" max |e| apart {abs(outputs['native'] - outputs['python']):.1e} rad")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    args = parser.parse_args()
    for name, tolerance in CASES:
        measure(name, tolerance, args.repeat)
    measure_system(args.repeat)
    measure_shapes(args.repeat)


if __name__ == "__main__":
    main()
