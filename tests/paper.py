"""The paper's scenarios for tests, with dotted-key overrides."""

import copy
from pathlib import Path

from gpi_cosim import load_scenario
from gpi_cosim.scenario import set_dotted

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
PAPER = {
    "single_link": tomllib.loads((SCENARIOS / "paper_single_link.toml").read_text()),
    "pendulum": tomllib.loads((SCENARIOS / "paper_inertia_wheel.toml").read_text()),
}


def paper_data(plant: str, **overrides) -> dict:
    """The paper scenario of ``plant`` as a dict; ``a__b=v`` sets the dotted key a.b."""
    data = copy.deepcopy(PAPER[plant])
    for key, value in overrides.items():
        set_dotted(data, key.replace("__", "."), value)
    return data


def paper_scenario(plant: str, **overrides):
    """The validated paper scenario of ``plant`` with dotted-key overrides."""
    return load_scenario(paper_data(plant, **overrides))
