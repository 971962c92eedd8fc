"""The monolithic PETSc TS integrator of M dU/dt + K U = M R(U).

With ``arkimex`` (``ep.scheme = "ts"``, ``ep.ts_type`` default) the diffusion is implicit and
the reaction explicit: ARKIMEX adds the explicit part to the state as if the mass matrix were
the identity, which the nodal reaction R is, and its Jacobian shift*M + K is a constant
linear operator. Any implicit type (``beuler``, ``cn``, ``theta``, ``bdf``...) takes the whole
system implicitly, Newton Jacobian shift*M + K - M diag(dR/dU). Explicit types are refused:
they cannot carry the stiff diffusion. PETSc options under ``-ep_``.
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from parallel_gut.ep.integrator_base import IntegratorBase, LinearPart, make_ts
from parallel_gut.ep.model import Electrophysiology
from parallel_gut.ep.stiffness import (ERK2_REAL_LIMIT, first_nonfinite_field,
                                       reaction_stiffness, state_note)
from parallel_gut.failures import NumericalFailure
from parallel_gut.solvers import options
from parallel_gut.timing import Timer

EXPLICIT_TS_TYPES = {"euler", "rk", "ssp", "mprk"}


class TSIntegrator(IntegratorBase):
    """PETSc TS on M dU/dt + K U = M R(U); the TS type decides IMEX vs fully implicit."""

    def __init__(self, ep: Electrophysiology, prefix: str = "ep_", timer: Timer | None = None):
        super().__init__(ep, timer)
        cfg = ep.cfg
        options.set_defaults(prefix, {
            "ts_type": cfg.ts_type,
            "ts_arkimex_type": "l2",  # M != I needs l2/ars122 (docs)
            "ts_adapt_type": "basic" if cfg.adaptive else "none",
            "ts_rtol": cfg.rtol,
            "ts_atol": cfg.atol,
            "ts_max_snes_failures": -1,
            "ts_max_reject": 50,
            "ksp_rtol": 1e-10})
        self.adaptive = PETSc.Options().getString(f"{prefix}ts_adapt_type") != "none"
        self.dt = cfg.dt_s
        self.ts = ts = make_ts(ep.domain.comm, prefix, cfg.dt_s)
        ts.setFromOptions()
        self.ts_type = ts.getType()
        if self.ts_type in EXPLICIT_TS_TYPES:
            raise ValueError(f"-{prefix}ts_type {self.ts_type}: explicit types cannot carry "
                             "the stiff diffusion; use arkimex or an implicit type")
        if self.ts_type == PETSc.TS.Type.ARKIMEX:
            # Diffusion implicit (a constant SPD operator), reaction explicit.
            options.set_defaults(prefix, {"ksp_type": "cg"})
            self.linear = linear = LinearPart(ep.M, ep.K)
            self.J = linear.J
            ts.setProblemType(PETSc.TS.ProblemType.LINEAR)
            ts.setIFunction(linear.ifunction, self.x.duplicate())
            ts.setIJacobian(linear.ijacobian, self.J, self.J)
            ts.setRHSFunction(self._rhs_reaction, self.x.duplicate())
        else:
            # Jacobian M (shift I - dR/dU) + K: M times a block-diagonal matrix, whose
            # product has full 4x4 node blocks; K's pattern is a subset of it.
            self._block = self._block_diagonal(ep)
            self._fill_blocks(np.broadcast_to(np.eye(4), (ep.n_owned, 4, 4)))
            self._MB = ep.M.matMult(self._block)
            self.J = self._MB.duplicate(copy=True)
            self._tmp = self.x.duplicate()
            ts.setProblemType(PETSc.TS.ProblemType.NONLINEAR)
            ts.setIFunction(self._ifunction_full, self.x.duplicate())
            ts.setIJacobian(self._ijacobian_full, self.J, self.J)
        ts.setFromOptions()
        ts.setPostStep(lambda ts_: self._post_step(ts_.getTime()))

    def _rhs_reaction(self, ts, t, x, g):
        # Identity-mass form, as ARKIMEX adds G to the state: M dU/dt + K U = M R(U).
        g.array[:] = self.ep.reaction(t, self.ep.owned(x)).ravel()

    def _ifunction_full(self, ts, t, x, xdot, f):
        self._tmp.array[:] = xdot.array_r - self.ep.reaction(t, self.ep.owned(x)).ravel()
        self.ep.M.mult(self._tmp, f)
        self.ep.K.multAdd(x, f, f)

    @staticmethod
    def _block_diagonal(ep):
        n = ep.n_owned
        comm = ep.domain.comm
        B = PETSc.Mat().createAIJ(((4 * n, PETSc.DETERMINE), (4 * n, PETSc.DETERMINE)),
                                  bsize=4, nnz=(4, 0), comm=comm)
        r0 = ep.M.getOwnershipRange()[0] // 4
        B.setLGMap(PETSc.LGMap().create(np.arange(r0, r0 + n, dtype=PETSc.IntType), bsize=4,
                                        comm=comm))
        B.setUp()
        return B

    def _fill_blocks(self, blocks: np.ndarray) -> None:
        idx = np.arange(len(blocks) + 1, dtype=PETSc.IntType)
        self._block.setValuesBlockedLocalCSR(idx, idx[:-1], np.ascontiguousarray(blocks).reshape(-1))
        self._block.assemble()

    def _ijacobian_full(self, ts, t, x, xdot, shift, A, P):
        ep = self.ep
        blocks = -ep.reaction_jacobian(ep.owned(x))
        blocks[:, np.arange(4), np.arange(4)] += shift
        self._fill_blocks(blocks)
        self._MB = ep.M.matMult(self._block, self._MB)   # M (shift I - dR/dU)
        self._MB.copy(A, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        A.axpy(1.0, ep.K, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        return True

    def _current_dt(self) -> float:
        return self.ts.getTimeStep()

    def _set_time(self, t: float, dt: float) -> None:
        self.t = t
        self.ts.setTime(t)
        self.ts.setTimeStep(dt)

    def _advance_to(self, t_end: float) -> None:
        comm = self.ep.domain.comm
        if self.ts_type == PETSc.TS.Type.ARKIMEX and not self.adaptive:
            # The reaction is explicit: refuse a fixed step beyond its stability limit.
            rho, bad = reaction_stiffness(self.ep, self.ep.owned(self.x), comm)
            if not bad and self.dt * rho > ERK2_REAL_LIMIT:
                raise NumericalFailure(
                    f"ep: the explicit reaction of ARKIMEX cannot be stable at the fixed step "
                    f"dt = {self.dt:g} s: its limit at t = {self.t:g} s is about "
                    f"{ERK2_REAL_LIMIT / rho:.3g} s (2/|lambda|, |lambda| <= {rho:.3g} 1/s); "
                    "use a smaller ep.dt_s, the adaptive step or ep.scheme = 'strang'",
                    step="ep", time_s=self.t, quantity="ep.dt_s")
        self.ts.setMaxTime(t_end)
        try:
            self.ts.solve(self.x)
        except PETSc.Error as err:
            raise NumericalFailure(
                f"ep: PETSc TS failed between t = {self.t:g} and {t_end:g} s "
                f"(PETSc error {err.ierr}); state: {state_note(self.ep, self.x, comm)}",
                step="ep", time_s=self.ts.getTime(),
                quantity=first_nonfinite_field(comm, self.ep.owned(self.x))) from None
        if not self.adaptive:
            # MATCHSTEP shortens the last step to land on t_end and keeps it: restore.
            self.ts.setTimeStep(self.dt)
        reason = self.ts.getConvergedReason()
        if reason < 0:
            raise NumericalFailure(
                f"ep: time integration failed at t = {self.ts.getTime():.4g} s "
                f"(TS converged reason {reason})", step="ep", time_s=self.ts.getTime(),
                quantity=first_nonfinite_field(comm, self.ep.owned(self.x)))
        self.t = self.ts.getTime()

    def stats(self) -> dict:
        return {"scheme": self.ts_type, "steps": self.steps,
                "rejected": self.ts.getStepRejections(),
                "nonlinear_its": self.ts.getSNESIterations(),
                "linear_its": self.ts.getKSPIterations(), "wall_s": self.wall_s}
