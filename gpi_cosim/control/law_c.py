"""A controller's traced law printed as C functions: the phases and the model's terms.

One printing of :attr:`Controller.law_program <gpi_cosim.control.base.Controller.
law_program>` (the operations the Python loop runs, in its order) for both C programs that
run it: the exported controller FMU (:mod:`gpi_cosim.export.law_c`, which reads the law's
run-time inputs from the FMU's values) and the loop in C (:mod:`gpi_cosim.sim.native`,
which reads them from an argument array). Each says how the inputs are spelled.

Imports: codegen, control.base.
"""

from __future__ import annotations

from gpi_cosim.codegen import Program
from gpi_cosim.codegen.render import NumberSpelling
from gpi_cosim.control.base import Controller

#: The name of the argument array ``v`` inside ``terms(y, jets, …)``, where a built-in
#: nominal model's parameters are read in the loop in C.
TERMS_ARGUMENTS = "gpi_cosim_v"


def _phase_function(k: int, program: Program, spell: dict[str, str], order: int,
                    number: NumberSpelling) -> str:
    """``phase_k(m, y, d, r, v, next, out)``: one phase as straight-line C."""
    lines = "".join(f"    {line}\n" for line in program.c_lines(spell, number))
    return (f"static void phase_{k}(const double *m, double y, const double *d, const double "
            f"*r, const double *v, double *next, double *out)\n{{\n"
            f"    double jets[{order}][{order + 1}];\n"
            "    (void)d;\n    (void)r;\n    (void)v;\n"
            "    memset(jets, 0, sizeof jets);\n    terms(y, jets, v);\n"
            f"{lines}}}\n")


def law_functions(controller: Controller, c_terms: str, spelling: dict[str, str],
                  terms: bool = True, number: NumberSpelling = None) -> str:
    """The model's ``terms`` (from ``c_terms``; a prototype only if not ``terms``) and
    ``phase_k(m, y, d, r, v, next, out)`` for each phase of the traced law.

    ``spelling`` spells the law's run-time inputs (``g[i]``, ``low``, ``high``, ``b``,
    ``L[i]``) as C expressions, e.g. ``v[VR_k0]`` or a literal; the memory ``m``, the
    angle ``y``, the measured derivatives ``d`` and the reference ``r`` are the phase's
    arguments, and ``terms`` gets ``v`` as :data:`TERMS_ARGUMENTS` (a name no model's
    ``c_terms()`` declares: its own locals may be called ``v``). ``number`` spells the law's
    numeric constants (those the sample period
    makes, h/2 and the like), phase after phase (:meth:`Program.c_lines
    <gpi_cosim.codegen.Program.c_lines>`), their literals by default."""
    order = getattr(controller, "order", 1)
    phases = [_phase_function(k, phase.program(), spelling, order, number)
              for k, phase in enumerate(controller.law_program.phases)]
    body = "".join(f"    {line}\n" for line in c_terms.strip().splitlines())
    signature = (f"static void terms(double y, double jets[][{order + 1}], "
                 f"const double *{TERMS_ARGUMENTS})")
    model = (f"{signature}\n{{\n    (void)y;\n    (void){TERMS_ARGUMENTS};\n{body}}}\n"
             if terms else f"{signature};\n")
    return ("/* the nominal model's terms(y): jets[k][j] = d^j phi_k / dy^j */\n" + model +
            "\n" + "\n".join(phases))
