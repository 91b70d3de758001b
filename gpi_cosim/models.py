"""Nominal models the controllers are built on.

Each plant, seen from its measured angle ``y``, is written as

    y'' = a(y) - c y' + b u

with ``u`` the applied torque [N·m] and ``b`` constant (see the paper notes). A
controller knows only this nominal model; the plant FMU may differ from it, and that
difference is the model mismatch a robustness study perturbs.

A nominal model is any object with the attributes of :class:`NominalModel`: the
controllers use nothing else. Third-party models implement the same protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


@runtime_checkable
class NominalModel(Protocol):
    """The nominal-model protocol: ``y'' = a(y) - c y' + b u``.

    Attributes
    ----------
    b : float
        Input gain [rad/s² per N·m].
    c : float
        Viscous friction coefficient of the output [1/s].
    natural_frequency : float
        ω0 [rad/s], the time scale that normalizes time (τ = ω0 t). Gains designed
        in normalized time scale by ω0, ω0², ω0³.
    """

    b: float
    c: float
    natural_frequency: float

    def a(self, y: float) -> float:
        """Drift acceleration a(y) [rad/s²] at output angle y [rad]."""
        ...


@dataclass(frozen=True)
class SingleLink:
    """Single-link manipulator ``m l² θ'' = m g l sin θ - c_v θ' + T`` (θ = 0 upright).

    Parameters
    ----------
    m : float
        Link mass [kg].
    l : float
        Link length [m].
    g : float
        Gravity [m/s²].
    friction : float
        Viscous joint friction c_v [N·m·s/rad].
    """

    m: float = 0.5
    l: float = 0.4
    g: float = 9.8
    friction: float = 0.0

    @property
    def inertia(self) -> float:
        """Link inertia m l² [kg·m²]."""
        return self.m * self.l**2

    @property
    def b(self) -> float:
        return 1.0 / self.inertia

    @property
    def c(self) -> float:
        return self.friction / self.inertia

    @property
    def natural_frequency(self) -> float:
        return math.sqrt(self.g / self.l)

    def a(self, y: float) -> float:
        return self.g / self.l * math.sin(y)


@dataclass(frozen=True)
class InertiaWheelPendulum:
    """Inertia-wheel pendulum (Spong), seen from the pendulum angle θ1 (0 upright).

    ``d11 q1'' + I2 q2'' = m̄ g sin q1 - c1 q1'`` and ``I2 (q1'' + q2'') = τ`` give
    ``q1'' = (m̄ g sin q1 - c1 q1' - τ) / (d11 - I2)``.

    Parameters
    ----------
    m1, m2 : float
        Pendulum and wheel masses [kg].
    l1, lc1 : float
        Pendulum length and its centre-of-mass distance [m].
    I1, I2 : float
        Pendulum and wheel inertias [kg·m²].
    g : float
        Gravity [m/s²].
    c1 : float
        Viscous friction of the pendulum joint [N·m·s/rad].
    """

    m1: float = 0.02
    m2: float = 0.063
    l1: float = 0.125
    lc1: float = 0.063
    I1: float = 47e-6
    I2: float = 32e-6
    g: float = 9.8
    c1: float = 0.0

    @property
    def d11(self) -> float:
        """Total inertia about the pivot d11 [kg·m²]."""
        return self.m1 * self.lc1**2 + self.m2 * self.l1**2 + self.I1 + self.I2

    @property
    def mass_moment(self) -> float:
        """m̄ = m1 lc1 + m2 l1 [kg·m]."""
        return self.m1 * self.lc1 + self.m2 * self.l1

    @property
    def epsilon(self) -> float:
        """ε = I2 / d11, the paper's dimensionless wheel inertia."""
        return self.I2 / self.d11

    @property
    def b(self) -> float:
        return -1.0 / (self.d11 - self.I2)

    @property
    def c(self) -> float:
        return self.c1 / (self.d11 - self.I2)

    @property
    def natural_frequency(self) -> float:
        return math.sqrt(self.mass_moment * self.g / self.d11)

    def a(self, y: float) -> float:
        return self.mass_moment * self.g * math.sin(y) / (self.d11 - self.I2)


@dataclass(frozen=True)
class RigidInertia:
    """A linear drive ``J y'' = -c_v y' + k u``: an inertia with a viscous damper.

    It has no gravity and so no natural time scale: ``natural_frequency`` is 1 rad/s,
    which makes normalized-time gains equal physical-time gains.

    Parameters
    ----------
    J : float
        Inertia [kg·m²].
    damping : float
        Viscous damping c_v [N·m·s/rad].
    k : float
        Input gain: torque per unit of the FMU's input [N·m per input unit].
    """

    J: float = 0.01
    damping: float = 0.0
    k: float = 1.0

    @property
    def b(self) -> float:
        return self.k / self.J

    @property
    def c(self) -> float:
        return self.damping / self.J

    natural_frequency = 1.0

    def a(self, y: float) -> float:
        return 0.0


#: Built-in nominal models by scenario name (``controller.model.kind``). Any other
#: ``kind`` of the form ``package.module:Class`` names a user's model class, built with
#: the table's other keys as keyword arguments.
MODELS: dict[str, type] = {
    "single_link": SingleLink,
    "inertia_wheel_pendulum": InertiaWheelPendulum,
    "rigid_inertia": RigidInertia,
}
