"""Import direction: arrows point down (the layout of docs/architecture.md).

Studies may import the model; the model imports no study. The studies are bench/ (the
benchmarks, and the paper-results study that runs the five scenes); the command line
(cli.py, __main__.py) is above everything. post/ reads and formats what runs wrote: it
imports no simulation. And no two modules import each other at module level, directly or
through others (a cycle).

The imports are read from the source (every ``import`` and ``from ... import``, at module
level or inside a function), so nothing is imported to check them.
"""
from __future__ import annotations

import ast
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "parallel_gut"
#: above every layer: they may import anything
TOP = {"parallel_gut.cli", "parallel_gut.__main__"}


def _module_name(path: Path, package: Path) -> str:
    parts = list(path.relative_to(package.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(name: str, package: Path) -> str:
    """The module a dotted name of the package is (a submodule if there is one of that
    name, else the name itself: an attribute of its parent package)."""
    path = package.parent.joinpath(*name.split("."))
    if path.with_suffix(".py").is_file() or (path / "__init__.py").is_file():
        return name
    return name.rpartition(".")[0]


def imports(package: Path = PACKAGE, module_level_only: bool = False) -> dict[str, set[str]]:
    """{module: the package's modules it imports} for every module under ``package``."""
    found = {}
    for path in sorted(package.rglob("*.py")):
        tree = ast.parse(path.read_text())
        nodes = tree.body if module_level_only else ast.walk(tree)
        targets = set()
        for node in nodes:
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            targets |= {_resolve(n, package) for n in names
                        if n == package.name or n.startswith(package.name + ".")}
        found[_module_name(path, package)] = targets
    return found


def _importers_of(prefix: str, graph: dict[str, set[str]]) -> dict[str, list[str]]:
    return {m: sorted(t for t in targets if t == prefix or t.startswith(prefix + "."))
            for m, targets in graph.items()}


def test_only_the_studies_and_the_command_line_import_bench():
    graph = imports()
    wrong = {m: t for m, t in _importers_of("parallel_gut.bench", graph).items()
             if t and m not in TOP and not m.startswith("parallel_gut.bench")}
    assert not wrong, f"modules below the studies that import bench/: {wrong}"


def test_post_processing_imports_no_simulation():
    graph = imports()
    wrong = {m: t for m, t in _importers_of("parallel_gut.simulation", graph).items()
             if t and m.startswith("parallel_gut.post")}
    assert not wrong, f"post/ modules that import the simulation: {wrong}"


def test_no_import_cycle_at_module_level():
    """Module-level imports only (an import inside a function runs when it is called, after
    both modules are loaded); a package's ``__init__`` counts as the package."""
    graph = imports(module_level_only=True)
    state: dict[str, int] = {}          # 1: on the current path, 2: done
    path: list[str] = []

    def visit(module):
        state[module] = 1
        path.append(module)
        for target in sorted(graph.get(module, ())):
            if target == module or (module.startswith(target + ".")
                                    and target in graph):   # a submodule's parent package
                continue
            if state.get(target) == 1:
                raise AssertionError("import cycle: "
                                     + " -> ".join(path[path.index(target):] + [target]))
            if state.get(target) is None:
                visit(target)
        path.pop()
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module)
