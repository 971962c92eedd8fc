"""Mechanics against analytic answers: homogeneous deformations, active shortening,
incompressibility under refinement, Newton's rate, the Robin springs, cut-backs."""
from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import config
from parallel_gut.mechanics import Mechanics, MechanicsDivergence, prescribed_smc_potential
from parallel_gut.mechanics import boundary_conditions as bc
from parallel_gut.mechanics import fibres
from parallel_gut.io.probes import PointProbes
from parallel_gut.mechanics.material import Material
from parallel_gut.mechanics.pressure import paper_pressure_at
from parallel_gut.mesh import OUTER, build as build_domain
from parallel_gut.solvers import options as options_

MU, K1, K2 = 2.5, 5.14, 1.19


@pytest.fixture
def petsc_options():
    """Set PETSc options for one test (solvers.options.temporary) and restore them after."""
    with contextlib.ExitStack() as stack:
        yield lambda **options: stack.enter_context(options_.temporary(options))


def cube(n, comm=MPI.COMM_WORLD):
    """Unit cube as a slab Domain (facet tags: x = 0 / x = 1 as the ends, rest outer)."""
    cfg = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=1.0, width_cm=1.0, cells_along=n, cells_across=n))
    return build_domain(cfg, comm)


def mechanics_config(**changes):
    cfg = config.MechanicsConfig()
    cfg.robin.enabled = False
    cfg.linear_solver = "direct"
    for key, value in changes.items():
        obj = cfg
        *path, last = key.split(".")
        for part in path:
            obj = getattr(obj, part)
        setattr(obj, last, value)
    return cfg


def symmetry_planes(stretch=None):
    """u_x = 0 on x = 0, u_y = 0 on y = 0, u_z = 0 on z = 0 (and u_x = stretch - 1 on x = 1)."""
    def make(W):
        out = []
        for i in range(3):
            Wi = W.sub(0).sub(i)
            dofs = fem.locate_dofs_geometrical((Wi, Wi.collapse()[0]),
                                               lambda x, i=i: np.isclose(x[i], 0.0))
            out.append(fem.dirichletbc(fem.Function(Wi.collapse()[0]), dofs, Wi))
        if stretch is not None:
            Wx = W.sub(0).sub(0)
            Vx = Wx.collapse()[0]
            g = fem.Function(Vx)
            g.x.array[:] = stretch - 1.0
            dofs = fem.locate_dofs_geometrical((Wx, Vx), lambda x: np.isclose(x[0], 1.0))
            out.append(fem.dirichletbc(g, dofs, Wx))
        return out
    return make


def nodal(mech):
    """Reference node coordinates, nodal displacement and pressure of the solution."""
    mech.update_outputs()
    X = mech.displacement_out.function_space.tabulate_dof_coordinates()
    return X, mech.displacement_out.x.array.reshape(-1, 3), mech.pressure_out.x.array


def reaction_x_on_right_face(mech) -> float:
    """Sum of the u_x residual entries on x = 1 (partition of unity: the total reaction)."""
    b = fem.petsc.assemble_vector(fem.form(mech.forms.residual))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    Wx = mech.W.sub(0).sub(0)
    dofs = fem.locate_dofs_geometrical((Wx, Wx.collapse()[0]), lambda x: np.isclose(x[0], 1.0))[0]
    n_own = mech.W.dofmap.index_map.size_local
    local = float(b.array_r[dofs[dofs < n_own]].sum())
    return mech.comm.allreduce(local, op=MPI.SUM)


def fibre_material(comm_mesh):
    return config.ZoneMaterial(mu_kPa=MU, k1_l_kPa=K1, k2_l=K2, k1_c_kPa=0.0, k2_c=1.0,
                               k1_d_kPa=0.0, k2_d=1.0)


# --------------------------------------------------------------------------------------------
@pytest.mark.mpi
@pytest.mark.parametrize("element", ["P1-P1", "P2-P1"])
def test_uniaxial_stretch_fibre_along_stretch(element):
    """F = diag(lam, lam^-1/2, lam^-1/2), fibre along x in tension: analytic p and P_xx."""
    lam = 1.25
    domain = cube(2)
    mat = Material(domain.mesh, None, fibre_material(domain.mesh))
    mech = Mechanics(domain, mechanics_config(element=element),
                     fibres=fibres.uniform((1, 0, 0), (0, 1, 0), 35.0), material=mat,
                     dirichlet=symmetry_planes(stretch=lam))
    report = mech.solve()
    assert report.increments == 1
    X, u, p = nodal(mech)
    a = lam ** -0.5
    expected = X * np.array([lam - 1.0, a - 1.0, a - 1.0])
    assert np.max(np.abs(u - expected)) < 1e-9
    p_exact = 2 * MU * (1 / lam - 1)               # lateral faces traction free
    assert np.max(np.abs(p - p_exact)) < 1e-8
    I4 = lam ** 2
    P_xx = 2 * MU * (lam - 1 / lam) + K1 * (I4 - 1) * math.exp(K2 * (I4 - 1) ** 2) * lam \
        - p_exact / lam
    assert abs(reaction_x_on_right_face(mech) - P_xx) < 1e-8 * abs(P_xx)
    assert P_xx > 2 * (2 * MU * (lam - 1 / lam) - p_exact / lam)  # the fibre does carry load


@pytest.mark.mpi
def test_uniaxial_stretch_fibre_across_is_switched_off():
    """Fibre along y is compressed (I4 = 1/lam < 1): no fibre stress, the answer is the
    isotropic one, with equal lateral contraction in y and z."""
    lam = 1.25
    domain = cube(2)
    mat = Material(domain.mesh, None, fibre_material(domain.mesh))
    mech = Mechanics(domain, mechanics_config(),
                     fibres=fibres.uniform((0, 1, 0), (1, 0, 0), 35.0), material=mat,
                     dirichlet=symmetry_planes(stretch=lam))
    mech.solve()
    X, u, p = nodal(mech)
    a = lam ** -0.5
    assert np.max(np.abs(u - X * np.array([lam - 1.0, a - 1.0, a - 1.0]))) < 1e-9
    p_exact = 2 * MU * (1 / lam - 1)
    assert np.max(np.abs(p - p_exact)) < 1e-8
    P_xx = 2 * MU * (lam - 1 / lam) - p_exact / lam
    assert abs(reaction_x_on_right_face(mech) - P_xx) < 1e-8 * abs(P_xx)


def _uniformly_activated_cube(cfg, g_l, g_c):
    """The unit cube on symmetry planes, unloaded, under uniform (gamma_l, gamma_c) along
    (x, y), solved: (domain, mechanics, X, u, p) at the nodes."""
    domain = cube(2)
    mech = Mechanics(domain, cfg, fibres=fibres.uniform((1, 0, 0), (0, 1, 0), 35.0),
                     dirichlet=symmetry_planes())
    n = len(mech.activation.gamma_l.x.array)
    mech.set_activation_strains(np.full(n, g_l), np.full(n, g_c))
    mech.solve()
    return (domain, mech, *nodal(mech))


@pytest.mark.mpi
def test_pure_active_shortening_is_stress_free():
    """Zero load, uniform activation: F = F_a exactly (isochoric), p = 0, all four fibre
    families with the paper's healthy parameters at zero elastic stretch."""
    g_l, g_c = -0.2, -0.1
    _, _, X, u, p = _uniformly_activated_cube(mechanics_config(**{"activation.isochoric": True}),
                                              g_l, g_c)
    g_n = 1.0 / ((1 + g_l) * (1 + g_c)) - 1.0
    assert np.max(np.abs(u - X * np.array([g_l, g_c, g_n]))) < 1e-9
    assert np.max(np.abs(p)) < 1e-8


@pytest.mark.mpi
def test_activation_law_from_smc_potential():
    """gamma_j = -beta_j <u_s - u_th>_+ at the nodes, capped; the result is F = F_a (for the
    isochoric law)."""
    domain = cube(1)
    cfg = mechanics_config(**{"activation.isochoric": True})
    mech = Mechanics(domain, cfg, fibres=fibres.uniform((1, 0, 0), (0, 1, 0), 35.0),
                     dirichlet=symmetry_planes())
    us = fem.Function(mech.activation.P1)
    us.x.array[:] = 0.9
    mech.set_activation(us)
    mech.solve()
    act = cfg.activation
    g_l, g_c = -act.beta_l * (0.9 - act.threshold), -act.beta_c * (0.9 - act.threshold)
    state = mech.activation
    assert np.allclose(state.gamma_l.x.array, g_l) and np.allclose(state.gamma_c.x.array, g_c)
    X, u, _ = nodal(mech)
    g_n = 1.0 / ((1 + g_l) * (1 + g_c)) - 1.0
    # 3e-9 relative to the strains (g_n = 1.6 at the default beta; Newton's tolerance)
    assert np.max(np.abs(u - X * np.array([g_l, g_c, g_n]))) < 1e-9 * max(1.0, abs(g_n)) * 3
    us.x.array[:] = act.threshold - 0.05          # below threshold: relaxed
    mech.set_activation(us)
    mech.solve()
    assert np.max(np.abs(mech.displacement.x.array)) < 1e-10


def _free_stretches_non_isochoric(g_l, g_c, omega_deg, m):
    """The homogeneous answer for a free cube under the uniform non-isochoric active strain
    F_a = diag(1 + g_l, 1 + g_c, 1), written out independently of the code's UFL: with
    F = diag(lam) (det = 1) and C_e = diag(lam^2 / a^2), traction-free means
    lam_i dPsi/dlam_i = p for i = 1, 2, 3, where Psi = J_a [mu (I1_e - 3 - 2 ln J_e)
    + sum_f k1/(4 k2) (exp(k2 <I4_f - 1>_+^2) - 1)] (the material module's energy). Returns
    (lam, p). Without fibres the answer is lam = J_a^(-1/3) a, p = 2 mu (J_a^(1/3) - J_a)."""
    from scipy.optimize import fsolve
    a = np.array([1 + g_l, 1 + g_c, 1.0])
    Ja = a.prod()
    w, c2 = math.sin(math.radians(omega_deg))**2, math.cos(math.radians(omega_deg))**2
    # (k1, k2, weights of C_e's diagonal in I4): l, c, d1, d2 (d1 and d2 alike here)
    families = [(m.k1_l_kPa, m.k2_l, (1, 0, 0)), (m.k1_c_kPa, m.k2_c, (0, 1, 0)),
                (m.k1_d_kPa, m.k2_d, (w, c2, 0)), (m.k1_d_kPa, m.k2_d, (w, c2, 0))]

    def equations(z):
        lam = np.array([z[0], z[1], 1.0 / (z[0] * z[1])])
        ce = lam**2 / a**2
        dpsi = m.mu_kPa * (2 * lam / a**2 - 2 / lam)
        for k1, k2, weights in families:
            e = max(np.dot(weights, ce) - 1.0, 0.0)
            dpsi = dpsi + 0.5 * k1 * e * math.exp(k2 * e * e) * np.array(weights) * 2 * lam / a**2
        return Ja * lam * dpsi - z[2]

    z = fsolve(equations, [1 + g_l, 1 + g_c, 0.0], xtol=1e-14)
    assert np.max(np.abs(equations(z))) < 1e-12
    return np.array([z[0], z[1], 1.0 / (z[0] * z[1])]), z[2]


@pytest.mark.mpi
@pytest.mark.parametrize("with_fibres", [False, True])
def test_non_isochoric_active_strain_on_a_free_cube(with_fibres):
    """gamma_n = 0 (det F_a < 1, the default law): the incompressible cube cannot follow F_a,
    so it shortens by J_a^(-1/3) F_a (no fibres) and carries a pressure; with the paper's
    healthy fibres the stretches come from the 3-equation balance above."""
    cfg = mechanics_config(**{"activation.isochoric": False})
    if not with_fibres:
        for key in ("k1_l_kPa", "k1_c_kPa", "k1_d_kPa"):
            setattr(cfg.material.healthy, key, 0.0)
    g_l, g_c = -0.2, -0.1
    domain, mech, X, u, p = _uniformly_activated_cube(cfg, g_l, g_c)
    lam, p_exact = _free_stretches_non_isochoric(g_l, g_c, 35.0, cfg.material.healthy)
    Ja = (1 + g_l) * (1 + g_c)
    if not with_fibres:
        assert np.allclose(lam, Ja**(-1 / 3) * np.array([1 + g_l, 1 + g_c, 1.0]), atol=1e-12)
        assert abs(p_exact - 2 * MU * (Ja**(1 / 3) - Ja)) < 1e-12
    assert np.max(np.abs(u - X * (lam - 1.0))) < 1e-9
    assert np.max(np.abs(p - p_exact)) < 1e-8
    # the printed (paper's) pressure: for the paper's J_a mu (I1_e - 3) - p (J - 1) without
    # fibres the multiplier of the free cube is 2 mu J_a^(1/3); in general p + 2 mu J_a
    probes = PointProbes(domain.mesh, np.array([[0.3, 0.4, 0.5], [0.9, 0.1, 0.2]]), ["a", "b"])
    printed = paper_pressure_at(probes, mech)[:, 0]
    paper = 2 * MU * Ja**(1 / 3) if not with_fibres else p_exact + 2 * MU * Ja
    assert np.allclose(printed, paper, rtol=0, atol=1e-8)


def _volume_defect(n, element):
    """|| J - 1 ||_L2 for a non-homogeneous activation gamma_c = -0.3 x on the unit cube."""
    domain = cube(n, MPI.COMM_WORLD)
    mech = Mechanics(domain, mechanics_config(element=element, linear_solver="fieldsplit"),
                     fibres=fibres.uniform((1, 0, 0), (0, 1, 0), 35.0),
                     dirichlet=symmetry_planes())
    x = mech.activation.P1.tabulate_dof_coordinates()
    mech.set_activation_strains(np.zeros(len(x)), -0.3 * x[:, 0])
    mech.solve()
    return mech.volume_change()


@pytest.mark.slow
@pytest.mark.parametrize("element,sizes,rate", [("P1-P1", (4, 8, 16), 0.9),
                                                ("P2-P1", (4, 8), 1.6)])
def test_incompressibility_improves_under_refinement(element, sizes, rate):
    """J -> 1: ||J - 1||_L2 falls like h for P1-P1 (grad of P1, plus the O(h^2)
    stabilisation) and like h^2 for P2-P1; measured rates on the finest pair (the coarsest
    P1-P1 pair is pre-asymptotic: 0.79 at n = 4 -> 8, 1.01 at 8 -> 16)."""
    defects = [_volume_defect(n, element) for n in sizes]
    rates = np.log2(np.array(defects[:-1]) / np.array(defects[1:]))
    assert np.all(rates > 0.7) and rates[-1] > rate, (defects, rates)


# --------------------------------------------------------------------------------------------
def slab(n, comm=MPI.COMM_WORLD):
    cfg = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=4.0, width_cm=1.0, cells_along=8 * n, cells_across=2 * n))
    return build_domain(cfg, comm)


def band_activation(mech, cfg):
    """A ring-like contraction band in the middle of the slab."""
    p = config.PrescribedActivation(amplitude=1.0, ramp_time_s=1.0, s_start_cm=1.5,
                                    s_end_cm=2.5, edge_cm=1.0)
    prescribed_smc_potential(mech.activation.smc_potential, mech.activation.s_nodes, p, 1.0)
    mech.set_activation(mech.activation.smc_potential.copy())


@pytest.mark.mpi
@pytest.mark.parametrize("element", ["P1-P1", "P2-P1"])
def test_the_wall_keeps_its_volume_while_j_oscillates(element, petsc_options):
    """A contraction band on the slab: the whole wall's volume is kept to the Newton
    tolerance (one slice longer than the slab: the constant is in the pressure space),
    though ||J - 1||_L2 is not small; slices of 0.5 cm see the volume the band moves."""
    petsc_options(mech_snes_rtol=1e-12, mech_snes_atol=1e-12)
    cfg = mechanics_config(element=element, linear_solver="fieldsplit")
    mech = Mechanics(slab(1), cfg)
    band_activation(mech, cfg)
    mech.solve()
    defect = mech.volume_change()
    assert defect > 1e-3
    assert mech.volume.slice_change(width_cm=10.0) < 1e-9
    assert mech.volume.slice_change(width_cm=0.5) > 1e-4


@pytest.mark.mpi
def test_newton_converges_quadratically(petsc_options):
    """Residual ratios near the solution: order log(r_k+1/r_k) / log(r_k/r_k-1) ~ 2."""
    petsc_options(mech_snes_rtol=1e-14, mech_snes_atol=1e-13)
    cfg = mechanics_config()
    cfg.robin.enabled = True
    mech = Mechanics(slab(2), cfg)
    band_activation(mech, cfg)
    norms = np.array(mech.solve().residual_norms)
    r0 = norms[0]
    # measured: 3.75, 0.765, 2.39e-2, 2.56e-4, 4.7e-9, 3.5e-15 (round-off)
    orders = [np.log(norms[k + 1] / norms[k]) / np.log(norms[k] / norms[k - 1])
              for k in range(1, len(norms) - 1)
              if norms[k] < 1e-3 * r0 and norms[k + 1] > 1e-12 * r0]   # near, above round-off
    assert len(orders) >= 1, norms
    assert min(orders) > 1.8, (norms, orders)
    ratios = norms[2:] / norms[1:-1] ** 2          # r_k+1 / r_k^2 stays bounded
    near = (norms[1:-1] < 0.1 * r0) & (norms[2:] > 1e-12 * r0)
    assert np.all(ratios[near] < 1.0), (norms, ratios)


@pytest.mark.mpi
def test_cutbacks_reach_the_same_answer_and_fail_clearly(petsc_options):
    """With too few Newton iterations allowed the step is halved and regrows, and ends at the
    one-shot answer; with no cut-backs allowed it stops with a message naming the reason."""
    cfg = mechanics_config()
    domain = slab(1)   # one mesh for all three: on 2 ranks two meshes may partition differently
    mech = Mechanics(domain, cfg)
    band_activation(mech, cfg)
    mech.solve()
    reference = mech.displacement.x.array.copy()

    petsc_options(mech_snes_max_it=4)
    cfg2 = mechanics_config()
    mech2 = Mechanics(domain, cfg2)
    band_activation(mech2, cfg2)
    report = mech2.solve()
    assert report.cutbacks >= 1 and report.increments >= 2
    assert "DIVERGED_MAX_IT" in report.failures[0]
    assert np.max(np.abs(mech2.displacement.x.array - reference)) < 1e-8

    cfg3 = mechanics_config()
    cfg3.increments.max_cutbacks = 0
    mech3 = Mechanics(domain, cfg3)
    band_activation(mech3, cfg3)
    with pytest.raises(MechanicsDivergence, match="cut-backs.*DIVERGED_MAX_IT"):
        mech3.solve()


# --------------------------------------------------------------------------------------------
def test_eta_formula_table_values():
    """The paper's eta(r, s) at points where it is known by hand (Table 2 parameters)."""
    p = config.RobinConfig()
    L, R = 20.0, 1.0
    eta = lambda s, r, th: float(bc.eta_formula(s, r, th, p, 0.0, L, R))  # noqa: E731
    assert eta(0.0, R, 0.0) == pytest.approx(0.3)                  # eta_max at theta0, s_min
    assert eta(L, R, 0.0) == pytest.approx(0.1 + 0.2 * 1.5)        # (1 + beta) at s_max
    assert eta(0.0, R, 0.5 * np.pi + 1e-6) == pytest.approx(0.1)   # G cut off beyond pi/2
    # Nodes on the cut-off plane carry coordinate roundoff that depends on the partition:
    # they must get one value whichever side of pi/2 the roundoff puts them.
    on_cut = eta(0.0, R, 0.5 * np.pi)
    assert on_cut > 0.1 + 1e-3
    for wobble in (-3e-15, 3e-15, -1e-12, 1e-12):
        assert eta(0.0, R, 0.5 * np.pi + wobble) == pytest.approx(on_cut, rel=1e-9)
        assert eta(0.0, R, -0.5 * np.pi + wobble) == pytest.approx(on_cut, rel=1e-9)
    assert eta(0.0, 2 * R, 0.0) == pytest.approx(0.1 + 0.2 * math.exp(-0.2))
    sigma = np.pi / 3
    assert eta(0.0, R, 1.0) == pytest.approx(0.1 + 0.2 * math.exp(-1.0 / (2 * sigma**2)))
    assert eta(0.0, R, -1.0) == pytest.approx(eta(0.0, R, 1.0))


def _erf_integral(a, b, sigma):
    """int_a^b exp(-t^2 / (2 sigma^2)) dt."""
    c = math.sqrt(2.0) * sigma
    return 0.5 * math.sqrt(math.pi) * c * (math.erf(b / c) - math.erf(a / c))


@pytest.mark.mpi
def test_robin_reaction_of_rigid_translation():
    """At u = u0 (constant), p = 0 the bulk is stress free, so the residual is the springs
    alone: its sum over the test functions is int_Gamma eta dA u0, with the analytic integral
    of the paper's eta over the U-tube's outer surface (contact strips excluded)."""
    cfg = config.load("ep-tube")
    domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
    mcfg = cfg.mechanics
    mcfg.linear_solver = "direct"
    mech = Mechanics(domain, mcfg)
    u0 = np.array([0.03, -0.02, 0.05])
    mech.state.x.array[mech.spaces.u_map] = np.tile(u0, len(mech.spaces.u_map) // 3)
    b = fem.petsc.assemble_vector(fem.form(mech.forms.residual))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    n_own = mech.W.dofmap.index_map.size_local
    owned_u = mech.spaces.u_map[mech.spaces.u_map < n_own]
    local = b.array_r[owned_u].reshape(-1, 3).sum(axis=0)
    reaction = np.empty(3)
    mech.comm.Allreduce(local, reaction, op=MPI.SUM)
    p_rows = mech.spaces.p_map[mech.spaces.p_map < n_own]
    assert mech.comm.allreduce(float(np.max(np.abs(b.array_r[p_rows]), initial=0)),
                               op=MPI.MAX) < 1e-12                 # J = 1: no pressure residual
    eta_area = mech.comm.allreduce(fem.assemble_scalar(fem.form(
        mech.forms.eta * ufl.ds(domain=domain.mesh, subdomain_data=domain.facet_tags,
                          subdomain_id=OUTER))), op=MPI.SUM)
    assert np.allclose(reaction, eta_area * u0, rtol=1e-10, atol=0)

    # Analytic int_Gamma eta dA on the smooth U-tube (r = R on the outer surface; on the
    # bends the area element R (1 -+ kappa R sin theta) integrates G(theta) sin theta to 0).
    t, rb = cfg.geometry.tube, mcfg.robin
    R, L, Ll = t.outer_radius_cm, domain.centreline.length, t.limb_length_cm
    alpha = math.radians(t.contact_half_angle_deg)
    d_eta = rb.eta_max_kPa_cm - rb.eta_min_kPa_cm
    along = lambda a, b: (b - a) + rb.beta * (b * b - a * a) / (2 * L)  # noqa: E731
    G_full = _erf_integral(-0.5 * np.pi, 0.5 * np.pi, rb.sigma_rad)
    G_strip = _erf_integral(0.5 * np.pi - alpha, 0.5 * np.pi, rb.sigma_rad)
    area = 2 * np.pi * R * L - 2 * (2 * alpha * R) * Ll
    exact = rb.eta_min_kPa_cm * area + d_eta * R * (
        along(0, L) * G_full - (along(0, Ll) + along(L - Ll, L)) * G_strip)
    assert eta_area == pytest.approx(exact, rel=0.02)


def _u_residual_sum(mech) -> np.ndarray:
    """Sum over the owned u test functions of the residual, per component (all ranks)."""
    b = fem.petsc.assemble_vector(fem.form(mech.forms.residual))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    n_own = mech.W.dofmap.index_map.size_local
    local = b.array_r[mech.spaces.u_map[mech.spaces.u_map < n_own]].reshape(-1, 3).sum(axis=0)
    total = np.empty(3)
    mech.comm.Allreduce(local, total, op=MPI.SUM)
    return total


@pytest.mark.slow
@pytest.mark.mpi
def test_adhesion_springs_act_on_the_adhesion_zone_only():
    """Rigid translation of a slab whose cells with 1 <= s <= 2 are tagged 'adhesion': the
    reaction is eta_a times the outer area of that band (4 faces of 1 cm x 1 cm) times u0."""
    gcfg = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=4.0, width_cm=1.0, cells_along=8, cells_across=2),
        zones=[config.Zone(kind="adhesion", s_start_cm=1.0, s_end_cm=2.0)])
    domain = build_domain(gcfg, MPI.COMM_WORLD)
    cfg = mechanics_config()
    mech = Mechanics(domain, cfg)
    assert np.allclose(sorted(set(mech.material.mu.x.array)), [2.5, 3.1])  # Table 4 zone
    u0 = np.array([0.02, 0.01, -0.03])
    mech.state.x.array[mech.spaces.u_map] = np.tile(u0, len(mech.spaces.u_map) // 3)
    reaction = _u_residual_sum(mech)
    assert np.allclose(reaction, cfg.robin.eta_adhesion_kPa_cm * 4.0 * u0, rtol=1e-12, atol=0)


@pytest.mark.slow
@pytest.mark.mpi
def test_lumen_pressure_resultant():
    """Follower pressure p0 on the lumen at u = 0: the resultant int p0 N dA over the open
    lumen surface equals p0 times the area vectors of the two end openings, -2 pi r_in^2 y
    (the faceted openings, ~16-gons of radius 0.7 cm, are 2.3 % smaller than the circles)."""
    cfg = config.load("ep-tube")
    domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
    mcfg = cfg.mechanics
    mcfg.robin.enabled = False
    mcfg.linear_solver = "direct"
    mcfg.lumen_pressure_kPa = 1.5
    mech = Mechanics(domain, mcfg)
    mech.activation.apply(1.0)
    r_in = cfg.geometry.tube.outer_radius_cm - cfg.geometry.tube.wall_thickness_cm
    expected = 1.5 * 2 * np.pi * r_in**2 * np.array([0.0, -1.0, 0.0])
    reaction = _u_residual_sum(mech)
    assert abs(reaction[0]) + abs(reaction[2]) < 1e-10 * abs(reaction[1])
    assert reaction[1] == pytest.approx(expected[1], rel=0.04)


def test_one_point_per_p1_cell_is_exact_where_the_activation_is_uniform():
    """The P1-P1 default integrates the energy at one point per cell. F is constant per
    cell, so with a uniform active strain (and the slab's uniform fibres) the residual at
    any state equals the degree-4 one to round-off; with an activation that varies along
    the slab it does not (the centroid reads the P1 strains' mean)."""
    gcfg = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=2.0, width_cm=1.0, cells_along=4, cells_across=2))
    domain = build_domain(gcfg, MPI.COMM_WORLD)
    mechs = [Mechanics(domain, mechanics_config(quadrature_degree=q)) for q in (0, 4)]
    assert [m.forms.dx.metadata()["quadrature_degree"] for m in mechs] == [1, 4]
    state = np.random.default_rng(7).uniform(-0.05, 0.05, mechs[0].state.x.array.size)
    x = mechs[0].activation.P1.tabulate_dof_coordinates()[:, 0]

    def residuals(gamma):
        out = []
        for m in mechs:
            m.state.x.array[:] = state
            m.activation.gamma_l.x.array[:] = gamma
            m.activation.gamma_c.x.array[:] = 0.5 * gamma
            b = fem.petsc.assemble_vector(fem.form(m.forms.residual))
            b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            out.append(b)
        return out[0].norm(), (out[0] - out[1]).norm()

    norm, diff = residuals(np.full_like(x, 0.2))
    assert diff < 1e-12 * norm
    norm, diff = residuals(0.3 * x / 2.0)
    assert diff > 1e-6 * norm


def test_a_lumen_pressure_needs_its_term_built():
    """At mechanics.lumen_pressure_kPa = 0 the forms leave the lumen term out (it would cost
    every Jacobian for nothing), so a pressure set later would be silently ignored: it is
    refused instead."""
    gcfg = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=2.0, width_cm=1.0, cells_along=2, cells_across=1))
    mech = Mechanics(build_domain(gcfg, MPI.COMM_WORLD), mechanics_config())
    assert not mech.forms.lumen_pressure
    mech.set_lumen_pressure(0.0)
    with pytest.raises(ValueError, match="lumen_pressure_kPa"):
        mech.set_lumen_pressure(1.0)


@pytest.mark.parametrize("energy_degree", [1, 2, 4])
def test_pressure_mass_is_definite_whatever_the_energy_quadrature(energy_degree):
    """The Schur preconditioner's -M_p / (2 mu) is negative definite and integrates to
    -|Omega| / (2 mu) at every quadrature degree of the energy: on one cube of six
    tetrahedra (8 vertices), one point per cell would give a mass of rank 6."""
    from dolfinx import mesh as dmesh

    from parallel_gut import compat
    from parallel_gut.mechanics.forms import pressure_mass
    cube = dmesh.create_unit_cube(MPI.COMM_SELF, 1, 1, 1)
    Q = compat.function_space(cube, "Lagrange", 1)
    dx = ufl.Measure("dx", domain=cube, metadata={"quadrature_degree": energy_degree})
    form = compat.form(pressure_mass(MU, ufl.TrialFunction(Q), ufl.TestFunction(Q), dx))
    M = fem.petsc.assemble_matrix(form)
    M.assemble()
    dense = M.convert("dense").getDenseArray()
    eigenvalues = np.linalg.eigvalsh(dense)
    assert eigenvalues.max() < -1e-3 / MU
    assert dense.sum() == pytest.approx(-1.0 / (2.0 * MU), rel=1e-12)
