"""A user's own nominal model, the worked example of the nominal-model protocol.

A scenario names it by import path, ``controller.model.kind = "user_models:DampedInertia"``,
and gives its constructor's keyword arguments beside ``kind``; gpi-cosim imports the
module from ``sys.path`` or from the scenario's folder. The controllers use only ``b``,
``c``, ``natural_frequency`` and ``a(y)`` of the model ``y'' = a(y) - c y' + b u``.
"""

from __future__ import annotations

from dataclasses import dataclass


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
