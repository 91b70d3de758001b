"""What ``gpi-cosim inspect`` prints of a system: its elements, wiring and free inputs.

:func:`describe_system` gives, as text, the element tree (each component's FMU, FMI
version and interfaces, and the implementation the system asks for), the system's
connectors, the connections with their conversions, the parameter bindings, and which
component inputs are free (a scenario's ``plant.input`` or ``plant.disturbance`` may
drive them) and which a connection already drives.

Imports: fmi.description (``read_description``), fmi.versions, system.master (``component_fmu``),
system.model.
"""

from __future__ import annotations

from gpi_cosim.fmi.description import read_description
from gpi_cosim.fmi.versions import fmi_version as version_of
from gpi_cosim.system.master import component_fmu
from gpi_cosim.system.model import System


def _interfaces(description) -> str:
    offered = [name for name, part in (("CS", description.coSimulation),
                                       ("ME", description.modelExchange)) if part is not None]
    return ", ".join(offered) or "none"


def describe_system(system: System, fmi_version: int = 2) -> str:
    """The system as ``gpi-cosim inspect`` prints it (one section per part)."""
    lines = [f"system {system.name}  ({system.source})"]
    if system.start_time is not None or system.stop_time is not None:
        lines.append(f"  experiment  start {system.start_time} s, stop {system.stop_time} s")
    lines.append("  components:")
    inputs = {}
    for component in system.components:
        fmu = component_fmu(component, fmi_version)
        description = read_description(fmu)
        lines.append(f"    {component.path}  {fmu.name}  FMI {version_of(description, fmu).name}, "
                     f"offers {_interfaces(description)}, implementation "
                     f"{component.implementation}")
        for name, value in sorted(component.parameters.items()):
            lines.append(f"      binding {name} = {value:g}")
        inputs.update({f"{component.path}.{v.name}": v for v in description.modelVariables
                       if v.causality == "input"})
    if system.connectors:
        lines.append("  connectors:")
        lines += [f"    {name} -> {target}" for name, target in sorted(system.connectors.items())]
    lines.append("  connections:")
    driven = {}
    for c in system.connections:
        scale = "" if (c.factor, c.offset) == (1.0, 0.0) else \
            f"  (× {c.factor:g} + {c.offset:g})"
        lines.append(f"    {c.source} -> {c.target}{scale}")
        driven[c.target] = c.source
    if not system.connections:
        lines.append("    none")
    lines.append("  inputs:")
    for name in sorted(inputs):
        state = f"driven by {driven[name]}" if name in driven else "free"
        lines.append(f"    {name}  [{inputs[name].unit or '-'}]  {state}")
    return "\n".join(lines)
