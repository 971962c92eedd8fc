"""What every EP time integrator shares: the state vector, time and step count, the
post-step activation recorder, checkpoint/restore, and stopping at the stimulus's switching
times; the linear part M xdot + K x as a PETSc TS IFunction; a TS set up to land on given
times.

The schemes themselves are :class:`parallel_gut.ep.strang.StrangIntegrator` and
:class:`parallel_gut.ep.ts_integrator.TSIntegrator`; a subclass provides ``_advance_to(t)``
(integrate to ``t``, no stimulus switch in between) and ``stats()``. Times in s.
"""
from __future__ import annotations

from petsc4py import PETSc

from parallel_gut.ep.activation_times import ActivationRecorder
from parallel_gut.ep.model import Electrophysiology
from parallel_gut.io import checkpoint
from parallel_gut.timing import Timer

#: the timer phase of the integration (summary.json's ``phases``)
PHASE = "ep.advance"


class IntegratorBase:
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
        #: the scheme's linear part, when it keeps one (its operator cached per step size)
        self.linear: LinearPart | None = None

    def stiffness_changed(self) -> None:
        """``ep.K`` was re-assembled in place (the deformed wall's conduction): the cached
        operator shift*M + K is rebuilt at the next step."""
        if self.linear is not None:
            self.linear.invalidate()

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


#: relative change of the TS shift (~ 1/dt) below which the operator shift*M + K is kept:
#: the step that ends on an output or mechanics time is dt up to round-off, and rebuilding
#: the operator for it (and so the CG preconditioner) cost a PCSetUp at most steps
SHIFT_RTOL = 1e-10


class LinearPart:
    """F = M xdot + K x and its Jacobian shift*M + K, rebuilt only when the shift changes
    (by more than :data:`SHIFT_RTOL`: the residual keeps the exact shift, so a Newton step
    of this linear problem on an operator 1e-10 off converges to the same solution) or K
    does (:meth:`invalidate`: the deformed wall's conduction, ``ep.mef``)."""

    def __init__(self, M: PETSc.Mat, K: PETSc.Mat):
        self.M, self.K = M, K
        self.J = M.duplicate(copy=True)
        self._shift = None

    def invalidate(self) -> None:
        """K changed: rebuild the operator at the next :meth:`ijacobian`."""
        self._shift = None

    def ifunction(self, ts, t, x, xdot, f):
        self.M.mult(xdot, f)
        self.K.multAdd(x, f, f)

    def ijacobian(self, ts, t, x, xdot, shift, A, P):
        if self._shift is None or abs(shift - self._shift) > SHIFT_RTOL * abs(self._shift):
            same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
            self.K.copy(A, structure=same)
            A.axpy(shift, self.M, structure=same)
            self._shift = shift
        return True


def make_ts(comm, prefix: str, dt: float) -> PETSc.TS:
    ts = PETSc.TS().create(comm)
    ts.setOptionsPrefix(prefix)
    ts.setTimeStep(dt)
    ts.setTime(0.0)
    ts.setMaxSteps(10**9)
    ts.setExactFinalTime(PETSc.TS.ExactFinalTime.MATCHSTEP)
    return ts
