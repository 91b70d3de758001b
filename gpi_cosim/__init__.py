"""gpi-cosim: plant FMUs in closed loop with discrete Generalized PI controllers.

The public API::

    scenario = gpi_cosim.load_scenario("scenarios/paper_single_link.toml")
    result = gpi_cosim.simulate(scenario)
    result.trace, result.metrics, result.plot("response.png")
"""

from .exceptions import BuildError, FmuError, GpiCosimError, ScenarioError
from .master import simulate
from .result import SimulationResult
from .scenario import Scenario, load_scenario

__all__ = [
    "BuildError",
    "FmuError",
    "GpiCosimError",
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "load_scenario",
    "simulate",
]
__version__ = "0.1.0"
