"""Analysis of plants and loops: identify a plant's nominal model, analyze the sampled loop.

``analysis`` sits beside ``sim``: it reads plants (one FMU or a system) and controllers,
and nothing below it imports it.

- :mod:`~gpi_cosim.analysis.rhs`: a plant's right-hand side x' = f(x, u), y = g(x, u)
  through Model Exchange (one FMU, or a system's components joined into one ODE);
- :mod:`~gpi_cosim.analysis.linearize`: :class:`Linearization` (A, B, C, D in the loop's
  units) and :func:`linearize` at an operating point;
- :mod:`~gpi_cosim.analysis.identify`: the relative degree n, the gain b, poles and zeros,
  and the proposed nominal models (``chain``, ``linear``, ``tabulated``) as
  ``[controller.model]`` tables;
- :mod:`~gpi_cosim.analysis.steps`: n and b estimated from input steps (a CS-only FMU);
- :mod:`~gpi_cosim.analysis.tabulate`: a(y) sampled at Chebyshev points;
- :mod:`~gpi_cosim.analysis.sampled`: the controller's discrete state-space from its
  traced law, and the sampled loop on the plant's exact zero-order hold;
- :mod:`~gpi_cosim.analysis.margins`: gain, phase and delay margins from a loop's exact
  frequency response;
- :mod:`~gpi_cosim.analysis.analyze`: one scenario's loop at the reference's ends (poles,
  margins, delay margin, the largest stable sample period), printed by
  :mod:`~gpi_cosim.analysis.table` and drawn by :mod:`~gpi_cosim.analysis.figures`.

Imports: errors, fmi, system, config, sim, models, control, codegen (the submodules, each
on its own).
"""

from gpi_cosim.analysis.linearize import Linearization, linearize, linearize_scenario

__all__ = ["Linearization", "linearize", "linearize_scenario"]
