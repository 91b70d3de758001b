"""The closed loop: the loop itself (``loop``: :func:`run_loop`, :func:`simulate`), its
recorder (``recorder``) and perturbation schedule (``schedule``), results (``result``)
and metrics (``metrics``, a registry: name -> function, unit, label).

Imports: errors, config, models, control, perturbations, fmi. Never batch, report,
preflight or cli.
"""
