"""A user's own nominal models, the worked examples of the nominal-model protocol.

A scenario names one by import path, ``controller.model.kind = "user_models:VoltageDrive"``,
and gives its constructor's keyword arguments beside ``kind``; gpi-cosim imports the
module from ``sys.path`` or from the scenario's folder. The short way states the model
as expressions (:class:`CrankDrive`, an :class:`~gpi_cosim.models.ExpressionModel`):
its ``terms``, their derivatives and the C for ``gpi-cosim export`` are derived. A model
of order n, written by hand,
``y^(n) = Σ_k d^k/dt^k φ_k(y) + b u``, states ``order``, ``input_quantity``, ``b``,
``natural_frequency`` and ``terms(y)`` (:class:`VoltageDrive`, order 3). A second-order
model may keep the shorter protocol ``y'' = a(y) − c y' + b u``: ``b``, ``c``,
``natural_frequency`` and ``a(y)`` (:class:`DampedInertia`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpi_cosim.models import ExpressionModel


@dataclass(frozen=True)
class CrankDrive(ExpressionModel):
    """A voltage-driven motor turning a crank that carries a load: order 3.

    The load M at radius r on the shaft gives a gravity torque M g r sin θ (θ = 0 up),
    so ``Jt θ'' = M g r sin θ − d θ' + k i`` with ``Jt = J + M r²`` and
    ``L i' = U − R i − k θ'``. Seen from θ, φ_0 = (R/L)(M g r/Jt) sin θ,
    φ_1 = (M g r/Jt) sin θ − (R d + k²)/(L Jt) θ, φ_2 = −(d/Jt + R/L) θ and
    b = k/(L Jt): written once below, exported with no C by hand.

    Parameters
    ----------
    J : float
        Rotor inertia [kg·m²].
    M : float
        Load mass [kg].
    r : float
        Crank radius [m].
    R : float
        Armature resistance [Ω].
    L : float
        Armature inductance [H].
    k : float
        Torque (and back-emf) constant [N·m/A].
    d : float
        Viscous friction [N·m·s/rad].
    g : float
        Gravity [m/s²].
    """

    J: float = 0.02
    M: float = 1.0
    r: float = 0.1
    R: float = 2.0
    L: float = 0.01
    k: float = 0.6
    d: float = 0.001
    g: float = 9.81

    input_quantity = "voltage"
    derived = {"inertia": "J + M * r**2",
               "weight": "M * g * r / inertia",
               "velocity_rate": "(R * d + k**2) / (L * inertia)",
               "acceleration_rate": "d / inertia + R / L"}
    input_gain = "k / (L * inertia)"
    phi = ("R / L * weight * sin(y)",
           "weight * sin(y) - velocity_rate * y",
           "-acceleration_rate * y")

    @property
    def natural_frequency(self) -> float:
        """√(M g r / Jt) [rad/s]."""
        return math.sqrt(self.weight)


@dataclass(frozen=True)
class DampedInertia:
    """An inertia with a viscous damper and a gear, ``J y'' = -d y' + n u``.

    Parameters
    ----------
    inertia : float
        J [kg·m²].
    damping : float
        d [N·m·s/rad].
    gear : float
        n, torque at the load per unit of input torque.
    bandwidth : float
        The time scale ω0 [rad/s] that normalizes time; normalized-time gains are
        scaled by ω0, ω0², ω0³.
    """

    inertia: float
    damping: float = 0.0
    gear: float = 1.0
    bandwidth: float = 1.0

    @property
    def b(self) -> float:
        """Input gain n / J [rad/s² per N·m]."""
        return self.gear / self.inertia

    @property
    def c(self) -> float:
        """Viscous coefficient d / J [1/s]."""
        return self.damping / self.inertia

    @property
    def natural_frequency(self) -> float:
        """ω0 [rad/s]."""
        return self.bandwidth

    def a(self, y: float) -> float:
        """No drift: a(y) = 0 [rad/s²]."""
        return 0.0


@dataclass(frozen=True)
class VoltageDrive:
    """A DC motor driving an inertia through its voltage: order 3, no gravity.

    ``J θ'' = −d θ' + k i`` and ``L i' = U − R i − k θ'`` seen from θ are
    ``θ''' = −(d/J + R/L) θ'' − (R d + k²)/(L J) θ' + k/(L J) U``: two linear terms,
    ``φ_2 = −(d/J + R/L) θ`` and ``φ_1 = −(R d + k²)/(L J) θ``, and ``φ_0 = 0``.

    Parameters
    ----------
    J : float
        Inertia on the shaft [kg·m²].
    R : float
        Armature resistance [Ω].
    L : float
        Armature inductance [H].
    k : float
        Torque (and back-emf) constant [N·m/A].
    damping : float
        d [N·m·s/rad].
    bandwidth : float
        The time scale ω0 [rad/s] that normalizes time.
    """

    J: float
    R: float
    L: float
    k: float
    damping: float = 0.0
    bandwidth: float = 10.0

    order = 3
    input_quantity = "voltage"

    @property
    def b(self) -> float:
        """Input gain k / (L J) [rad/s³ per V]."""
        return self.k / (self.L * self.J)

    @property
    def natural_frequency(self) -> float:
        """ω0 [rad/s]."""
        return self.bandwidth

    def terms(self, y: float):
        """``(φ_k(y), …, φ_k^(k)(y))`` for k = 0, 1, 2: all linear in y."""
        second = -(self.damping / self.J + self.R / self.L)
        first = -(self.R * self.damping + self.k**2) / (self.L * self.J)
        return (0.0,), (first * y, first), (second * y, second, 0.0)

    def c_terms(self) -> str:
        """:meth:`terms` in C, for ``gpi-cosim export``: the same constants as literals
        (``repr`` gives back the same double), the same operations."""
        second = -(self.damping / self.J + self.R / self.L)
        first = -(self.R * self.damping + self.k**2) / (self.L * self.J)
        return (f"jets[1][0] = ({first!r}) * y;\njets[1][1] = {first!r};\n"
                f"jets[2][0] = ({second!r}) * y;\njets[2][1] = {second!r};\n")


@dataclass(frozen=True)
class ChainOfIntegrators:
    """``y^(n) = u``, of any order n (a float from the scenario, made an integer).

    Parameters
    ----------
    n : float
        The order.
    """

    n: float = 5.0
    natural_frequency = 1.0
    b = 1.0

    @property
    def order(self) -> int:
        """n as an integer."""
        return int(self.n)

    def terms(self, y: float):
        """No drift: every φ_k is 0."""
        return tuple((0.0,) * (k + 1) for k in range(self.order))
