"""The motor + arm system driven by voltage, its armature resistance swept: the sweep the
process, Dask and cluster tests run on a system plant."""

from __future__ import annotations


def motor_arm_sweep(t_start: float, t_end: float, stop_time: float) -> dict:
    """The scenario, as a dict: the paper arm swung from π to −π/2 over [t_start, t_end] s
    by the DC motor's voltage, ``plant.parameters.motor.R`` over four values [Ω]."""
    return {"name": "motor_arm_R",
            "plant": {"components": [{"name": "motor", "model": "DCMotorElectrics"},
                                     {"name": "arm", "model": "SingleLinkManipulator"}],
                      "connections": [{"from": "arm.omega", "to": "motor.w"},
                                      {"from": "motor.tau", "to": "arm.T"}],
                      "input": "motor.U", "output": "arm.theta",
                      "parameters": {"arm.theta0": "pi"}},
            "reference": {"initial": "pi", "final": "-pi/2", "t_start": t_start,
                          "t_end": t_end},
            "controller": {"sample_period": 2e-3, "model": {
                "kind": "dc_motor", "J": 0.0, "R": 1.0, "k": 0.5, "L": 0.04, "m": 0.5,
                "l": 0.4, "g": 9.8}},
            "simulation": {"stop_time": stop_time},
            "sweep": {"grid": {"plant.parameters.motor.R": [0.8, 1.0, 1.2, 1.5]}}}
