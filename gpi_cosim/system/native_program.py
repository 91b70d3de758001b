"""A system of Co-Simulation FMUs as a program for the loop in C (``fmus/native/system.c``).

:func:`system_program` writes the calls the Python master (:mod:`gpi_cosim.system.master`)
makes for the loop's reads, its writes and a communication step, in the same order, as
rows ``(op, part, count, refs, slot)``: get a component's variables into a buffer, set
them from it, convert a connection's value (``target = factor · source + offset``), step
a component. The C then calls each component's own functions.

Imports: fmi.adapters (the handles); it reads a SystemPlant's layout (its feeds, groups
and step order) through the plant it is given.
"""

from __future__ import annotations

from dataclasses import dataclass

from gpi_cosim.fmi.adapters import NativeHandles

#: The operations of a :class:`SystemProgram`'s rows (``fmus/native/system.c``).
OP_GET, OP_SET, OP_CONVERT, OP_STEP = 1, 2, 3, 4


@dataclass
class SystemProgram:
    """A system's calls for the loop in C (:func:`system_program`).

    Attributes
    ----------
    parts : list of NativeHandles
        Each component's, in the system's order (the rows' ``part``).
    rows : list of list of int
        The program being written: ``(op, part, count, refs, slot)`` each.
    programs : dict of str to list of list of int
        ``read``, ``write`` and ``step``, each its rows.
    refs : list of int
        The value references the rows index.
    factors : list of float
        ``factor, offset`` of each conversion.
    buffer_size : int
        The values moved, in slots.
    read_slots, write_slots : list of int
        Where the loop's read values and written values are in the buffer.
    """

    parts: list
    rows: list = None
    programs: dict = None
    refs: list = None
    factors: list = None
    buffer_size: int = 0
    read_slots: list = None
    write_slots: list = None

    def __post_init__(self):
        self.rows, self.programs, self.refs, self.factors = [], {}, [], []

    def slots(self, count: int) -> int:
        """``count`` new slots of the buffer; the first."""
        first, self.buffer_size = self.buffer_size, self.buffer_size + count
        return first

    def end(self, name: str, slots: list[int] | None = None) -> None:
        """The rows written so far are the program ``name``."""
        self.programs[name], self.rows = self.rows, []
        if slots is not None:
            setattr(self, f"{name}_slots", slots)


def system_handles(plant) -> NativeHandles:
    """The system as the loop in C sees it before a run: handles of interface
    ``"system"`` (its program comes per run from :func:`system_program`), refused if a
    component is Model Exchange."""
    me = [path for path, component in plant.plants.items() if component.interface != "cs"]
    refused = (f"the system's component {me[0]!r} is model exchange (a system runs in C "
               "with co-simulation components only)") if me else None
    return NativeHandles(2, "system", 0, {}, refused=refused)


def system_program(plant, read_names, write_names) -> SystemProgram:
    """The calls of a :class:`~gpi_cosim.system.master.SystemPlant`'s ``reader``,
    ``writer`` and ``stepper`` for the loop in C: the same calls in the same order, each
    component's through its own functions. ``write_names`` are the loop's inputs,
    registered as ``writer`` registers them."""
    plant.writer(write_names)  # the loop drives them: their connections are replaced
    paths = list(plant.plants)
    program = SystemProgram([plant.plants[p].native_handles() for p in paths])

    def access(op: int, path: str, references: list[int]) -> int:
        """A GET or SET row of ``references``; their first slot."""
        slot = program.slots(len(references))
        program.rows.append([op, paths.index(path), len(references),
                             len(program.refs), slot])
        program.refs += references
        return slot

    for kind, names in (("read", read_names), ("write", write_names)):
        slots = [0] * len(names)
        for path, group in plant._grouped(list(names), "plant").items():
            first = access(OP_GET if kind == "read" else OP_SET, path,
                           [r for _, r in group])
            for i, (position, _) in enumerate(group):
                slots[position] = first + i
        program.end(kind, slots)
    fed = plant._fed(plant._loop_inputs)
    feeds = {path: _feed_rows(plant, program, access, paths, path, fed[path])
             for path in plant.order if path in fed}
    if plant.coupling == "jacobi":
        program.rows += [row for path in plant.order for row in feeds.get(path, [])]
    for path in plant.order:
        if plant.coupling != "jacobi":
            program.rows += feeds.get(path, [])
        program.rows.append([OP_STEP, paths.index(path), 0, 0, 0])
    program.end("step")
    return program


def _feed_rows(plant, program, access, paths, path: str, connections) -> list[list]:
    """The rows of one feed (the system's ``_feed``): each source's outputs got, each
    connection converted, the target's inputs set."""
    sources, plan, targets = plant._feed_layout(connections)
    rows, program.rows = program.rows, []
    first = {p: access(OP_GET, p, refs) for p, refs in sources.items()}
    slot = program.slots(len(targets))
    for j, (source_path, i, factor, offset) in enumerate(plan):
        program.rows.append([OP_CONVERT, paths.index(path), first[source_path] + i,
                             len(program.factors) // 2, slot + j])
        program.factors += [factor, offset]
    program.rows.append([OP_SET, paths.index(path), len(targets), len(program.refs),
                         slot])
    program.refs += targets
    feed, program.rows = program.rows, rows
    return feed
