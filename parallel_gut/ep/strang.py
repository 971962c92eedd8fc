"""The Strang splitting of M dU/dt + K U = M R(U) (``ep.scheme = "strang"``, the default).

Half a step of nodal RK4 reaction, one step of a PETSc TS for the diffusion (Crank-Nicolson
by default, its linear operator set up once per step size), half a step of reaction. The
diffusion step carries the two potentials only: the recovery variables do not diffuse, so
it leaves them exactly as they are (a TS of all four fields did twice the Krylov work to
reproduce them to its tolerance). The reaction half-steps are sub-stepped where the state
is too stiff for one RK4 step (:mod:`parallel_gut.ep.stiffness`). ``bench
ep-work-precision`` measured this scheme the cheapest at 1 % activation-time error
(docs/ep.md). PETSc options under ``-ep_split_``.
"""
from __future__ import annotations

import math

from petsc4py import PETSc

from parallel_gut.ep.integrator_base import IntegratorBase, LinearPart, make_ts
from parallel_gut.ep.model import FIELDS, POTENTIALS, Electrophysiology
from parallel_gut.ep.stiffness import (MAX_REACTION_SUBSTEPS, REACTION_SAFETY, RK4_REAL_LIMIT,
                                       first_nonfinite_field, reaction_stiffness, state_note)
from parallel_gut.failures import NumericalFailure
from parallel_gut.solvers import options
from parallel_gut.timing import Timer


class StrangIntegrator(IntegratorBase):
    """Strang splitting R(dt/2) . D(dt) . R(dt/2): nodal RK4 for the reaction, one step of a
    PETSc TS (Crank-Nicolson by default, ``-ep_split_ts_type``) for the diffusion, whose
    linear operator shift*M + K is set up once per step size."""

    def __init__(self, ep: Electrophysiology, prefix: str = "ep_split_",
                 timer: Timer | None = None):
        super().__init__(ep, timer)
        self.dt = ep.cfg.dt_s
        # CG to 1e-10: looser (1e-6 took 40 % fewer iterations, the state 4e-7 off after
        # 60 s, bench mechanics-levers) would make the answers depend on the ranks' block
        # Jacobi at about that level, and they agree from 1 to N ranks to 1e-8 now
        options.set_defaults(prefix, {"ts_type": "cn", "ts_adapt_type": "none",
                                      "ksp_type": "cg", "ksp_rtol": 1e-10})
        self.ts = ts = make_ts(ep.domain.comm, prefix, self.dt)
        self.linear = linear = LinearPart(ep.M_potentials, ep.K_potentials)
        self.potentials = ep.M_potentials.createVecRight()   # (u_s, u_i) per node
        ts.setProblemType(PETSc.TS.ProblemType.LINEAR)
        ts.setIFunction(linear.ifunction, self.potentials.duplicate())
        ts.setIJacobian(linear.ijacobian, linear.J, linear.J)
        ts.setFromOptions()
        self.diffusion_ts_type = ts.getType()
        self.linear_its = 0
        #: reaction half-steps that had to be sub-stepped for stability, the most sub-steps
        #: one of them took, and the largest stiffness rho seen (see reaction_stiffness)
        self.shortened_steps = 0
        self.max_substeps = 1
        self.max_stiffness = 0.0
        self._stiffness_at = None   # (t, rho) of the state the last step ended with

    def _react(self, t, U, h):
        R = self.ep.reaction
        k1 = R(t, U)
        k2 = R(t + 0.5 * h, U + 0.5 * h * k1)
        k3 = R(t + 0.5 * h, U + 0.5 * h * k2)
        k4 = R(t + h, U + h * k3)
        return U + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _react_stable(self, t, U0, h, rho0):
        """RK4 over ``h`` in as many equal sub-steps n as keep h/n * rho within
        REACTION_SAFETY * RK4_REAL_LIMIT, rho the stiffness at the start (``rho0``) and at the
        end of the step (inspected after it, one Allreduce: a step that ends stiffer or
        non-finite is redone with more sub-steps). n = 1 is the plain RK4 step, bit for bit.
        Returns (U, rho at the end)."""
        comm = self.ep.domain.comm
        limit = REACTION_SAFETY * RK4_REAL_LIMIT
        n = max(1, math.ceil(h * rho0 / limit))
        U = U0
        while True:
            if n > MAX_REACTION_SUBSTEPS:
                field = first_nonfinite_field(comm, U, default="reaction stiffness")
                why = f"non-finite {field}" if field in FIELDS else "still too stiff"
                raise NumericalFailure(
                    f"ep: the explicit (RK4) reaction step h = {h:g} s from t = {t:g} s cannot "
                    f"be made stable ({why} with {MAX_REACTION_SUBSTEPS} sub-steps; "
                    f"stability limit about "
                    f"{RK4_REAL_LIMIT / max(rho0, 1e-300):.3g} s = 2.785/|lambda| at the start, "
                    f"|lambda| <= {rho0:.3g} 1/s); end state: {state_note(self.ep, U, comm)}",
                    step="ep", time_s=t + h, quantity=field)
            if n == 1:
                U = self._react(t, U0, h)
            else:
                U, sub = U0, h / n
                for i in range(n):
                    U = self._react(t + i * sub, U, sub)
            rho, bad = reaction_stiffness(self.ep, U, comm)
            if not bad and h / n * rho <= limit:
                break
            n = 4 * n if bad else max(2 * n, math.ceil(h * max(rho, rho0) / limit))
        if n > 1:
            self.shortened_steps += 1
            self.max_substeps = max(self.max_substeps, n)
        self.max_stiffness = max(self.max_stiffness, rho0, rho)
        return U, rho

    def _start_stiffness(self) -> float:
        """The stiffness of the current state: remembered from the end of the last step, or
        inspected (a restored state); a non-finite state is a NumericalFailure."""
        if self._stiffness_at is not None and self._stiffness_at[0] == self.t:
            return self._stiffness_at[1]
        comm = self.ep.domain.comm
        U = self.ep.owned(self.x)
        rho, bad = reaction_stiffness(self.ep, U, comm)
        if bad:
            field = first_nonfinite_field(comm, U)
            raise NumericalFailure(f"non-finite {field} in the EP state at t = {self.t:g} s",
                                   step="ep", time_s=self.t, quantity=field)
        return rho

    def step(self, dt: float) -> None:
        ep = self.ep
        comm = ep.domain.comm
        U, rho = self._react_stable(self.t, ep.owned(self.x).copy(), 0.5 * dt,
                                    self._start_stiffness())
        potentials = self.potentials.array.reshape(-1, len(POTENTIALS))
        potentials[:] = U[:, POTENTIALS]
        self.ts.setTime(self.t)
        self.ts.setTimeStep(dt)
        self.ts.setMaxTime(self.t + dt)
        self.ts.setStepNumber(0)
        try:
            self.ts.solve(self.potentials)
        except PETSc.Error as err:
            self.x.array[:] = self._take_potentials(U).ravel()   # the state the messages read
            raise NumericalFailure(
                f"ep: the diffusion step from t = {self.t:g} s failed (PETSc error {err.ierr}); "
                f"state: {state_note(ep, self.x, comm)}", step="ep", time_s=self.t + dt,
                quantity=first_nonfinite_field(comm, ep.owned(self.x))) from None
        if self.ts.getConvergedReason() < 0:
            self.x.array[:] = self._take_potentials(U).ravel()
            raise NumericalFailure(
                f"ep: the diffusion step from t = {self.t:g} s failed (TS converged reason "
                f"{self.ts.getConvergedReason()})", step="ep", time_s=self.t + dt,
                quantity=first_nonfinite_field(comm, ep.owned(self.x)))
        self.linear_its += self.ts.getKSPIterations()
        U, rho = self._react_stable(self.t + 0.5 * dt, self._take_potentials(U), 0.5 * dt, rho)
        self.x.array[:] = U.ravel()
        self.t += dt
        self._stiffness_at = (self.t, rho)
        self._post_step(self.t)

    def _take_potentials(self, U):
        """The (n, 4) state U with the diffusion step's potentials put in (in place)."""
        U[:, POTENTIALS] = self.potentials.array_r.reshape(-1, len(POTENTIALS))
        return U

    def _advance_to(self, t_end: float) -> None:
        while self.t < t_end - 1e-12:
            # a last step shorter than dt/1000 would be a round-off artefact: stretch instead
            dt = t_end - self.t if t_end - self.t < 1.001 * self.dt else self.dt
            self.step(dt)

    def stats(self) -> dict:
        return {"scheme": "strang", "diffusion_ts_type": self.diffusion_ts_type,
                "steps": self.steps, "rejected": 0, "nonlinear_its": 0,
                "linear_its": self.linear_its, "wall_s": self.wall_s,
                "reaction": self.reaction_stats()}

    def reaction_stats(self) -> dict:
        """The explicit reaction's stability: half-steps sub-stepped (an EP step the
        integrator had to shorten), the most sub-steps, the largest stiffness rho seen and
        the EP dt at which a plain RK4 half-step would reach the stability limit there."""
        rho = self.max_stiffness
        return {"shortened_steps": self.shortened_steps, "max_substeps": self.max_substeps,
                "max_stiffness_1_s": rho,
                "rk4_dt_limit_s": 2.0 * RK4_REAL_LIMIT / rho if rho > 0 else None,
                "substep_above_dt_s": 2.0 * REACTION_SAFETY * RK4_REAL_LIMIT / rho
                if rho > 0 else None}
