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

import numpy as np
from petsc4py import PETSc

from parallel_gut.ep.activation_times import ActivationRecorder
from parallel_gut.ep.model import Electrophysiology
from parallel_gut.solvers import options
from parallel_gut.timing import Timer

EXPLICIT_TS_TYPES = {"euler", "rk", "ssp", "mprk"}
PHASE = "ep.advance"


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
        """(owned arrays, scalars) that :meth:`restore` needs to continue exactly."""
        arrays, meta = self.activation.state()
        arrays = {**arrays, "ep_state": self.x.array_r.copy()}
        meta = {**meta, "t": self.t, "steps": self.steps, "dt": self._current_dt()}
        return arrays, meta

    def restore(self, arrays: dict, meta: dict) -> None:
        self.x.array[:] = arrays["ep_state"]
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
        self.ts.setMaxTime(t_end)
        self.ts.solve(self.x)
        if not self.adaptive:
            # MATCHSTEP shortens the last step to land on t_end and keeps it: restore.
            self.ts.setTimeStep(self.dt)
        reason = self.ts.getConvergedReason()
        if reason < 0:
            raise RuntimeError(f"EP time integration failed at t = {self.ts.getTime():.4g} s "
                               f"(TS converged reason {reason})")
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

    def _react(self, t, U, h):
        R = self.ep.reaction
        k1 = R(t, U)
        k2 = R(t + 0.5 * h, U + 0.5 * h * k1)
        k3 = R(t + 0.5 * h, U + 0.5 * h * k2)
        k4 = R(t + h, U + h * k3)
        return U + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    def step(self, dt: float) -> None:
        ep = self.ep
        self.x.array[:] = self._react(self.t, ep.owned(self.x).copy(), 0.5 * dt).ravel()
        self.ts.setTime(self.t)
        self.ts.setTimeStep(dt)
        self.ts.setMaxTime(self.t + dt)
        self.ts.setStepNumber(0)
        self.ts.solve(self.x)
        if self.ts.getConvergedReason() < 0:
            raise RuntimeError(f"EP diffusion step failed at t = {self.t:.4g} s")
        self.linear_its += self.ts.getKSPIterations()
        self.x.array[:] = self._react(self.t + 0.5 * dt, ep.owned(self.x).copy(), 0.5 * dt).ravel()
        self.t += dt
        self._post_step(self.t)

    def _advance_to(self, t_end: float) -> None:
        while self.t < t_end - 1e-12:
            # a last step shorter than dt/1000 would be a round-off artefact: stretch instead
            dt = t_end - self.t if t_end - self.t < 1.001 * self.dt else self.dt
            self.step(dt)

    def stats(self) -> dict:
        return {"scheme": "strang", "diffusion_ts_type": self.diffusion_ts_type,
                "steps": self.steps, "rejected": 0, "nonlinear_its": 0,
                "linear_its": self.linear_its, "wall_s": self.wall_s}


def make_integrator(ep: Electrophysiology, timer: Timer | None = None):
    """The time integrator chosen by ``ep.scheme``; an ``-ep_ts_type`` given by the user (on
    the command line, or by :func:`parallel_gut.solvers.options.temporary`) selects the
    monolithic TS scheme of that type even when the default is splitting."""
    if ep.cfg.scheme == "strang" and not options.user_gave("ep_ts_type"):
        return StrangIntegrator(ep, timer=timer)
    return TSIntegrator(ep, timer=timer)
