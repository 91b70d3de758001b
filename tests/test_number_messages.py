"""A value that is not a number names the quantity its key takes, with its unit.

Only angle keys (``reference.initial``/``final``) and FMU parameters (whose unit the
scenario cannot know) read multiples of pi; every other key says "must be a number",
with its unit when the schema or the model's docstring gives one.
"""

from __future__ import annotations

import math
import re

import pytest
from paper import paper_data

from gpi_cosim import load_scenario
from gpi_cosim.errors import ScenarioError

CASES = {  # dotted key -> (value, what the message must say)
    "controller.model.m": ("heavy", r"must be a number \[kg\], got 'heavy'"),
    "controller.model.l": ("pi", r"must be a number \[m\], got 'pi'"),
    "controller.design.wn": ("fast", r"must be a number \[rad per time unit\]"),
    "controller.design.chi": ("x", r"must be a number, got 'x'"),
    "controller.sample_period": ("pi", r"must be a number \[s\], got 'pi'"),
    "controller.torque_limit": (["low", 1.0], r"must be a number \[N·m\]"),
    "simulation.stop_time": ("x", r"must be a number \[s\]"),
    "plant.parameters.m": ("heavy", r"cannot read 'heavy' as a number in the FMU's unit"),
    "disturbance.amplitude": ("x", r"must be a number \[N·m\]"),
    "sensor.noise_std": ("x", r"must be a number \[rad\]"),
}


@pytest.mark.parametrize("key", list(CASES))
def test_a_value_that_is_not_a_number_names_the_right_quantity(key):
    value, message = CASES[key]
    data = paper_data("single_link", **{key.replace(".", "__"): value})
    if key.startswith("disturbance"):
        data["disturbance"].setdefault("kind", "step")
    with pytest.raises(ScenarioError, match=re.escape(key) + r"(\.0)?: " + message) as raised:
        load_scenario(data)
    assert "angle" not in str(raised.value) or key.startswith("plant.parameters")


def test_an_event_time_and_value_say_a_number():
    data = paper_data("single_link")
    data["events"] = [{"time": "soon", "parameter": "m", "factor": 2.0}]
    with pytest.raises(ScenarioError, match=r"events\[0\]\.time: must be a number \[s\]"):
        load_scenario(data)
    data["events"] = [{"time": 1.0, "parameter": "m", "value": "heavy"}]
    with pytest.raises(ScenarioError, match=r"events\[0\]\.value: must be a number, got"):
        load_scenario(data)


def test_angle_keys_and_fmu_parameters_read_multiples_of_pi():
    scenario = load_scenario(paper_data("single_link", reference__initial="-pi/2",
                                        plant__parameters__theta0="-pi/2"))
    assert scenario.reference.initial == -math.pi / 2
    assert scenario.plant.parameters["theta0"] == -math.pi / 2
    with pytest.raises(ScenarioError, match=r"reference\.final: cannot read 'up' as an angle"):
        load_scenario(paper_data("single_link", reference__final="up"))
