"""Batch runs: sweep plans, the child-process protocol, executors and the result store.

Imports: errors, config, sim, fmi. Never report, preflight or cli.
"""
