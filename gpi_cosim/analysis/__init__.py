"""Analysis of plants and loops: the sampled closed loop on a linearized plant.

:mod:`gpi_cosim.analysis.sampled` builds the controller's discrete state-space from its
traced law and closes the loop on the plant's exact zero-order hold;
:mod:`gpi_cosim.analysis.analyze` reports one scenario (poles, margins, the largest
stable sample period); :mod:`gpi_cosim.analysis.figures` draws it.

Imports: nothing here (its modules import codegen, control, models, config, sim).
"""
