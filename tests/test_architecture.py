"""The package's shape: no import cycles, data flowing one way, small modules and
functions, module docstrings that say what they own, and packages found, not listed.

The import graph is read from the source with ``ast``: every ``import`` and ``from``
anywhere in a module (inside functions too, since a lazy import is still a dependency),
except under ``if TYPE_CHECKING:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "gpi_cosim"

#: Each part of the package and the parts below it that it may import. Data flows
#: scenario -> plant + controller + perturbations -> loop -> result -> sweep -> report.
LAYERS = {
    "errors": set(),
    "version": set(),
    "cache_keys": set(),  # what the caches of computed numbers key by
    "folders": {"errors"},
    "codegen": set(),
    "trajectory": {"codegen"},
    "models": {"trajectory", "codegen", "fmi"},  # fmi: the plants' model.toml facts
    "control": {"errors", "models", "codegen", "trajectory", "cache_keys"},
    "perturbations": {"errors", "config.reader"},
    "config.reader": {"errors"},
    "fmi": {"errors"},
    "system": {"errors", "fmi", "config.reader"},
    "config": {"errors", "models", "control", "perturbations", "trajectory", "fmi", "system"},
    "sim": {"errors", "models", "control", "perturbations", "trajectory", "fmi", "config",
            "system", "cache_keys"},
    "batch": {"errors", "version", "folders", "config", "config.reader", "sim", "fmi",
              "models", "control", "perturbations", "system", "cache_keys"},
    "preflight": {"errors", "config", "sim", "fmi", "batch", "models", "perturbations",
                  "system"},
    "report": {"errors", "config", "config.reader", "sim", "fmi", "batch", "models",
               "control", "perturbations", "analysis"},
    "export": {"errors", "folders", "config", "sim", "fmi", "models", "control", "trajectory",
               "perturbations", "codegen"},
    # beside sim: reads plants and controllers (identify, analyze); nothing below imports it
    "analysis": {"errors", "fmi", "system", "config", "config.reader", "sim", "models",
                 "control", "trajectory", "codegen"},
    "cli": None,  # the top: may import anything
}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 60
#: Functions allowed to be longer, with the reason (tables and generated text only).
LONG_FUNCTIONS: dict[str, str] = {}


def modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if "fmu_sources" in path.parts:
            continue
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


MODULES = modules()


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                lines.update(range(child.lineno, child.end_lineno + 1))
    return lines


def imports_of(name: str) -> set[str]:
    """The package modules that module ``name`` imports."""
    path = MODULES[name]
    tree = ast.parse(path.read_text())
    skip = _type_checking_lines(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # A name that is a submodule depends on it; any other name, on the module
            # that defines it. (Parent packages are not edges, for any import.)
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base
                       for alias in node.names]
        else:
            continue
        for target in targets:
            if target.startswith("gpi_cosim"):
                while target not in MODULES and "." in target:
                    target = target.rpartition(".")[0]
                if target in MODULES and target != name:
                    found.add(target)
    return found


GRAPH = {name: imports_of(name) for name in MODULES}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_lazy_imports():
    """The walker itself: cli imports the loop lazily, inside a function."""
    assert any(target.startswith("gpi_cosim.sim") for name in MODULES
               if name.startswith("gpi_cosim.cli") for target in GRAPH[name])
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert _cycles(GRAPH) == []


def part_of(name: str) -> str:
    """The layer a module belongs to: ``config.reader``, ``sim``, ``errors``, …"""
    rest = name.removeprefix("gpi_cosim").lstrip(".")
    if rest in LAYERS:
        return rest
    head = rest.split(".")[0]
    return head if head in LAYERS else rest


def test_data_flows_one_way():
    wrong = []
    for name, targets in GRAPH.items():
        part = part_of(name) if name != "gpi_cosim" else "cli"
        allowed = LAYERS.get(part, set())
        if allowed is None:
            continue
        for target in targets:
            other = part_of(target)
            if other != part and other not in allowed and not \
                    (part == "config" and other == "config.reader"):
                wrong.append(f"{name} imports {target}")
    assert wrong == []


def test_every_module_part_is_in_a_layer():
    assert {part_of(name) for name in MODULES if name != "gpi_cosim"} <= set(LAYERS)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_is_small_and_says_what_it_owns(name):
    path = MODULES[name]
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_MODULE_LINES, f"{path}: split it"
    tree = ast.parse(text)
    docstring = ast.get_docstring(tree)
    assert docstring, f"{path}: a module docstring says what it owns"
    assert "Imports:" in docstring, f"{path}: the docstring says what it may import"
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            key = f"{name}:{node.name}"
            assert length <= MAX_FUNCTION_LINES or key in LONG_FUNCTIONS, \
                f"{path}:{node.lineno} {node.name} is {length} lines"


def test_packages_are_discovered_not_listed():
    from setuptools import find_namespace_packages

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "packages" not in config or isinstance(config["packages"], dict)
    include = config["packages"]["find"]["include"]
    found = set(find_namespace_packages(where=str(ROOT), include=include))
    folders = {".".join(p.parent.relative_to(ROOT).parts) for p in PACKAGE.rglob("*.py")}
    assert folders <= found
    assert "gpi_cosim.fmu_sources.common" in found  # the C sources ship in the wheel
