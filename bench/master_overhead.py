"""Per-step cost of the closed loop, native and Python, against the FMU's own doStep.

For the paper's single link and inertia-wheel pendulum (FMI 2.0 Co-Simulation, h = 1 ms,
2 s: 2000 steps), measured alternately in one run, best of ``--repeat``:

- the FMU's doStep called from C, 2000 times in a row and nothing else (``step_only`` of
  ``fmus/native/closed_loop.c``): the floor of any master;
- the native loop: :func:`gpi_cosim.sim.loop.run_loop` with ``engine = "native"``, its
  set-up and the assembly of the trace included;
- the Python loop: the same with ``engine = "python"``.

It prints each per step and the ratios native ÷ doStep (issue 24's goal: at most 1.5)
and Python ÷ doStep.

Run: ``python bench/master_overhead.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpi_cosim import load_scenario  # noqa: E402
from gpi_cosim.fmi.plant import FMI_FAILURE  # noqa: E402
from gpi_cosim.sim import native_library  # noqa: E402
from gpi_cosim.sim.loop import LoopOptions, build_controller, open_plant, run_loop  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PLANTS = ("paper_single_link", "paper_inertia_wheel")


def step_only(plant, library, steps: int, h: float) -> float:
    """Seconds for ``steps`` doSteps of the FMU called from C."""
    handles = plant.native_handles()
    loop = native_library.Loop(fmi_version=handles.version, instance=handles.instance,
                        do_step=handles.functions["step"], failure=FMI_FAILURE)
    start = time.perf_counter()
    done = library.step_only(ctypes.byref(loop), 0.0, h, steps)
    elapsed = time.perf_counter() - start
    assert done == steps, plant.log.last()
    return elapsed


def closed_loop(plant, scenario, engine: str) -> float:
    """Seconds for one closed-loop run by ``engine``, from a started plant."""
    sim = scenario.simulation
    options = LoopOptions(sim.start_time, sim.stop_time, scenario.controller.sample_period,
                          engine=engine)
    controller = build_controller(scenario)
    plant.start(scenario.plant.parameters, sim.start_time, sim.stop_time)
    start = time.perf_counter()
    run_loop(plant, controller, scenario.reference, options, scenario.plant.roles)
    return time.perf_counter() - start


def measure(name: str, repeat: int) -> None:
    scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    scenario = replace(scenario, simulation=replace(scenario.simulation, stop_time=2.0))
    h = scenario.controller.sample_period
    steps = LoopOptions(0.0, 2.0, h).samples
    with open_plant(scenario) as plant:
        library = native_library.compiled_loop(build_controller(scenario))
        best = {"doStep from C": [], "native loop": [], "Python loop": []}
        for _ in range(repeat):
            plant.start(scenario.plant.parameters)
            best["doStep from C"].append(step_only(plant, library, steps, h) / steps)
            best["native loop"].append(closed_loop(plant, scenario, "native") / (steps + 1))
            best["Python loop"].append(closed_loop(plant, scenario, "python") / (steps + 1))
    floor = min(best["doStep from C"])
    print(f"{name} ({steps} steps of {h * 1e3:g} ms, FMI 2.0 CS), best of {repeat}:")
    for label, values in best.items():
        print(f"  {label:<14} {min(values) * 1e6:7.2f} µs/step   {min(values) / floor:5.2f}× "
              "the doStep from C")
    print(f"  native ÷ doStep from C: {min(best['native loop']) / floor:.2f}  (goal <= 1.5); "
          f"Python ÷ native: {min(best['Python loop']) / min(best['native loop']):.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    for name in PLANTS:
        measure(name, args.repeat)


if __name__ == "__main__":
    main()
