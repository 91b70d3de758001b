"""Every scenario key, with its type, default and meaning: the sets the readers accept.

:data:`KEYS` documents the keys of the tables config reads itself (the top level,
``[plant]``, ``[reference]``, ``[controller]`` and ``[controller.design]``,
``[simulation]``, ``[sweep]``), dotted key -> :class:`~gpi_cosim.config.reader.KeyDoc`.
The readers take the keys each table accepts from it (:func:`table_keys`), so a key
cannot be read without being documented. :func:`scenario_keys` adds what the
registries declare: each controller kind's ``scenario_options``, each built-in nominal
model's parameters (``controller.model``), the system tables of
:mod:`gpi_cosim.system.inline` and each perturbation kind's ``key_docs``; a new kind's
keys appear with it. Units are not here: :func:`documented_unit` gives the one
:mod:`gpi_cosim.config.schema` holds (or the model class's docstring states), and
:attr:`~gpi_cosim.config.reader.KeyDoc.unit` names a unit the scenario cannot fix
(the FMU's).

The scenario reference of the documentation is rendered from :func:`scenario_keys`.

Imports: config.reader, config.schema, control (the kinds' options), models (the nominal
models' parameters), perturbations (the kinds' keys), system (the inline system's keys,
the couplings, the SSP document limit), fmi.versions (the FMI version numbers).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

from gpi_cosim.config.reader import REQUIRED, KeyDoc, names, parameter_doc
from gpi_cosim.config.schema import ENGINES, KEY_UNITS, PlantSpec, SimulationSpec
from gpi_cosim.control import CONTROLLERS
from gpi_cosim.control.base import ScenarioOption
from gpi_cosim.fmi.versions import NUMBERS as FMI_NUMBERS
from gpi_cosim.models import MODELS
from gpi_cosim.perturbations import PERTURBATION_KEYS, PERTURBATIONS
from gpi_cosim.system.inline import COMPONENT_KEYS, CONNECTION_KEYS
from gpi_cosim.system.model import COUPLINGS
from gpi_cosim.system.ssp_files import DEFAULT_MAX_DOCUMENT_SIZE


def _default(cls: type, name: str):
    """The default of the dataclass field ``cls.name``: one source for a default."""
    return cls.__dataclass_fields__[name].default


_ROLE = "an FMU variable name (a dotted component.variable for a system)"

#: The keys of the tables config reads, in the order their readers list them.
KEYS: dict[str, KeyDoc] = {
    "name": KeyDoc("the scenario's name, which names its result folders (letters, digits, "
                   "_ . -)", "string", "the file's stem"),
    "description": KeyDoc("free text shown in reports", "string", ""),
    "plant": KeyDoc("the plant: a built-in plant, an FMU file or a system of FMUs", "table",
                    "the built-in SingleLinkManipulator"),
    "reference": KeyDoc("the reference trajectory the angle tracks", "table"),
    "controller": KeyDoc("the controller and its design", "table",
                         "gpi with the damped design"),
    "simulation": KeyDoc("the experiment interval and recording grid", "table"),
    **{key: KeyDoc(f"the {key} perturbation (see its keys below)",
                   "array of tables" if key == "events" else "table", "none")
       for key in PERTURBATION_KEYS},
    "sweep": KeyDoc("the runs of `gpi-cosim sweep`: grid, zip and random axes of dotted "
                    "keys", "table", "none"),
    # [plant]: where the plant comes from
    "plant.model": KeyDoc("a built-in plant, a folder of fmus/ (give one of model, fmu, "
                          "system or components)", "string", "SingleLinkManipulator"),
    "plant.fmu": KeyDoc("a third-party FMU file, relative to the scenario's folder", "path",
                        "none"),
    "plant.system": KeyDoc("a system of FMUs: an .ssp or .ssd file", "path", "none"),
    "plant.components": KeyDoc("a system declared inline, one table per FMU "
                               "([[plant.components]])", "array of tables", "none"),
    "plant.connections": KeyDoc("the inline system's connections ([[plant.connections]])",
                                "array of tables", "none"),
    "plant.coupling": KeyDoc("how a system's co-simulation components are stepped",
                             " | ".join(COUPLINGS), _default(PlantSpec, "coupling")),
    "plant.fmi_version": KeyDoc("FMI version of a built-in plant",
                                " | ".join(map(str, FMI_NUMBERS)), 2),
    "plant.interface": KeyDoc("co-simulation, model exchange (CVODE) or CS when "
                              "offered", "cs | me | auto",
                              "cs for a built-in plant, else auto"),
    "plant.parameters": KeyDoc("FMU parameters and start values by FMU name; an angle may "
                               "be a multiple of pi", "table of numbers", "none",
                               unit="the FMU's"),
    "plant.tolerance": KeyDoc("CVODE's relative tolerance, for model exchange",
                              default=_default(PlantSpec, "tolerance")),
    "plant.max_unpacked_size": KeyDoc("the most bytes the FMU or SSP archive may unpack to; "
                                      "raise it only for a file you trust", "integer",
                                      _default(PlantSpec, "max_unpacked_size")),
    "plant.max_document_size": KeyDoc("the most bytes an SSD, SSV or SSM file may hold",
                                      "integer", DEFAULT_MAX_DOCUMENT_SIZE),
    # [plant]: the parts its variables play (built-in plants declare theirs)
    "plant.input": KeyDoc(f"the control input (torque, voltage or force): {_ROLE}", "string",
                          "the built-in plant's"),
    "plant.output": KeyDoc(f"the measured angle: {_ROLE}", "string", "the built-in plant's"),
    "plant.velocity": KeyDoc(f"the angle's derivative y', if the FMU outputs it: {_ROLE}",
                             "string", "the built-in plant's"),
    "plant.derivatives": KeyDoc("the outputs giving y', …, y^(n−1), for measured_velocity "
                                "on an order-n model", "list of strings",
                                "[plant.velocity]"),
    "plant.disturbance": KeyDoc(f"the disturbance torque input: {_ROLE}", "string",
                                "the built-in plant's"),
    "plant.record": KeyDoc("further outputs recorded in the trace", "list of strings",
                           "the built-in plant's"),
    # [reference]
    "reference.kind": KeyDoc("the trajectory: the smooth step from initial to final (paper "
                             "2.14)", "smooth_step", "smooth_step"),
    "reference.initial": KeyDoc("the angle before the step", "angle"),
    "reference.final": KeyDoc("the angle after the step", "angle"),
    "reference.t_start": KeyDoc("when the step starts", default="simulation.start_time"),
    "reference.t_end": KeyDoc("when the step ends (after t_start)"),
    # [controller]: what every kind reads
    "controller.kind": KeyDoc("the control law: a kind of the CONTROLLERS registry",
                              " | ".join(CONTROLLERS), "gpi"),
    "controller.sample_period": KeyDoc("h, the controller's sample period", default=1e-3),
    "controller.integrals": KeyDoc("m, the iterated integrals of the error (0: law 2.9, 1: "
                                   "the paper's law)", "integer",
                                   "n − 1 (0 for gpi_observer)"),
    "controller.delay": KeyDoc("computation delay: 0 applies the input computed at t_k on "
                               "[t_k, t_k+1), 1 one sample later", "0 | 1", 0),
    "controller.torque_limit": KeyDoc("saturation, in the input's unit (N·m; V for a "
                                      "voltage, N for a force): symmetric, or [low, high]",
                                      "number or [low, high]", "none"),
    "controller.model": KeyDoc("the controller's nominal model; values that differ from the "
                               "plant's are a model mismatch", "table",
                               "the plant's own model"),
    "controller.design": KeyDoc("the gains: one of (chi, wn, beta), gains, poles or "
                                "bandwidth", "table", "the damped design"),
    # [controller.design]
    "controller.design.time": KeyDoc("the time gains and poles are given in: normalized "
                                     "(τ = ω0 t, ω0 the model's natural frequency) or "
                                     "physical", "normalized | physical", "normalized"),
    "controller.design.chi": KeyDoc("χ of the damped design (s² + 2χωn s + ωn²)(s + "
                                    "β)^(n+m−2)", default=0.85),
    "controller.design.wn": KeyDoc("ωn of the damped design", default=2.0),
    "controller.design.beta": KeyDoc("β of the damped design", default=2.0),
    "controller.design.gains": KeyDoc("the n + m coefficients [k_{n+m−1}, …, k0] of a Hurwitz "
                                      "polynomial, highest power first", "list of numbers",
                                      "none", unit="(per time unit)^k"),
    "controller.design.poles": KeyDoc("the n + m roots of that polynomial (complex ones as "
                                      "strings, \"-1+2j\")", "list of numbers", "none",
                                      unit="rad per time unit"),
    "controller.design.bandwidth": KeyDoc("every tracking pole at −bandwidth, in physical "
                                          "time whatever time says; the observers' at "
                                          "−observer_speed · bandwidth", default="none"),
    # [simulation]
    "simulation.start_time": KeyDoc("t0, the start of the run",
                                    default=0.0),
    "simulation.stop_time": KeyDoc("the end of the run"),
    "simulation.substeps": KeyDoc("communication steps per controller sample: the plant is "
                                  "recorded at h/substeps", "integer",
                                  _default(SimulationSpec, "substeps")),
    "simulation.divergence_limit": KeyDoc("|error| that stops a run as diverged",
                                          default=_default(SimulationSpec,
                                                           "divergence_limit")),
    "simulation.settle_tolerance": KeyDoc("|error| a run must end below, and not growing, "
                                          "to be ok (else lost)",
                                          default="2 % of |final − initial|, at least "
                                                  "0.01 rad"),
    "simulation.engine": KeyDoc("what runs the loop: C (an FMU or a system, CS or ME, and a "
                                "model with C), Python, or C where it can",
                                " | ".join(ENGINES), _default(SimulationSpec, "engine")),
    # [sweep]: read when the sweep is planned (gpi_cosim.batch.axes)
    "sweep.grid": KeyDoc("\"dotted.key\" = [values]: every combination of the lists",
                         "table of lists", "none"),
    "sweep.zip": KeyDoc("named groups [sweep.zip.NAME] of lists of equal length, stepped "
                        "together", "table of tables", "none"),
    "sweep.random": KeyDoc("seeded random draws of dotted keys", "table", "none"),
    "sweep.random.n": KeyDoc("the number of draws", "integer", unit="count"),
    "sweep.random.seed": KeyDoc("the draws' seed", "integer", 0, unit="-"),
    "sweep.random.draws": KeyDoc("\"dotted.key\" = { uniform = [low, high] } and the like",
                                 "table of tables"),
}


@functools.cache  # a few dozen tables; KEYS is fixed
def table_keys(table: str) -> tuple[str, ...]:
    """The keys the table ``table`` (dotted; ``""`` the top level) accepts, in order.

    Examples
    --------
    >>> table_keys("reference")
    ('kind', 'initial', 'final', 't_start', 't_end')
    """
    depth = table.count(".") + 1 if table else 0
    return names({key: doc for key, doc in KEYS.items()
                  if key.count(".") == depth and (not table or key.startswith(table + "."))})


@dataclass(frozen=True)
class ScenarioKey:
    """One row of the scenario reference.

    Attributes
    ----------
    key : str
        Dotted, the items of an array of tables written ``events[].time``.
    doc : KeyDoc
        Its meaning, type and default.
    unit : str
        Its unit; ``""`` for a word, a name, a path or a table.
    section : str
        The table it belongs to, as the reference groups the keys.
    """

    key: str
    doc: KeyDoc
    unit: str
    section: str


def documented_unit(key: str, doc: KeyDoc) -> str:
    """The unit of ``key``: the schema's (:data:`KEY_UNITS`), else the doc's, else ``""``."""
    return KEY_UNITS.get(key) or doc.unit or ""


def _option_doc(option: ScenarioOption) -> KeyDoc:
    kind = " | ".join(option.choices) if option.choices else \
        "list of poles" if option.poles else "number"
    default = list(option.default) if option.poles else option.default
    return KeyDoc(option.doc, kind, default if default != [] else "none")


def _section(key: str) -> str:
    """``controller.design.chi`` -> ``controller.design``; top-level keys -> ``""``."""
    return key.rsplit(".", 1)[0] if "." in key else ""


def controller_keys() -> list[ScenarioKey]:
    """The ``[controller]`` keys each registered kind declares, once each, naming the
    kinds that read them."""
    readers: dict[str, list[str]] = {}
    options: dict[str, ScenarioOption] = {}
    for name, cls in CONTROLLERS.items():
        for key, option in cls.scenario_options.items():
            readers.setdefault(key, []).append(name)
            options.setdefault(key, option)
    rows = []
    for key, option in options.items():
        doc = _option_doc(option)
        doc = dataclasses.replace(doc, meaning=f"{', '.join(readers[key])} only: {doc.meaning}")
        rows.append(ScenarioKey(f"controller.{key}", doc, option.unit, "controller"))
    return rows


def model_keys() -> list[ScenarioKey]:
    """``controller.model.kind`` and each built-in model's parameters, one section per
    model (``controller.model (single_link)``) with the model class's units and
    defaults."""
    rows = [ScenarioKey("controller.model.kind", KeyDoc(
        "the nominal model: a built-in one or a user's package.module:Class (whose "
        "constructor's keywords are the table's other keys)",
        " | ".join(MODELS) + " | package.module:Class", "the plant's own"), "",
        "controller.model")]
    for kind, cls in MODELS.items():
        for field in dataclasses.fields(cls):  # not its ClassVars (derived_units)
            name = field.name
            default = REQUIRED if field.default is dataclasses.MISSING else field.default
            value_type = model_field_type(cls, field)
            unit, meaning = parameter_doc(cls, name)
            if value_type == "string":
                value_type = " | ".join(f'"{choice}"' for choice in cls.choices[name])
            doc = KeyDoc(meaning or name, value_type,
                         "from the other keys" if default is None else default)
            rows.append(ScenarioKey(f"controller.model.{name}", doc,
                                    unit or ("-" if value_type != "number" else ""),
                                    f"controller.model (kind = \"{kind}\")"))
    return rows


def model_field_type(cls: type, field: dataclasses.Field) -> str:
    """How a built-in model's field is read: ``"integer"`` (an int field, such as
    ``order``), ``"string"`` (one of the class's ``choices[name]``, such as
    ``output_quantity``), ``"list of numbers"`` (a tuple field, such as a table's
    samples) or ``"number"``."""
    text = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", "")
    if text == "int":
        return "integer"
    if field.name in getattr(cls, "choices", {}):
        return "string"
    if text.startswith("tuple"):
        return "list of numbers"
    return "number"


def _rows(keys: dict[str, KeyDoc], units: dict[str, str]) -> list[ScenarioKey]:
    return [ScenarioKey(key, doc, units.get(key) or documented_unit(key, doc), _section(key))
            for key, doc in keys.items()]


def scenario_keys() -> list[ScenarioKey]:
    """Every key a scenario may hold, documented: :data:`KEYS`, the controller kinds'
    options, the nominal models' parameters, the inline system's tables and each
    perturbation kind's keys, in the order the reference lists them."""
    rows = _rows(KEYS, {})
    position = max(i for i, row in enumerate(rows) if row.section == "controller") + 1
    rows[position:position] = controller_keys()
    position = max(i for i, row in enumerate(rows) if row.section.startswith("controller")) + 1
    rows[position:position] = model_keys()
    position = max(i for i, row in enumerate(rows) if row.section == "plant") + 1
    rows[position:position] = _rows({**COMPONENT_KEYS, **CONNECTION_KEYS}, {})
    for kind in PERTURBATIONS:
        rows += _rows(kind.key_docs, kind.key_units)
    return rows
