"""Freeing PETSc objects: explicitly, never by garbage collection.

petsc4py frees an object whose last Python reference goes only through PETSc's deferred
"garbage" of collective objects (``PETSc.garbage_cleanup``), and the duplicate of a
dolfinx (ghosted) vector not even then: on PETSc 3.18 (Debian 12) and 3.22 (Debian 13),
serially and on 2 ranks, every ``vec.copy()`` or ``vec.duplicate()`` left to go out of
scope stays allocated. A temporary made once per Newton iteration is then a leak that grows
with the run: before the work vectors of :class:`parallel_gut.solvers.snes.SNESProblem`
and the contact surface were made once, 30 repeated contact solves of the U-tube grew
memory by 19.4 MiB (``tests/test_mechanics_solvers.py::
test_repeated_contact_solves_do_not_grow_memory``), and the coarse mesentery scene by
0.13 MiB per Newton iteration (docs/accuracy.md). So a PETSc object needed again is made
once and kept; a one-off temporary is destroyed with :func:`destroy`, on every rank
(destroy is collective), as soon as it is no longer needed.
"""
from __future__ import annotations


def destroy(*objects) -> None:
    """Destroy the PETSc objects given (None is skipped); collective over their comms."""
    for obj in objects:
        if obj is not None:
            obj.destroy()
