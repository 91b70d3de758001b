"""A system of FMUs as a program for the loop in C (``fmus/native/system.c``).

:func:`system_program` writes the calls the Python master (:mod:`gpi_cosim.system.master`)
makes for the loop's reads, its writes and a communication step, in the same order, as
rows ``(op, part, count, refs, slot)``: get a component's variables into a buffer, set
them from it, convert a connection's value (``target = factor · source + offset``), step
a Co-Simulation component, or step the Model Exchange components (one, or the coupled
group) as one ODE, whose connections among them (the ``group`` program) the C applies at
every right-hand side. The C then calls each component's own functions.

Imports: nothing of the project; it reads a SystemPlant's layout (its feeds, groups and
step order, each component's handles) through the plant it is given.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: The operations of a :class:`SystemProgram`'s rows (``fmus/native/system.c``).
OP_GET, OP_SET, OP_CONVERT, OP_STEP, OP_STEP_ME = 1, 2, 3, 4, 5


@dataclass
class SystemProgram:
    """A system's calls for the loop in C (:func:`system_program`).

    Attributes
    ----------
    parts : list of gpi_cosim.fmi.adapters.NativeHandles
        Each component's, in the system's order (the rows' ``part``).
    programs : dict of str to list of list of int
        ``read``, ``write``, ``step`` and ``group`` (the connections among the Model
        Exchange components): rows ``(op, part, count, refs, slot)`` each.
    groups : list of list of int
        The parts integrated together by each ``OP_STEP_ME`` (its ``count``): none, or
        every Model Exchange component, as the master couples them.
    tolerance : float
        CVODE's relative tolerance for them (the system's).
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
    programs: dict = field(default_factory=dict)
    groups: list = field(default_factory=list)
    tolerance: float = 0.0
    refs: list = field(default_factory=list)
    factors: list = field(default_factory=list)
    buffer_size: int = 0
    read_slots: list = field(default_factory=list)
    write_slots: list = field(default_factory=list)

    def slots(self, count: int) -> int:
        """``count`` new slots of the buffer; the first."""
        first, self.buffer_size = self.buffer_size, self.buffer_size + count
        return first

    def access(self, rows: list, op: int, part: int, references: list[int],
               slot: int | None = None) -> int:
        """Append to ``rows`` a GET or SET of ``references`` of ``part`` at ``slot`` (new
        slots if None); the first slot."""
        slot = self.slots(len(references)) if slot is None else slot
        rows.append([op, part, len(references), len(self.refs), slot])
        self.refs += references
        return slot


def system_program(plant, read_names, write_names) -> SystemProgram:
    """The calls of a :class:`~gpi_cosim.system.master.SystemPlant`'s ``reader``,
    ``writer`` and ``stepper`` for the loop in C: the same calls in the same order, each
    component's through its own functions. ``write_names`` are the loop's inputs,
    registered as ``writer`` registers them."""
    plant.writer(write_names)  # the loop drives them: their connections are replaced
    part = {path: index for index, path in enumerate(plant.plants)}
    program = SystemProgram([component.native_handles() for component in plant.plants.values()],
                            tolerance=plant._tolerance)
    for kind, op, names in (("read", OP_GET, read_names), ("write", OP_SET, write_names)):
        rows, slots = [], [0] * len(names)
        for path, group in plant._grouped(list(names), "plant").items():
            first = program.access(rows, op, part[path], [r for _, r in group])
            for i, (position, _) in enumerate(group):
                slots[position] = first + i
        program.programs[kind] = rows
        setattr(program, f"{kind}_slots", slots)
    me = [path for path in plant.order if plant.plants[path].interface == "me"]
    program.groups = [[part[path] for path in me]] if me else []
    inner = plant._fed(plant._loop_inputs, within=True) if plant.coupled else {}
    program.programs["group"] = [row for path in plant.order if path in inner
                                 for row in _feed_rows(plant, program, part, path, inner[path])]
    fed = plant._fed(plant._loop_inputs, within=False if plant.coupled else None)
    feeds = {path: _feed_rows(plant, program, part, path, fed[path])
             for path in plant.order if path in fed}
    steps = []  # (the feeds before it, the step), as the master's stepper
    for path in plant.order:
        if path not in me:
            steps.append((feeds.get(path, []), [OP_STEP, part[path], 0, 0, 0]))
        elif path == me[0]:  # the ME components as one, fed first
            steps.append(([row for p in me for row in feeds.get(p, [])],
                          [OP_STEP_ME, part[path], 0, 0, 0]))
    jacobi, rows = plant.coupling == "jacobi", []
    if jacobi:  # every input set from the outputs at t, then every component stepped
        rows += [row for feed, _ in steps for row in feed]
    for feed, step in steps:
        if not jacobi:  # each component fed from what the ones before it reached
            rows += feed
        rows.append(step)
    program.programs["step"] = rows
    return program


def _feed_rows(plant, program: SystemProgram, part: dict, path: str, connections) -> list:
    """The rows of one feed (the system's ``_feed``): each source's outputs got, each
    connection converted, the target's inputs set."""
    sources, plan, targets = plant._feed_layout(connections)
    rows: list = []
    first = {p: program.access(rows, OP_GET, part[p], refs) for p, refs in sources.items()}
    slot = program.slots(len(targets))
    for j, (source_path, i, factor, offset) in enumerate(plan):
        rows.append([OP_CONVERT, part[path], first[source_path] + i,
                     len(program.factors) // 2, slot + j])
        program.factors += [factor, offset]
    program.access(rows, OP_SET, part[path], targets, slot)
    return rows
