"""The mechanics' Newton-Krylov solver: the option presets, the (u, p) fieldsplit with the
rigid-body near-nullspace on u, and the SNES problem built from them.

The default linear solver is FGMRES preconditioned by a lower Schur-complement fieldsplit on
(u, p): algebraic multigrid on A (GAMG with the six rigid-body modes as near-nullspace; or
BoomerAMG), rebuilt at each solve's first Newton iteration and every third Jacobian after
it, with Eisenstat-Walker Krylov tolerances; and
for the Schur complement S = -zeta L - B A^-1 B^T the matrix
-zeta L - M_p / (2 mu) (M_p the pressure mass matrix, spectrally equivalent to S
independently of h; it enters only the preconditioning matrix). ``linear_solver = "direct"``
selects MUMPS LU, ``"fieldsplit-legacy"`` the configuration before issue 11 (BoomerAMG
rebuilt at every Newton iteration, FGMRES to 1e-8). Every choice is a ``-mech_*`` option
(see SOLVER_OPTIONS).
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.solvers import SNESProblem
from parallel_gut.solvers.options import replace_defaults

PREFIX = "mech_"

# Default PETSc options of the linear-solver presets (``-mech_<key>`` overrides any of them).
# Schur complement (lower factorisation) on (u, p): S is preconditioned by the (p, p) block of
# the preconditioning matrix, -zeta L - M_p/(2 mu), with SOR; the u block by one AMG V-cycle.
# The near-nullspace (rigid-body modes) is always attached to the u split, so any
# ``-mech_fieldsplit_u_pc_type gamg`` uses it.
_SCHUR = {
    "ksp_type": "fgmres", "ksp_rtol": 1e-8, "ksp_atol": 1e-12, "ksp_max_it": 1000,
    "ksp_gmres_restart": 200,
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "lower", "pc_fieldsplit_schur_precondition": "a11",
    "fieldsplit_u_ksp_type": "preonly",
    "fieldsplit_p_ksp_type": "preonly", "fieldsplit_p_pc_type": "sor",
}
_BOOMERAMG = {"fieldsplit_u_pc_type": "hypre", "fieldsplit_u_pc_hypre_type": "boomeramg"}
_GAMG = {"fieldsplit_u_pc_type": "gamg", "fieldsplit_u_pc_gamg_type": "agg",
         "fieldsplit_u_pc_gamg_threshold": 0.01, "fieldsplit_u_pc_gamg_square_graph": 1,
         "fieldsplit_u_mg_levels_ksp_type": "chebyshev",
         "fieldsplit_u_mg_levels_pc_type": "jacobi", "fieldsplit_u_mg_levels_ksp_max_it": 4}
# The default's V-cycle on u: plain (unsmoothed) aggregation and two Chebyshev sweeps per
# level. Smoothed prolongators made the coarse operators' Galerkin products (MatPtAP) 17 %
# of the coarse window's mechanics; unsmoothed ones and half the sweeps cost 45 % more
# FGMRES iterations for a cheaper mechanics: 1.31x over 170-180 s, 1.15x over the window
# (bench mechanics-levers: "before: smoothed aggregation, 4 sweeps"; docs/mechanics.md).
_GAMG_CHEAP_CYCLE = {"fieldsplit_u_pc_gamg_agg_nsmooths": 0,
                     "fieldsplit_u_mg_levels_ksp_max_it": 2}
# The fast Newton-Krylov loop (``bench mechanics-solvers`` measures each part with and
# without on the coarse mesentery window; docs/mechanics.md):
# - inexact Newton: Eisenstat-Walker forcing terms, starting at and capped at 1e-2
#   (PETSc's defaults 0.3/0.9 cost extra Newton iterations, and one Jacobian assembly
#   costs as much as 10-40 FGMRES iterations; a first one of 1e-3 cost 30 % more Krylov
#   iterations for no fewer Newton ones); the SNES still stops at the same snes_rtol/atol;
# - the preconditioner (AMG hierarchy, Schur blocks) rebuilt at the first Newton iteration
#   of every solve and at every third Jacobian after it (FGMRES always applies the current
#   Jacobian): one kept from the last solve's early iterates took 60-90 FGMRES iterations
#   for a step's first system, most of the Krylov work (1262 -> 860 iterations over
#   170-180 s at the same Newton count);
# - GAMG with the rigid-body modes on u: 2-4x cheaper per V-cycle than BoomerAMG's
#   defaults here, with as many iterations.
_FAST = {"snes_ksp_ew": 1, "snes_ksp_ew_rtol0": 1e-2, "snes_ksp_ew_rtolmax": 1e-2,
         "snes_lag_preconditioner": 3, "snes_lag_preconditioner_persists": 0}
# BoomerAMG for 3-D elasticity: HMIS coarsening, ext+i interpolation, strong threshold 0.5,
# at most 4 interpolation weights per row, nodal (3-component) coarsening.
_BOOMERAMG_ELASTICITY = {
    **_BOOMERAMG, "fieldsplit_u_pc_hypre_boomeramg_coarsen_type": "HMIS",
    "fieldsplit_u_pc_hypre_boomeramg_interp_type": "ext+i",
    "fieldsplit_u_pc_hypre_boomeramg_strong_threshold": 0.5,
    "fieldsplit_u_pc_hypre_boomeramg_P_max": 4,
    "fieldsplit_u_pc_hypre_boomeramg_nodal_coarsen": 1}
# What SNESProblem would default to anyway; named here so that switching presets in one
# process (tests, benchmarks) also resets them.
SNES_DEFAULTS = {"snes_type": "newtonls", "snes_linesearch_type": "bt", "snes_rtol": 1e-9,
                 "snes_atol": 1e-10, "snes_max_it": 30}
# ``pmat_reuse_pattern`` (package option, not PETSc's): the preconditioning matrix
# P = J + M_p follows J's pattern with array copies (see SNESProblem); 0 gives the
# row-by-row copy and AXPY of every Jacobian of the legacy configuration. ``jacobian_coo``
# (package option): the Jacobian's cell matrices put in by one MatSetValuesCOO
# (solvers/coo_assembly.py); 0 gives dolfinx's insertion, cell by cell.
#: MUMPS LU. Its workspace is its analysis' estimate plus ICNTL(14) %: the contact pattern
#: envelope's explicit zeros (contact.pattern_envelope_nodes) make the estimate short on P2
#: contact (dolfinx 0.9's MUMPS 5.7: INFOG(1) = -9 at the default 20 %, solved at 50 %)
DIRECT_LU = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
             "mat_mumps_icntl_14": 50}
SOLVER_OPTIONS = {
    "direct": DIRECT_LU,
    "fieldsplit": {**_SCHUR, **_GAMG, **_GAMG_CHEAP_CYCLE, **_FAST},
    "fieldsplit-boomeramg": {**_SCHUR, **_BOOMERAMG_ELASTICITY, **_FAST},
    "fieldsplit-gamg": {**_SCHUR, **_GAMG},
    # the default until issue 11: BoomerAMG with its defaults (the mesh-robust one in our
    # measurements: outer iterations per Newton step grew 1.09-1.18x per refinement on the
    # U-tube and a slab, against 1.14-1.40x for GAMG), rebuilt at every Newton iteration,
    # FGMRES to 1e-8 at every iteration
    "fieldsplit-legacy": {**_SCHUR, **_BOOMERAMG, "pmat_reuse_pattern": 0,
                          "jacobian_coo": 0},
}


def reason_name(reason: int) -> str:
    """The name of a SNES converged/diverged reason."""
    names = {getattr(PETSc.SNES.ConvergedReason, k): k for k in dir(PETSc.SNES.ConvergedReason)
             if k.startswith(("CONVERGED", "DIVERGED"))}
    return names.get(reason, str(reason))


def rigid_body_modes(is_u: PETSc.IS, coordinates: np.ndarray, comm) -> PETSc.NullSpace:
    """The six rigid-body modes (translations, then rotations about x, y, z), orthonormal, in
    the ordering of the index set ``is_u`` whose entries are (node, component) triples;
    ``coordinates``: (n_local_entries/3, 3)."""
    n = is_u.getLocalSize()
    vecs = []
    for k in range(6):
        vec = PETSc.Vec().createMPI((n, PETSc.DECIDE), comm=comm)
        a = np.zeros((n // 3, 3))
        if k < 3:
            a[:, k] = 1.0
        else:  # rotations about x, y, z
            i, j = [(1, 2), (2, 0), (0, 1)][k - 3]
            a[:, i], a[:, j] = -coordinates[:, j], coordinates[:, i]
        vec.setArray(a.ravel())
        vecs.append(vec)
    compat.orthonormalize(vecs)
    return PETSc.NullSpace().create(vectors=vecs, comm=comm)


def fieldsplit_index_sets(spaces, comm) -> tuple[PETSc.IS, PETSc.IS]:
    """(u, p) index sets of the owned dofs in the mixed numbering. Where each node's three
    components are consecutive in the sorted u numbering (checked here, not assumed), the u
    set gets block size 3 and the rigid-body modes as near-nullspace."""
    n_own, first = spaces.n_owned, spaces.first
    u_local = spaces.u_map[spaces.u_map < n_own]
    order = np.argsort(u_local)
    is_u = PETSc.IS().createGeneral((u_local[order] + first).astype(PETSc.IntType), comm=comm)
    p_local = np.sort(spaces.p_map[spaces.p_map < n_own])
    is_p = PETSc.IS().createGeneral((p_local + first).astype(PETSc.IntType), comm=comm)
    triples = order.reshape(-1, 3) if len(order) % 3 == 0 else None
    if triples is not None and np.all(triples % 3 == [0, 1, 2]) and np.all(
            triples // 3 == triples[:, :1] // 3) and np.all(
            np.diff(u_local[order].reshape(-1, 3), axis=1) == 1):
        is_u.setBlockSize(3)
        coordinates = spaces.V.tabulate_dof_coordinates()[triples[:, 0] // 3]
        is_u.compose("nearnullspace", rigid_body_modes(is_u, coordinates, comm))
    return is_u, is_p


class FieldSplit:
    """``configure_pc`` of the SNES problem: sets the (u, p) splits on the PC (again after
    a PC rebuild); ``index_sets`` holds the last ones."""

    def __init__(self, spaces, comm):
        self.spaces, self.comm = spaces, comm
        self.index_sets = None

    def __call__(self, pc: PETSc.PC) -> None:
        is_u, is_p = fieldsplit_index_sets(self.spaces, self.comm)
        pc.setType("fieldsplit")
        pc.setFieldSplitIS(("u", is_u), ("p", is_p))
        self.index_sets = (is_u, is_p)


def snes_problem(forms, state, bcs, spaces, linear_solver: str, prefix: str = PREFIX,
                 newton_rtol: float = SNES_DEFAULTS["snes_rtol"],
                 **hooks) -> tuple[SNESProblem, FieldSplit | None]:
    """The SNES problem for ``forms`` (:class:`~parallel_gut.mechanics.forms.MechanicsForms`)
    with the ``linear_solver`` preset and ``newton_rtol`` as defaults; with a fieldsplit PC
    (by the preset or the user's ``-<prefix>pc_type``), the splits and the pressure mass in
    the preconditioner."""
    defaults = {**SNES_DEFAULTS, "snes_rtol": newton_rtol, **SOLVER_OPTIONS[linear_solver]}
    replace_defaults(prefix, defaults)
    fieldsplit = None
    if PETSc.Options().getString(prefix + "pc_type", "") == "fieldsplit":
        fieldsplit = FieldSplit(spaces, state.function_space.mesh.comm)
    problem = SNESProblem(
        forms.residual, state, bcs, jacobian=forms.jacobian, prefix=prefix, defaults=defaults,
        configure_pc=fieldsplit, pc_addition=forms.pressure_mass if fieldsplit else None,
        **hooks)
    return problem, fieldsplit
