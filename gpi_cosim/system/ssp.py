"""A system from an SSP 1.0 or 2.0 archive (``.ssp``) or ``.ssd`` file: :func:`read_system`.

The XML is parsed by :mod:`xml.parsers.expat` into an ElementTree, noting each element's
line (:class:`Doc`), and validated with ``xmlschema`` against the official XSDs of its
``version`` (``schemas/1.0`` from fmpy, ``schemas/2.0`` from the Modelica Association;
for a file without one, the first whose schema it meets, with a warning): a violation
is a :class:`SchemaWarning` naming ``FILE:LINE`` (a ScenarioError if ``strict``). The
system is flattened into a :class:`~gpi_cosim.system.model.System`:

- **Paths** are dotted from the top-level system (its name left out): ``SuT.motor``,
  ``SuT.U`` (connector U of subsystem SuT), ``U`` (of the top-level system).
- **Connections** go from the connector that sends to the one that receives, whatever
  their start and end: a component's (or subsystem's) output or calculatedParameter
  sends, its input or parameter receives; a system's own connector, seen from inside,
  the other way round (other kinds: start sends; a component's ``inout``, which SSP
  does not allow an FMU, as its variable's causality, with a warning). Chains through
  system connectors are followed to component variables, each step's conversion
  composed into ``target = factor · source + offset``. One step is the unit conversion between the
  two connectors' units (SI = factor · value + offset of each unit, from ``ssd:Units``,
  else :data:`gpi_cosim.fmi.units.UNITS`), then the ``LinearTransformation``; with
  ``suppressUnitConversion="true"`` the transformation alone. A free input (driven by
  no component) fanning out to several inputs: connections from the first of them.
- **Connectors** resolve to a component variable: an input or parameter to the first one
  it drives, others to the one driving it (else the other way); ``connector_scales``
  keeps the conversion. Connectors and connections are read and flattened by
  :class:`~gpi_cosim.system.ssp_connections.Wiring`.
- **Parameter bindings** (inline ``ssv:ParameterSet`` or an external ``.ssv``, names
  after the binding's ``prefix``, then through its parameter mapping if any:
  :mod:`gpi_cosim.system.ssm`; files beside the SSD or, ``sourceBase="component"``,
  inside the component's FMU; other MIME types refused): a binding of a component
  names its variables; a binding of a system names ``element path.variable`` or a
  system connector (which binds the variables it drives). A value with a unit is
  converted to the unit of the connector it names if that declares one, else to the
  unit the FMU declares for the variable (:mod:`gpi_cosim.system.fmu_units`; SI if it
  declares none), and refused if they are of different quantities; one without is
  kept. Later bindings of an element override earlier ones, an outer system's those of
  inner elements (SSP's rule); names matching no connector or FMU variable are ignored
  with a warning (SSP: ignored).
- ``DefaultExperiment``: start and stop time kept, annotations ignored. FMUs are found,
  and their model descriptions read only for the names and units of bindings; an
  ``.ssp``'s are unpacked into ``unpack_dir`` (default: :func:`unpack_cache`, a folder
  of the FMU cache named by the archive's sha256).
- **Limits** (:class:`~gpi_cosim.system.ssp_files.SspLimits`): resource paths stay in the
  folder or archive, members and documents are bounded in size, systems in depth.

Imports: errors, fmi.build (a built-in component, on use), system.fmu_units,
system.model, system.ssm, system.ssp_connections, system.ssp_files, system.ssp_xml,
system.ssv.
"""

from __future__ import annotations

import hashlib
import warnings
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

from gpi_cosim.errors import STRICT, ScenarioError, nonconformant
from gpi_cosim.system.fmu_units import DeclaredUnits, declared_units
from gpi_cosim.system.model import Component, System
from gpi_cosim.system.ssm import MAPPING_TYPE, ParameterMapping, read_mapping
from gpi_cosim.system.ssp_connections import Node, Wiring
from gpi_cosim.system.ssp_files import CHUNK, Files, SspLimits
from gpi_cosim.system.ssp_xml import (
    FMU_TYPE,
    IMPLEMENTATION,
    NS,
    Doc,
    SchemaWarning,
    UnitScale,
    attribute,
    attribute_float,
    convert,
    document_version,
    find_all,
    inline_versions,
    local_name,
    parse,
    transformed,
    unit_definitions,
    unit_of,
    validate,
)
from gpi_cosim.system.ssv import Parameter, parameter_values

__all__ = ["SchemaWarning", "SspLimits", "read_system"]


def read_system(path: Path, strict: bool | None = None, *, unpack_dir: Path | None = None,
                limits: SspLimits | None = None) -> System:
    """Read an ``.ssp`` archive or an ``.ssd`` file (resources beside it) into a System.

    Parameters
    ----------
    path : Path
        The ``.ssp`` (a zip with ``SystemStructure.ssd`` at its root) or ``.ssd`` file.
    strict : bool, optional
        Raise on a schema violation instead of warning; :data:`gpi_cosim.errors.STRICT`
        (``--strict``) if None.
    unpack_dir : Path, optional
        Where an ``.ssp``'s FMUs are unpacked; :func:`unpack_cache` if None.
    limits : SspLimits, optional
        Sizes [bytes] and depth allowed; the defaults (1 GiB unpacked, 64 MiB per
        document, 32 systems deep) if None.

    Returns
    -------
    System
        Flattened: component FMUs, connections between component variables, connectors.

    Raises
    ------
    ScenarioError
        One line naming the file (and line) and the fix: not XML, not an SSD, an unknown
        version, a missing resource or one outside the folder or archive, a file beyond
        a limit, an unknown element or connector, a unit mismatch (of a connection or a
        binding), two drivers of one input; a schema violation if ``strict``.
    """
    strict = STRICT.get() if strict is None else strict
    with Files(Path(path), limits) as files:
        folder = unpack_dir
        if folder is None and files.zip is not None:
            folder = unpack_cache(Path(path))
        doc = parse(files.read(files.ssd, "the SSD"), files.label(files.ssd))
        inline_versions(doc, strict)
        version = document_version(doc, "ssd:SystemStructureDescription", "Description",
                                   strict)
        validate(doc, doc.root, "Description", version, strict)
        return _Reader(files, doc, strict, folder).read()


def unpack_cache(archive: Path) -> Path:
    """The folder an ``.ssp``'s FMUs are unpacked into when no ``unpack_dir`` is given.

    ``$GPI_COSIM_CACHE/ssp/<sha256 of the archive>``: named by content, so reading one
    archive again (every run of a sweep, every key a tune checks) unpacks nothing, and an
    edited archive never meets a stale FMU. Members are renamed into place whole
    (:meth:`Files.unpack`), so processes may share the folder.
    """
    from gpi_cosim.fmi.build import cache_root

    digest = hashlib.sha256()
    with open(archive, "rb") as stream:
        while chunk := stream.read(CHUNK):
            digest.update(chunk)
    return cache_root() / "ssp" / digest.hexdigest()[:16]


#: A component ``source`` of this scheme names a built-in plant (``gpi-cosim:DCMotorElectrics``),
#: built on first use: our own scenarios ship an SSD without FMU binaries.
BUILT_IN = "gpi-cosim:"


def _built_in(name: str, where: str) -> str:
    from gpi_cosim.fmi.build import plant_names

    if name not in plant_names():
        raise ScenarioError(f"{where}: source {BUILT_IN}{name}: no such built-in plant; one of "
                            f"{', '.join(plant_names())}")
    return name


#: The MIME type of an SSP parameter set, the only one defined.
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
_FIX = "give the value in a unit of the parameter's quantity"


class _Reader:
    """Walks an SSD's systems, then flattens connections, connectors and bindings."""

    def __init__(self, files: Files, doc: Doc, strict: bool, folder: Path | None):
        self.files, self.doc, self.strict, self.folder = files, doc, strict, folder
        self.declared: dict[str, DeclaredUnits] = {}
        self.unreadable: set[str] = set()  # components whose FMU description cannot be read
        self.units = unit_definitions(doc, find_all(doc.root, "ssd:Units"))
        self.wiring = Wiring(doc, self.units, strict, self)
        self.components: dict[str, tuple[str | None, str, str | None]] = {}
        self.bindings: list[tuple[int, str, bool, ET.Element]] = []  # level, owner, ...

    def read(self) -> System:
        top = self.doc.root.find("ssd:System", NS)
        if top is None:
            raise ScenarioError(f"{self.doc.where(self.doc.root)}: the SSD has no <ssd:System>; "
                                "add the top-level system")
        self._system(top, "", 0)
        self.wiring.check_unconnected()
        connections, connectors, scales = self.wiring.flatten()
        linear = frozenset(c for c in connectors
                           if transformed(self.wiring.incoming, self.wiring.outgoing, c))
        parameters = self._parameters()
        archive = self.files.zip is not None
        components = tuple(Component(path, self._fmu(rel) if rel else None, model, impl,
                                     parameters.get(path, {}),
                                     f"{self.files.path}/{rel}" if rel and archive else None)
                           for path, (rel, impl, model) in self.components.items())
        experiment = self.doc.root.find("ssd:DefaultExperiment", NS)
        times = [attribute_float(self.doc, experiment, k, None) if experiment is not None else None
                 for k in ("startTime", "stopTime")]
        return System(attribute(self.doc, top, "name"), components, tuple(connections),
                      connectors, scales, str(self.files.path), times[0], times[1],
                      transformed_connectors=linear)

    def _fmu(self, rel: str) -> Path:
        """The FMU file of the resource ``rel``: beside the SSD, or unpacked."""
        if self.files.zip is None:
            return self.files.path.parent / rel
        return self.files.unpack(rel, self.folder)

    def _system(self, elem: ET.Element, prefix: str, level: int) -> dict[str, Node]:
        """Read the system ``elem`` at ``prefix`` (``""`` or ``"SuT."``); its connectors."""
        if level >= (limit := self.files.limits.max_depth):
            raise ScenarioError(f"{self.doc.where(elem)}: system {prefix[:-1]!r} is nested "
                                f"more than {limit} systems deep; flatten the hierarchy")
        own = self.wiring.connectors(elem, prefix, component=False)
        children: dict[str, dict[str, Node]] = {}
        for child in find_all(elem, "ssd:Elements"):
            name, kind = attribute(self.doc, child, "name"), local_name(child)
            if name in children:
                raise ScenarioError(f"{self.doc.where(child)}: a second element {name!r} in "
                                    f"one system; rename one")
            if kind == "Component":  # its FMU first: an "inout" connector is read by it
                self._component(child, prefix + name, level + 1)
                children[name] = self.wiring.connectors(child, f"{prefix}{name}.",
                                                        component=True)
            elif kind == "System":
                children[name] = self._system(child, f"{prefix}{name}.", level + 1)
        self.bindings += [(level, prefix, False, b)
                          for b in find_all(elem, "ssd:ParameterBindings")]
        label = f"system {prefix[:-1]!r}" if prefix else f"top system {elem.get('name')!r}"
        for connection in find_all(elem, "ssd:Connections"):
            self.wiring.connection(connection, own, children, label)
        return own

    def _component(self, elem: ET.Element, path: str, level: int) -> None:
        where, kind = self.doc.where(elem), elem.get("type", FMU_TYPE)
        if kind != FMU_TYPE:
            raise ScenarioError(f"{where}: component {path!r} is of type {kind!r}; gpi-cosim "
                                f"takes FMUs ({FMU_TYPE}) only: inline the nested system")
        implementation = elem.get("implementation", "any")
        if implementation not in IMPLEMENTATION:
            raise ScenarioError(f"{where}: component {path!r} has implementation "
                                f"{implementation!r}; use one of {', '.join(IMPLEMENTATION)}")
        source = self._forward(attribute(self.doc, elem, "source"), where)
        if source.startswith(BUILT_IN):
            self.components[path] = (None, IMPLEMENTATION[implementation],
                                     _built_in(source[len(BUILT_IN):], where))
        else:
            rel = self.files.resolve(source, where)
            self.files.check(rel, f"the FMU of component {path!r}", where)
            self.components[path] = (rel, IMPLEMENTATION[implementation], None)
        self.bindings += [(level, path, True, b) for b in find_all(elem, "ssd:ParameterBindings")]

    def _forward(self, source: str, where: str) -> str:
        """``source`` with a Windows path's backslashes as '/' (the intent is clear: a
        one-line warning, an error with ``--strict``); the path rules apply after."""
        if "\\" not in source or "\x00" in source:
            return source
        forward = source.replace("\\", "/")
        nonconformant(f"{where}: source '{source}' writes its path with backslashes, but "
                      "SSP's are URIs, with '/'", ScenarioError,
                      read_anyway=f"read as '{forward}'", fix="write the path with forward "
                      "slashes", strict=self.strict, stacklevel=5)
        return forward

    def _declared(self, component: str) -> DeclaredUnits:
        """The variables and units a component's FMU declares (read once)."""
        if component not in self.declared:
            rel, _, model = self.components[component]
            self.declared[component] = declared_units(
                self._fmu(rel) if rel else None, model, self.files.limits.max_unpacked_size,
                f"{self.files.path}/{rel}" if rel and self.files.zip is not None else None)
        return self.declared[component]

    def declared_if_readable(self, component: str) -> DeclaredUnits | None:
        """:meth:`_declared`, or None for an FMU whose description cannot be read: the
        checks of connectors leave it to the opening of the plant to say why."""
        if component in self.unreadable:
            return None
        try:
            return self._declared(component)
        except ScenarioError:
            self.unreadable.add(component)
            return None

    def _parameters(self) -> dict[str, dict[str, float]]:
        """Each component's bound values: inner levels first, so outer ones win."""
        out: dict[str, dict[str, float]] = {}
        for _, owner, component, binding in sorted(self.bindings, key=lambda b: -b[0]):
            where = self.doc.where(binding)
            at = owner if component else None
            doc, pset = self._parameter_set(binding, where, at)
            mapping = self._mapping(binding, where, at)
            defined = {**self.units, **unit_definitions(doc, find_all(pset, "ssv:Units"))}
            prefix = binding.get("prefix", "")
            for parameter in parameter_values(doc, pset, self.strict):
                parameter = replace(parameter, name=prefix + parameter.name)
                for bound in mapping.apply(parameter) if mapping else [parameter]:
                    self._bind(out, owner, component, bound, defined)
        return out

    @staticmethod
    def _supported(elem: ET.Element, kind: str, what: str, where: str) -> None:
        """Refuse, in one line, a ``type`` other than SSP's own (none other is defined)."""
        if elem.get("type", kind) != kind:
            raise ScenarioError(f"{where}: {what} of type {elem.get('type')!r} is not "
                                f"supported; give an SSP {what} ({kind})")

    def _files(self, elem: ET.Element, component: str | None, where: str) -> Files:
        """Where ``elem``'s source is: beside the SSD, or (``sourceBase="component"``)
        inside the FMU of ``component`` (None: a system's binding)."""
        if elem.get("sourceBase", "SSD") != "component":
            return self.files
        rel = self.components[component][0] if component else None
        if rel is None:
            owner = f"the built-in plant of {component!r}" if component else "a system"
            raise ScenarioError(f"{where}: sourceBase=\"component\" names a file inside "
                                f"{owner}, which has none; name the file relative to the SSD")
        return Files.inside(self._fmu(rel), self.files.limits)

    def _document(self, elem: ET.Element, root: str, kind: str, what: str, where: str,
                  component: str | None) -> tuple[Doc, ET.Element]:
        """The document and root element ``root`` of ``elem``'s source (else inline),
        validated against the schema ``kind``."""
        if source := elem.get("source"):
            files = self._files(elem, component, where)
            try:
                rel = files.resolve(self._forward(source, where), where)
                doc = parse(files.read(rel, f"the {what}", where), files.label(rel))
            finally:
                if files is not self.files:  # an FMU's archive, opened for this document
                    files.close()
            top = doc.root
        else:
            doc, top = self.doc, elem.find(root, NS)
            if top is None:
                raise ScenarioError(f"{where}: the {what} has neither a source nor an inline "
                                    f"<{root}>; add one")
        version = document_version(Doc(top, doc.lines, doc.label), root, kind, self.strict)
        validate(doc, top, kind, version, self.strict)
        return doc, top

    def _parameter_set(self, binding: ET.Element, where: str, component: str | None
                       ) -> tuple[Doc, ET.Element]:
        """The document and ``ssv:ParameterSet`` of a binding (external or inline)."""
        self._supported(binding, PARAMETER_SET_TYPE, "parameter file", where)
        if not binding.get("source"):
            values = binding.find("ssd:ParameterValues", NS)
            binding = values if values is not None else binding
        return self._document(binding, "ssv:ParameterSet", "ParameterValues", "parameter file",
                              where, component)

    def _mapping(self, binding: ET.Element, where: str, component: str | None
                 ) -> ParameterMapping | None:
        """The binding's parameter mapping (an .ssm or inline), or None."""
        elem = binding.find("ssd:ParameterMapping", NS)
        if elem is None:
            return None
        where = self.doc.where(elem)
        self._supported(elem, MAPPING_TYPE, "parameter mapping", where)
        doc, root = self._document(elem, "ssm:ParameterMapping", "ParameterMapping",
                                   "parameter mapping", where, component)
        return read_mapping(doc, root, self.strict)

    def _bind(self, out: dict, owner: str, component: bool, parameter: Parameter,
              defined: dict[str, UnitScale]) -> None:
        """Bind ``parameter`` (its name relative to ``owner``), converted to its target's
        unit, then transformed, then through the connections to the variables."""
        name, where = parameter.name, parameter.where
        path = f"{owner}.{name}" if component else owner + name
        node = self.wiring.nodes.get(path)
        if component or self.owner(path):
            targets = [(path, 1.0, 0.0)]
        elif node is not None:  # a system connector: the variables it drives
            targets = self.wiring.driven(path)
        else:
            warnings.warn(f"{where}: parameter {path!r} names no component variable or "
                          "connector of the system; the binding is ignored", stacklevel=3)
            return
        at_node = parameter.unit and node is not None and node.unit
        if at_node:  # to the connector's unit
            scale = convert(parameter.unit, node.unit, defined, where, fix=_FIX)
        for target, f, o in targets:
            variable_of = owner if component else self.owner(target)
            variable = target[len(variable_of) + 1:]
            if not at_node:
                scale = self._to_variable(parameter, variable_of, variable, defined)
                if scale is None:
                    continue
            value = parameter.factor * (scale[0] * parameter.value + scale[1]) + \
                parameter.offset
            out.setdefault(variable_of, {})[variable] = f * value + o

    def _to_variable(self, parameter: Parameter, component: str, variable: str,
                     defined: dict[str, UnitScale]) -> tuple[float, float] | None:
        """``(factor, offset)`` from the parameter's unit to the one the FMU declares for
        ``variable`` (SI if none; no change for a value without a unit); None, with a
        warning, if the FMU has no such variable (SSP: the binding is ignored)."""
        declared = self._declared(component)
        if variable not in declared.units:
            warnings.warn(f"{parameter.where}: parameter {parameter.name!r}: {declared.source} "
                          f"has no variable {variable!r}; the binding is ignored", stacklevel=4)
            return None
        unit = declared.units[variable]
        if not parameter.unit:
            return 1.0, 0.0
        if unit is None:
            return unit_of(parameter.unit, defined, parameter.where)[1:]
        return convert(parameter.unit, unit, defined, f"{parameter.where}: parameter "
                       f"{parameter.name!r} of {component}.{variable} ({declared.source})",
                       declared.definitions, _FIX)

    def owner(self, path: str) -> str | None:
        """The component whose variable ``path`` is (the longest prefix), or None."""
        owners = [c for c in self.components if path.startswith(c + ".")]
        return max(owners, key=len) if owners else None

    def shown(self, component: str) -> str:
        """How messages name the FMU of ``component``: its resource, or its built-in plant."""
        rel, _, model = self.components[component]
        return rel or f"built-in {model}"
