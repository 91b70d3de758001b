"""Scenario configuration: the typed Scenario, TOML loading and dotted-key overrides.

- :mod:`~gpi_cosim.config.schema`: the frozen Scenario and its parts, the schema's
  constants and the unit of every scenario key;
- :mod:`~gpi_cosim.config.load`: :func:`~gpi_cosim.config.load.load_scenario` and the
  reader of each part (it re-exports the schema's names);
- :mod:`~gpi_cosim.config.overrides`: dotted keys (``set_dotted``, ``--set`` parsing,
  ``apply_overrides``, ``toml_value``);
- :mod:`~gpi_cosim.config.reader`: typed values, each error naming the file and key;
- :mod:`~gpi_cosim.config.keys`: every key's type, default and meaning, which the
  readers accept keys from and the scenario reference is rendered from.

Imports: errors, models, control, perturbations, trajectory, fmi.archive (the default
unpacked-size limit), fmi.build (the built-in plants' [loop] tables). Never sim, batch,
report, preflight or cli.
"""
