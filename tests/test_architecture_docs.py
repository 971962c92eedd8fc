"""docs/architecture.md cannot drift from the code: every module is listed with its role,
the size figures it quotes are those tests/regression/sizes.py measures, the package keeps
its size limits, and no doc or comment points at a file that is gone."""
from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "parallel_gut"
ARCHITECTURE = ROOT / "docs" / "architecture.md"
sys.path.insert(0, str(ROOT / "tests" / "regression"))
from sizes import sizes  # noqa: E402

#: the project's limits (lines): module, class, function
LIMITS = {"module": 450, "class": 250, "function": 80}
SIZES_BLOCK = re.compile(r"<!-- sizes: (?P<cmd>[^>]*?) -->\n```\n(?P<body>.*?)```", re.S)


def _modules() -> list[str]:
    """Every module and subpackage of the package, relative to parallel_gut/ (the
    subpackages' __init__.py stand for the subpackage, as ``mesh/``)."""
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.name == "__init__.py":
            if rel.parent != Path("."):
                names.append(f"{rel.parent.as_posix()}/")
        elif rel.name != "__main__.py":
            names.append(rel.as_posix())
    return names


def _listed() -> set[str]:
    """The module paths named in the first column of architecture.md's tables."""
    rows = re.findall(r"^\| *`([^`]+)`", ARCHITECTURE.read_text(), re.M)
    return set(rows)


def test_every_module_is_listed_with_its_role():
    listed = _listed()
    missing = [name for name in _modules() if name not in listed]
    assert not missing, f"docs/architecture.md does not list: {', '.join(missing)}"
    stale = [name for name in listed if name.endswith((".py", "/"))
             and not (PACKAGE / name).exists()]
    assert not stale, f"docs/architecture.md lists modules that are gone: {stale}"


def test_the_quoted_sizes_are_the_measured_ones():
    """The block under ``<!-- sizes: python tests/regression/sizes.py --top N -->`` is
    that command's output."""
    match = SIZES_BLOCK.search(ARCHITECTURE.read_text())
    assert match, "docs/architecture.md has no sizes block"
    top = int(re.search(r"--top (\d+)", match["cmd"])[1])
    lines = []
    for title, rows in zip(("modules", "classes", "functions"), sizes(PACKAGE)):
        lines.append(f"largest {title}:")
        lines += [f"  {n:5d}  {name}" for n, name in rows[:top]]
    assert match["body"].rstrip("\n").splitlines() == lines


def test_size_limits():
    for kind, rows in zip(("module", "class", "function"), sizes(PACKAGE)):
        over = [(n, name) for n, name in rows if n > LIMITS[kind]]
        assert not over, f"{kind}s over {LIMITS[kind]} lines: {over}"


def _referenced_paths(text: str) -> set[str]:
    return set(re.findall(r"parallel_gut/[A-Za-z0-9_/]+\.py", text))


def test_no_reference_to_a_file_that_is_gone():
    """Paths ``parallel_gut/....py`` in the README, docs/ and the package's own comments and
    docstrings exist."""
    sources = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
               *sorted(PACKAGE.rglob("*.py"))]
    gone = sorted({(src.relative_to(ROOT).as_posix(), ref) for src in sources
                   for ref in _referenced_paths(src.read_text())
                   if not (ROOT / ref).exists()})
    assert not gone, "stale references: " + "; ".join(f"{s} -> {r}" for s, r in gone)
