"""Freeing PETSc objects: explicitly, never by garbage collection.

petsc4py frees an object whose last Python reference goes only through PETSc's deferred
"garbage" of collective objects (``PETSc.garbage_cleanup``), and the duplicate of a
dolfinx (ghosted) vector not even then: measured on PETSc 3.18 (Debian 12), serially and
on 2 ranks, every ``vec.copy()`` or ``vec.duplicate()`` left to go out of scope stayed
allocated (236 KiB each for a 30 000-entry vector, ``tests/test_solvers.py``). A temporary
made once per Newton iteration is then a leak that grows with the run: before this module
the coarse mesentery scene grew by 0.13 MiB per Newton iteration, the full preset to
2.8 GiB per rank. So every temporary PETSc object made in a loop is destroyed here, on
every rank (destroy is collective), as soon as it is no longer needed.
"""
from __future__ import annotations


def destroy(*objects) -> None:
    """Destroy the PETSc objects given (None is skipped); collective over their comms."""
    for obj in objects:
        if obj is not None:
            obj.destroy()
