"""The FMI layer: FMUs opened as plants, their roles and units, building the built-in FMUs.

- :mod:`~gpi_cosim.fmi.plant`: :class:`~gpi_cosim.fmi.plant.Plant`;
- :mod:`~gpi_cosim.fmi.description`: ``read_description``, the one reader of model
  descriptions (strict, else lenient with one warning; ``--strict`` refuses);
- :mod:`~gpi_cosim.fmi.versions`: the supported FMI versions and the adapter of each
  (the only reader of ``fmiVersion``; any other version is one ``FmuError``);
- :mod:`~gpi_cosim.fmi.adapters`: one adapter per FMI version × interface (the only
  place that turns FMI status codes into ``FmuError``);
- :mod:`~gpi_cosim.fmi.roles`: may a variable play its part in the loop (causality,
  tunability, unit)?
- :mod:`~gpi_cosim.fmi.units`: the unit table and conversion to SI;
- :mod:`~gpi_cosim.fmi.build`: model.toml, code generation, building and caching.

Imports: errors and fmpy. Never config, sim, batch, report, preflight or cli.
"""
