"""The loop in C as a library: the mirrors of its C structures, its generated source,
its build on first use and its loading.

The generated source holds the controller's law (the traced phases printed by
:func:`gpi_cosim.control.law_c.law_functions`, every run-time input and every numeric
constant read from an argument array, so that one library serves every design and every
sample period of a sweep; the nominal model's ``c_terms()``) and includes the fixed
``fmus/native/closed_loop.c`` (which includes ``me_stepper.c`` and ``system.c``). It is
compiled with the FMUs' flags (``-O3 -ffp-contract=off``: C then rounds as Python does)
into the cache, ``$GPI_COSIM_CACHE/native/<sha256>.so``, keyed by its source, the fixed C
and the SUNDIALS libraries it links: those fmpy ships, which fmpy loads first
(:func:`sundials_folder`); the :data:`KEPT` most recently used are kept.
:mod:`gpi_cosim.sim.native` runs it.

Imports: cache_keys, errors, models, control (base, law_c), fmi.build.cache, and fmpy (its
SUNDIALS libraries).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import subprocess
import tempfile
import weakref
from pathlib import Path

from gpi_cosim.cache_keys import exact_key
from gpi_cosim.errors import BuildError, one_line

#: The compiler's flags: the FMUs' (optimized, no fused multiply-adds), a shared library.
FLAGS = ("-O3", "-ffp-contract=off", "-std=c99", "-shared", "-fPIC")
#: The fixed loop, in ``fmus/native/``.
LOOP_SOURCE = "closed_loop.c"
#: What the compiler's absence costs, and its fix.
NO_COMPILER = "no C compiler (cc, gcc or clang) on the PATH"
#: The fix of a loop that C cannot run, unless its reason has its own.
ENGINE_FIX = "set simulation.engine = \"auto\" (C where it can, Python elsewhere) or \"python\""


class Loop(ctypes.Structure):
    """``Loop`` of ``closed_loop.c``, field by field."""

    _array = ctypes.c_void_p  # every array by its address (numpy's .ctypes.data)
    _fields_ = [
        ("fmi_version", ctypes.c_int64),
        ("instance", ctypes.c_void_p), ("get_real", ctypes.c_void_p),
        ("set_real", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
        ("read_refs", _array), ("n_read", ctypes.c_int64),
        ("write_refs", _array), ("n_write", ctypes.c_int64),
        ("failure", ctypes.c_int64),
        ("times", _array), ("rows", ctypes.c_int64), ("substeps", ctypes.c_int64),
        ("step", ctypes.c_double),
        ("reference", _array),
        ("y_scale", ctypes.c_double), ("y_offset", ctypes.c_double),
        ("u_gain", ctypes.c_double), ("u_shift", ctypes.c_double),
        ("limit", ctypes.c_double),
        ("derivative_index", _array),
        ("derivative_scale", _array), ("derivative_offset", _array),
        ("n_derivatives", ctypes.c_int64),
        ("has_measure", ctypes.c_int64), ("noise", _array),
        ("resolution", ctypes.c_double),
        ("extra_inputs", _array),
        ("arguments", _array),
        ("memory", _array), ("next", _array), ("outputs", _array),
        ("steps", ctypes.c_int64), ("saturated_steps", ctypes.c_int64),
        ("u", ctypes.c_double), ("velocity", ctypes.c_double),
        ("y_measured", ctypes.c_double),
        ("read_values", _array), ("write_values", _array),
        ("recorded", _array), ("control", _array), ("estimate", _array),
        ("measured", _array),
        ("row", ctypes.c_int64), ("failed", ctypes.c_int64), ("status", ctypes.c_int64),
        ("me", ctypes.c_void_p), ("written", _array),
    ]


class MeMember(ctypes.Structure):
    """``MeMember`` of ``me_stepper.c``: one Model Exchange FMU of a :class:`MeStepper`."""

    _fields_ = [
        ("fmi_version", ctypes.c_int64), ("instance", ctypes.c_void_p),
        *((role, ctypes.c_void_p) for role in (
            "set_time", "set_states", "get_derivatives", "get_states", "get_nominals",
            "completed_step", "enter_event_mode", "update_discrete", "enter_continuous",
            "get_event_indicators")),
        ("states", ctypes.c_int64),
    ]


class MeStepper(ctypes.Structure):
    """``MeStepper`` of ``me_stepper.c``, field by field."""

    _fields_ = [
        ("members", ctypes.c_void_p), ("n_members", ctypes.c_int64),
        ("states", ctypes.c_int64), ("rtol", ctypes.c_double), ("max_steps", ctypes.c_int64),
        ("failure", ctypes.c_int64), ("feed", ctypes.c_void_p), ("feed_data", ctypes.c_void_p),
        ("indicators", ctypes.c_int64), ("next_event", ctypes.c_double),
        ("dirty", ctypes.c_int64), ("failed", ctypes.c_int64), ("status", ctypes.c_int64),
        ("member", ctypes.c_int64), ("time", ctypes.c_double), ("rhs_calls", ctypes.c_int64),
        ("stiff", ctypes.c_int64),
        *((name, ctypes.c_void_p) for name in (
            "memory", "adams", "bdf", "context", "x", "x0", "abstol", "matrix", "solver",
            "fixed_point")),
        ("fmu_failed", ctypes.c_int64),
    ]


class Part(ctypes.Structure):
    """``Part`` of ``system.c``: one component of a system."""

    _fields_ = [("fmi_version", ctypes.c_int64), ("instance", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
                ("do_step", ctypes.c_void_p), ("stepper", ctypes.c_int64)]


class System(ctypes.Structure):
    """``System`` of ``system.c``, field by field."""

    _fields_ = [("parts", ctypes.c_void_p), ("read", ctypes.c_void_p),
                ("write", ctypes.c_void_p), ("step", ctypes.c_void_p),
                ("group", ctypes.c_void_p), ("steppers", ctypes.c_void_p),
                ("refs", ctypes.c_void_p), ("factors", ctypes.c_void_p),
                ("buffer", ctypes.c_void_p), ("written", ctypes.c_void_p),
                ("read_slots", ctypes.c_void_p),
                ("write_slots", ctypes.c_void_p), ("failure", ctypes.c_int64),
                ("failed_part", ctypes.c_int64), ("failed_stepper", ctypes.c_int64),
                ("terminated", ctypes.c_int64)]


#: The roles of a Model Exchange FMU's functions in :class:`MeMember`.
ME_ROLES = tuple(name for name, _ in MeMember._fields_[2:12])


def law_source(controller) -> str:
    """The generated C of the controller's loop: its law and the fixed loop it includes.

    Every run-time input of the law is read from ``v``: the gains ``g[i]`` at ``v[i]``,
    then the input limits, ``b``, the constant vector ``L``
    (:meth:`~gpi_cosim.control.base.Controller._arguments`' order), then the numbers of
    a built-in nominal model's terms (its parameters) and the law's numeric constants
    (:func:`law_literals`), so that the text depends on the operations only: the
    designs, the sample periods and the nominal parameters of a sweep share it.
    Rendered once per traced law, model terms and argument sizes.
    """
    return _rendered(controller)[0]


def law_literals(controller) -> tuple[float, ...]:
    """The numbers of a built-in nominal model's terms, then the numeric constants of
    the controller's traced law (h/2, h², …, 0.5), in the order :func:`law_source` reads
    them from ``v``, after the run-time inputs."""
    return _rendered(controller)[1]


def _rendered(controller) -> tuple[str, tuple[float, ...]]:
    g, _, _, _, constants, _ = controller._arguments()
    program = controller.law_program
    key = (model_terms(controller.model), len(g), len(constants))
    rendered = _SOURCES.setdefault(program, {})
    if key not in rendered:
        source, literals = _render(controller, *key)
        if len(rendered) >= _RENDERED_KEPT:  # a Monte Carlo over a model's parameters
            rendered.pop(next(iter(rendered)))
        if len(_TEXTS) >= _RENDERED_KEPT:
            _TEXTS.clear()
        rendered[key] = _TEXTS.setdefault(source, source), literals  # one text, shared
    return rendered[key]


def model_terms(model) -> str:
    """The model's ``c_terms()``, once per model (a frozen dataclass, so hashable), keyed
    by :func:`~gpi_cosim.cache_keys.exact_key`: a parameter of -0.0 prints its own C,
    not that of an equal model with 0.0."""
    try:
        key = exact_key(model)
        return _TERMS[key]
    except KeyError:
        terms = _TERMS[key] = model.c_terms()
        if len(_TERMS) > 256:
            _TERMS.pop(next(iter(_TERMS)))
        return terms
    except TypeError:  # a user's model that cannot be hashed
        return model.c_terms()


#: Each model's ``c_terms()`` by its :func:`~gpi_cosim.cache_keys.exact_key`.
_TERMS: dict = {}
#: The rendered sources and their literals by traced law
#: (:class:`~gpi_cosim.control.law.LawProgram`), then by model terms and argument sizes
#: (the latest :data:`_RENDERED_KEPT` of each law); each distinct text once in _TEXTS.
_SOURCES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_TEXTS: dict[str, str] = {}
_RENDERED_KEPT = 64


def _render(controller, c_terms: str, count: int, constant_count: int
            ) -> tuple[str, tuple[float, ...]]:
    """:func:`law_source` and :func:`law_literals`, rendered."""
    from gpi_cosim.control.base import _slot_index
    from gpi_cosim.control.law_c import TERMS_ARGUMENTS, law_functions
    from gpi_cosim.models import MODELS

    spelling = {f"g[{i}]": f"v[{i}]" for i in range(count)}
    spelling |= {"low": f"v[{count}]", "high": f"v[{count + 1}]", "b": f"v[{count + 2}]"}
    spelling |= {f"L[{i}]": f"v[{count + 3 + i}]" for i in range(constant_count)}
    literals: list[float] = []

    def number(value: float, array: str = "v") -> str:  # each printed constant its own
        literals.append(value)  # slot: no value (a period equal to another) merges two
        return f"{array}[{count + 3 + constant_count + len(literals) - 1}]"

    model = controller.model
    if type(model) in MODELS.values():  # ours: its parameters read from v too
        c_terms = model.c_terms(number=lambda value: number(value, TERMS_ARGUMENTS))
    program = controller.law_program
    phases = len(program.phases)
    dispatch = "".join(f"    {'else ' if k else ''}if (phase == {k}) "
                       f"phase_{k}(m, y, d, r, v, next, out);\n" for k in range(phases))
    order = getattr(controller, "order", 1)
    functions = law_functions(controller, c_terms, spelling, number=number)
    return ("/* Generated by gpi-cosim (gpi_cosim/sim/native_library.py). Do not edit. */\n"
            "#include <math.h>\n#include <stdint.h>\n#include <string.h>\n\n"
            f"#define LAW_PHASES {phases}\n"
            f"#define LAW_REFERENCE {controller.reference_order + 1}\n"
            f"#define LAW_DERIVATIVES {max(order - 1, 1)}\n"
            f"#define LAW_SATURATED {_slot_index(controller.memory_layout(), 'saturated')}\n\n"
            + functions +
            "\nstatic void law(int64_t phase, const double *m, double y, const double *d, "
            "const double *r, const double *v, double *next, double *out)\n{\n"
            f"{dispatch}}}\n\n#include \"{LOOP_SOURCE}\"\n"), tuple(literals)


def compiled_loop(controller) -> ctypes.CDLL:
    """The compiled loop of the controller's law, built on first use (see the module)."""
    source = law_source(controller)
    library = LOADED.get(source)
    if library is None:
        library = LOADED[source] = _load(source)
    return library


#: The loaded libraries by generated source.
LOADED: dict[str, ctypes.CDLL] = {}
#: ``fmus/native/``'s file of the metrics in C, which every loop library includes.
METRICS_SOURCE = "trace_metrics.c"


def metrics_library() -> ctypes.CDLL | None:
    """``trace_metrics.c`` alone, built on first use into the cache (for the runs whose
    loop is Python's, :mod:`gpi_cosim.sim.native_metrics`); None, once per process,
    where it cannot be built or loaded (no compiler): NumPy then computes the metrics."""
    if not _METRICS:
        _METRICS.append(_metrics_loaded())
    return _METRICS[0]


def _metrics_loaded() -> ctypes.CDLL | None:
    """The library, or None: whatever stops it (no cache, no compiler, a cache evicting
    it meanwhile twice) leaves the run to NumPy, which needs none of it."""
    from gpi_cosim.fmi.build import cache

    source = f'#include "{METRICS_SOURCE}"\n'
    try:
        folder = cache.source_root() / "native"
        key = hashlib.sha256(source.encode() + (folder / METRICS_SOURCE).read_bytes())
        key.update(f"\0{' '.join(FLAGS)}".encode())
        target = library_folder() / f"metrics-{key.hexdigest()[:24]}.so"
        for _ in range(2):  # another process may evict it between its check and its load
            _built(target, source, folder, None)
            with contextlib.suppress(OSError):
                return ctypes.CDLL(str(target))
    except (BuildError, OSError):
        pass
    return None


#: The metrics library, once :func:`metrics_library` has tried it (None: NumPy's).
_METRICS: list = []


#: The compiled loops the cache keeps, the most recently used (about 30 kB each).
KEPT = 128


def _evict(folder: Path, kept: int) -> None:
    """Delete all but the ``kept`` most recently used libraries of ``folder`` (a process
    that has one loaded keeps its copy)."""
    libraries = []
    for path in folder.glob("*.so"):
        with contextlib.suppress(OSError):
            libraries.append((path.stat().st_mtime, path))
    for _, path in sorted(libraries, reverse=True)[kept:]:
        for stale in (path, path.with_suffix(".lock")):
            with contextlib.suppress(OSError):
                stale.unlink()


def library_folder() -> Path:
    """Where the compiled loops are kept: the cache's ``native/`` folder."""
    from gpi_cosim.fmi.build.cache import cache_root

    return cache_root() / "native"


def _built(target: Path, source: str, folder: Path, sundials) -> None:
    """Compile ``source`` into ``target`` unless it is there (then mark it used now)."""
    from gpi_cosim.fmi.build import cache

    if target.is_file():
        with contextlib.suppress(OSError):
            os.utime(target)  # used now: the last to be evicted
        return
    compiler = cache.c_compiler()
    if compiler is None:
        raise BuildError(f"cannot build the native loop: {NO_COMPILER}",
                         fix=f"install gcc, or {ENGINE_FIX}")
    cache.writable(target.parent)
    with cache._lock(target.with_suffix(".lock")):
        if not target.is_file():
            _compile(compiler, source, folder, sundials, target)
    _evict(target.parent, KEPT)


def _load(source: str) -> ctypes.CDLL:
    from gpi_cosim.fmi.build import cache

    folder = cache.source_root() / "native"
    sundials = sundials_folder()
    key = hashlib.sha256(source.encode())
    for path in sorted(folder.glob("*.c")):
        key.update(b"\0" + path.read_bytes())
    key.update(f"\0{' '.join(FLAGS)}\0{sundials}".encode())
    target = library_folder() / f"{key.hexdigest()[:24]}.so"
    _built(target, source, folder, sundials)
    try:
        library = ctypes.CDLL(str(target))
    except OSError:
        if target.is_file():
            raise
        _built(target, source, folder, sundials)  # another process evicted it meanwhile
        library = ctypes.CDLL(str(target))
    mirrors = (Loop, MeStepper, System, Part, MeMember)
    sizes = (ctypes.c_int64 * len(mirrors))()
    library.layout_sizes(sizes)
    if tuple(sizes) != tuple(map(ctypes.sizeof, mirrors)):  # a stale build
        raise BuildError(f"the native loop {target} does not match this gpi-cosim "
                         f"(structures of {tuple(sizes)} bytes)",
                         fix=f"delete {target.parent} and run again")
    for function in ("me_open", "me_step"):
        getattr(library, function).restype = ctypes.c_int64
    library.me_open.argtypes = [ctypes.POINTER(MeStepper), ctypes.c_double]
    library.me_step.argtypes = [ctypes.POINTER(MeStepper), ctypes.c_double, ctypes.c_double,
                                ctypes.c_double]
    library.me_close.restype = None
    library.me_close.argtypes = [ctypes.POINTER(MeStepper)]
    library.loop_rows.restype = ctypes.c_int64
    library.loop_rows.argtypes = [ctypes.POINTER(Loop), ctypes.c_int64, ctypes.c_int64]
    library.step_only.restype = ctypes.c_int64
    library.step_only.argtypes = [ctypes.POINTER(Loop), ctypes.c_double, ctypes.c_double,
                                  ctypes.c_int64]
    return library


def sundials_folder() -> Path:
    """The folder of the SUNDIALS 7 libraries fmpy ships, loaded by fmpy (so that the
    loop's library, linked against their names, finds them in this process).

    Raises
    ------
    BuildError
        If fmpy cannot load them on this platform.
    """
    try:
        from fmpy.sundials.libraries import library_dir
    except Exception as error:  # noqa: BLE001 - an OSError, or fmpy's own version check
        raise BuildError(f"fmpy's SUNDIALS libraries cannot be loaded ({one_line(error)})",
                         fix=f"reinstall fmpy, or {ENGINE_FIX}") from None
    return Path(library_dir)


#: The SUNDIALS libraries the loop links (CVODE and what it needs), as fmpy names them.
SUNDIALS = ("sundials_cvode", "sundials_nvecserial", "sundials_sunmatrixdense",
            "sundials_sunlinsoldense", "sundials_core")


def _compile(compiler: str, source: str, include: Path, sundials: Path | None,
             target: Path) -> None:
    """Compile ``source`` into ``target`` atomically, linked to the SUNDIALS libraries of
    ``sundials`` (None: none, the metrics alone); BuildError with the compiler's lines."""
    from fmpy import sharedLibraryExtension

    libraries = [] if sundials is None else \
        [f"-L{sundials}", *(f"-l:{name}{sharedLibraryExtension}" for name in SUNDIALS)]
    with tempfile.TemporaryDirectory(prefix="gpi-cosim-native-") as tmp:
        c_file, built = Path(tmp, "loop.c"), Path(tmp, "loop.so")
        c_file.write_text(source, encoding="utf-8")
        done = subprocess.run([compiler, *FLAGS, f"-I{include}", str(c_file), "-o", str(built),
                               *libraries, "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            lines = " | ".join((done.stderr or done.stdout).strip().splitlines()[-3:])
            raise BuildError(f"compiling the native loop failed: {lines}",
                             fix=f"report it with the scenario; {ENGINE_FIX} meanwhile")
        with contextlib.suppress(FileNotFoundError):
            os.replace(built, target)
