"""gpi-cosim: plant FMUs in closed loop with discrete Generalized PI controllers.

The public API::

    scenario = gpi_cosim.load_scenario("scenarios/paper_single_link.toml")
    result = gpi_cosim.simulate(scenario)
    result.trace, result.metrics, result.plot("response.png")

The names are imported on first use, so that ``import gpi_cosim.fmi.plant`` (as the
sweep's and the preflight check's worker processes do) does not pay for pandas and
matplotlib.

Imports: errors and version at import time; config, sim and batch on first use of a name.
"""

from importlib import import_module

from gpi_cosim.errors import BuildError, FmuError, GpiCosimError, ScenarioError
from gpi_cosim.version import __version__

_LAZY = {
    "simulate": "sim.loop",
    "SimulationResult": "sim.result",
    "Scenario": "config.load",
    "load_scenario": "config.load",
    "run_sweep": "batch.sweep",
}

__all__ = ["BuildError", "FmuError", "GpiCosimError", "ScenarioError", "__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'gpi_cosim' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
