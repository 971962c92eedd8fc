"""The package's layout rules that a reader cannot see from one module alone.

No import cycle: a module that imports (at module level or inside a function) one that
imports it back, directly or through others, ties the two into one unit that can only be
understood, tested and changed together (the hernia ring's module imported the mechanics'
problem, which imported the forms, which imported the ring). The graph is read from the
source (``ast``), so it also holds the imports that only run on a code path no test takes.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "parallel_gut"


def module_name(path: Path, root: Path = PACKAGE) -> str:
    """``parallel_gut.a.b`` of ``root/a/b.py`` (``parallel_gut.a`` of ``root/a/__init__.py``)."""
    parts = [root.name, *path.relative_to(root).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _absolute(node: ast.ImportFrom, importer: str, is_package: bool) -> str:
    """The module a ``from ... import`` names, relative imports resolved."""
    if not node.level:
        return node.module or ""
    base = importer.split(".")
    base = base[:len(base) - node.level + (1 if is_package else 0)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    """{module: the package's modules it imports}, every import statement counted (module
    level, inside functions and under ``if``); ``from pkg import name`` is an import of
    ``pkg.name`` when that is a module of the package, else of ``pkg``."""
    paths = {module_name(p, root): p for p in root.rglob("*.py")}
    graph = {}
    for name, path in paths.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                module = _absolute(node, name, path.name == "__init__.py")
                for alias in node.names:
                    sub = f"{module}.{alias.name}"
                    targets.add(sub if sub in paths else module)
        graph[name] = {t for t in targets if t in paths and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_import_graph_sees_function_level_imports(tmp_path):
    """The checker itself: a cycle closed only by an import inside a function is found, and
    an import of a package's name resolves to the package (not to a module of that name)."""
    pkg = tmp_path / "parallel_gut"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("from parallel_gut.sub.b import B\n")
    (pkg / "sub" / "a.py").write_text("from parallel_gut.sub import B\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from parallel_gut.sub import a\n")
    (pkg / "c.py").write_text("from . import sub\n")
    graph = import_graph(pkg)
    assert graph["parallel_gut.sub.a"] == {"parallel_gut.sub"}
    assert graph["parallel_gut.sub.b"] == {"parallel_gut.sub.a"}
    assert graph["parallel_gut.c"] == {"parallel_gut.sub"}
    assert cycles(graph) == [["parallel_gut.sub", "parallel_gut.sub.a", "parallel_gut.sub.b"]]


def test_no_import_cycle():
    """No module of parallel_gut imports itself through others."""
    found = cycles(import_graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)
