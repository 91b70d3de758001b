"""The nominal-model protocol the controllers are built on.

Each plant, seen from its measured angle ``y``, is written as

    y'' = a(y) - c y' + b u

with ``u`` the applied torque [N·m] and ``b`` constant (see the paper notes). A
controller knows only this nominal model; the plant FMU may differ from it, and that
difference is the model mismatch a robustness study perturbs.

A nominal model is any object with the attributes of :class:`NominalModel`: the
controllers use nothing else. Third-party models implement the same protocol.

A model may also carry two optional hooks, for what only it knows about its plant:

- ``derived_signals(reference, trace) -> dict of str to ndarray``: columns added to a
  run's trace after the run (the pendulum's flatness-based wheel nominal);
- ``response_style(trace) -> ResponseStyle or None``: how ``response.png`` names the
  angle and the input, and what its middle panel draws (the pendulum's wheel speed).

:func:`derived_signals` and :func:`response_style` call them, with defaults for models
(built-in or a user's ``package.module:Class``) that lack them, so that the sim code
never needs to know which model it has.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable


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


def draw_error_panel(ax, trace) -> None:
    """The default middle panel of ``response.png``: the error θ − θ* [rad] over time."""
    ax.plot(trace["time"], trace["error"], color="C3")
    ax.set_ylabel("error θ − θ* [rad]")


@dataclass(frozen=True)
class ResponseStyle:
    """How a model's ``response.png`` names its signals and fills its middle panel.

    Attributes
    ----------
    angle : str
        Symbol of the measured angle, e.g. ``"θ1"``; its axis is labelled in rad.
    input_label : str
        Name of the input on the bottom panel, before its unit ``[N·m]``.
    middle_panel : callable
        ``middle_panel(ax, trace) -> None`` draws the middle panel on a matplotlib
        ``Axes``, labelling its y axis with a unit; ``trace`` has the time [s] column.
    """

    angle: str = "θ"
    input_label: str = "torque T"
    middle_panel: Callable[[Any, Any], None] = draw_error_panel


def derived_signals(model: Any, reference: Any, trace: Any) -> dict:
    """The model's extra trace columns after a run; none if it has no such hook.

    Parameters
    ----------
    model : object
        The controller's nominal model.
    reference : object
        ``reference.evaluate(t) -> (y*, y*', y*'')`` [rad, rad/s, rad/s²].
    trace : mapping of str to array_like
        The run's columns (``time`` [s], ``output`` [rad], recorded variables).

    Returns
    -------
    dict of str to ndarray
        Columns on the trace's rows, in SI units.
    """
    hook = getattr(model, "derived_signals", None)
    return hook(reference, trace) if hook is not None else {}


def response_style(model: Any, trace: Any) -> ResponseStyle:
    """How ``response.png`` draws this model's run; the generic style by default."""
    hook = getattr(model, "response_style", None)
    style = hook(trace) if hook is not None else None
    return style if style is not None else ResponseStyle()
