"""Expression trees printed as Python and as C, operation for operation.

Both renderings print the same tree: the same binary operations on the same operands in
the same order, parenthesized where either language's precedence would regroup them.
Numbers print as ``repr`` of the double, which both languages read back to the same
double. A :class:`Program` is straight-line code: named results of trees over named
inputs, where every node that several results or operations share is computed once, into
a temporary, before its first use.

Imports: codegen.expr.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence

from gpi_cosim.codegen.expr import ARITHMETIC, COMPARISONS, FUNCTIONS, Node

#: How tightly each operation binds, in the printed text (higher binds tighter).
_PRECEDENCE = {"select": 1, "or": 2, "and": 3, "not": 4, **dict.fromkeys(COMPARISONS, 5),
               "+": 6, "-": 6, "*": 7, "/": 7, "neg": 8}
#: Names the Python rendering needs in its globals: the C library's functions.
PYTHON_NAMESPACE: dict[str, object] = {name: getattr(math, python_name)
                                       for name, python_name in FUNCTIONS.items()}

Spelling = Callable[[str], str] | Mapping[str, str] | None
#: How a rendering spells each numeric constant it prints (None: its literal).
NumberSpelling = Callable[[float], str] | None


def _speller(spell: Spelling) -> Callable[[str], str]:
    if spell is None:
        return lambda text: text
    if callable(spell):
        return spell
    return lambda text: spell.get(text, text)


def _number(value: float, language: str) -> str:
    if math.isnan(value):
        raise ValueError("a NaN constant in a traced law")
    if math.isinf(value):
        text = ("math.inf" if language == "python" else "HUGE_VAL")
        return text if value > 0 else f"(-{text})"
    text = repr(value)
    return f"({text})" if text.startswith("-") else text


class _Printer:
    """Prints trees in one language, with shared nodes spelled by their temporaries."""

    def __init__(self, language: str, spell: Spelling, temporaries: Mapping[int, str],
                 number: NumberSpelling = None):
        self.language, self.spell = language, _speller(spell)
        self.temporaries, self.number = temporaries, number

    def text(self, node: Node, top: bool = True) -> str:
        bound = self.temporaries.get(id(node))
        if bound is not None and not top:
            return bound
        op, args = node.op, node.args
        if op == "num":
            text = _number(args[0], self.language)  # refuses a NaN
            return text if self.number is None else self.number(args[0])
        if op == "name":
            return self.spell(args[0])
        if op == "call":
            inner = ", ".join(self.text(a, False) for a in args[1:])
            return f"{args[0]}({inner})"
        if op == "neg":
            return f"-{self._operand(args[0], _PRECEDENCE['neg'], right=True)}"
        if op == "not":
            return f"(not {self.text(args[0], False)})" if self.language == "python" else \
                f"(!{self._operand(args[0], 9, True)})"
        if op == "select":
            condition, yes, no = (self.text(a, False) for a in args)
            return f"({yes} if {condition} else {no})" if self.language == "python" else \
                f"({condition} ? {yes} : {no})"
        if op in ("and", "or"):
            word = op if self.language == "python" else ("&&" if op == "and" else "||")
            return f"({self.text(args[0], False)} {word} {self.text(args[1], False)})"
        if op in ARITHMETIC or op in COMPARISONS:
            level = _PRECEDENCE[op]
            return (f"{self._operand(args[0], level, right=False)} {op} "
                    f"{self._operand(args[1], level, right=True)}")
        raise ValueError(f"unknown node {op!r}")

    def _operand(self, node: Node, level: int, right: bool) -> str:
        text = self.text(node, False)
        if id(node) in self.temporaries or node.op in ("num", "name", "call", "select"):
            return text
        own = _PRECEDENCE.get(node.op, 9)
        # a right operand of equal precedence is parenthesized: a - (b - c), a / (b * c)
        if own < level or (right and own == level) or (own == level and node.op in COMPARISONS):
            return f"({text})"
        return text


def _children(node: Node) -> Iterable[Node]:
    if node.op in ("num", "name"):
        return ()
    return (a for a in (node.args[1:] if node.op == "call" else node.args)
            if isinstance(a, Node))


def _shared(roots: Sequence[Node]) -> list[Node]:
    """The operation nodes used more than once, dependencies first."""
    uses: dict[int, int] = {}
    order: list[Node] = []
    stack: list[tuple[Node, bool]] = [(root, False) for root in reversed(roots)]
    seen: set[int] = set()
    while stack:
        node, done = stack.pop()
        if done:
            order.append(node)
            continue
        uses[id(node)] = uses.get(id(node), 0) + 1
        if id(node) in seen:
            continue
        seen.add(id(node))
        stack.append((node, True))
        stack.extend((child, False) for child in reversed(list(_children(node))))
    return [n for n in order if uses[id(n)] > 1 and n.op not in ("num", "name")]


def _is_condition(node: Node) -> bool:
    return node.op in COMPARISONS or node.op in ("and", "or", "not")


class Program:
    """Straight-line code computing named results from named inputs.

    Parameters
    ----------
    results : sequence of (str, Node)
        Each target (its spelling in the rendered code, e.g. ``"next[3]"``) and its tree.
        Targets are assigned after every temporary, in order; they must not be inputs.
    prefix : str
        Names of the temporaries: ``prefix0``, ``prefix1``, ….

    Examples
    --------
    >>> from gpi_cosim.codegen.expr import name
    >>> x = name("x")
    >>> shared = x * x
    >>> print("\\n".join(Program([("y", shared + shared / 2.0)]).python_lines()))
    _t0 = x * x
    y = _t0 + _t0 / 2.0
    """

    def __init__(self, results: Sequence[tuple[str, Node]], prefix: str = "_t"):
        self.results = [(target, node) for target, node in results]
        shared = _shared([node for _, node in self.results])
        self._temporaries = {id(node): f"{prefix}{i}" for i, node in enumerate(shared)}
        self._shared = shared

    def _lines(self, language: str, spell: Spelling, declare: Callable[[Node], str],
               number: NumberSpelling = None) -> list[str]:
        printer = _Printer(language, spell, self._temporaries, number)
        end = ";" if language == "c" else ""
        lines = [f"{declare(node)}{self._temporaries[id(node)]} = {printer.text(node)}{end}"
                 for node in self._shared]
        lines += [f"{target} = {printer.text(node, top=id(node) not in self._temporaries)}"
                  f"{end}" for target, node in self.results]
        return lines

    def python_lines(self, spell: Spelling = None) -> list[str]:
        """The statements in Python (the C library's functions from
        :data:`PYTHON_NAMESPACE`)."""
        return self._lines("python", spell, lambda node: "")

    def c_lines(self, spell: Spelling = None, number: NumberSpelling = None) -> list[str]:
        """The statements in C99, each temporary a ``const double`` (``const int`` for a
        condition), with ``<math.h>``; ``number(value)`` spells each numeric constant where
        it is printed, in the order printed (e.g. as an element of an argument array, so
        that the text does not depend on the values), its literal by default."""
        return self._lines("c", spell, lambda node: "const int " if _is_condition(node)
                           else "const double ", number)


def python_expression(node: Node, spell: Spelling = None) -> str:
    """One tree as a Python expression (shared nodes printed again where used)."""
    return _Printer("python", spell, {}).text(node)


def c_expression(node: Node, spell: Spelling = None) -> str:
    """One tree as a C expression (shared nodes printed again where used)."""
    return _Printer("c", spell, {}).text(node)


def c_number(value: float) -> str:
    """A double as a C literal that reads back to the same double."""
    return _number(float(value), "c")


def compile_python(source: str, function: str, namespace: Mapping[str, object] | None = None,
                   filename: str = "<gpi_cosim.codegen>"):
    """The function ``function`` that ``source`` (our own generated text) defines, with the
    C library's functions and ``namespace`` in its globals."""
    scope: dict = {**PYTHON_NAMESPACE, "math": math, **(namespace or {})}
    exec(compile(source, filename, "exec"), scope)  # noqa: S102 - generated, not user text
    return scope[function]
