r"""Time integrators of the EP system M dU/dt + K U = M R(U) (:mod:`parallel_gut.ep.model`).

All of them solve the same semi-discrete system, so they converge to the same discrete
solution and can be compared on equal terms:

* Strang splitting (``ep.scheme = "strang"``, the default): half a step of nodal RK4
  reaction, one Crank-Nicolson step of a PETSc TS for the diffusion (its linear operator set
  up once per step size), half a step of reaction. ``bench ep-work-precision`` measured it
  the cheapest at 1 % activation-time error (docs/ep.md has the figures).
* PETSc TS, ``arkimex`` (``ep.scheme = "ts"``): diffusion implicit, reaction explicit. ARKIMEX adds the
  explicit part to the state as if the mass matrix were the identity, which the nodal
  reaction R is; its Jacobian shift*M + K is a constant linear operator.
* PETSc TS, any implicit type (``beuler``, ``cn``, ``theta``, ``bdf``...): the whole system
  implicit, Newton Jacobian shift*M + K - M diag(dR/dU).

Solver settings are PETSc options under ``-ep_`` (TS) and ``-ep_split_`` (the splitting's
diffusion TS); the defaults below go through :func:`parallel_gut.solvers.options.set_defaults`,
so the command line wins. Integration time is the phase ``ep.advance`` of a
:class:`parallel_gut.timing.Timer`.
"""
from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut.ep.activation_times import ActivationRecorder
from parallel_gut.ep.model import FIELDS, Electrophysiology
from parallel_gut.io import checkpoint
from parallel_gut.failures import NumericalFailure
from parallel_gut.solvers import options
from parallel_gut.timing import Timer

EXPLICIT_TS_TYPES = {"euler", "rk", "ssp", "mprk"}
PHASE = "ep.advance"

#: |h lambda| at which classical RK4 stops being stable on the negative real axis
RK4_REAL_LIMIT = 2.785
#: |h lambda| at which the explicit part of ARKIMEX (2 stages) stops being stable
ERK2_REAL_LIMIT = 2.0
#: fraction of the RK4 limit a reaction (sub-)step may use: margin for the state changing
#: within the step and for the bound's estimate. At the default dt (0.1 s, half-steps of
#: 0.05 s) h * rho stays below 0.7 in the scenes measured (docs/stability.md), far from this.
REACTION_SAFETY = 0.5
#: most sub-steps of one reaction half-step before the step is given up as non-finite
MAX_REACTION_SUBSTEPS = 1024


def jacobian_norm_bound(ep: Electrophysiology, U: np.ndarray) -> float:
    """An upper bound of max over the nodes of || dR/dU ||_inf (the largest row sum of
    |ep.reaction_jacobian(U)|) from the ranges of u_s and u_i alone, in closed form: only the
    diagonal entries k u (u - a)(1 - u)' + c of the two potentials depend on the state, and
    a parabola's modulus over an interval peaks at an end or at the vertex. About 30 times
    cheaper than evaluating the Jacobian at every node (tests/test_stability.py checks the
    bound against reaction_jacobian)."""
    if not len(U):
        return 0.0
    cfg, smc, icc = ep.cfg, ep.cfg.smc, ep.cfg.icc

    def peak(layer, u, c):
        lo, hi = float(np.min(u)), float(np.max(u))
        vertex = (1.0 + layer.a) / 3.0
        points = [lo, hi] + ([vertex] if lo < vertex < hi else [])
        return max(abs(layer.k * (-3 * v * v + 2 * (1 + layer.a) * v - layer.a) + c)
                   for v in points)

    rows = [peak(smc, U[:, 0], ep.c_s) + 1.0 + abs(ep.c_s),
            cfg.eps_smc * (abs(smc.lam) + 1.0),
            abs(ep.c_i) + peak(icc, U[:, 2], -ep.c_i) + 1.0,
            float(np.max(ep.eps_icc, initial=0.0)) * (abs(icc.lam) + 1.0)]
    return max(rows)


def reaction_stiffness(ep: Electrophysiology, U: np.ndarray, comm) -> tuple[float, int]:
    """(rho, non-finite count) over all ranks: rho bounds the infinity norm of dR/dU at the
    owned states U (n, 4) (:func:`jacobian_norm_bound`), hence the reaction's spectral
    radius (Gershgorin), so that an explicit step h is stable where h * rho stays within its
    real-axis limit; and the number of NaN/Inf values of U. One Allreduce."""
    bad = np.count_nonzero(~np.isfinite(U))
    rho = jacobian_norm_bound(ep, U) if not bad else 0.0
    local = np.array([rho, float(bad)])
    total = np.empty_like(local)
    comm.Allreduce(local, total, op=MPI.MAX)
    return float(total[0]), int(total[1])


def _first_nonfinite_field(comm, U: np.ndarray, default: str = FIELDS[0]) -> str:
    """The first EP field with a NaN/Inf on any rank (``default`` if none); collective."""
    local = np.array([np.count_nonzero(~np.isfinite(U[:, i])) for i in range(U.shape[1])])
    total = np.empty_like(local)
    comm.Allreduce(local, total, op=MPI.SUM)
    bad = np.flatnonzero(total)
    return FIELDS[bad[0]] if len(bad) else default


class _Integrator:
    """Shared bookkeeping: state vector, time, step counters, post-step recorders.

    ``advance(t_end)`` stops at the stimulus switching times on its way, so that no step
    straddles a discontinuity of I_stim (which would cost every scheme an order)."""

    def __init__(self, ep: Electrophysiology, timer: Timer | None = None):
        self.ep = ep
        self.timer = timer if timer is not None else Timer(ep.domain.comm)
        self.x = ep.M.createVecRight()
        self.x.array[:] = ep.owned(ep.state.x.array).ravel()
        self.t = 0.0
        self.steps = 0
        self.activation = ActivationRecorder(ep)
        self.activation.update(0.0, ep.owned(self.x)[:, 0])
        st = ep.cfg.stimulus
        self.breakpoints = sorted({st.start_s, st.start_s + st.duration_s}) if st.amplitude else []

    def _post_step(self, t: float) -> None:
        self.steps += 1
        self.activation.update(t, self.ep.owned(self.x)[:, 0])

    def sync(self) -> None:
        """Copy the integrator's state into ``ep.state`` (with ghosts)."""
        self.ep.set_state(self.ep.owned(self.x))

    def checkpoint(self) -> tuple[dict, dict]:
        """(owned arrays as checkpoint Fields on the EP space, scalars) that :meth:`restore`
        needs to continue exactly, on this partition or another."""
        arrays, meta = self.activation.state()
        arrays = {**arrays, "ep_state": checkpoint.on_dofs(self.x.array_r.copy(), self.ep.V)}
        meta = {**meta, "t": self.t, "steps": self.steps, "dt": self._current_dt()}
        return arrays, meta

    def restore(self, arrays, meta: dict) -> None:
        """From :meth:`checkpoint`'s arrays or a checkpoint read back (io.checkpoint)."""
        self.x.array[:] = checkpoint.restored(arrays, "ep_state", self.ep.V)
        self.activation.restore(arrays, meta)
        self.steps = meta["steps"]
        self._set_time(meta["t"], meta["dt"])
        self.sync()

    def _current_dt(self) -> float:
        return self.dt

    def _set_time(self, t: float, dt: float) -> None:
        self.t, self.dt = t, dt

    def advance(self, t_end: float) -> None:
        """Integrate to ``t_end`` exactly (timed as the phase ``ep.advance``)."""
        st = self.ep.cfg.stimulus
        with self.timer.phase(PHASE):
            for stop in [b for b in self.breakpoints if self.t + 1e-12 < b < t_end] + [t_end]:
                if stop > self.t + 1e-12:
                    middle = 0.5 * (self.t + stop)
                    self.ep.stimulus_on = st.start_s <= middle < st.start_s + st.duration_s
                    self._advance_to(stop)

    @property
    def wall_s(self) -> float:
        """Wall time spent in :meth:`advance` (on this timer's phase ``ep.advance``)."""
        return self.timer.total(PHASE)


class _LinearPart:
    """F = M xdot + K x and its Jacobian shift*M + K, rebuilt only when the shift changes."""

    def __init__(self, ep: Electrophysiology):
        self.M, self.K = ep.M, ep.K
        self.J = ep.M.duplicate(copy=True)
        self._shift = None

    def ifunction(self, ts, t, x, xdot, f):
        self.M.mult(xdot, f)
        self.K.multAdd(x, f, f)

    def ijacobian(self, ts, t, x, xdot, shift, A, P):
        if shift != self._shift:
            same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
            self.K.copy(A, structure=same)
            A.axpy(shift, self.M, structure=same)
            self._shift = shift
        return True


def _make_ts(comm, prefix: str, dt: float) -> PETSc.TS:
    ts = PETSc.TS().create(comm)
    ts.setOptionsPrefix(prefix)
    ts.setTimeStep(dt)
    ts.setTime(0.0)
    ts.setMaxSteps(10**9)
    ts.setExactFinalTime(PETSc.TS.ExactFinalTime.MATCHSTEP)
    return ts


class TSIntegrator(_Integrator):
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
        self.ts = ts = _make_ts(ep.domain.comm, prefix, cfg.dt_s)
        ts.setFromOptions()
        self.ts_type = ts.getType()
        if self.ts_type in EXPLICIT_TS_TYPES:
            raise ValueError(f"-{prefix}ts_type {self.ts_type}: explicit types cannot carry "
                             "the stiff diffusion; use arkimex or an implicit type")
        if self.ts_type == PETSc.TS.Type.ARKIMEX:
            # Diffusion implicit (a constant SPD operator), reaction explicit.
            options.set_defaults(prefix, {"ksp_type": "cg"})
            linear = _LinearPart(ep)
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
                f"(PETSc error {err.ierr}); state: {_state_note(self.ep, self.x, comm)}",
                step="ep", time_s=self.ts.getTime(),
                quantity=_first_nonfinite_field(comm, self.ep.owned(self.x))) from None
        if not self.adaptive:
            # MATCHSTEP shortens the last step to land on t_end and keeps it: restore.
            self.ts.setTimeStep(self.dt)
        reason = self.ts.getConvergedReason()
        if reason < 0:
            raise NumericalFailure(
                f"ep: time integration failed at t = {self.ts.getTime():.4g} s "
                f"(TS converged reason {reason})", step="ep", time_s=self.ts.getTime(),
                quantity=_first_nonfinite_field(comm, self.ep.owned(self.x)))
        self.t = self.ts.getTime()

    def stats(self) -> dict:
        return {"scheme": self.ts_type, "steps": self.steps,
                "rejected": self.ts.getStepRejections(),
                "nonlinear_its": self.ts.getSNESIterations(),
                "linear_its": self.ts.getKSPIterations(), "wall_s": self.wall_s}


class StrangIntegrator(_Integrator):
    """Strang splitting R(dt/2) . D(dt) . R(dt/2): nodal RK4 for the reaction, one step of a
    PETSc TS (Crank-Nicolson by default, ``-ep_split_ts_type``) for the diffusion, whose
    linear operator shift*M + K is set up once per step size."""

    def __init__(self, ep: Electrophysiology, prefix: str = "ep_split_",
                 timer: Timer | None = None):
        super().__init__(ep, timer)
        self.dt = ep.cfg.dt_s
        options.set_defaults(prefix, {"ts_type": "cn", "ts_adapt_type": "none",
                                      "ksp_type": "cg", "ksp_rtol": 1e-10})
        self.ts = ts = _make_ts(ep.domain.comm, prefix, self.dt)
        linear = _LinearPart(ep)
        ts.setProblemType(PETSc.TS.ProblemType.LINEAR)
        ts.setIFunction(linear.ifunction, self.x.duplicate())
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
                field = _first_nonfinite_field(comm, U, default="reaction stiffness")
                why = f"non-finite {field}" if field in FIELDS else "still too stiff"
                raise NumericalFailure(
                    f"ep: the explicit (RK4) reaction step h = {h:g} s from t = {t:g} s cannot "
                    f"be made stable ({why} with {MAX_REACTION_SUBSTEPS} sub-steps; "
                    f"stability limit about "
                    f"{RK4_REAL_LIMIT / max(rho0, 1e-300):.3g} s = 2.785/|lambda| at the start, "
                    f"|lambda| <= {rho0:.3g} 1/s); end state: {_state_note(self.ep, U, comm)}",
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
            field = _first_nonfinite_field(comm, U)
            raise NumericalFailure(f"non-finite {field} in the EP state at t = {self.t:g} s",
                                   step="ep", time_s=self.t, quantity=field)
        return rho

    def step(self, dt: float) -> None:
        ep = self.ep
        comm = ep.domain.comm
        U, rho = self._react_stable(self.t, ep.owned(self.x).copy(), 0.5 * dt,
                                    self._start_stiffness())
        self.x.array[:] = U.ravel()
        self.ts.setTime(self.t)
        self.ts.setTimeStep(dt)
        self.ts.setMaxTime(self.t + dt)
        self.ts.setStepNumber(0)
        try:
            self.ts.solve(self.x)
        except PETSc.Error as err:
            raise NumericalFailure(
                f"ep: the diffusion step from t = {self.t:g} s failed (PETSc error {err.ierr}); "
                f"state: {_state_note(ep, self.x, comm)}", step="ep", time_s=self.t + dt,
                quantity=_first_nonfinite_field(comm, ep.owned(self.x))) from None
        if self.ts.getConvergedReason() < 0:
            raise NumericalFailure(
                f"ep: the diffusion step from t = {self.t:g} s failed (TS converged reason "
                f"{self.ts.getConvergedReason()})", step="ep", time_s=self.t + dt,
                quantity=_first_nonfinite_field(comm, ep.owned(self.x)))
        self.linear_its += self.ts.getKSPIterations()
        U, rho = self._react_stable(self.t + 0.5 * dt, ep.owned(self.x).copy(), 0.5 * dt, rho)
        self.x.array[:] = U.ravel()
        self.t += dt
        self._stiffness_at = (self.t, rho)
        self._post_step(self.t)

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


def _state_note(ep: Electrophysiology, x, comm) -> str:
    """'max |u_s| = ..., N non-finite values' of a state (collective)."""
    U = ep.owned(x)
    finite = np.isfinite(U)
    local = np.array([np.max(np.abs(np.where(finite, U, 0.0)), initial=0.0),
                      float(np.count_nonzero(~finite))])
    total = np.empty_like(local)
    comm.Allreduce(local, total, op=MPI.MAX)
    return f"max |U| = {total[0]:.3g}, non-finite values on some rank: {int(total[1])}"


def make_integrator(ep: Electrophysiology, timer: Timer | None = None):
    """The time integrator chosen by ``ep.scheme``; an ``-ep_ts_type`` given by the user (on
    the command line, or by :func:`parallel_gut.solvers.options.temporary`) selects the
    monolithic TS scheme of that type even when the default is splitting."""
    if ep.cfg.scheme == "strang" and not options.user_gave("ep_ts_type"):
        return StrangIntegrator(ep, timer=timer)
    return TSIntegrator(ep, timer=timer)
