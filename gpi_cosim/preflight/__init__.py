"""Preflight: ``inspect`` (what an FMU offers) and ``check`` (can the loop use it).

``preflight.inspect`` describes an FMU from its model description;
``preflight.results`` holds the check options, coded results and report;
``preflight.checks`` runs the checks of one FMU in a check process;
``preflight.target`` checks what ``gpi-cosim check`` names: an FMU, a scenario's FMU or
its system (``preflight.system``: each component, then the whole);
``preflight.plugin_load`` loads a scenario naming a user's model in a process first;
``preflight.summary`` says what the sweep engine can do with the FMU.

Imports: errors, config, fmi, perturbations, batch (plan, isolation), sim and system (a
system's check). Never report or cli.
"""
