"""Sizes of the package's modules, classes and functions (lines), largest first.

    python tests/regression/sizes.py [PACKAGE_DIR] [--top N]

The architecture guideline (docs/architecture.md): modules under about 400 lines, classes
under about 250, functions under about 60.
"""
from __future__ import annotations

import argparse
import ast
from pathlib import Path


def sizes(root: Path):
    modules, classes, functions = [], [], []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        rel = str(path.relative_to(root.parent))
        modules.append((len(text.splitlines()), rel))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ClassDef):
                classes.append((node.end_lineno - node.lineno + 1, f"{rel}:{node.name}"))
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                functions.append((node.end_lineno - node.lineno + 1, f"{rel}:{node.name}"))
    return [sorted(x, reverse=True) for x in (modules, classes, functions)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("package", nargs="?", default=str(Path(__file__).resolve().parents[2]
                                                     / "parallel_gut"))
    p.add_argument("--top", type=int, default=5)
    args = p.parse_args()
    for title, rows in zip(("modules", "classes", "functions"), sizes(Path(args.package))):
        print(f"largest {title}:")
        for n, name in rows[: args.top]:
            print(f"  {n:5d}  {name}")


if __name__ == "__main__":
    main()
