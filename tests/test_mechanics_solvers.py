"""Mechanics solvers: the fast default against the legacy configuration (same answers),
mesh robustness of the fieldsplit preconditioner, 1 vs 2 ranks, and the contact wiring (a
stand-in contact model, and SelfContact on the U-tube)."""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from mpi4py import MPI

from parallel_gut.mechanics import boundary_conditions as bc
from parallel_gut import config
from parallel_gut.mesh import build as build_domain
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2, OUTER
from parallel_gut.mechanics import Mechanics, prescribed_smc_potential
from parallel_gut.io.probes import PointProbes


def slab(n, comm=MPI.COMM_WORLD):
    cfg = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=4.0, width_cm=1.0, cells_along=8 * n, cells_across=2 * n))
    return build_domain(cfg, comm)


def activate(mech, amplitude=1.0, band=(1.5, 2.5), edge=1.0):
    p = config.PrescribedActivation(amplitude=amplitude, ramp_time_s=1.0, s_start_cm=band[0],
                                    s_end_cm=band[1], edge_cm=edge)
    prescribed_smc_potential(mech.activation.smc_potential, mech.activation.s_nodes, p, 1.0)
    mech.set_activation(mech.activation.smc_potential.copy())


def _slab_steps(preset: str, amplitudes=(0.4, 0.7, 1.0)):
    """A slab with Robin springs and a contraction band raised in three load steps (so that
    a lagged preconditioner is carried across solves): the displacement after each step, the
    step reports, and the solver's PCSetUp count."""
    from petsc4py import PETSc
    cfg = config.MechanicsConfig()
    cfg.linear_solver = preset
    mech = Mechanics(slab(2), cfg)
    setups = PETSc.Log.Event("PCSetUp")
    PETSc.Log.begin()
    before = setups.getPerfInfo()["count"]
    fields, reports = [], []
    for amplitude in amplitudes:
        activate(mech, amplitude=amplitude)
        reports.append(mech.solve())
        fields.append(mech.displacement.x.array.copy())
    return fields, reports, setups.getPerfInfo()["count"] - before, mech


def test_fast_default_and_legacy_preset_give_the_same_answer():
    """The default preset (GAMG on u, preconditioner rebuilt every third Jacobian across
    solves, Eisenstat-Walker Krylov tolerances) and the pre-issue-11 configuration
    ("fieldsplit-legacy": BoomerAMG rebuilt at every Newton iteration, FGMRES to 1e-8) stop
    at the same nonlinear tolerance, so their displacements agree far below the 1e-3 the
    issue asks for, at every step; the default does take the cheaper path: fewer
    preconditioner set-ups, no more Newton iterations. Its V-cycle (plain aggregation, two
    Chebyshev sweeps) is cheaper than either BoomerAMG's or smoothed aggregation's, so its
    Krylov count (201 against 192 here) is no measure of its cost (bench mechanics-levers
    measures that); it is held within 1.5x of the legacy one, where inexact solves that
    failed to converge would show."""
    assert config.MechanicsConfig().linear_solver == "fieldsplit"
    fast, fast_reports, fast_setups, mech = _slab_steps("fieldsplit")
    legacy, legacy_reports, legacy_setups, _ = _slab_steps("fieldsplit-legacy")
    umax = max(np.max(np.abs(u)) for u in legacy)
    assert umax > 0.05                      # a real deformation, not the trivial solution
    for u_fast, u_legacy in zip(fast, legacy):
        assert np.max(np.abs(u_fast - u_legacy)) < 1e-6 * umax, np.max(np.abs(u_fast - u_legacy))
    # the nonlinear tolerance is the same: the fast answer's residual is converged
    assert mech.problem.residual_norm() <= max(1e-9 * fast_reports[-1].residual_norms[0],
                                               1e-10)
    assert sum(r.krylov_its for r in fast_reports) < 1.5 * sum(
        r.krylov_its for r in legacy_reports)
    assert sum(r.newton_its for r in fast_reports) <= sum(
        r.newton_its for r in legacy_reports) + 3
    assert fast_setups < legacy_setups, (fast_setups, legacy_setups)


@pytest.mark.slow
def test_fieldsplit_iterations_grow_at_most_1_3x_under_refinement():
    """BoomerAMG fieldsplit ("fieldsplit-legacy": Schur lower, BoomerAMG on u, -zeta L -
    M_p/(2 mu) with SOR on S, FGMRES to 1e-8): outer FGMRES iterations per Newton step on a
    slab with Robin springs and a contraction band, before and after one uniform refinement
    (8x the cells). Measured: 11.6 -> 13.6, on the isochoric law at beta 0.3 that the
    legacy solver was tuned on (pinned here); the default law's stronger contraction
    (non-isochoric, beta 0.48) gives 12.9 -> 17.9, 1.39x."""
    per_newton = []
    for n in (2, 4):
        cfg = config.MechanicsConfig()
        cfg.linear_solver = "fieldsplit-legacy"
        cfg.activation.isochoric, cfg.activation.beta_l, cfg.activation.beta_c = True, 0.3, 0.3
        mech = Mechanics(slab(n), cfg)
        activate(mech)
        report = mech.solve()
        assert report.cutbacks == 0
        per_newton.append(report.krylov_its_per_newton)
    assert per_newton[1] <= 1.3 * per_newton[0], per_newton


def _u_tube_probe_values(comm):
    cfg = config.load("ep-tube")
    domain = build_domain(cfg.geometry, comm)
    mech = Mechanics(domain, cfg.mechanics)
    activate(mech, amplitude=0.6, band=(3.0, 7.0), edge=1.0)
    report = mech.solve()
    mech.update_outputs()
    line = domain.centreline
    s = np.linspace(1.0, line.length - 1.0, 7)
    mid_wall = cfg.geometry.tube.outer_radius_cm - 0.5 * cfg.geometry.tube.wall_thickness_cm
    points = line.point(s) + mid_wall * np.array([0.0, 0.0, 1.0])
    probes = PointProbes(domain.mesh, points, [f"p{i}" for i in range(len(points))])
    return (probes.evaluate(mech.displacement_out), probes.evaluate(mech.pressure_out),
            mech.max_displacement(), report)


@pytest.mark.slow
@pytest.mark.mpi(min_size=2)
def test_one_and_two_ranks_agree(petsc_tight):
    """The U-tube with a contraction band, default (fieldsplit) solver: displacement and
    pressure at probes agree between a serial solve and a solve on all ranks to 1e-8."""
    u1, p1, umax1, _ = _u_tube_probe_values(MPI.COMM_SELF)
    u2, p2, umax2, report = _u_tube_probe_values(MPI.COMM_WORLD)
    assert umax1 > 0.05                      # a real deformation, not the trivial solution
    assert np.all(np.isfinite(u1)) and np.all(np.isfinite(u2))
    assert np.max(np.abs(u1 - u2)) < 1e-8, np.max(np.abs(u1 - u2))
    assert np.max(np.abs(p1 - p2)) < 1e-8, np.max(np.abs(p1 - p2))
    assert abs(umax1 - umax2) < 1e-8


@pytest.fixture
def petsc_tight():
    from petsc4py import PETSc
    opts = PETSc.Options()
    keys = {"mech_snes_rtol": 1e-12, "mech_snes_atol": 1e-11, "mech_ksp_rtol": 1e-10}
    for k, v in keys.items():
        opts[k] = v
    yield
    for k in keys:
        opts.delValue(k)


class SpringContact:
    """A stand-in contact model (parallel_gut.contact.protocol.ContactModel): springs of
    stiffness k on the outer surface (the same term as a constant-eta Robin condition), a
    search counter, and multipliers that ask for ``outer`` Uzawa updates."""

    def __init__(self, domain, k, outer):
        self.ds = ufl.Measure("ds", domain=domain.mesh, subdomain_data=domain.facet_tags)
        self.cfg = config.ContactConfig(augmented_lagrangian=True, al_max_iterations=5,
                                        partner_tangent=False, update="step")
        self.al_tolerance = 0.5
        self.k, self.outer, self.updates, self.al_updates = k, outer, 0, 0
        self.last_max = None

    def residual(self, u, v):
        F = ufl.Identity(3) + ufl.grad(u)
        return bc.spring_residual(self.k, F, u, v, self.ds(OUTER))

    def update(self, displacement):
        self.updates += 1
        self.last_max = float(np.max(np.abs(displacement.x.array), initial=0.0))

    def refresh_partners(self, displacement):
        raise AssertionError("no partner tangent asked for")

    def add_partner_tangent(self, A, u, test=None, trial=None, bc_global=None):
        raise AssertionError("no partner tangent asked for")

    def multiplier_change(self):
        return 1.0 if self.al_updates < self.outer else 0.0

    def update_multipliers(self):
        self.al_updates += 1

    def stats(self):
        return {"updates": self.updates}

    def checkpoint_arrays(self):
        return {"spring_updates": np.array([self.al_updates], dtype=float)}

    def restore_arrays(self, arrays):
        self.al_updates = int(arrays["spring_updates"][0])


@pytest.mark.slow
@pytest.mark.mpi
def test_contact_hooks():
    """The contact residual enters the problem (same answer as the equivalent Robin springs),
    the search sees the current displacement before every solve (and once after each, for
    the pairing test), the Uzawa loop runs as long as the multipliers ask for it, and the
    model's own state goes into the checkpoint."""
    from parallel_gut.contact.protocol import ContactModel
    from parallel_gut.mechanics import MixedSpaces

    k = 0.2
    cfg = config.MechanicsConfig()
    cfg.robin.eta_max_kPa_cm = cfg.robin.eta_min_kPa_cm = k
    domain = slab(1)
    robin = Mechanics(domain, cfg)
    activate(robin)
    robin.solve()

    cfg2 = config.MechanicsConfig()
    cfg2.robin.enabled = False
    spaces = MixedSpaces(domain.mesh, cfg2.element)
    contact = SpringContact(domain, k, outer=2)
    assert isinstance(contact, ContactModel)
    mech = Mechanics(domain, cfg2, spaces=spaces, contact=contact)
    activate(mech)
    report = mech.solve()
    assert np.max(np.abs(mech.displacement.x.array - robin.displacement.x.array)) < 1e-8
    assert report.outer_iterations == 2 and contact.al_updates == 2
    assert report.pairing_rounds == 3 and contact.updates == 6
    assert contact.last_max == pytest.approx(float(np.max(np.abs(mech.displacement.x.array))))
    arrays, meta = mech.checkpoint()
    assert sorted(arrays) == ["gamma_c", "gamma_l", "spring_updates", "state"]
    assert sorted(meta) == ["lumen_pressure_kPa", "totals"]
    contact.al_updates = 0
    mech.restore(arrays, meta)
    assert contact.al_updates == 2 and mech.stats()["steps"] == 1


def _self_contact(domain, cfg, spaces):
    from parallel_gut.contact import SelfContact
    return SelfContact(domain.mesh, domain.facet_tags, (CONTACT_1, CONTACT_2),
                       spaces.displacement_space, cfg.contact, stiffness_kPa=5.0,
                       jacobian_numbering=spaces.displacement_jacobian_numbering())


@pytest.mark.slow
def test_contact_with_partner_tangent_keeps_newton_quadratic():
    """The U-tube inflated by a lumen pressure until the facing walls of the two limbs touch,
    with parallel_gut.contact.SelfContact built on the mechanics' displacement space: the
    contact forces on the two surfaces are equal and opposite, and with the partner tangent
    wired into the Jacobian every Newton solve converges quadratically (measured: 27 Newton
    iterations in 12 pairing rounds; without the partner tangent 220 in 60 rounds, a cap of
    60 given for the measurement, without settling)."""
    from parallel_gut.mechanics import MixedSpaces

    cfg = config.load("mechanics-activation", ["mechanics.prescribed.amplitude=0.0",
                                               "mechanics.lumen_pressure_kPa=2.5",
                                               # Newton's own order: linear solves to 1e-8
                                               "mechanics.linear_solver=fieldsplit-legacy"])
    assert cfg.contact.partner_tangent
    domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
    spaces = MixedSpaces(domain.mesh, cfg.mechanics.element)
    mech = Mechanics(domain, cfg.mechanics, spaces=spaces,
                     contact=_self_contact(domain, cfg, spaces))
    solves = []
    plain_solve = mech.problem.solve

    def logged(stop_below=None):
        result = plain_solve(stop_below)
        solves.append(np.array(result.residual_norms))
        return result
    mech.problem.solve = logged
    mech.set_prescribed_activation(0.0)
    report = mech.solve()
    stats = mech.contact.stats()
    assert stats["active_points"] > 0
    f1, f2 = (np.array(f) for f in stats["contact_force"])
    assert np.linalg.norm(f1 + f2) < 0.02 * np.linalg.norm(f1)
    assert report.pairing_rounds < cfg.contact.max_pairing_iterations
    orders = []
    for norms in solves:
        for k in range(1, len(norms) - 1):
            # the asymptotic range: below 1e-4 of the solve's first residual (the first
            # solve's first iterations barely reduce it, and at 1e-3 of it one iteration
            # with the energy at one point per cell read 1.4), above round-off
            if norms[k] < 1e-4 * norms[0] and norms[k + 1] > 1e-12:
                orders.append(np.log(norms[k + 1] / norms[k]) / np.log(norms[k] / norms[k - 1]))
    assert orders and min(orders) > 1.7, (orders, solves)


def _resident_MiB() -> float:
    """This process' resident memory [MiB], after returning freed heap to the system (so that
    only memory still allocated counts)."""
    import ctypes
    import os
    ctypes.CDLL("libc.so.6").malloc_trim(0)
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.mpi
def test_repeated_contact_solves_do_not_grow_memory():
    """A run's memory must not grow with its number of solves. The U-tube inflated into
    self-contact is solved again 30 times at its solution: each solve runs the whole contact
    loop (searches, residual norms, a Newton solve with its Jacobian and partner tangent).
    Until petsc4py temporaries were freed explicitly (parallel_gut.solvers.objects) each
    such solve left at least four vectors of the mechanics state allocated (measured: 19.4
    MiB over the 30 solves, against 0.12 MiB for one vector); now the growth over the 30
    solves must stay below one such vector."""
    from parallel_gut.mechanics import MixedSpaces

    cfg = config.load("mechanics-activation", ["mechanics.prescribed.amplitude=0.0",
                                               "mechanics.lumen_pressure_kPa=2.5"])
    comm = MPI.COMM_WORLD
    domain = build_domain(cfg.geometry, comm)
    spaces = MixedSpaces(domain.mesh, cfg.mechanics.element)
    mech = Mechanics(domain, cfg.mechanics, spaces=spaces,
                     contact=_self_contact(domain, cfg, spaces))
    mech.set_prescribed_activation(0.0)
    for _ in range(3):   # into contact; later solves start at the solution
        report = mech.solve()
    assert not report.failures and mech.contact.stats()["active_points"] > 0
    vector_MiB = 8.0 * mech.state.x.array.size / 2**20   # one local state vector
    before = _resident_MiB()
    for _ in range(30):
        report = mech.solve()
        assert not report.failures and report.pairing_rounds >= 1
    growth = comm.allreduce(_resident_MiB() - before, op=MPI.MAX)
    assert growth < vector_MiB, (growth, vector_MiB)


def _inflated_into_contact(comm, preset="fieldsplit"):
    """The U-tube of the test above, inflated into self-contact, on ``comm``: probe
    displacements, max |u|, the contact forces on the two strips and the smallest gap."""
    from parallel_gut.mechanics import MixedSpaces

    cfg = config.load("mechanics-activation", ["mechanics.prescribed.amplitude=0.0",
                                               "mechanics.lumen_pressure_kPa=2.5",
                                               f"mechanics.linear_solver={preset}"])
    domain = build_domain(cfg.geometry, comm)
    spaces = MixedSpaces(domain.mesh, cfg.mechanics.element)
    mech = Mechanics(domain, cfg.mechanics, spaces=spaces,
                     contact=_self_contact(domain, cfg, spaces))
    mech.set_prescribed_activation(0.0)
    mech.solve()
    mech.update_outputs()
    stats = mech.contact.stats()
    line = domain.centreline
    s = np.linspace(1.0, line.length - 1.0, 9)
    tube = cfg.geometry.tube
    mid_wall = tube.outer_radius_cm - 0.5 * tube.wall_thickness_cm
    points = line.point(s) + mid_wall * np.array([0.0, 0.0, 1.0])
    probes = PointProbes(domain.mesh, points, [f"p{i}" for i in range(len(points))])
    return (probes.evaluate(mech.displacement_out), mech.max_displacement(),
            np.array(stats["contact_force"]), stats["smallest_gap_cm"], stats["active_points"])


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.mpi(min_size=2)
def test_self_contact_on_the_u_tube_one_and_two_ranks_agree(petsc_tight):
    """The U-tube inflated into self-contact (mesentery springs, pairing iteration, partner
    tangent): displacements, contact forces and the smallest gap agree between 1 and 2 ranks
    to 1e-8, so the gathered search, the scatter back and the pairing rounds do not depend on
    the partition."""
    u1, umax1, f1, gap1, active1 = _inflated_into_contact(MPI.COMM_SELF)
    u2, umax2, f2, gap2, active2 = _inflated_into_contact(MPI.COMM_WORLD)
    assert active1 > 0 and np.linalg.norm(f1[0]) > 0.1          # really in contact
    assert np.all(np.isfinite(u1)) and np.all(np.isfinite(u2))
    assert active1 == active2
    assert np.max(np.abs(u1 - u2)) < 1e-8, np.max(np.abs(u1 - u2))
    assert abs(umax1 - umax2) < 1e-8
    assert np.max(np.abs(f1 - f2)) < 1e-8 * np.linalg.norm(f1[0]), np.max(np.abs(f1 - f2))
    assert abs(gap1 - gap2) < 1e-8


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_self_contact_fast_default_and_legacy_preset_agree():
    """The U-tube inflated into self-contact (pairing rounds, partner tangent added into the
    Jacobian's grown pattern, P = J + M_p following it): the default preset and the legacy
    one agree on the displacements, the contact forces and the smallest gap far below the
    issue's 1e-3."""
    u_fast, umax_fast, f_fast, gap_fast, active_fast = _inflated_into_contact(MPI.COMM_WORLD)
    u_leg, umax_leg, f_leg, gap_leg, active_leg = _inflated_into_contact(
        MPI.COMM_WORLD, "fieldsplit-legacy")
    assert active_leg > 0 and np.linalg.norm(f_leg[0]) > 0.1          # really in contact
    assert active_fast == active_leg
    assert abs(umax_fast / umax_leg - 1.0) < 1e-6
    assert np.max(np.abs(u_fast - u_leg)) < 1e-6 * umax_leg, np.max(np.abs(u_fast - u_leg))
    assert np.max(np.abs(f_fast - f_leg)) < 1e-5 * np.linalg.norm(f_leg[0])
    assert abs(gap_fast - gap_leg) < 1e-6


def _nonlinear_diffusion(V, prefix, lag):
    """-div((1 + 20 u^2) grad u) = 20 on the unit square (P1 space ``V``), u = 0 on the
    boundary: Newton's Jacobian changes much between iterations. GMRES limited to 2
    iterations at rtol 1e-10 meets its tolerance only with the current Jacobian's LU."""
    from dolfinx import fem, mesh as dmesh
    from petsc4py import PETSc
    from parallel_gut.solvers.snes import SNESProblem
    msh = V.mesh
    u, v = fem.Function(V), ufl.TestFunction(V)
    residual = ((1 + 20 * u ** 2) * ufl.inner(ufl.grad(u), ufl.grad(v)) - 20.0 * v) * ufl.dx
    facets = dmesh.locate_entities_boundary(msh, 1, lambda x: np.full(x.shape[1], True))
    bc0 = fem.dirichletbc(PETSc.ScalarType(0.0), fem.locate_dofs_topological(V, 1, facets), V)
    return u, SNESProblem(residual, u, [bc0], prefix=prefix, defaults={
        "snes_linesearch_type": "basic", "snes_lag_preconditioner": lag,
        "snes_lag_preconditioner_persists": 1, "ksp_type": "gmres", "ksp_max_it": 2,
        "ksp_rtol": 1e-10, "pc_type": "lu"})


@pytest.mark.mpi
def test_a_stale_lagged_preconditioner_is_rebuilt_and_newton_still_converges():
    """With the LU lagged by 4 the Krylov solve fails at the second Newton iteration
    (DIVERGED_LINEAR_SOLVE); SNESProblem repeats the solve with the preconditioner rebuilt
    at every iteration, converges to the solution of an unlagged Newton (1e-10), and puts
    the lag back for the next solves."""
    from dolfinx import mesh as dmesh
    from petsc4py import PETSc
    from parallel_gut import compat
    # one mesh for both (two meshes may be partitioned differently on 2 ranks)
    V = compat.function_space(dmesh.create_unit_square(MPI.COMM_WORLD, 12, 12), "Lagrange", 1)
    reference, exact = _nonlinear_diffusion(V, "lagref_", 1)
    unlagged = exact.solve()
    assert unlagged.converged
    u, problem = _nonlinear_diffusion(V, "lagged_", 4)
    result = problem.solve()
    assert result.converged and result.retried_fresh_pc
    assert problem.fresh_pc_retries == 1
    # the residual history is the converged attempt's alone: it starts from the initial
    # residual once (the failed attempt started there too) and ends converged; the counts
    # add both attempts
    norms = np.array(result.residual_norms)
    assert np.isclose(norms[0], unlagged.residual_norms[0], rtol=1e-8)
    assert np.sum(np.isclose(norms, norms[0], rtol=1e-8)) == 1
    assert norms[-1] < 1e-8 * norms[0]
    assert len(norms) < result.newton_its + 1 and result.newton_its > unlagged.newton_its
    err = MPI.COMM_WORLD.allreduce(float(np.max(np.abs(u.x.array - reference.x.array))),
                                   op=MPI.MAX)
    assert err < 1e-10 * MPI.COMM_WORLD.allreduce(float(np.max(np.abs(reference.x.array))),
                                                  op=MPI.MAX)
    assert PETSc.Options().getInt("lagged_snes_lag_preconditioner") == 4


def _fail_next_linear_solve(ksp):
    """Make the next Krylov solve of ``ksp`` end DIVERGED_MAX_IT at its first iteration (a
    stand-in for a preconditioner gone stale), then give ``ksp`` PETSc's default
    convergence test back for every solve after it."""
    from petsc4py import PETSc

    def fail_once(ksp, its, rnorm):
        ksp.setConvergenceTest(None)                  # PETSc's default test from now on
        return PETSc.KSP.ConvergedReason.DIVERGED_MAX_IT
    ksp.setConvergenceTest(fail_once)


@pytest.mark.mpi
def test_a_failed_linear_solve_of_the_default_solver_is_recovered_before_any_cutback():
    """The default preset (GAMG fieldsplit, lagged by 3 across solves): the second load step's
    first Krylov solve is made to fail. SNESProblem rebuilds the preconditioner from the
    current Jacobian and repeats the solve: the step converges without a cut-back, to the
    displacement of the same steps without the fault (to Newton's tolerance), and the
    rebuild is counted in the step's report and in the mechanics' totals."""
    cfg = config.MechanicsConfig()
    assert cfg.linear_solver == "fieldsplit"
    domain = slab(2)
    runs = {}
    for faulted in (False, True):
        mech = Mechanics(domain, cfg)
        activate(mech, amplitude=0.4)
        first = mech.solve()
        activate(mech, amplitude=1.0)
        if faulted:
            _fail_next_linear_solve(mech.problem.snes.getKSP())
        runs[faulted] = (first, mech.solve(), mech.displacement.x.array.copy(), mech.totals)
    (first, clean, u_clean, totals_clean) = runs[False]
    (_, recovered, u_recovered, totals) = runs[True]
    assert first.fresh_pc_retries == 0 and clean.fresh_pc_retries == 0
    assert recovered.fresh_pc_retries == 1 and totals["fresh_pc_retries"] == 1
    assert totals_clean["fresh_pc_retries"] == 0
    assert recovered.cutbacks == 0 and recovered.increments == 1 and not recovered.failures
    umax = MPI.COMM_WORLD.allreduce(float(np.max(np.abs(u_clean))), op=MPI.MAX)
    assert umax > 0.05                      # a real deformation, not the trivial solution
    err = MPI.COMM_WORLD.allreduce(float(np.max(np.abs(u_recovered - u_clean))), op=MPI.MAX)
    assert err < 1e-6 * umax, err
