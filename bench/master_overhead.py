"""Per-step cost of the closed-loop master against a bare fmpy loop on the same FMU.

Both loops step the single-link FMU (FMI 2.0 CS) for 2000 samples of 1 ms:

- baseline: fmpy's own wrappers, ``getReal``, ``setReal`` and ``doStep`` per step;
- master: :func:`gpi_cosim.sim.loop.run_loop` with the GPI controller, which also
  evaluates the law and records the trace.

The two are measured alternately in the same run, best of several repeats, and the
ratio master / baseline is printed (goal: at or below 1.0).

Run: ``python bench/master_overhead.py``
"""

from __future__ import annotations

import time

from gpi_cosim import load_scenario
from gpi_cosim.sim.loop import LoopOptions, build_controller, open_plant, run_loop

SCENARIO = {
    "plant": {"model": "SingleLinkManipulator", "parameters": {"theta0": "pi"}},
    "reference": {"initial": "pi", "final": "-pi/2", "t_start": 0.4, "t_end": 1.2},
    "controller": {"sample_period": 1e-3},
    "simulation": {"stop_time": 2.0},
}


def bare_fmpy(plant, steps: int, h: float) -> float:
    """Seconds for ``steps`` rounds of getReal, setReal and doStep through fmpy."""
    fmu = plant.adapter.fmu
    theta, torque = plant.references(["theta"]), plant.references(["T"])
    plant.start({"theta0": 3.141592653589793})
    start = time.perf_counter()
    for k in range(steps):
        y = fmu.getReal(theta)[0]
        fmu.setReal(torque, [0.0 * y])
        fmu.doStep(k * h, h)
    return time.perf_counter() - start


def master(plant, scenario) -> float:
    """Seconds for one closed-loop run of the master with the GPI controller."""
    sim = scenario.simulation
    options = LoopOptions(sim.start_time, sim.stop_time, scenario.controller.sample_period)
    controller = build_controller(scenario)
    plant.start(scenario.plant.parameters)
    start = time.perf_counter()
    run_loop(plant, controller, scenario.reference, options, scenario.plant.roles)
    return time.perf_counter() - start


def main(repeats: int = 15) -> None:
    scenario = load_scenario(SCENARIO)
    steps = LoopOptions(0.0, 2.0, 1e-3).samples
    with open_plant(scenario) as plant:
        bare, loop = [], []
        for _ in range(repeats):
            bare.append(bare_fmpy(plant, steps, 1e-3) / steps)
            loop.append(master(plant, scenario) / (steps + 1))
    b, m = min(bare), min(loop)
    print(f"bare fmpy loop (getReal + setReal + doStep): {b * 1e6:7.2f} µs/step")
    print(f"gpi-cosim master + GPI controller + record:  {m * 1e6:7.2f} µs/step")
    print(f"ratio master / bare fmpy: {m / b:.2f}  (goal <= 1.0)")


if __name__ == "__main__":
    main()
