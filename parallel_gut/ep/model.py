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
at the nodes ("interpolated reaction"): M dU/dt + K U = M R(U). I_stim is nodal too, with
weights that integrate the stimulated region exactly (:mod:`parallel_gut.ep.stimulus`).
This module holds the model (state, nodal parameters, M, K, R and dR/dU); every time
integrator of :mod:`parallel_gut.ep.integrators` solves this same ODE system; M and K of
the two potentials alone (``M_potentials``, ``K_potentials``) serve a diffusion step.
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.config import EPConfig
from parallel_gut.ep.stimulus import region_weights
from parallel_gut.ep.stretch_activated import StretchActivatedCurrent
from parallel_gut.mesh.domain import Domain
from parallel_gut.mesh.tags import ZONE_ID
from parallel_gut.solvers.objects import destroy

FIELDS = ("smc_potential", "smc_recovery", "icc_potential", "icc_recovery")
#: the fields that diffuse (columns of the (n, 4) state): M_potentials, K_potentials hold them
POTENTIALS = (0, 2)


class Electrophysiology:
    """The EP model on a domain: state, nodal parameters, M and K, reaction R and dR/dU."""

    def __init__(self, domain: Domain, cfg: EPConfig, source=None):
        self.domain, self.cfg = domain, cfg
        mesh = domain.mesh
        self.V = compat.function_space(mesh, "Lagrange", 1, (4,))
        self.state = fem.Function(self.V, name="ep_state")
        imap = self.V.dofmap.index_map
        self.n_owned = imap.size_local
        self._nodal_parameters()
        self.source = source  # optional callable (t) -> (n_owned, 4), e.g. manufactured sources
        # I_stim is piecewise constant in time; integrators set this flag per interval between
        # its switching times, so that a step ending exactly at a switch sees one value.
        self.stimulus_on: bool | None = None
        #: the stretch-activated current of ``ep.mef`` (None when off: R and dR/dU as before)
        self.sac = StretchActivatedCurrent(cfg.mef, self.n_owned) if cfg.mef.enabled else None
        self._matrices()
        self.smc_potential = fem.Function(self.V0, name="smc_potential")

    def _nodal_parameters(self) -> None:
        """eps_i(s), the stimulus weights (:mod:`parallel_gut.ep.stimulus`) and the coupling
        signs, at the owned nodes."""
        cfg, line = self.cfg, self.domain.centreline
        s_local = line.locate(self.V.tabulate_dof_coordinates())["s"]   # owned and ghosts
        self.s_nodes = s_local[: self.n_owned]
        length = line.length
        self.eps_icc = cfg.eps_icc_proximal + (cfg.eps_icc_distal - cfg.eps_icc_proximal) * (
            np.clip(self.s_nodes / length, 0.0, 1.0))
        st = cfg.stimulus
        if not st.amplitude:
            self.stimulus_weight = np.zeros(self.n_owned)
        elif st.discretisation == "nodal":
            self.stimulus_weight = (self.s_nodes < st.s_extent_cm).astype(float)
        else:
            self.stimulus_weight = region_weights(
                compat.function_space(self.domain.mesh, "Lagrange", 1), s_local,
                st.s_extent_cm, self.n_owned)
        if cfg.coupling == "diffusive":
            self.c_s, self.c_i = -cfg.smc.gap_junction_1_s, cfg.icc.gap_junction_1_s
        else:
            self.c_s, self.c_i = cfg.smc.gap_junction_1_s, -cfg.icc.gap_junction_1_s

    def _matrices(self) -> None:
        """The zone factor on the diffusivities (cell-wise, DG0), and M and K.

        M and K are the Kronecker products of the scalar P1 mass and (zone-weighted)
        stiffness matrices with the 4x4 component pattern, so that they hold only the
        couplings they have (1/4 of the entries of a full blocked-space assembly)."""
        domain, cfg, mesh = self.domain, self.cfg, self.domain.mesh
        Q0 = compat.function_space(mesh, "DG", 0)
        self.diffusivity_factor = fem.Function(Q0, name="diffusivity_factor")
        self.diffusivity_factor.x.array[:] = 1.0
        if cfg.zone_diffusivity and domain.cell_tags is not None:
            for kind, factor in cfg.diffusivity_factor.items():
                cells = domain.cell_tags.find(ZONE_ID[kind])
                self.diffusivity_factor.x.array[cells] = factor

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
        # the two potentials alone (u_s, u_i interleaved): the recovery variables do not
        # diffuse, so a diffusion step leaves them as they are and need not carry them
        self.M_potentials = _kron_components(self.M0, np.ones(len(POTENTIALS)))
        self.K, self.K_potentials = self._stiffnesses(K0)
        destroy(K0)

    def _stiffnesses(self, K0: PETSc.Mat) -> tuple[PETSc.Mat, PETSc.Mat]:
        """K of the four fields and of the two potentials from the scalar stiffness K0."""
        D = self._diffusivities()
        return _kron_components(K0, D), _kron_components(K0, D[list(POTENTIALS)])

    def _diffusivities(self) -> np.ndarray:
        cfg = self.cfg
        return np.array([cfg.smc.diffusivity_cm2_s, 0.0, cfg.icc.diffusivity_cm2_s, 0.0])

    def set_stiffness(self, scalar_stiffness_form) -> None:
        """Re-assemble K in place from a compiled bilinear form on the scalar P1 space, the
        scalar stiffness with its zone factor and any tensor (the deformed wall's
        conduction, :mod:`parallel_gut.mechano_electric`); the layers' diffusivities scale
        it as in :meth:`_matrices`. K keeps its sparsity pattern and identity (the
        integrators hold it): the integrator must be told (``stiffness_changed``)."""
        K0 = fem.petsc.assemble_matrix(scalar_stiffness_form)
        K0.assemble()
        same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
        K, K_potentials = self._stiffnesses(K0)
        K.copy(self.K, structure=same)
        K_potentials.copy(self.K_potentials, structure=same)
        destroy(K0, K, K_potentials)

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
            R[:, 2] += st.amplitude * self.stimulus_weight
        if self.sac is not None:
            self.sac.add_to_reaction(R, U)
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
        if self.sac is not None:
            self.sac.add_to_jacobian(J)
        return J

    def set_state(self, U: np.ndarray) -> None:
        self.owned(self.state.x.array)[:] = U
        self.state.x.scatter_forward()

    def update_outputs(self) -> None:
        self.smc_potential.x.array[:] = self.state.x.array[self._map0]

    def l2_norm_nodal(self, values: np.ndarray) -> float:
        """L2 norm of a nodal P1 field given by its owned values."""
        v, w = self.M0.createVecs()
        v.array[:] = values
        self.M0.mult(v, w)
        norm = float(np.sqrt(max(v.dot(w), 0.0)))
        destroy(v, w)  # temporaries are not freed by garbage collection
        return norm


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
