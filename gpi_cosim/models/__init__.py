"""Nominal models (``y^(n) = Σ d^k/dt^k φ_k(y) + b u``) and their registry.

``MODELS`` is the only list of built-in models: ``controller.model.kind`` names one of
its keys, or a user's ``package.module:Class``. Each model lives in its own module,
stated as expressions (:mod:`gpi_cosim.models.expression`) with whatever it alone
derives (e.g. the pendulum's flatness-based wheel nominal), takes its parameters, their
units and defaults from its plant's model.toml (:mod:`gpi_cosim.models.plant_facts`),
and names in ``signed_parameters`` the parameters a scenario may set to zero or below.
The three kinds that ``gpi-cosim identify`` proposes (``chain``, ``linear``,
``tabulated``) model no plant of ours: they carry coefficient lists, so they are written
as plain arithmetic traced into C (:mod:`gpi_cosim.models.traced`), and their output may
be a position [m] as well as an angle (``output_quantity``).

Imports: the model modules of this package only.
"""

from __future__ import annotations

from gpi_cosim.models.base import NominalModel
from gpi_cosim.models.chain import Chain
from gpi_cosim.models.dc_motor import DCMotor
from gpi_cosim.models.expression import ExpressionModel
from gpi_cosim.models.flexible_joint import FlexibleJoint
from gpi_cosim.models.inertia_wheel import InertiaWheelPendulum
from gpi_cosim.models.linear import Linear
from gpi_cosim.models.rigid_inertia import RigidInertia
from gpi_cosim.models.single_link import SingleLink
from gpi_cosim.models.tabulated import Tabulated

#: Built-in nominal models by scenario name (``controller.model.kind``). Any other
#: ``kind`` of the form ``package.module:Class`` names a user's model class, built with
#: the table's other keys as keyword arguments.
MODELS: dict[str, type] = {
    "single_link": SingleLink,
    "inertia_wheel_pendulum": InertiaWheelPendulum,
    "rigid_inertia": RigidInertia,
    "dc_motor": DCMotor,
    "flexible_joint": FlexibleJoint,
    "chain": Chain,
    "linear": Linear,
    "tabulated": Tabulated,
}

__all__ = ["MODELS", "Chain", "DCMotor", "ExpressionModel", "FlexibleJoint",
           "InertiaWheelPendulum", "Linear", "NominalModel", "RigidInertia", "SingleLink",
           "Tabulated"]
