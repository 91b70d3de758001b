"""The single-link manipulator, seen from its link angle, stated as expressions.

Imports: models.expression.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpi_cosim.models.expression import ExpressionModel


@dataclass(frozen=True)
class SingleLink(ExpressionModel):
    """Single-link manipulator ``m l² θ'' = m g l sin θ − c θ' + T`` (θ = 0 upright).

    ``θ'' = (g/l) sin θ − (c/(m l²)) θ' + T/(m l²)``: φ_0 = (g/l) sin θ and
    φ_1 = −(c/(m l²)) θ, b = 1/(m l²). The parameters are the plant's
    (``fmus/SingleLinkManipulator/model.toml``), under its names.
    """

    plant = "SingleLinkManipulator"
    parameters = ("m", "l", "g", "c")
    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("c",)
    #: Parameters of earlier versions, by their new names.
    renamed_parameters = {"friction": "c"}

    derived = {"inertia": "m * l**2",            # the link's inertia [kg·m²]
               "damping_rate": "c / inertia"}    # c/(m l²) [1/s]
    input_gain = "1 / inertia"
    phi = ("g / l * sin(y)", "-damping_rate * y")

    @property
    def natural_frequency(self) -> float:
        """√(g/l) [rad/s]."""
        return math.sqrt(self.g / self.l)
