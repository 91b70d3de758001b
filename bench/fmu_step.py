"""Cost of one Co-Simulation doStep of the single-link FMU next to a bare ctypes call.

Both are measured in the same run through fmpy's loaded library: the raw ctypes function
``fmi2DoStep`` (1 ms step, i.e. 10 RK4 substeps at the default 1e-4 s) and the raw
``fmi2GetReal`` of one variable with preallocated arrays, which is the floor any call from
Python pays; beside them, the same step through gpi-cosim's hot path
(:meth:`gpi_cosim.fmi.plant.Plant.stepper`, ctypes bound once) on a second instance.
Prints the means in µs and the ratios doStep / bare call and Plant.stepper / raw doStep.

Usage: python bench/fmu_step.py [--steps N]
"""

from __future__ import annotations

import argparse
import ctypes
import time

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2True

from gpi_cosim.fmi.build import fmu_path
from gpi_cosim.fmi.plant import Plant


def mean_microseconds(call, n: int) -> float:
    """Best of 5 repeats of the mean cost of ``call()`` over ``n`` calls, in µs."""
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(n):
            call()
        best = min(best, (time.perf_counter() - start) / n)
    return best * 1e6


def plant_stepper_microseconds(path, h: float, n: int) -> float:
    """Mean cost in µs of one ``h`` [s] step through :meth:`Plant.stepper` (best of 5)."""
    with Plant(path, interface="cs", instance_name="bench-plant") as plant:
        plant.start()
        step = plant.stepper()
        state = {"k": 0}

        def call() -> None:
            k = state["k"]
            step(k * h, h)
            state["k"] = k + 1

        return mean_microseconds(call, n)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="calls per repeat")
    args = parser.parse_args()

    path = fmu_path("SingleLinkManipulator", 2)
    md = read_model_description(path)
    unzip_dir = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()

    component = fmu.component
    do_step = fmu._functions["fmi2DoStep"]
    get_real = fmu._functions["fmi2GetReal"]
    vr_theta = next(v.valueReference for v in md.modelVariables if v.name == "theta")
    vrs = (ctypes.c_uint * 1)(vr_theta)
    values = (ctypes.c_double * 1)()
    h = 1e-3
    state = {"k": 0}

    def step() -> None:
        k = state["k"]
        do_step(component, k * h, h, fmi2True)
        state["k"] = k + 1

    def bare() -> None:
        get_real(component, vrs, 1, values)

    step_us = mean_microseconds(step, args.steps)
    bare_us = mean_microseconds(bare, args.steps)
    wrapped_us = mean_microseconds(lambda: fmu.doStep(state["k"] * h, h), args.steps // 4)
    plant_us = plant_stepper_microseconds(path, h, args.steps)
    fmu.terminate()
    fmu.freeInstance()

    print(f"doStep (raw ctypes, h = 1 ms, 10 RK4 substeps): {step_us:8.3f} us")
    print(f"doStep through fmpy's FMU2Slave.doStep:         {wrapped_us:8.3f} us")
    print(f"bare ctypes call (fmi2GetReal of 1 variable):   {bare_us:8.3f} us")
    print(f"doStep through gpi-cosim's Plant.stepper:       {plant_us:8.3f} us")
    print(f"ratio doStep / bare call:                       {step_us / bare_us:8.2f}")
    print(f"ratio Plant.stepper / raw doStep:               {plant_us / step_us:8.2f}")


if __name__ == "__main__":
    main()
