r"""Active-strain, incompressible, anisotropic mechanics of the gut wall (paper Sec. 2.3, 4).

Find the displacement u [cm] and the hydrostatic pressure p [kPa] with, for all (v, q),

    R_u = int P(u, p) : grad v dX + int_Gamma eta F^-T u . v dA
          + int_adh eta_a F^-T u . v dA + int_lumen p_0 J F^-T N . v dA [+ contact] = 0
    R_p = - int (J - 1) q dX - int zeta grad p . grad q dX                         = 0

with P = dPsi/dF - p J F^-T from the strain energy of :mod:`material` on the active-strain
split of :mod:`kinematics` and the fibres of :mod:`fibres`. The u-part is the derivative of
the energy int Psi - p (J - 1); the q-equation is the paper's times -1, which makes the
Jacobian symmetric, [[A, -B^T], [-B, -zeta L]] (same solution).

Elements: P1-P1 with the Brezzi-Pitkaranta term zeta = zeta_factor h^2 / mu (default; it
perturbs J - 1 by O(h^2)), or Taylor-Hood P2-P1 (zeta = 0).

Activation (docs/model.md, a documented choice): the SMC potential u_s (a scalar P1
Function, from the EP or prescribed) gives the active strains at the nodes,

    gamma_j = max(-beta_j <u_s - u_th>_+, -max_shortening),   j = l, c,
    gamma_n = 1 / ((1 + gamma_l)(1 + gamma_c)) - 1  (isochoric: det F_a = 1),

optionally lagged, tau dgamma/dt = gamma* - gamma (backward Euler over the step).

Solver: :class:`nonlinear.NonlinearProblem` (PETSc SNES, prefix ``mech_``). The default
linear solver is FGMRES preconditioned by a lower Schur-complement fieldsplit on (u, p):
algebraic multigrid on A (BoomerAMG; or GAMG with the six rigid-body modes as
near-nullspace), and for the Schur complement S = -zeta L - B A^-1 B^T the matrix
-zeta L - M_p / (2 mu) (M_p the pressure mass matrix, spectrally equivalent to S
independently of h; it enters only the preconditioning matrix). ``linear_solver =
"direct"`` selects MUMPS LU. Every choice is a ``-mech_*`` option (see SOLVER_OPTIONS).

A step (new activation and lumen pressure) is reached in increments: an increment whose
Newton solve diverges is halved and retried, a converged one lets the next grow again; after
``max_cutbacks`` halvings the step fails with :class:`MechanicsDivergence`, whose message
lists the SNES reasons.

Contact (optional, duck-typed): ``contact.residual(u, v)`` is added to R_u before the
Jacobian is derived; ``contact.update(displacement)`` is called before every Newton solve
(and before every Newton iteration if ``contact.update_each_newton_iteration`` is true or
``contact.cfg.update == "newton"``), after :attr:`Mechanics.displacement` holds the current
displacement. Otherwise the pairing is frozen per solve and the solve is repeated (at most
``contact.cfg.max_pairing_iterations`` times) until the residual with the new pairing is
converged. With ``contact.cfg.partner_tangent`` and ``add_partner_tangent`` /
``refresh_partners`` / ``set_jacobian_numbering`` available, the partner side of the
contact linearisation is added to the assembled Jacobian (in W's numbering) and the partner
points move with the displacement inside a solve, so Newton stays exact. If the object has
``augmented_lagrangian_update(displacement)`` (returns whether another solve is needed) and
optionally ``outer_loop_needed()``, converged solves are wrapped in an Uzawa loop (at most
``contact.max_outer_iterations``, or ``al_max_iterations`` of its ``cfg``, default 10).
``contact`` may also be a factory ``contact(V) -> object``, called with the collapsed
displacement space V that ``displacement`` lives on (a freshly created vector space numbers
its dofs differently, so contact data must be built on this one).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut.mechanics import boundary_conditions as bc
from parallel_gut import compat
from parallel_gut.mechanics import fibres as fibre_fields
from parallel_gut.mechanics import kinematics as kin
from parallel_gut.config import MechanicsConfig, PrescribedActivation
from parallel_gut.mesh.geometry import CONTACT_1, CONTACT_2, END_DISTAL, END_PROXIMAL, LUMEN, OUTER, ZONE_ID
from parallel_gut.mechanics.material import Material
from parallel_gut.solvers.snes import NonlinearProblem

PREFIX = "mech_"

# Default PETSc options of the linear-solver presets (``-mech_<key>`` overrides any of them).
# Schur complement (lower factorisation) on (u, p): S is preconditioned by the (p, p) block of
# the preconditioning matrix, -zeta L - M_p/(2 mu), with SOR; the u block by one AMG V-cycle.
# BoomerAMG on u is the default because it was the mesh-robust one in our measurements (outer
# iterations per Newton step grew 1.09-1.18x per refinement on the U-tube and a slab, against
# 1.14-1.40x for GAMG); "fieldsplit-gamg" uses PETSc's GAMG with the rigid-body modes as
# near-nullspace instead (faster per iteration at small sizes). The near-nullspace is always
# attached to the u split, so ``-mech_fieldsplit_u_pc_type gamg`` uses it too.
_SCHUR = {
    "ksp_type": "fgmres", "ksp_rtol": 1e-8, "ksp_atol": 1e-12, "ksp_max_it": 1000,
    "ksp_gmres_restart": 200,
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "lower", "pc_fieldsplit_schur_precondition": "a11",
    "fieldsplit_u_ksp_type": "preonly",
    "fieldsplit_p_ksp_type": "preonly", "fieldsplit_p_pc_type": "sor",
}
SOLVER_OPTIONS = {
    "direct": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"},
    "fieldsplit": {**_SCHUR, "fieldsplit_u_pc_type": "hypre",
                   "fieldsplit_u_pc_hypre_type": "boomeramg"},
    "fieldsplit-gamg": {
        **_SCHUR, "fieldsplit_u_pc_type": "gamg", "fieldsplit_u_pc_gamg_type": "agg",
        "fieldsplit_u_pc_gamg_threshold": 0.01, "fieldsplit_u_pc_gamg_square_graph": 1,
        "fieldsplit_u_mg_levels_ksp_type": "chebyshev",
        "fieldsplit_u_mg_levels_pc_type": "jacobi", "fieldsplit_u_mg_levels_ksp_max_it": 4},
}


class MechanicsDivergence(RuntimeError):
    """A mechanics step failed after the allowed cut-backs."""


def _reason_name(reason: int) -> str:
    names = {getattr(PETSc.SNES.ConvergedReason, k): k for k in dir(PETSc.SNES.ConvergedReason)
             if k.startswith(("CONVERGED", "DIVERGED"))}
    return names.get(reason, str(reason))


@dataclass
class StepReport:
    """What one call of :meth:`Mechanics.solve` did."""
    increments: int = 0             # converged increments
    cutbacks: int = 0
    newton_its: int = 0             # over all solves of the step (failed ones included)
    krylov_its: int = 0
    outer_iterations: int = 0       # Uzawa iterations (contact)
    pairing_rounds: int = 0         # Newton solves with a fresh contact pairing
    wall_s: float = 0.0
    failures: list = field(default_factory=list)    # "fraction 0.5 -> 1: DIVERGED_..." lines
    residual_norms: list = field(default_factory=list)  # of the last converged solve

    @property
    def krylov_its_per_newton(self) -> float:
        return self.krylov_its / max(self.newton_its, 1)


# --------------------------------------------------------------------------------------------
def activation_strains(smc_potential: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Nodal (gamma_l, gamma_c) from nodal u_s, the law of docs/model.md (``cfg``:
    ActivationConfig)."""
    drive = np.maximum(np.asarray(smc_potential) - cfg.threshold, 0.0)
    cap = -cfg.max_shortening
    return np.maximum(-cfg.beta_l * drive, cap), np.maximum(-cfg.beta_c * drive, cap)


def prescribed_smc_potential(target: fem.Function, s_nodes: np.ndarray,
                             p: PrescribedActivation, t: float) -> None:
    """u_s(s, t) = amplitude min(t / ramp, 1) w(s) into the P1 Function ``target``; w = 1 on
    [s_start, s_end] with cosine edges of width ``edge_cm`` outside."""
    outside = np.maximum(p.s_start_cm - s_nodes, 0.0) + np.maximum(s_nodes - p.s_end_cm, 0.0)
    if p.edge_cm > 0:
        window = np.where(outside < p.edge_cm,
                          0.5 * (1.0 + np.cos(np.pi * np.minimum(outside / p.edge_cm, 1.0))), 0.0)
    else:
        window = (outside <= 0).astype(float)
    target.x.array[:] = p.amplitude * min(t / p.ramp_time_s, 1.0) * window


def _rigid_body_modes_on(is_u: PETSc.IS, coordinates: np.ndarray, comm) -> PETSc.NullSpace:
    """The six rigid-body modes, orthonormal, in the ordering of the index set ``is_u`` whose
    entries are (node, component) triples; ``coordinates``: (n_local_entries/3, 3)."""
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
    for k, vec in enumerate(vecs):       # modified Gram-Schmidt
        for prev in vecs[:k]:
            vec.axpy(-vec.dot(prev), prev)
        vec.scale(1.0 / vec.norm())
    return PETSc.NullSpace().create(vectors=vecs, comm=comm)


# --------------------------------------------------------------------------------------------
class Mechanics:
    """The wall's quasi-static mechanics on a :class:`geometry.Domain`."""

    def __init__(self, domain, cfg: MechanicsConfig, contact=None, fibres=None, material=None,
                 dirichlet=None, prefix: str = PREFIX):
        """``fibres`` (:class:`fibres.Fibres`), ``material`` (:class:`material.Material`):
        defaults from the centreline and the zone table. ``dirichlet``: callable W -> list of
        DirichletBCs replacing the clamped ends (e.g. symmetry planes in tests)."""
        self.domain, self.cfg, self.contact, self.prefix = domain, cfg, contact, prefix
        self._dirichlet = dirichlet
        mesh = self.mesh = domain.mesh
        self.comm = mesh.comm
        degree_u = 2 if cfg.element == "P2-P1" else 1
        self.W = compat.mixed_space(mesh, [("Lagrange", degree_u, (3,)), ("Lagrange", 1)])
        self.state = fem.Function(self.W, name="mechanics_state")
        self.V, self._u_map = self.W.sub(0).collapse()
        self.Q, self._p_map = self.W.sub(1).collapse()
        self._u_map, self._p_map = np.asarray(self._u_map), np.asarray(self._p_map)
        #: the current displacement [cm] (collapsed, P1 or P2), synchronised after each solve
        self.displacement = fem.Function(self.V, name="displacement")
        self.pressure = fem.Function(self.Q, name="pressure")
        V1 = compat.function_space(mesh, "Lagrange", 1, (3,))
        #: P1 copies for XDMF output (see :meth:`update_outputs`)
        self.displacement_out = fem.Function(V1, name="displacement")
        self.pressure_out = fem.Function(compat.function_space(mesh, "Lagrange", 1),
                                         name="pressure")

        # Activation: nodal P1 active strains, the accepted ones and the step's target.
        self.P1 = compat.function_space(mesh, "Lagrange", 1)
        self.smc_potential = fem.Function(self.P1, name="smc_potential")
        self.gamma_l = fem.Function(self.P1, name="gamma_l")
        self.gamma_c = fem.Function(self.P1, name="gamma_c")
        self._gamma_accepted = (self.gamma_l.x.array.copy(), self.gamma_c.x.array.copy())
        self._gamma_target = tuple(a.copy() for a in self._gamma_accepted)
        self.lumen_pressure = fem.Constant(mesh, compat.scalar_type(0.0))
        self._p0_accepted = 0.0
        self._p0_target = cfg.lumen_pressure_kPa
        self.s_nodes = domain.centreline.locate(self.P1.tabulate_dof_coordinates())["s"]

        if contact is not None and not hasattr(contact, "residual") and callable(contact):
            # a factory: the contact points must live on this collapsed displacement space
            self.contact = contact = contact(self.V)
        self.fibres = fibres if fibres is not None else fibre_fields.from_centreline(
            domain, cfg.omega_deg)
        self.material = material if material is not None else Material(
            mesh, domain.cell_tags, cfg.material)
        self._build_forms()
        self._build_solver()
        self.totals = {"steps": 0, "increments": 0, "cutbacks": 0, "newton_its": 0,
                       "krylov_its": 0, "wall_s": 0.0}

    # ----------------------------------------------------------------------------------------
    def _build_forms(self) -> None:
        cfg, mesh, domain = self.cfg, self.mesh, self.domain
        qdeg = cfg.quadrature_degree or (4 if cfg.element == "P2-P1" else 2)
        metadata = {"quadrature_degree": qdeg}
        self.dx = ufl.Measure("dx", domain=mesh, metadata=metadata)
        self.ds = ufl.Measure("ds", domain=mesh, subdomain_data=domain.facet_tags,
                              metadata=metadata)
        w, dw = self.state, ufl.TrialFunction(self.W)
        test = ufl.TestFunction(self.W)
        u, p = ufl.split(w)
        v, q = ufl.split(test)
        self.u_ufl, self.v_ufl = u, v

        F = kin.deformation_gradient(u)
        J = kin.volume_ratio(F)
        gl, gc = self.gamma_l, self.gamma_c
        if cfg.activation.isochoric:
            gammas = (gl, gc, 1.0 / ((1.0 + gl) * (1.0 + gc)) - 1.0)
            Ja = 1.0
        else:
            gammas = (gl, gc, 0.0)
            Ja = kin.active_volume_ratio(gammas)
        Fa_inv = kin.inverse_active_deformation_gradient(self.fibres.frame, gammas)
        psi = self.material.strain_energy(F, Fa_inv, Ja, self.fibres)
        self.F, self.J = F, J

        energy = psi * self.dx - p * (J - 1.0) * self.dx
        R = ufl.derivative(energy, w, test)
        mu = self.material.mu
        if cfg.element == "P1-P1":
            h = ufl.CellDiameter(mesh)
            self.zeta = cfg.zeta_factor * h**2 / mu
            R = R - self.zeta * ufl.inner(ufl.grad(p), ufl.grad(q)) * self.dx
        else:
            self.zeta = 0.0

        ds, rb = self.ds, cfg.robin
        if rb.enabled:
            self.eta = bc.mesentery_stiffness(domain, rb)
            tags = (OUTER, CONTACT_1, CONTACT_2) if rb.on_contact_surfaces else (OUTER,)
            R = R + bc.spring_residual(self.eta, F, u, v, ds(tags))
        else:
            self.eta = None
        self.adhesion = bc.zone_indicator(mesh, domain.cell_tags, ZONE_ID["adhesion"])
        n_adhesion = self.comm.allreduce(
            int(np.count_nonzero(self.adhesion.x.array[: self._n_owned_cells()])), op=MPI.SUM)
        if n_adhesion and rb.eta_adhesion_kPa_cm > 0:
            R = R + bc.spring_residual(rb.eta_adhesion_kPa_cm * self.adhesion, F, u, v,
                                       ds((OUTER, CONTACT_1, CONTACT_2)))
        R = R + bc.follower_pressure_residual(self.lumen_pressure, F, v, ds(LUMEN), mesh)
        if self.contact is not None:
            R = R + self.contact.residual(u, v)
        self.residual_form = R
        self.jacobian_form = ufl.derivative(R, w, dw)
        # Preconditioning matrix only: -M_p / (2 mu) in the (p, p) block (see module doc).
        dp = ufl.split(dw)[1]
        self.pressure_mass_form = -1.0 / (2.0 * mu) * dp * q * self.dx

    def _n_owned_cells(self) -> int:
        return self.mesh.topology.index_map(self.mesh.topology.dim).size_local

    def _build_solver(self) -> None:
        cfg = self.cfg
        if self._dirichlet is not None:
            self.bcs = list(self._dirichlet(self.W))
        elif cfg.fixed_ends:
            self.bcs = bc.clamped(self.W, self.domain.facet_tags, (END_PROXIMAL, END_DISTAL))
        else:
            self.bcs = []
        defaults = dict(SOLVER_OPTIONS[cfg.linear_solver])
        from parallel_gut.solvers.snes import set_default_options
        set_default_options(self.prefix, defaults)
        pc_type = PETSc.Options().getString(self.prefix + "pc_type", "")
        self.uses_fieldsplit = pc_type == "fieldsplit"
        self.problem = NonlinearProblem(
            self.residual_form, self.state, self.bcs, jacobian=self.jacobian_form,
            prefix=self.prefix, defaults=defaults,
            configure_pc=self._configure_fieldsplit if self.uses_fieldsplit else None,
            pc_addition=self.pressure_mass_form if self.uses_fieldsplit else None,
            **self._contact_hooks())

    def _contact_hooks(self) -> dict:
        """NonlinearProblem hooks for the contact: the search before every Newton iteration
        (``cfg.update == 'newton'``), and the partner-side tangent with partner points that
        move with the displacement inside a linearisation (``cfg.partner_tangent``)."""
        contact = self.contact
        self._pairing_rounds = 1
        if contact is None:
            return {}
        ccfg = getattr(contact, "cfg", None)
        hooks = {}
        if getattr(contact, "update_each_newton_iteration", False) or \
                getattr(ccfg, "update", "") == "newton":
            hooks["before_iteration"] = lambda state: self._update_contact()
        else:  # pairing frozen per solve, solves repeated until the pairing settles
            self._pairing_rounds = int(getattr(ccfg, "max_pairing_iterations", 1))
        if hasattr(contact, "add_partner_tangent") and getattr(ccfg, "partner_tangent", False):
            imap = self.W.dofmap.index_map
            contact.set_jacobian_numbering(imap.local_to_global(self._u_map.astype(np.int32)))
            n_own = imap.size_local
            bc_local = (np.concatenate([b.dof_indices()[0] for b in self.bcs]) if self.bcs
                        else np.zeros(0, dtype=np.int32))
            bc_global = imap.local_to_global(bc_local[bc_local < n_own].astype(np.int32))
            v, dw = ufl.TestFunction(self.W), ufl.TrialFunction(self.W)
            test, trial = ufl.split(v)[0], ufl.split(dw)[0]

            def refresh(state):
                self._sync()
                contact.refresh_partners(self.displacement)
            hooks["before_evaluation"] = refresh
            hooks["after_jacobian_assembly"] = lambda A: contact.add_partner_tangent(
                A, self.u_ufl, test=test, trial=trial, bc_global=bc_global)
        return hooks

    def _configure_fieldsplit(self, pc: PETSc.PC) -> None:
        """(u, p) index sets in the mixed numbering; rigid-body modes on the u split."""
        imap = self.W.dofmap.index_map
        n_own = imap.size_local * self.W.dofmap.index_map_bs
        first = imap.local_range[0] * self.W.dofmap.index_map_bs
        u_local = self._u_map[self._u_map < n_own]
        order = np.argsort(u_local)
        is_u = PETSc.IS().createGeneral((u_local[order] + first).astype(PETSc.IntType),
                                        comm=self.comm)
        p_local = np.sort(self._p_map[self._p_map < n_own])
        is_p = PETSc.IS().createGeneral((p_local + first).astype(PETSc.IntType), comm=self.comm)
        # In the sorted u numbering each node's three components are consecutive (checked
        # here, not assumed): then the u block has block size 3 and the modes are per node.
        triples = order.reshape(-1, 3) if len(order) % 3 == 0 else None
        if triples is not None and np.all(triples % 3 == [0, 1, 2]) and np.all(
                triples // 3 == triples[:, :1] // 3) and np.all(
                np.diff(u_local[order].reshape(-1, 3), axis=1) == 1):
            is_u.setBlockSize(3)
            coordinates = self.V.tabulate_dof_coordinates()[triples[:, 0] // 3]
            is_u.compose("nearnullspace", _rigid_body_modes_on(is_u, coordinates, self.comm))
        pc.setType("fieldsplit")
        pc.setFieldSplitIS(("u", is_u), ("p", is_p))
        self._index_sets = (is_u, is_p)

    # ----------------------------------------------------------------------------------------
    # Inputs
    def set_activation(self, smc_potential: fem.Function, dt: float | None = None) -> None:
        """Target active strains of the next :meth:`solve` from the SMC potential (a scalar
        P1 Function on the same mesh; interpolated). ``dt`` [s]: step for the optional lag."""
        self.smc_potential.interpolate(smc_potential)
        self.set_activation_strains(*activation_strains(self.smc_potential.x.array,
                                                        self.cfg.activation), dt=dt)

    def set_activation_strains(self, gamma_l: np.ndarray, gamma_c: np.ndarray,
                               dt: float | None = None) -> None:
        """Target nodal active strains (arrays over the local P1 dofs, ghosts included)."""
        tau = self.cfg.activation.relaxation_time_s
        target = [np.asarray(gamma_l, float), np.asarray(gamma_c, float)]
        if tau > 0 and dt is not None:
            a = dt / tau
            target = [(old + a * new) / (1.0 + a) for old, new in zip(self._gamma_accepted,
                                                                        target)]
        self._gamma_target = tuple(target)

    def set_prescribed_activation(self, t: float) -> None:
        """Target activation from the configured prescribed u_s(s, t) (scenes without EP)."""
        prescribed_smc_potential(self.smc_potential, self.s_nodes, self.cfg.prescribed, t)
        self.set_activation_strains(*activation_strains(self.smc_potential.x.array,
                                                        self.cfg.activation))

    def set_lumen_pressure(self, pressure_kPa: float) -> None:
        """Target follower pressure on the lumen for the next :meth:`solve` [kPa]."""
        self._p0_target = float(pressure_kPa)

    def _apply_fraction(self, fraction: float) -> None:
        for fn, old, new in zip((self.gamma_l, self.gamma_c), self._gamma_accepted,
                                self._gamma_target):
            fn.x.array[:] = old + fraction * (new - old)
        self.lumen_pressure.value = self._p0_accepted + fraction * (self._p0_target
                                                                    - self._p0_accepted)

    # ----------------------------------------------------------------------------------------
    # Solve
    def _sync(self) -> None:
        """Copy the state's displacement and pressure into the collapsed Functions."""
        arr = self.state.x.array
        self.displacement.x.array[:] = arr[self._u_map]
        self.pressure.x.array[:] = arr[self._p_map]

    def _update_contact(self) -> None:
        self._sync()
        self.contact.update(self.displacement)

    def _newton(self, report: StepReport):
        """One Newton solve; with contact, the search first, and in the per-solve pairing mode
        repeated solves until the residual with the new pairing is converged."""
        if self.contact is None:
            result = self.problem.solve()
            report.newton_its += result.newton_its
            report.krylov_its += result.krylov_its
            return result
        rtol, atol = self.problem.snes.getTolerances()[:2]
        reference = None
        for k in range(self._pairing_rounds):
            self._update_contact()
            if k > 0 and self.problem.residual_norm() <= max(rtol * reference, atol):
                break
            if reference is None:
                reference = self.problem.residual_norm()
            result = self.problem.solve()
            report.newton_its += result.newton_its
            report.krylov_its += result.krylov_its
            report.pairing_rounds += 1
            if not result.converged:
                break
        return result

    def solve(self) -> StepReport:
        """Reach the target activation/pressure in increments (see the module doc)."""
        t0 = time.perf_counter()
        report = StepReport()
        inc = self.cfg.increments
        done, step = 0.0, inc.initial_fraction
        while done < 1.0:
            trial = min(1.0, done + step)
            self._apply_fraction(trial)
            result = self._newton(report)
            if result.converged:
                done = trial
                report.increments += 1
                report.residual_norms = result.residual_norms
                step = min(step * inc.growth, 1.0)
                continue
            report.failures.append(f"increment {done:.4g} -> {trial:.4g}: "
                                   f"{_reason_name(result.reason)} after "
                                   f"{result.newton_its} Newton its")
            report.cutbacks += 1
            if report.cutbacks > inc.max_cutbacks:
                self._apply_fraction(done)
                self._accept_partial(done)
                raise MechanicsDivergence(
                    f"mechanics: no convergence after {inc.max_cutbacks} cut-backs; reached "
                    f"{done:.4g} of the step. SNES: " + "; ".join(report.failures))
            step *= 0.5
        self._accept()
        report.outer_iterations = self._uzawa(report)
        self._sync()
        report.wall_s = time.perf_counter() - t0
        self._count(report)
        return report

    def _accept(self) -> None:
        self._gamma_accepted = tuple(a.copy() for a in self._gamma_target)
        self._p0_accepted = self._p0_target

    def _accept_partial(self, fraction: float) -> None:
        self._gamma_accepted = (self.gamma_l.x.array.copy(), self.gamma_c.x.array.copy())
        self._p0_accepted = float(self.lumen_pressure.value)
        self._sync()

    def _uzawa(self, report: StepReport) -> int:
        """Augmented-Lagrangian outer loop around converged solves (contact with multipliers):
        ``contact.augmented_lagrangian_update(displacement)`` updates the multipliers and
        returns whether another solve is needed (falsy: converged)."""
        contact = self.contact
        if contact is None or not hasattr(contact, "augmented_lagrangian_update"):
            return 0
        max_outer = getattr(contact, "max_outer_iterations", None)
        for holder in ("cfg", "config"):
            settings = getattr(contact, holder, None)
            for name in ("max_outer_iterations", "al_max_iterations"):
                max_outer = max_outer or getattr(settings, name, None)
        max_outer = int(max_outer or 10)
        for k in range(max_outer + 1):
            self._sync()
            if hasattr(contact, "outer_loop_needed") and not contact.outer_loop_needed():
                return k
            if not contact.augmented_lagrangian_update(self.displacement):
                return k
            if k == max_outer:
                break
            result = self._newton(report)
            if not result.converged:
                raise MechanicsDivergence(
                    f"mechanics: Newton failed in contact outer iteration {k + 1}: "
                    f"{_reason_name(result.reason)}")
        raise MechanicsDivergence(f"mechanics: contact outer loop not converged after "
                                  f"{max_outer} iterations")

    def _count(self, report: StepReport) -> None:
        t = self.totals
        t["steps"] += 1
        for key in ("increments", "cutbacks", "newton_its", "krylov_its", "wall_s"):
            t[key] += getattr(report, key)

    # ----------------------------------------------------------------------------------------
    # Outputs
    def update_outputs(self) -> None:
        """Fill the P1 output Functions (displacement_out, pressure_out) from the state."""
        self._sync()
        # interpolation, not an array copy: collapsed sub-spaces number their dofs differently
        self.displacement_out.interpolate(self.displacement)
        self.pressure_out.interpolate(self.pressure)

    def output_functions(self) -> list:
        return [self.displacement_out, self.pressure_out]

    def max_displacement(self) -> float:
        """max |u| over the nodes [cm] (all ranks)."""
        u = self.displacement.x.array.reshape(-1, 3)
        local = float(np.max(np.linalg.norm(u, axis=1))) if len(u) else 0.0
        return self.comm.allreduce(local, op=MPI.MAX)

    def volume_change(self) -> float:
        """|| J - 1 ||_L2 / |Omega|^(1/2) (incompressibility defect)."""
        err = fem.assemble_scalar(fem.form((self.J - 1.0) ** 2 * self.dx))
        vol = fem.assemble_scalar(fem.form(1.0 * self.dx))
        err, vol = self.comm.allreduce(err, op=MPI.SUM), self.comm.allreduce(vol, op=MPI.SUM)
        return float(np.sqrt(err / vol))

    def dofs(self) -> int:
        return self.W.dofmap.index_map.size_global * self.W.dofmap.index_map_bs

    def checkpoint(self) -> tuple[dict, dict]:
        """(owned arrays, scalars) that :meth:`restore` needs to continue exactly: the
        state, the accepted activation and lumen pressure, the contact multipliers."""
        n_w = self.W.dofmap.index_map.size_local * self.W.dofmap.index_map_bs
        n_p1 = self.P1.dofmap.index_map.size_local
        arrays = {"state": self.state.x.array[:n_w].copy(),
                  "gamma_l": self._gamma_accepted[0][:n_p1].copy(),
                  "gamma_c": self._gamma_accepted[1][:n_p1].copy()}
        if self.contact is not None and hasattr(self.contact, "multiplier"):
            m = self.contact.multiplier
            arrays["contact_multiplier"] = m.x.array[:m.function_space.dofmap.index_map.size_local].copy()
        return arrays, {"lumen_pressure_kPa": float(self._p0_accepted), "totals": dict(self.totals)}

    def restore(self, arrays: dict, meta: dict) -> None:
        n_w = self.W.dofmap.index_map.size_local * self.W.dofmap.index_map_bs
        self.state.x.array[:n_w] = arrays["state"]
        self.state.x.scatter_forward()
        accepted = []
        for name in ("gamma_l", "gamma_c"):
            fn = fem.Function(self.P1)
            fn.x.array[:len(arrays[name])] = arrays[name]
            fn.x.scatter_forward()
            accepted.append(fn.x.array.copy())
        self._gamma_accepted = tuple(accepted)
        self._gamma_target = tuple(a.copy() for a in accepted)
        self.gamma_l.x.array[:], self.gamma_c.x.array[:] = accepted
        self._p0_accepted = self._p0_target = meta["lumen_pressure_kPa"]
        self.lumen_pressure.value = self._p0_accepted
        if "contact_multiplier" in arrays and self.contact is not None:
            m = self.contact.multiplier
            m.x.array[:len(arrays["contact_multiplier"])] = arrays["contact_multiplier"]
            m.x.scatter_forward()
        self.totals.update(meta["totals"])
        self._sync()

    def stats(self) -> dict:
        t = dict(self.totals)
        t["krylov_its_per_newton"] = t["krylov_its"] / max(t["newton_its"], 1)
        t["dofs"] = self.dofs()
        t["element"] = self.cfg.element
        t["linear_solver"] = "fieldsplit" if self.uses_fieldsplit else "other"
        return t
