"""Nominal models stated once, as expressions: :class:`ExpressionModel`.

A model of ``y^(n) = Σ_k d^k/dt^k φ_k(y) + b u`` (:mod:`gpi_cosim.models.base`) states
its parameters, the quantities it derives from them, its input gain ``b`` and
``φ_0 … φ_{n−1}`` as expressions in ``y`` and those names: strings that sympy parses
with ``evaluate=False``, so that the written order is the order of evaluation
(``"g / l * sin(y)"`` is ``(g / l) * sin(y)``, left to right). Everything else is
derived from that one statement (:func:`derivation`):

- ``terms(y)``: each φ_k and its y-derivatives up to k, by ``sympy.diff`` (no
  hand-written derivatives), rendered as Python source by :mod:`gpi_cosim.codegen` and
  compiled once per statement, with the parameters and derived quantities as arguments:
  a sweep builds many models of one class and runs sympy once, and a model pickles with
  its source, so a sweep's worker process compiles it and never imports sympy; the
  source is also kept on disk (:func:`python_source`), so a later process (``gpi-cosim
  run``) compiles it without sympy's 0.5 s import;
- ``b`` and the derived quantities (``model.inertia``), evaluated once per model from the
  same rendered source;
- ``c_terms()``: the same trees rendered as C, the statements of the export's hook
  and of the loop in C (they set ``jets[k][j]`` from ``double y``), the values as exact
  literals (:func:`gpi_cosim.models.base.c_literal`), from a template kept on disk as
  the Python source is (:func:`c_template`). One tree and one operation order in both
  languages give the same doubles.

A built-in model names its plant (``plant = "SingleLinkManipulator"``) and the
parameters it takes from that plant's model.toml (``parameters = ("m", "l", "g", "c")``):
their defaults, units and docstring entries come from there
(:mod:`gpi_cosim.models.plant_facts`), under the FMU's names. A user's model declares
its parameters as annotated fields with defaults, documented in its numpydoc
docstring (``m : float`` / ``Link mass [kg].``). Either way the class is a frozen
dataclass (``@dataclass(frozen=True)``); its ``derived_signals``, ``response_style`` and
``natural_frequency`` hooks are written as before (they are not φ).

Imports: models.base, models.plant_facts, codegen (the renderers), fmi.build.cache (the
cache folder); sympy, when a statement is first derived.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from gpi_cosim.models.base import ParameterError, c_literal

#: The measured angle's name in every expression [rad].
ANGLE = "y"


@dataclass(frozen=True)
class Statement:
    """What an expression-defined model states, in the form :func:`derivation` caches.

    Attributes
    ----------
    parameters : tuple of str
        The parameter names, in the order of the model's fields.
    derived : tuple of (str, str or sympy.Expr)
        ``(name, expression)`` in order: each in the parameters and the names before it.
    input_gain : str or sympy.Expr
        The expression of b [rad/s^n per input unit].
    phi : tuple of str or sympy.Expr
        ``φ_0 … φ_{n−1}``, expressions in ``y`` and every name above. A string is
        evaluated in its written order; a sympy expression in its own argument order
        (sympy's, even unevaluated: write a string to choose the order).
    """

    parameters: tuple[str, ...]
    derived: tuple[tuple[str, str], ...]
    input_gain: str
    phi: tuple[str, ...]

    @property
    def names(self) -> tuple[str, ...]:
        """The parameters, then the derived quantities: the arguments of ``terms``."""
        return self.parameters + tuple(name for name, _ in self.derived)


@dataclass(frozen=True)
class Derivation:
    """A statement's Python source and its trees, derived once (:func:`derivation`).

    Attributes
    ----------
    source : str
        The Python source of two functions (:func:`compiled` compiles it):
        ``constants(*parameters) -> (*derived, b)`` and
        ``terms(*names, y) -> ((φ_0,), (φ_1, φ_1'), …)`` for :attr:`Statement.names` (the
        angle last, so that a model binds its values once with :func:`functools.partial`).
        A model pickles with it, so that a sweep's worker needs no sympy.
    jets : tuple of tuple of Node or None
        ``jets[k][j]``: the tree of the j-th y-derivative of φ_k, None where it is 0.
    """

    source: str
    jets: tuple[tuple[Any, ...], ...]

    def c_template(self, names: tuple[str, ...]) -> str:
        """The C statements ``jets[k][j] = …;`` with each of ``names`` spelled ``@name@``
        (:func:`fill_c_template` puts in the values; the zero entries are left out: the
        export zeroes the array)."""
        from gpi_cosim.codegen import c_expression

        named = set(names)

        def spell(text: str) -> str:
            return f"@{text}@" if text in named else text

        return "".join(f"jets[{k}][{j}] = {c_expression(tree, spell)};\n"
                       for k, row in enumerate(self.jets)
                       for j, tree in enumerate(row) if tree is not None)


def fill_c_template(template: str, values: dict[str, float], number=None) -> str:
    """A :meth:`Derivation.c_template` with each name as the exact literal of its value
    (:func:`gpi_cosim.models.base.c_literal`), or as ``number(value)`` spells it (an
    element of the loop in C's argument array)."""
    for name, value in values.items():
        template = template.replace(f"@{name}@", c_literal(value) if number is None
                                    else number(float(value)))
    return template


def _check_names(statement: Statement) -> None:
    from gpi_cosim.codegen.expr import FUNCTIONS

    for name in statement.names:
        if name in (ANGLE, "b") or name in FUNCTIONS or not name.isidentifier():
            raise ValueError(f"{name!r} cannot name a parameter or derived quantity "
                             f"({ANGLE}, b and the functions {', '.join(FUNCTIONS)} are taken)")


def _by_symbol(expression, nodes: dict) -> dict:
    """The node of each free symbol of the sympy ``expression`` that ``nodes`` names."""
    return {s: nodes[s.name] for s in expression.free_symbols if s.name in nodes}


def _written(expression, nodes: dict):
    """The tree of ``expression`` in its own order: a string as written
    (:func:`~gpi_cosim.codegen.text.from_text`), a sympy expression in its arguments'."""
    from gpi_cosim.codegen.sympy_bridge import from_sympy
    from gpi_cosim.codegen.text import from_text

    if isinstance(expression, str):
        return from_text(expression, nodes)
    import sympy

    expression = sympy.sympify(expression)  # a number too
    return from_sympy(expression, _by_symbol(expression, nodes))


def _jet(expression, k: int, nodes: dict, where: str) -> tuple:
    """φ_k in its own order (:func:`_written`) and its y-derivatives 1 … k by
    ``sympy.diff`` (in sympy's order), None for a zero."""
    import sympy

    from gpi_cosim.codegen.sympy_bridge import from_sympy, parse

    try:
        written = _written(expression, nodes)
        phi = parse(expression, {name: sympy.Symbol(name) for name in nodes}) \
            if isinstance(expression, str) else sympy.sympify(expression)
        angle = next((s for s in phi.free_symbols if s.name == ANGLE), sympy.Symbol(ANGLE))
        derivatives = [sympy.diff(phi, angle, j) for j in range(1, k + 1)]
        return (None if phi.is_zero else written,) + tuple(
            None if d.is_zero else from_sympy(d, _by_symbol(d, nodes)) for d in derivatives)
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None


@functools.lru_cache(maxsize=256)
def compiled(source: str) -> tuple[Any, Any]:
    """``(constants, terms)``: the functions of a :attr:`Derivation.source`, compiled once."""
    from gpi_cosim.codegen.render import compile_python

    constants = compile_python(source, "constants", filename="<an expression model>")
    return constants, compile_python(source, "terms", filename="<an expression model>")


@functools.lru_cache(maxsize=256)
def derivation(statement: Statement) -> Derivation:
    """Derive, render and compile ``statement`` (once per statement in a process).

    Raises
    ------
    ValueError
        If an expression does not parse, uses a name the statement does not give, or
        has no exact rendering in both languages.
    """
    from gpi_cosim.codegen import name, python_expression

    _check_names(statement)
    nodes = {parameter: name(parameter) for parameter in statement.parameters}
    lines = []
    for quantity, text in statement.derived + (("b", statement.input_gain),):
        try:
            lines.append(f"    {quantity} = {python_expression(_written(text, nodes))}\n")
        except ValueError as error:
            raise ValueError(f"{quantity}: {error}") from None
        nodes[quantity] = name(quantity)
    outputs = ", ".join(quantity for quantity, _ in statement.derived + (("b", ""),))
    constants = (f"def constants({', '.join(statement.parameters)}):\n{''.join(lines)}"
                 f"    return ({outputs},)\n")
    del nodes["b"]
    nodes[ANGLE] = name(ANGLE)
    jets = tuple(_jet(text, k, nodes, f"phi[{k}]") for k, text in enumerate(statement.phi))
    rows = "".join("(" + "".join(("0.0" if tree is None else python_expression(tree)) + ", "
                                 for tree in row) + "), " for row in jets)
    terms = f"def terms({', '.join(statement.names + (ANGLE,))}):\n    return ({rows})\n"
    return Derivation(source=f"{constants}\n\n{terms}", jets=jets)


@functools.lru_cache(maxsize=1)
def _renderer_fingerprint() -> str:
    """What a derived source depends on beyond its statement: this module, the renderers
    (:mod:`gpi_cosim.codegen`) and sympy's version."""
    from importlib.metadata import PackageNotFoundError, version

    import gpi_cosim.codegen as codegen

    digest = hashlib.sha256()
    for path in [Path(__file__), *sorted(Path(codegen.__file__).parent.glob("*.py"))]:
        digest.update(path.read_bytes())
    try:
        digest.update(version("sympy").encode())
    except PackageNotFoundError:
        pass
    return digest.hexdigest()


def _cache_file(statement: Statement, suffix: str = ".py") -> Path:
    """Where :func:`python_source` (``.py``) and :func:`c_template` (``.c``) keep what
    they derive of ``statement``: the FMU cache's ``models/`` folder, by the sha256 of
    the statement and the renderers."""
    from gpi_cosim.fmi.build.cache import cache_root

    key = hashlib.sha256(f"{_renderer_fingerprint()}\n{statement!r}".encode()).hexdigest()
    return cache_root() / "models" / f"{key[:32]}{suffix}"


@functools.lru_cache(maxsize=256)
def python_source(statement: Statement) -> str:
    """:attr:`Derivation.source` of ``statement``, derived once per machine.

    It is read from the cache file of the statement (:func:`_cache_file`) when a process
    before this one derived it, and checked there: the file names its statement on its
    first line and must compile. Otherwise it is derived (:func:`derivation`, sympy) and
    written, whole or not at all. A cache that cannot be read or written is skipped.
    """
    return _kept(statement, ".py", lambda: derivation(statement).source, compiled)


@functools.lru_cache(maxsize=256)
def c_template(statement: Statement) -> str:
    """:meth:`Derivation.c_template` of ``statement``, derived once per machine and kept
    as :func:`python_source` is: the loop in C (:mod:`gpi_cosim.sim.native`) of a sweep's
    worker needs no sympy either."""
    return _kept(statement, ".c", lambda: derivation(statement).c_template(statement.names),
                 None)


def _kept(statement: Statement, suffix: str, derive, check) -> str:
    """``derive()``, or the text a process before this one wrote for ``statement`` in
    its cache file of ``suffix`` (passing ``check(text)``, if given)."""
    header = f"# {statement!r}\n"
    try:
        path = _cache_file(statement, suffix)
        text = path.read_text(encoding="utf-8")
        if text.startswith(header):
            if check is not None:
                check(text[len(header):])
            return text[len(header):]
    except Exception:  # noqa: BLE001 - absent, unreadable or damaged: derive it again
        pass
    source = derive()
    partial = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, partial = tempfile.mkstemp(dir=path.parent, suffix=".partial")
        with os.fdopen(handle, "w", encoding="utf-8") as file:
            file.write(header + source)
        os.replace(partial, path)
    except Exception:  # noqa: BLE001 - a read-only or full cache: derived each time
        if partial is not None:
            Path(partial).unlink(missing_ok=True)
    return source


def _docstring_entries(plant: str, names: tuple[str, ...]) -> str:
    """The numpydoc entries of ``names``, from the plant's model.toml."""
    from gpi_cosim.models.plant_facts import plant_parameters

    facts = plant_parameters(plant)
    entries = []
    for name in names:
        fact = facts[name]
        unit = f" [{fact.unit}]" if fact.unit else ""
        text = fact.description[:1].upper() + fact.description[1:]
        entries.append(f"{name} : float\n    {text}{unit}: the plant's {name}.\n")
    return "".join(entries)


def _plant_fields(cls: type) -> None:
    """Give ``cls`` a float field per name of ``cls.parameters`` (before its own fields),
    defaulting to its plant's start value, and their docstring entries."""
    from gpi_cosim.models.plant_facts import plant_parameters

    facts = plant_parameters(cls.plant)
    missing = [name for name in cls.parameters if name not in facts]
    if missing:
        raise TypeError(f"{cls.__name__}: fmus/{cls.plant}/model.toml declares no "
                        f"parameter {', '.join(missing)} with a start value")
    own = dict(cls.__dict__.get("__annotations__", {}))
    cls.__annotations__ = {name: "float" for name in cls.parameters} | own
    for name in cls.parameters:
        setattr(cls, name, facts[name].default)
    # cleaned, as Python 3.13 compiles docstrings and inspect.getdoc reads them: the
    # entries appended unindented line up with the class's own in every version
    doc = inspect.cleandoc(cls.__doc__ or "") + "\n"
    if "Parameters\n" not in doc:
        doc += "\nParameters\n----------\n"
    cls.__doc__ = doc + _docstring_entries(cls.plant, cls.parameters)


class ExpressionModel:
    """Base of the nominal models stated as expressions (see the module).

    A subclass gives, as class attributes:

    - ``derived``: ``{name: expression}``, in order (e.g. ``{"inertia": "m * l**2"}``);
      an expression is a string (evaluated as written) or a sympy expression;
    - ``input_gain``: the expression of b;
    - ``phi``: ``(φ_0, …, φ_{n−1})``, expressions in ``y``; n is their number;
    - ``input_quantity``: ``"torque"`` (the default), ``"voltage"`` or ``"force"``;
    - ``natural_frequency``: ω0 [rad/s] (a number or a property);
    - its parameters: for a built-in model ``plant`` and ``parameters`` (names of the
      plant's model.toml, made fields before the decorator runs), for a user's
      annotated fields with defaults; the class is a ``@dataclass(frozen=True)``.

    A model whose statement depends on a discrete field (the DC motor's ``order``)
    overrides :meth:`expressions`; one that refuses inconsistent parameters overrides
    :meth:`check` and raises :class:`~gpi_cosim.models.base.ParameterError`.
    """

    plant: ClassVar[str | None] = None
    parameters: ClassVar[tuple[str, ...]] = ()
    derived: ClassVar[dict[str, str]] = {}
    input_gain: ClassVar[str] = "1"
    phi: ClassVar[tuple[str, ...]] = ()
    input_quantity: ClassVar[str] = "torque"
    output_quantity: ClassVar[str] = "angle"
    #: The optional hooks of :mod:`gpi_cosim.models.base`, none unless a subclass defines
    #: them: found here, where a miss would go through :meth:`__getattr__` and raise (after
    #: every run of a sweep).
    derived_signals = None
    response_style = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("plant"):
            _plant_fields(cls)

    def __init__(self, *args, **kwargs):
        raise TypeError(f"{type(self).__name__} is not a dataclass: decorate it with "
                        "@dataclasses.dataclass(frozen=True), its parameters its fields")

    def __post_init__(self):
        self.check()
        self._bind(python_source(self.statement()))

    def _bind(self, source: str) -> None:
        """Evaluate the derived quantities and b, and bind them to ``terms``."""
        statement = self.statement()
        constants, terms = compiled(source)
        parameters = tuple(getattr(self, name) for name in statement.parameters)
        try:
            values = constants(*parameters)
        except ArithmeticError as error:
            self.degenerate(error)
            raise
        derived = values[:-1]
        object.__setattr__(self, "_source", source)
        object.__setattr__(self, "_names", statement.names)
        object.__setattr__(self, "_arguments", parameters + derived)
        object.__setattr__(self, "_terms", functools.partial(terms, *parameters, *derived))
        object.__setattr__(self, "_values", dict(zip(
            [name for name, _ in statement.derived] + ["b"], values, strict=True)))

    def __getstate__(self) -> dict:
        """The fields and the generated Python: unpickling needs no sympy."""
        return {**{field.name: getattr(self, field.name) for field in dataclasses.fields(self)},
                "_source": self._source}

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        source = state.pop("_source")
        for name, value in state.items():
            object.__setattr__(self, name, value)
        self._bind(source)

    def __getattr__(self, name: str):
        values = self.__dict__.get("_values") if not name.startswith("_") else None
        if values is not None and name in values and name != "b":
            return values[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def check(self) -> None:
        """Refuse inconsistent parameters (:class:`ParameterError`) before the derived
        quantities are evaluated; none by default."""

    def degenerate(self, error: ArithmeticError) -> None:
        """Called when the derived quantities cannot be evaluated (a division by zero):
        raise a :class:`ParameterError` naming the parameter at fault."""
        raise ParameterError(self._names_of_fields()[0], f"these parameters make a derived "
                             f"quantity of {type(self).__name__} undefined ({error})")

    def _names_of_fields(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self))

    def expressions(self) -> tuple[dict[str, str], str, tuple[str, ...]]:
        """``(derived, input_gain, phi)`` of this model: the class's by default."""
        return self.derived, self.input_gain, self.phi

    def statement(self) -> Statement:
        """This model's :class:`Statement`: its parameters are its float fields."""
        derived, input_gain, phi = self.expressions()
        parameters = tuple(f.name for f in dataclasses.fields(self) if f.type not in ("int", int))
        return Statement(parameters, tuple(derived.items()), input_gain, tuple(phi))

    @property
    def order(self) -> int:
        """n, the number of φ_k."""
        return len(self.expressions()[2])

    @property
    def b(self) -> float:
        """The input gain [rad/s^n per input unit], from ``input_gain``."""
        return self._values["b"]

    def terms(self, y: float):
        """``(φ_k(y), φ_k'(y), …, φ_k^(k)(y))`` for k = 0 … n−1 (the protocol's)."""
        return self._terms(y)

    def c_terms(self, number=None) -> str:
        """:meth:`terms` as C statements that set ``jets[k][j]`` from ``double y``; each
        parameter as ``number(value)`` spells it if given (the loop in C reads them from
        its argument array), else as its literal."""
        return fill_c_template(c_template(self.statement()),
                               dict(zip(self._names, self._arguments, strict=True)), number)
