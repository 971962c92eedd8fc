"""Provenance: what made a run, recorded as ``provenance`` in every summary.json.

A run's numbers depend on more than its configuration (the summary's ``config``) and the
FEniCSx/PETSc versions (its ``versions``, parallel_gut/compat.py): on the package's own code
-- its version, and the git commit of the checkout with whether that had uncommitted
changes --, on the gmsh version (another gmsh meshes differently; the mesh cache key
includes it), and on the PETSc options in force (the package's solver defaults and the
user's). The host and the command line say where and how to make the run again.

Each item is gathered without failing the run: outside a git checkout (an installed
package), without git, or with a checkout git refuses to read, the commit and the dirty
flag are null; without gmsh its version is null. ``dirty`` counts changes to tracked files
only (as ``git describe --dirty`` does): untracked files such as results/ do not make it
dirty. :func:`gather` runs on the rank that writes the summary; it communicates with no
other rank.
"""
from __future__ import annotations

import shlex
import socket
import subprocess
import sys
from pathlib import Path

from parallel_gut import __version__

#: The checkout this package was imported from (if it is one): parallel_gut/io/ -> root.
CHECKOUT = Path(__file__).resolve().parents[2]
GIT_TIMEOUT_S = 10.0

_COMMAND: dict = {}       # set by the command line: its arguments and the PETSc options given


def record_command_line(argv: list[str], petsc: list[str]) -> None:
    """Remember the command line's arguments (without the program) and the PETSc options
    among them, for the summaries this process writes."""
    _COMMAND.update(argv=list(argv), petsc=list(petsc))


def command_line() -> str:
    """The command that started this process, as one shell-quoted line."""
    if "argv" in _COMMAND:
        return shlex.join(["python", "-m", "parallel_gut", *_COMMAND["argv"]])
    return shlex.join(sys.argv)


def _git(*args: str) -> str | None:
    """``git -C CHECKOUT args`` 's output, None if git fails or is missing."""
    try:
        done = subprocess.run(["git", "-C", str(CHECKOUT), *args], capture_output=True,
                              text=True, timeout=GIT_TIMEOUT_S)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_state() -> dict:
    """{"commit": the checkout's HEAD, "dirty": tracked files changed}; both None unless
    the package is imported from the top of a git checkout of its own (not, say, from a
    site-packages folder that happens to lie inside some other repository)."""
    top = _git("rev-parse", "--show-toplevel") if (CHECKOUT / "pyproject.toml").exists() \
        else None
    if top is None or Path(top).resolve() != CHECKOUT:
        return {"commit": None, "dirty": None}
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"commit": _git("rev-parse", "HEAD"), "dirty": None if status is None else
            bool(status)}


def gmsh_version() -> str | None:
    from parallel_gut.mesh.gmsh_build import gmsh_module   # (SIGINT stays the run's)
    try:
        gmsh = gmsh_module()
    except ImportError:
        return None
    return getattr(gmsh, "__version__", None)


def mesh_key(summary: dict) -> str | None:
    """The mesh cache key of the run's geometry (parallel_gut/mesh/cache.py: a hash of the
    geometry parameters and, for gmsh meshes, the gmsh version); None for a summary without
    a configuration and for the Hertz scene, whose mesh is built from ``hertz.*``, not from
    the geometry."""
    config = summary.get("config")
    if not isinstance(config, dict) or "hertz" in config.get("scene", {}).get("physics", []):
        return None
    from parallel_gut.config import GeometryConfig, from_dict
    from parallel_gut.mesh import mesh_key as key_of
    return key_of(from_dict(GeometryConfig, config["geometry"], "geometry"))


def petsc_options() -> dict:
    """The PETSc options database now (the package's defaults and the user's options, by
    name without the dash; a flag's value is null), and the options the command line gave."""
    from petsc4py import PETSc
    return {"in_force": dict(sorted(PETSc.Options().getAll().items())),
            "given": list(_COMMAND.get("petsc", []))}


def gather(summary: dict) -> dict:
    """The ``provenance`` block of ``summary`` (see the module docstring)."""
    return {"package": {"name": "parallel_gut", "version": __version__},
            "git": git_state(), "gmsh": gmsh_version(), "mesh_key": mesh_key(summary),
            "host": socket.gethostname(), "command_line": command_line(),
            "python": sys.version.split()[0], "petsc_options": petsc_options()}


def version_line() -> str:
    """One line: the package's version and those of what decides its numbers."""
    from parallel_gut import compat
    v = compat.versions()
    return (f"parallel_gut {__version__} (dolfinx {v['dolfinx']}, PETSc {v['petsc']}, "
            f"petsc4py {v['petsc4py']}, ufl {v['ufl']}, gmsh {gmsh_version() or 'missing'})")
