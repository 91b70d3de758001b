"""A linear drive: an inertia with a viscous damper, for third-party FMUs without gravity.

It models no built-in plant, so its parameters are stated here (a user's model is
written the same way): J and c have no default, since no plant gives them.

Imports: models.expression.
"""

from __future__ import annotations

from dataclasses import dataclass

from gpi_cosim.models.expression import ExpressionModel


@dataclass(frozen=True)
class RigidInertia(ExpressionModel):
    """A linear drive ``J y'' = −c y' + k u``: an inertia with a viscous damper.

    It has no gravity and so no natural time scale: ``natural_frequency`` is 1 rad/s,
    which makes normalized-time gains equal physical-time gains.

    Parameters
    ----------
    J : float
        Inertia [kg·m²].
    c : float
        Viscous damping coefficient [N·m·s/rad].
    k : float
        Input gain: torque per unit of the FMU's input [N·m per input unit].
    """

    J: float
    c: float
    k: float = 1.0

    #: Parameters that may be zero or negative; config requires the others to be > 0.
    signed_parameters = ("c", "k")
    #: Parameters of earlier versions, by their new names.
    renamed_parameters = {"damping": "c"}

    derived = {"damping_rate": "c / J"}   # c/J [1/s]
    input_gain = "k / J"
    phi = ("0", "-damping_rate * y")
    natural_frequency = 1.0
