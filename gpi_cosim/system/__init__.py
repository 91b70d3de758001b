"""Systems of FMUs as plants: several FMUs wired together, stepped by one master.

- :mod:`~gpi_cosim.system.model`: :class:`~gpi_cosim.system.model.System`, its components,
  connections and dotted names;
- :mod:`~gpi_cosim.system.inline`: a system from the scenario's ``[[plant.components]]``;
- :mod:`~gpi_cosim.system.ssp`: a system from an SSP 1.0 or 2.0 archive or ``.ssd`` file;
- :mod:`~gpi_cosim.system.master`: :class:`~gpi_cosim.system.master.SystemPlant`, the
  multi-FMU master that makes a system a plant like any other.

Imports: errors, fmi, config.reader. Never sim, batch, report, preflight or cli.
"""
