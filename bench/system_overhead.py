"""Per-step cost of the multi-FMU master against bare fmpy loops on its component FMUs.

Both step the motor + arm system: DCMotorElectrics and SingleLinkManipulator (FMI 2.0 CS),
wired arm.omega -> motor.w and motor.tau -> arm.T, for 2000 steps of 1 ms:

- baseline: each FMU on its own through fmpy's own wrappers, ``getReal``, ``setReal``
  and ``doStep`` per step; the sum of the two loops' costs;
- master: :class:`gpi_cosim.system.master.SystemPlant` as :func:`gpi_cosim.sim.loop.run_loop`
  uses it (its reader, writer and stepper, bound once), with a constant voltage and no
  controller: per step it also feeds both connections (Gauss-Seidel).

The two are measured alternately in the same run, best of several repeats, and the
ratio master / baseline is printed (goal: at or below 1.1).

Run: ``python bench/system_overhead.py``
"""

from __future__ import annotations

import time

from gpi_cosim import load_scenario
from gpi_cosim.sim.loop import LoopOptions, open_plant

SCENARIO = {
    "plant": {"components": [{"name": "motor", "model": "DCMotorElectrics"},
                             {"name": "arm", "model": "SingleLinkManipulator"}],
              "connections": [{"from": "arm.omega", "to": "motor.w"},
                              {"from": "motor.tau", "to": "arm.T"}],
              "input": "motor.U", "output": "arm.theta", "interface": "cs",
              "fmi_version": 2, "parameters": {"arm.theta0": "pi"}},
    "reference": {"initial": "pi", "final": "pi", "t_end": 1.0},
    "controller": {"sample_period": 1e-3, "model": {
        "kind": "dc_motor", "J": 0.0, "R": 1.0, "k": 0.5, "L": 0.04, "m": 0.5, "l": 0.4}},
    "simulation": {"stop_time": 2.0},
}
VOLTAGE = 2.0  # V, held
#: Per component: the output read and the input set by its bare loop.
BARE = {"motor": ("tau", "U"), "arm": ("theta", "T")}


def bare_fmpy(plant, scenario, steps: int, h: float) -> float:
    """Seconds for ``steps`` rounds of getReal, setReal and doStep through fmpy, summed
    over the component FMUs, each stepped on its own."""
    plant.start(scenario.plant.parameters)
    total = 0.0
    for path, (output, inp) in BARE.items():
        component = plant.plants[path]
        fmu = component.adapter.fmu
        y, u = component.references([output]), component.references([inp])
        start = time.perf_counter()
        for k in range(steps):
            value = fmu.getReal(y)[0]
            fmu.setReal(u, [0.0 * value])
            fmu.doStep(k * h, h)
        total += time.perf_counter() - start
    return total


def master(plant, scenario, steps: int, h: float) -> float:
    """Seconds for ``steps`` rounds of the master's read, write and step, as the loop
    calls them, under a constant voltage."""
    plant.start(scenario.plant.parameters)
    read, out = plant.reader([scenario.plant.roles.output])
    write, inp = plant.writer([scenario.plant.roles.input])
    step = plant.stepper()
    start = time.perf_counter()
    for k in range(steps):
        read()
        inp[0] = VOLTAGE + 0.0 * out[0]
        write()
        step(k * h, h)
    return time.perf_counter() - start


def main(repeats: int = 15) -> None:
    scenario = load_scenario(SCENARIO)
    h = scenario.controller.sample_period
    steps = LoopOptions(0.0, 2.0, h).samples
    with open_plant(scenario) as plant:
        bare, loop = [], []
        for _ in range(repeats):
            bare.append(bare_fmpy(plant, scenario, steps, h) / steps)
            loop.append(master(plant, scenario, steps, h) / steps)
    b, m = min(bare), min(loop)
    print(f"bare fmpy loops, 2 FMUs (getReal + setReal + doStep): {b * 1e6:7.2f} µs/step")
    print(f"gpi-cosim system master (read + write + step):       {m * 1e6:7.2f} µs/step")
    print(f"ratio master / bare fmpy: {m / b:.2f}  (goal <= 1.1)")


if __name__ == "__main__":
    main()
