"""The paper's scenarios for tests, with dotted-key overrides."""

import copy
import json
from pathlib import Path

from gpi_cosim import load_scenario
from gpi_cosim.config.overrides import set_dotted, toml_value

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


def write_scenario(folder: Path, data: dict, name: str = "scenario.toml") -> Path:
    """Write a scenario dict as a TOML file (tables as [sections]) and check it reads back."""
    lines = []

    def key(name: str) -> str:
        return name if name.replace("_", "").replace("-", "").isalnum() else json.dumps(name)

    def table(prefix, d):
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{key(k)} = {toml_value(v)}" for k, v in d.items()
                     if not isinstance(v, dict))
        for k, v in d.items():
            if isinstance(v, dict):
                table(f"{prefix}.{key(k)}" if prefix else key(k), v)

    table("", data)
    path = Path(folder) / name
    path.write_text("\n".join(lines) + "\n")
    same = json.dumps(tomllib.loads(path.read_text()), sort_keys=True)  # NaN-proof
    assert same == json.dumps(data, sort_keys=True)
    return path
