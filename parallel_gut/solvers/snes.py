"""A PETSc SNES on a dolfinx residual form: the one Newton solver of the package.

The residual F(w) and its Jacobian (``ufl.derivative`` unless given) are assembled into
PETSc objects; Dirichlet rows follow the usual lifting convention (b = x - g on BC rows, so
the update drives the BC dofs to g). Every solver choice is a PETSc option under the
problem's prefix (``-mech_snes_type``, ``-mech_ksp_type``, ``-mech_pc_type``, ...); the code
only supplies defaults that the user's options override
(:func:`parallel_gut.solvers.options.set_defaults`).

Hooks let other parts of the model take part without reaching into SNES:
``before_iteration(state)`` runs before each Newton iteration (e.g. a contact search with
the pairing then frozen for that linearisation), and ``configure_pc(pc)`` sets up what needs
objects rather than options (fieldsplit index sets, near-nullspaces);
``before_evaluation(state)`` runs before every residual and Jacobian evaluation, once the
trial point is in ``state`` (e.g. moving contact partner points with the displacement), and
``after_jacobian_assembly(A)`` after every Jacobian assembly (e.g. adding a contact tangent
that UFL cannot express; it may add nonzeros). ``pc_addition`` is an
optional constant bilinear form added to the Jacobian in the preconditioning matrix only,
P = J + M (e.g. a pressure mass matrix for a Schur-complement preconditioner); the Krylov
operator stays the exact Jacobian.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.solvers import coo_assembly
from parallel_gut.solvers.options import set_defaults


@dataclass
class SolveResult:
    converged: bool
    reason: int
    newton_its: int
    krylov_its: int
    residual_norms: list = field(default_factory=list)
    retried_fresh_pc: bool = False

    @property
    def krylov_its_per_newton(self) -> float:
        return self.krylov_its / max(self.newton_its, 1)


class SNESProblem:
    """Newton (SNES) for F(state; test) = 0 with Dirichlet ``bcs``.

    Named apart from dolfinx's ``NonlinearProblem`` (a residual/Jacobian pair for dolfinx's
    own ``NewtonSolver``), whose API this class does not share."""

    def __init__(self, residual, state: fem.Function, bcs=(), jacobian=None, prefix="mech_",
                 defaults: dict | None = None, before_iteration=None, configure_pc=None,
                 pc_addition=None, before_evaluation=None, after_jacobian_assembly=None):
        self.state = state
        self.bcs = list(bcs)
        self.prefix = prefix
        if jacobian is None:
            jacobian = ufl.derivative(residual, state, ufl.TrialFunction(state.function_space))
        self.L = compat.form(residual)
        self.a = compat.form(jacobian)
        self.b = fem.petsc.create_vector(self.L)
        self.A = fem.petsc.create_matrix(self.a)
        self.x = compat.petsc_vec(state).copy()
        # Work vectors made once: a temporary per call would never be freed
        # (parallel_gut.solvers.objects).
        self._start = self.x.duplicate()                     # solve's restart point
        self._work = (self.x.duplicate(), self.b.duplicate())   # residual_norm's
        self._bc_values = self.x.duplicate()                 # _bcs_hold's
        self.P = self.M_pc = self._M_in_P = None
        self._P_nnz = None
        if pc_addition is not None:  # assembled once; BC rows/columns zero
            self.M_pc = fem.petsc.assemble_matrix(fem.form(pc_addition), bcs=self.bcs,
                                                  diagonal=0.0)
            self.M_pc.assemble()
            self.P = fem.petsc.create_matrix(self.a)
            fem.petsc.assemble_matrix(self.P, self.a, bcs=self.bcs)  # fixes P's pattern
            self.P.assemble()
        self.before_iteration = before_iteration
        self._before_evaluation = before_evaluation
        self._configure_pc = configure_pc
        self._nnz = None
        self._after_jacobian_assembly = after_jacobian_assembly
        set_defaults(prefix, {"snes_type": "newtonls", "snes_linesearch_type": "bt",
                              "snes_rtol": 1e-9, "snes_atol": 1e-10, "snes_max_it": 30,
                              "ksp_type": "preonly", "pc_type": "lu", **(defaults or {})})
        # package option: P = J + M follows J's pattern by array copies (0: row by row)
        self._reuse_pattern = PETSc.Options().getBool(prefix + "pmat_reuse_pattern", True)
        # package option: the Jacobian through PETSc's COO assembly (0: dolfinx's); forms it
        # cannot take keep dolfinx's (``jacobian_assembly`` says which, and why)
        self._assembly = coo_assembly.assembly(
            self.a, state.function_space, self.bcs,
            coo=PETSc.Options().getBool(prefix + "jacobian_coo", True))
        self.jacobian_assembly = self._assembly.name
        self.snes = snes = PETSc.SNES().create(state.function_space.mesh.comm)
        snes.setOptionsPrefix(prefix)
        snes.setFunction(self._residual, self.b)
        snes.setJacobian(self._jacobian, self.A, self.A if self.P is None else self.P)
        self._norms: list[float] = []
        self.fresh_pc_retries = 0       # solves repeated with a fresh preconditioner (solve)
        snes.setMonitor(lambda s, it, norm: self._norms.append(float(norm)))
        if configure_pc is not None:
            configure_pc(snes.getKSP().getPC())
        snes.setFromOptions()
        if before_iteration is not None:
            snes.setUpdate(lambda s, it: self.before_iteration(self.state))

    def _copy_in(self, x) -> None:
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        vec = compat.petsc_vec(self.state)
        x.copy(vec)
        vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)

    def _residual(self, snes, x, b) -> None:
        self._copy_in(x)
        if self._before_evaluation is not None:
            self._before_evaluation(self.state)
        with b.localForm() as local:
            local.set(0.0)
        fem.petsc.assemble_vector(b, self.L)
        if not self._bcs_hold(x):
            compat.apply_lifting(b, [self.a], [self.bcs], [x], -1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        compat.set_bc(b, self.bcs, x, -1.0)

    def _bcs_hold(self, x) -> bool:
        """Whether x has every Dirichlet value already: the lifting term A (g - x) is then
        zero, and dolfinx's apply_lifting (it packs all the Jacobian's coefficients and runs
        its kernel on the cells at the BC dofs: 2.9 ms of a 8 ms residual on the default
        scene) is skipped, the residual unchanged to the bit. Collective."""
        if not self.bcs:
            return True
        g = self._bc_values
        x.copy(g)
        compat.set_bc(g, self.bcs)
        holds = np.array_equal(g.getArray(readonly=True), x.getArray(readonly=True))
        return self.state.function_space.mesh.comm.allreduce(holds, op=MPI.LAND)

    def _jacobian(self, snes, x, A, P) -> None:
        self._copy_in(x)
        if self._before_evaluation is not None:
            self._before_evaluation(self.state)
        self._assembly.assemble(A)
        A.assemble()
        if self._after_jacobian_assembly is not None:
            self._after_jacobian_assembly(A)
            self._rebuild_pc_if_pattern_changed(A)
        if self.M_pc is not None and P.handle != A.handle:
            if self._reuse_pattern:
                self._update_pc_matrix(A, P)
            else:  # row by row, every time
                P.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
                A.copy(P, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
                P.axpy(1.0, self.M_pc, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)

    def _update_pc_matrix(self, A, P) -> None:
        """P = A + M_pc. A's pattern only grows (zeroEntries keeps it; a hook may add
        nonzeros), and P follows it: only when A's pattern changed is A copied into P row by
        row (DIFFERENT_NONZERO_PATTERN, which merges A's pattern into P's) and M_pc expanded
        into that pattern; otherwise both are plain array operations on equal patterns
        (SAME_NONZERO_PATTERN), not the row-by-row MatCopy/MatAXPY of every iteration."""
        same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
        nnz = A.getInfo()["nz_used"]          # global sum: the same decision on every rank
        if self._M_in_P is None or nnz != self._P_nnz or P.getInfo()["nz_used"] != nnz:
            P.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
            A.copy(P, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
            if self._M_in_P is not None:
                self._M_in_P.destroy()
            self._M_in_P = P.duplicate(copy=False)      # P's pattern, zero values
            self._M_in_P.axpy(1.0, self.M_pc,
                              structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
            self._P_nnz = nnz
        else:
            A.copy(P, structure=same)
        P.axpy(1.0, self._M_in_P, structure=same)

    def _rebuild_pc_if_pattern_changed(self, A) -> None:
        """A hook that added nonzeros changes A's pattern (the contact tangent merges its
        pattern by a MatAXPY that replaces A's internals): the PC is rebuilt, since
        PCFieldSplit (PETSc 3.22) would try to reuse its off-diagonal blocks ("Cannot reuse
        matrix. wrong number of nonzeros") and a factorisation would stay on the old
        matrix (silently wrong LU solves)."""
        nnz = A.getInfo()["nz_used"]          # global sum: the same decision on every rank
        changed = self._nnz is not None and nnz != self._nnz
        self._nnz = nnz
        if changed:
            pc = self.snes.getKSP().getPC()
            pc.reset()
            if self._configure_pc is not None:
                self._configure_pc(pc)
            pc.setFromOptions()

    def residual_norm(self) -> float:
        """||F|| at the current state (does not change the state)."""
        saved, b = self._work
        compat.petsc_vec(self.state).copy(saved)
        self._residual(self.snes, saved, b)
        norm = b.norm()
        saved.copy(compat.petsc_vec(self.state))
        return norm

    def solve(self, stop_below: float | None = None) -> SolveResult:
        """Newton from the current state; on failure the state is restored. ``stop_below``:
        an absolute residual norm at which this solve may stop too (a contact round after the
        first of a step needs only reach the step's own target, not rtol times its own,
        already small, starting residual).

        A lagged preconditioner (``snes_lag_preconditioner`` other than 1: rebuilt every
        n-th Jacobian, or never, -1, or once more, -2) can go stale within its lag when
        contact switches on or a stiff spring engages, and the Krylov solve then fails
        (DIVERGED_LINEAR_SOLVE) though Newton would converge. Such a solve is repeated once,
        before the caller sees a failure (so before any cut-back of its load), from the same
        start with the preconditioner rebuilt from the current Jacobian at every iteration
        (``retried_fresh_pc``, counted in ``fresh_pc_retries``; the counts add both
        attempts, the residual norms are the converged attempt's); the lag is put back for
        the next solves. With the preconditioner rebuilt at every Jacobian anyway (lag 1) a
        repeat would fail the same way, and the failure goes to the caller at once."""
        vec = compat.petsc_vec(self.state)
        vec.copy(self.x)
        start = self._start
        self.x.copy(start)
        result = self._newton(stop_below)
        lag_key = self.prefix + "snes_lag_preconditioner"
        lag = PETSc.Options().getInt(lag_key, 1)
        if result.reason == PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE and lag != 1:
            start.copy(self.x)
            self._copy_in(self.x)
            PETSc.Options().setValue(lag_key, 1)
            self.snes.setFromOptions()
            try:
                retry = self._newton(stop_below)
            finally:
                PETSc.Options().setValue(lag_key, lag)
                self.snes.setFromOptions()
            result = SolveResult(retry.converged, retry.reason,
                                 result.newton_its + retry.newton_its,
                                 result.krylov_its + retry.krylov_its,
                                 retry.residual_norms,
                                 retried_fresh_pc=True)
            self.fresh_pc_retries += 1
        self._copy_in(self.x if result.converged else start)
        return result

    def _newton(self, stop_below: float | None = None) -> SolveResult:
        self._norms = []
        rtol, atol, stol, max_it = self.snes.getTolerances()
        if stop_below is not None and stop_below > atol:
            self.snes.setTolerances(atol=stop_below)
        try:
            self.snes.solve(None, self.x)
        finally:
            self.snes.setTolerances(atol=atol)
        reason = self.snes.getConvergedReason()
        return SolveResult(reason > 0, reason, self.snes.getIterationNumber(),
                           self.snes.getLinearSolveIterations(), list(self._norms))
