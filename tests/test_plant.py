"""The FMI adapters of gpi_cosim.fmi.plant, stepped as the master steps them.

Free swing of the single link from 1 rad against scipy's DOP853, through the bound
reader and stepper of every FMI version × interface, and the adapters' bookkeeping:
reset, parameter changes mid-run and clean-up.
"""

import math
import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gpi_cosim.fmi.build import fmu_path
from gpi_cosim.fmi.plant import Plant

H, STEPS = 1e-3, 2000
CASES = [(2, "cs"), (3, "cs"), (2, "me"), (3, "me")]
BOUND = {"cs": 1e-8, "me": 1e-6}  # rad


def free_swing_reference():
    def rhs(t, x):  # m l² θ'' = m g l sin θ, with g/l = 9.8/0.4
        return [x[1], 9.8 / 0.4 * math.sin(x[0])]

    t = H * np.arange(STEPS + 1)
    return solve_ivp(rhs, (0, t[-1]), [1.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12,
                     t_eval=t).y[0]


def swing(plant):
    read, out = plant.reader(["theta"])
    step = plant.stepper()
    angle = []
    for k in range(STEPS + 1):
        assert read() == 0
        angle.append(out[0])
        if k < STEPS:
            assert step(k * H, H) == 0
    return np.array(angle)


@pytest.mark.parametrize("version, interface", CASES)
def test_the_adapters_step_the_free_swing_exactly(version, interface):
    reference = free_swing_reference()
    with Plant(fmu_path("SingleLinkManipulator", version), interface=interface) as plant:
        plant.start({"theta0": 1.0})
        first = swing(plant)
        assert np.max(np.abs(first - reference)) < BOUND[interface]
        plant.start({"theta0": 1.0})  # reset, then the same run again
        assert np.array_equal(swing(plant), first)


@pytest.mark.parametrize("version, interface", CASES)
def test_a_parameter_change_mid_run_reaches_the_plant(version, interface):
    """With zero torque at θ = π/2, ω' = g/l: doubling g mid-run doubles it."""
    with Plant(fmu_path("SingleLinkManipulator", version), interface=interface) as plant:
        plant.start({"theta0": math.pi / 2})
        step = plant.stepper()
        h = 1e-6
        step(0.0, h)
        before = plant.get(["omega"])[0] / h
        plant.set_parameters({"g": 19.6}, h)
        step(h, h)
        after = (plant.get(["omega"])[0] - before * h) / h
    assert before == pytest.approx(9.8 / 0.4, rel=1e-4)
    assert after == pytest.approx(19.6 / 0.4, rel=1e-4)


def test_close_deletes_the_extracted_fmu():
    plant = Plant(fmu_path("SingleLinkManipulator", 2))
    folder = plant.unzip_dir
    plant.start()
    plant.close()
    assert not os.path.exists(folder)
    plant.close()  # a second close frees nothing twice (which crashes many FMUs)


@pytest.mark.parametrize(("version", "interface"), CASES)
def test_each_instance_quotes_its_own_log_however_many_are_open(version, interface):
    """fmpy's FMI 2.0 logger proxy keeps one logger per process, the last registered: a
    system's first component logged into the last one's log (its error said "no message
    logged", the other quoted a message not its own)."""
    from gpi_cosim.errors import FmuError

    first = Plant(fmu_path("SingleLinkManipulator", version), interface=interface,
                  instance_name="first")
    second = Plant(fmu_path("SingleLinkManipulator", version), interface=interface,
                   instance_name="second")
    try:
        for plant in (first, second):
            plant.start()
        reference = first.references(["T"])
        with pytest.raises(FmuError, match=r"value of 'T' is not finite"):
            first.adapter.set_values(reference, [math.nan])
        assert not second.log.messages
        second.close()  # its logger freed: the first must still log safely
        with pytest.raises(FmuError, match=r"value of 'T' is not finite"):
            first.adapter.set_values(reference, [math.inf])
    finally:
        first.close()
        second.close()


@pytest.mark.parametrize(("version", "interface"), CASES)
def test_an_error_of_a_run_quotes_no_message_of_an_earlier_run(version, interface):
    """A plant is kept open across a sweep's runs: what the FMU logged in one run must not
    be quoted by the error of the next, which logged nothing of its own."""
    from gpi_cosim.errors import FmuError

    with Plant(fmu_path("SingleLinkManipulator", version), interface=interface) as plant:
        plant.start()
        reference = plant.references(["T"])
        with pytest.raises(FmuError, match=r"value of 'T' is not finite"):
            plant.adapter.set_values(reference, [math.nan])
        plant.start()  # the next run
        assert not plant.log.messages
        assert plant.fail("reading outputs", 3).problem.endswith("no message logged")
