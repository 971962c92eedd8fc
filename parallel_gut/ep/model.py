r"""Two-layer slow-wave electrophysiology (paper Sec. 2.2, Table A.1), time in s.

Four fields per node, interleaved in one blocked P1 space: SMC potential u_s and recovery
v_s, ICC potential u_i and recovery v_i,

    du_s/dt = k_s u_s (u_s - a_s)(1 - u_s) - v_s + c_s (u_s - u_i) + div(D_s grad u_s)
    dv_s/dt = eps_s (lam_s (u_s - beta_s) - v_s)
    du_i/dt = k_i u_i (u_i - a_i)(1 - u_i) - v_i + c_i (u_s - u_i) + div(D_i grad u_i) + I_stim
    dv_i/dt = eps_i(s) (lam_i (u_i - beta_i) - v_i)

with c_s = -D_si, c_i = +D_is for the diffusive coupling (default) or c_s = +D_si,
c_i = -D_is for the signs as printed (``ep.coupling = "paper"``, see docs/model.md); eps_i
falls linearly in the arc length s; D_s and D_i carry zone factors (hernia, adhesion).

Semi-discretisation: consistent P1 mass matrix M, stiffness K, and the reaction R evaluated
at the nodes ("interpolated reaction"): M dU/dt + K U = M R(U). Every time integrator below
solves this same ODE system, so they converge to the same discrete solution and can be
compared on equal terms:

* Strang splitting (``ep.scheme = "strang"``, the default): half a step of nodal RK4
  reaction, one Crank-Nicolson step of a PETSc TS for the diffusion (its linear operator set
  up once per step size), half a step of reaction. ``bench ep-work-precision`` measured it
  the cheapest at 1 % activation-time error (docs/ep.md has the figures).
* PETSc TS, ``arkimex`` (``ep.scheme = "ts"``): diffusion implicit, reaction explicit. ARKIMEX adds the
  explicit part to the state as if the mass matrix were the identity, which the nodal
  reaction R is; its Jacobian shift*M + K is a constant linear operator.
* PETSc TS, any implicit type (``beuler``, ``cn``, ``theta``, ``bdf``...): the whole system
  implicit, Newton Jacobian shift*M + K - M diag(dR/dU).
"""
from __future__ import annotations

import time as _time

import numpy as np
import ufl
from dolfinx import fem
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.config import EPConfig
from parallel_gut.mesh.geometry import Domain, ZONE_ID

FIELDS = ("smc_potential", "smc_recovery", "icc_potential", "icc_recovery")
EXPLICIT_TS_TYPES = {"euler", "rk", "ssp", "mprk"}


def _set_default(options: PETSc.Options, key: str, value) -> None:
    """Set a PETSc option unless the user already gave it on the command line."""
    if not options.hasName(key):
        options[key] = value


class Electrophysiology:
    """The EP model on a domain: state, nodal parameters, M and K, reaction R and dR/dU."""

    def __init__(self, domain: Domain, cfg: EPConfig, source=None):
        self.domain, self.cfg = domain, cfg
        mesh = domain.mesh
        self.V = compat.function_space(mesh, "Lagrange", 1, (4,))
        self.state = fem.Function(self.V, name="ep_state")
        imap = self.V.dofmap.index_map
        self.n_owned = imap.size_local
        nodes = self.V.tabulate_dof_coordinates()[: self.n_owned]
        where = domain.centreline.locate(nodes)
        self.s_nodes = where["s"]
        length = domain.centreline.length
        self.eps_icc = cfg.eps_icc_proximal + (cfg.eps_icc_distal - cfg.eps_icc_proximal) * (
            np.clip(self.s_nodes / length, 0.0, 1.0))
        self.stimulated = self.s_nodes < cfg.stimulus.s_extent_cm
        if cfg.coupling == "diffusive":
            self.c_s, self.c_i = -cfg.smc.gap_junction_1_s, cfg.icc.gap_junction_1_s
        else:
            self.c_s, self.c_i = cfg.smc.gap_junction_1_s, -cfg.icc.gap_junction_1_s
        self.source = source  # optional callable (t) -> (n_owned, 4), e.g. manufactured sources
        # I_stim is piecewise constant in time; integrators set this flag per interval between
        # its switching times, so that a step ending exactly at a switch sees one value.
        self.stimulus_on: bool | None = None

        # Zone factor on the diffusivities, cell-wise (DG0).
        Q0 = compat.function_space(mesh, "DG", 0)
        self.diffusivity_factor = fem.Function(Q0, name="diffusivity_factor")
        self.diffusivity_factor.x.array[:] = 1.0
        if cfg.zone_diffusivity and domain.cell_tags is not None:
            for kind, factor in cfg.diffusivity_factor.items():
                cells = domain.cell_tags.find(ZONE_ID[kind])
                self.diffusivity_factor.x.array[cells] = factor

        # Scalar P1 mass and (zone-weighted) stiffness matrices; the four-field matrices are
        # their Kronecker products with the 4x4 component pattern, so that M and K hold only
        # the couplings they have (1/4 of the entries of a full blocked-space assembly).
        self.V0, self._map0 = self.V.sub(0).collapse()
        scalar = compat.function_space(mesh, "Lagrange", 1)
        if not np.allclose(scalar.tabulate_dof_coordinates(), self.V.tabulate_dof_coordinates()):
            raise RuntimeError("scalar and blocked P1 spaces number their nodes differently")
        u, w = ufl.TrialFunction(scalar), ufl.TestFunction(scalar)
        dx = ufl.dx(domain=mesh)
        self.M0 = fem.petsc.assemble_matrix(fem.form(ufl.inner(u, w) * dx))
        self.M0.assemble()
        K0 = fem.petsc.assemble_matrix(fem.form(
            self.diffusivity_factor * ufl.inner(ufl.grad(u), ufl.grad(w)) * dx))
        K0.assemble()
        self.M = _kron_components(self.M0, np.ones(4))
        self.K = _kron_components(K0, np.array([cfg.smc.diffusivity_cm2_s, 0.0,
                                                 cfg.icc.diffusivity_cm2_s, 0.0]))
        self.smc_potential = fem.Function(self.V0, name="smc_potential")

    # ----------------------------------------------------------------------------------------
    def owned(self, vec_or_array) -> np.ndarray:
        a = vec_or_array.array_r if hasattr(vec_or_array, "array_r") else vec_or_array
        return a[: 4 * self.n_owned].reshape(-1, 4)

    def reaction(self, t: float, U: np.ndarray) -> np.ndarray:
        """Nodal right-hand side R(U) of the four equations, U of shape (n, 4)."""
        c, smc, icc = self.cfg, self.cfg.smc, self.cfg.icc
        us, vs, ui, vi = U.T
        R = np.empty_like(U)
        R[:, 0] = smc.k * us * (us - smc.a) * (1.0 - us) - vs + self.c_s * (us - ui)
        R[:, 1] = c.eps_smc * (smc.lam * (us - smc.beta) - vs)
        R[:, 2] = icc.k * ui * (ui - icc.a) * (1.0 - ui) - vi + self.c_i * (us - ui)
        R[:, 3] = self.eps_icc * (icc.lam * (ui - icc.beta) - vi)
        st = c.stimulus
        on = self.stimulus_on
        if on is None:
            on = st.start_s <= t < st.start_s + st.duration_s
        if st.amplitude and on:
            R[self.stimulated, 2] += st.amplitude
        if self.source is not None:
            R += self.source(t)
        return R

    def reaction_jacobian(self, U: np.ndarray) -> np.ndarray:
        """dR/dU per node, shape (n, 4, 4)."""
        smc, icc = self.cfg.smc, self.cfg.icc
        us, ui = U[:, 0], U[:, 2]
        J = np.zeros((len(U), 4, 4))
        J[:, 0, 0] = smc.k * (-3 * us**2 + 2 * (1 + smc.a) * us - smc.a) + self.c_s
        J[:, 0, 1] = -1.0
        J[:, 0, 2] = -self.c_s
        J[:, 1, 0] = self.cfg.eps_smc * smc.lam
        J[:, 1, 1] = -self.cfg.eps_smc
        J[:, 2, 0] = self.c_i
        J[:, 2, 2] = icc.k * (-3 * ui**2 + 2 * (1 + icc.a) * ui - icc.a) - self.c_i
        J[:, 2, 3] = -1.0
        J[:, 3, 2] = self.eps_icc * icc.lam
        J[:, 3, 3] = -self.eps_icc
        return J

    def set_state(self, U: np.ndarray) -> None:
        self.owned(self.state.x.array)[:] = U
        self.state.x.scatter_forward()

    def update_outputs(self) -> None:
        self.smc_potential.x.array[:] = self.state.x.array[self._map0]

    def l2_norm_nodal(self, values: np.ndarray) -> float:
        """L2 norm of a nodal P1 field given by its owned values."""
        v = self.M0.createVecRight()
        v.array[:] = values
        w = v.duplicate()
        self.M0.mult(v, w)
        return float(np.sqrt(max(v.dot(w), 0.0)))


def _kron_components(A0: PETSc.Mat, weights: np.ndarray) -> PETSc.Mat:
    """The interleaved four-field matrix with entries weights[c] * A0[i, j] at (4i+c, 4j+c).

    Zero weights keep their (zero) entries, so every matrix built here has one sparsity
    pattern and they can be added with SAME_NONZERO_PATTERN."""
    indptr, indices, values = A0.getValuesCSR()  # owned rows, global columns
    comps = len(weights)
    nnz_row = np.diff(indptr)
    new_indptr = np.concatenate([[0], np.cumsum(np.repeat(nnz_row, comps))]).astype(PETSc.IntType)
    row = np.repeat(np.arange(len(nnz_row)), nnz_row)
    local = np.arange(len(indices)) - indptr[row]
    new_indices = np.empty(comps * len(indices), dtype=PETSc.IntType)
    new_values = np.empty(comps * len(indices))
    for c in range(comps):
        pos = new_indptr[comps * row + c] + local
        new_indices[pos] = comps * indices + c
        new_values[pos] = weights[c] * values
    (m, M), _ = A0.getSizes()
    A = PETSc.Mat().createAIJ(((comps * m, comps * M), (comps * m, comps * M)),
                              csr=(new_indptr, new_indices, new_values), comm=A0.getComm())
    A.assemble()
    return A


# --------------------------------------------------------------------------------------------
class ActivationRecorder:
    """Times u_s crosses the threshold upwards at each node, linearly interpolated within
    the step: ``crossings[n, k]`` is the k-th crossing since the last :meth:`reset` (NaN
    where there was none; at most ``max_crossings`` are kept), ``times`` the first."""

    def __init__(self, ep: Electrophysiology, max_crossings: int = 16):
        self.threshold = ep.cfg.activation_threshold
        self.crossings = np.full((ep.n_owned, max_crossings), np.nan)
        self.count = np.zeros(ep.n_owned, dtype=np.int64)
        self._t, self._u = None, None

    @property
    def times(self) -> np.ndarray:
        return self.crossings[:, 0]

    def reset(self) -> None:
        """Forget the crossings so far (e.g. those of an EP warm-up)."""
        self.crossings[:] = np.nan
        self.count[:] = 0

    def update(self, t: float, us: np.ndarray) -> None:
        if self._u is not None:
            crossed = np.flatnonzero((self._u < self.threshold) & (us >= self.threshold)
                                     & (self.count < self.crossings.shape[1]))
            if len(crossed):
                frac = (self.threshold - self._u[crossed]) / (us[crossed] - self._u[crossed])
                self.crossings[crossed, self.count[crossed]] = self._t + frac * (t - self._t)
                self.count[crossed] += 1
        self._t, self._u = t, us.copy()

    def state(self) -> tuple[dict, dict]:
        return ({"activation_crossings": self.crossings, "activation_count": self.count,
                 "activation_last_us": self._u}, {"activation_last_t": self._t})

    def restore(self, arrays: dict, meta: dict) -> None:
        self.crossings = arrays["activation_crossings"].reshape(self.crossings.shape).copy()
        self.count = arrays["activation_count"].astype(np.int64)
        self._u = arrays["activation_last_us"].copy()
        self._t = meta["activation_last_t"]


class _Integrator:
    """Shared bookkeeping: state vector, time, step counters, post-step recorders.

    ``advance(t_end)`` stops at the stimulus switching times on its way, so that no step
    straddles a discontinuity of I_stim (which would cost every scheme an order)."""

    def __init__(self, ep: Electrophysiology):
        self.ep = ep
        self.x = ep.M.createVecRight()
        self.x.array[:] = ep.owned(ep.state.x.array).ravel()
        self.t = 0.0
        self.steps = 0
        self.wall_s = 0.0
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
        """Integrate to ``t_end`` exactly."""
        start = _time.perf_counter()
        st = self.ep.cfg.stimulus
        for stop in [b for b in self.breakpoints if self.t + 1e-12 < b < t_end] + [t_end]:
            if stop > self.t + 1e-12:
                middle = 0.5 * (self.t + stop)
                self.ep.stimulus_on = st.start_s <= middle < st.start_s + st.duration_s
                self._advance_to(stop)
        self.wall_s += _time.perf_counter() - start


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

    def __init__(self, ep: Electrophysiology, prefix: str = "ep_"):
        super().__init__(ep)
        cfg = ep.cfg
        opts = PETSc.Options()
        _set_default(opts, f"{prefix}ts_type", cfg.ts_type)
        _set_default(opts, f"{prefix}ts_arkimex_type", "l2")  # M != I needs l2/ars122 (docs)
        _set_default(opts, f"{prefix}ts_adapt_type", "basic" if cfg.adaptive else "none")
        _set_default(opts, f"{prefix}ts_rtol", cfg.rtol)
        _set_default(opts, f"{prefix}ts_atol", cfg.atol)
        _set_default(opts, f"{prefix}ts_max_snes_failures", -1)
        _set_default(opts, f"{prefix}ts_max_reject", 50)
        _set_default(opts, f"{prefix}ksp_rtol", 1e-10)
        self.adaptive = opts.getString(f"{prefix}ts_adapt_type") != "none"
        self.dt = cfg.dt_s
        self.ts = ts = _make_ts(ep.domain.comm, prefix, cfg.dt_s)
        ts.setFromOptions()
        self.ts_type = ts.getType()
        if self.ts_type in EXPLICIT_TS_TYPES:
            raise ValueError(f"-{prefix}ts_type {self.ts_type}: explicit types cannot carry "
                             "the stiff diffusion; use arkimex or an implicit type")
        if self.ts_type == PETSc.TS.Type.ARKIMEX:
            # Diffusion implicit (a constant SPD operator), reaction explicit.
            _set_default(opts, f"{prefix}ksp_type", "cg")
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

    def __init__(self, ep: Electrophysiology, prefix: str = "ep_split_"):
        super().__init__(ep)
        self.dt = ep.cfg.dt_s
        opts = PETSc.Options()
        _set_default(opts, f"{prefix}ts_type", "cn")
        _set_default(opts, f"{prefix}ts_adapt_type", "none")
        _set_default(opts, f"{prefix}ksp_type", "cg")
        _set_default(opts, f"{prefix}ksp_rtol", 1e-10)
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


def make_integrator(ep: Electrophysiology):
    """The time integrator chosen by ``ep.scheme``; an ``-ep_ts_type`` given on the command
    line selects the monolithic TS scheme of that type even when the default is splitting."""
    if ep.cfg.scheme == "strang" and not PETSc.Options().hasName("ep_ts_type"):
        return StrangIntegrator(ep)
    return TSIntegrator(ep)
