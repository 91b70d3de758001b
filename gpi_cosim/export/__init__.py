"""The scenario's controller as a Co-Simulation FMU, in generated C (``gpi-cosim export``).

:func:`export_controller` writes an FMU (FMI 2.0 or 3.0) whose doStep is one sample of
the scenario's controller, built from C sources it carries: the controller's law traced
into C (:mod:`gpi_cosim.export.law_c`: the same operations the Python loop runs, for
every kind of :data:`gpi_cosim.control.CONTROLLERS`), the nominal model's terms from the
model's ``c_terms()`` hook, the fixed FMI wrapper ``fmus/controller/gpi_controller.c``
and the FMI layer of ``fmus/common/`` (:mod:`gpi_cosim.export.declaration` says what it
declares).

The FMU's contract, for a host such as Dymola, OpenModelica or an HIL rig:

- every doStep is one sample period (``sample_period``); a step of any other size is
  refused with an error logged through the host's logger;
- at a communication point t_k the host sets ``y`` (and the other inputs) and reads
  ``u``, which depends on them directly; the doStep from t_k takes that sample;
- the sample times are ``start + k h``, k counted by the FMU, so a host's rounding of
  time does not move them.

:class:`gpi_cosim.export.fmu_controller.FMUController` runs such an FMU as the loop's
controller, which is how the tests show it to be the same controller as the Python one.

Imports: errors, folders, config, sim, fmi, models, control, trajectory.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import warnings
from pathlib import Path

from gpi_cosim.control import Controller
from gpi_cosim.errors import GpiCosimError, ScenarioError
from gpi_cosim.export.declaration import PlantSignals, check_exportable, model_toml, variables
from gpi_cosim.export.law_c import law_c, law_header
from gpi_cosim.fmi.units import OUTPUT_RATES, SI_UNIT, declared_unit
from gpi_cosim.folders import check_lengths, output_folder
from gpi_cosim.models import MODELS
from gpi_cosim.models.base import input_quantity, output_quantity

__all__ = ["export_controller", "model_c_terms", "plant_signals"]

#: The fixed FMI wrapper's files, in ``fmus/controller/``.
RUNTIME = ("gpi_controller.c", "gpi_controller.h")
#: The longest model identifier [characters]: the FMU's C prefix and the name of its
#: build folders, well within every file system's name limit.
MAX_IDENTIFIER = 64


def model_c_terms(scenario) -> str:
    """The nominal model's ``terms`` in C, from its ``c_terms()`` hook.

    Raises
    ------
    ScenarioError
        If the model gives no C (a user's ``module:Class`` without the hook): one line
        naming ``controller.model.kind`` and the hook to add.
    """
    model = scenario.controller.model
    try:
        return model.c_terms()
    except AttributeError as error:
        if type(model) in MODELS.values():
            raise
        kind = f"{type(model).__module__}:{type(model).__qualname__}"
        raise ScenarioError(
            f"{scenario.source}: controller.model.kind: {kind} gives no C code ({error}), so "
            "its controller cannot be exported; give the class a method c_terms() returning "
            "C statements that set jets[k][j] from y (README, \"Export the controller\")"
        ) from None


def _unit(plant, name: str, quantity: str) -> str:
    return declared_unit(plant.variable(name)) or SI_UNIT[quantity]


def plant_signals(scenario, controller: Controller) -> PlantSignals:
    """The units and conversions of the scenario's plant signals, read from its FMU."""
    from gpi_cosim.sim.loop import LoopSignals, open_plant

    plant = open_plant(scenario)
    try:
        roles = scenario.plant.roles
        quantity, output = input_quantity(controller.model), output_quantity(controller.model)
        plant.check_roles(roles, scenario.source, quantity, output)
        signals = LoopSignals.of(plant, roles, controller)
        measured = roles.measured_derivatives() if controller.needs_velocity else ()
        rates = OUTPUT_RATES[output]
        return PlantSignals(
            output_unit=_unit(plant, roles.output, rates[0]),
            input_unit=_unit(plant, roles.input, quantity),
            derivative_units=tuple(_unit(plant, name, rates[i + 1])
                                   for i, (_, name) in enumerate(measured)),
            output=signals.output, derivatives=signals.derivatives, input=signals.input,
            output_si=SI_UNIT[rates[0]])
    finally:
        plant.close()


def _identifier(out: Path) -> str:
    """The FMU's model identifier: the file's stem as a C identifier of at most
    :data:`MAX_IDENTIFIER` characters (other characters as ``_``); a stem that needs
    changing is said in one warning line naming ``--out``. The staging folder is named
    by it, never by the stem."""
    stem = out.stem
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", stem) and len(stem) <= MAX_IDENTIFIER:
        return stem
    name = re.sub(r"[^A-Za-z0-9_]", "_", stem)[:MAX_IDENTIFIER]
    if not re.search(r"[A-Za-z0-9]", name):
        name = "GPIController"
    elif name[0].isdigit():
        name = f"_{name}"[:MAX_IDENTIFIER]
    shown = stem if len(stem) <= 40 else f"{stem[:37]}..."
    warnings.warn(f"--out {shown!r}: the FMU's modelIdentifier is {name!r} (a C "
                  f"identifier of at most {MAX_IDENTIFIER} characters, as FMI "
                  "requires); the file keeps its name", stacklevel=3)
    return name


def _checked_out(out: str | Path) -> tuple[Path, Path]:
    """``out`` and the folder to stage in, checked before any work."""
    path = Path(out)
    check_lengths(path, "--out")
    folder, anchor = output_folder(path.parent if str(path.parent) else ".", "--out")
    if path.is_dir():
        raise GpiCosimError(f"--out {out}: is a folder; name the FMU file, e.g. "
                            f"--out {path / 'controller.fmu'}")
    if path.suffix.lower() != ".fmu":
        raise GpiCosimError(f"--out {out}: an FMU file ends in .fmu; e.g. --out controller.fmu")
    return folder, anchor


def export_controller(scenario, out: str | Path, fmi_version: int = 2,
                      external_reference: bool = False) -> Path:
    """Write the scenario's controller as a Co-Simulation FMU.

    Parameters
    ----------
    scenario : Scenario
        From :func:`gpi_cosim.load_scenario`; its plant is opened for its units.
    out : path-like
        The FMU file to write (``.fmu``); its folder is created if missing.
    fmi_version : {2, 3}
        The FMI standard.
    external_reference : bool
        Take ``y*, y*', …, y*^(n)`` as inputs instead of the scenario's smooth step.

    Returns
    -------
    pathlib.Path
        ``out``, written atomically: nothing is left behind on failure.

    Raises
    ------
    GpiCosimError
        One line: a bad ``out``, a model without C, a plant unit the FMU cannot declare,
        or a failed build (BuildError, with the compiler's lines).
    """
    from gpi_cosim.fmi.build.cache import build_plant, source_root
    from gpi_cosim.fmi.versions import NUMBERS

    if fmi_version not in NUMBERS:
        raise GpiCosimError(f"--fmi-version {fmi_version}: give one of {list(NUMBERS)}")
    folder, anchor = _checked_out(out)
    controller = Controller.from_spec(scenario.controller)
    c_terms = model_c_terms(scenario)
    signals = plant_signals(scenario, controller)
    check_exportable(controller, scenario.reference, external_reference, signals,
                     scenario.source)
    quantity = SI_UNIT[input_quantity(controller.model)]
    declared = variables(controller, scenario.reference, signals, external_reference, quantity)
    name = _identifier(Path(out))
    sim = scenario.simulation
    with tempfile.TemporaryDirectory(prefix=".gpi-cosim-export-", dir=anchor) as tmp:
        staged = Path(tmp, name)
        staged.mkdir()
        description = (f"{scenario.controller.kind} controller of {scenario.name} "
                       f"(gpi-cosim export)")
        (staged / "model.toml").write_text(
            model_toml(name, description, fmi_version, declared,
                       (sim.start_time, sim.stop_time)), encoding="utf-8")
        (staged / "model.c").write_text(
            law_c(controller, signals, external_reference, c_terms, scenario.source),
            encoding="utf-8")
        (staged / "law_gen.h").write_text(law_header(controller), encoding="utf-8")
        for file in RUNTIME:
            shutil.copyfile(source_root() / "controller" / file, staged / file)
        built = build_plant(staged, Path(tmp, "built"))[0]
        folder.mkdir(parents=True, exist_ok=True)
        os.replace(built, out)
    return Path(out)
