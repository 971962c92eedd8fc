"""Two readings of the paper the calibration tests (issue 24): the fibre-wise active strain
(``mechanics.activation.active_strain = 'fibres'``) and the mesentery's angle from +x
(``mechanics.robin.theta_from = 'x'``), each against closed-form values written here in
numpy, and the defaults against the documented formulas."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import compat, config
from parallel_gut.fields import FieldSet
from parallel_gut.io.probes import PointProbes
from parallel_gut.mechanics import boundary_conditions as bc
from parallel_gut.mechanics import fibres, forms
from parallel_gut.mechanics import kinematics as kin
from parallel_gut.mechanics.material import Material
from parallel_gut.mechanics.pressure import paper_pressure_at
from parallel_gut.mesh import OUTER, build as build_domain
from parallel_gut.mesh.u_tube import tube_centreline
from test_mechanics import _uniformly_activated_cube, cube, mechanics_config

# a general homogeneous F (det F != 1, shear) and active strains for which the l fibre and
# the collagen d1 are stretched, d2 is compressed, and the c fibre is compressed in total
# (I4 = 0.9435) but stretched elastically (I4 / (1 + gamma_c)^2 = 1.045)
F_TEST = np.array([[1.10, 0.05, 0.00], [0.02, 0.97, 0.03], [0.00, 0.01, 1.02]])
G_L, G_C = -0.15, -0.05
OMEGA_DEG = 35.0


def _families(m, omega_deg):
    """(name, k1, k2, unit direction) of the four families for l = x, c = y."""
    w = math.radians(omega_deg)
    l, c = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    d = (math.cos(w) * c + math.sin(w) * l, math.cos(w) * c - math.sin(w) * l)
    return [("l", m.k1_l_kPa, m.k2_l, l), ("c", m.k1_c_kPa, m.k2_c, c),
            ("d1", m.k1_d_kPa, m.k2_d, d[0]), ("d2", m.k1_d_kPa, m.k2_d, d[1])]


def _fibre_term(k1, k2, I4):
    """(psi_f, dpsi_f / dI4) of k1 / (4 k2) (exp(k2 <I4 - 1>_+^2) - 1)."""
    e = max(I4 - 1.0, 0.0)
    return k1 / (4 * k2) * (math.exp(k2 * e * e) - 1.0), 0.5 * k1 * e * math.exp(k2 * e * e)


def closed_form(F, g_l, g_c, m, reading):
    """(Psi, P = dPsi/dF) [kPa] of docs/model.md's two readings, for the non-isochoric
    F_a = diag(1 + g_l, 1 + g_c, 1) along (l, c, n) = (x, y, z)."""
    mu, J, FinvT = m.mu_kPa, np.linalg.det(F), np.linalg.inv(F).T
    active = {"l": 1 + g_l, "c": 1 + g_c}
    if reading == "fibres":
        C = F.T @ F
        psi = mu * (np.trace(C) - 3 - 2 * math.log(J))
        P = mu * (2 * F - 2 * FinvT)
        for name, k1, k2, a in _families(m, OMEGA_DEG):
            b = a / active.get(name, 1.0)           # I4_e = b . C b
            f, df = _fibre_term(k1, k2, b @ C @ b)
            psi, P = psi + f, P + df * 2 * F @ np.outer(b, b)
        return psi, P
    Fa_inv = np.diag([1 / (1 + g_l), 1 / (1 + g_c), 1.0])
    Ja = (1 + g_l) * (1 + g_c)
    Ce = Fa_inv.T @ F.T @ F @ Fa_inv
    psi = mu * (np.trace(Ce) - 3 - 2 * math.log(J / Ja))
    P = mu * (2 * F @ Fa_inv @ Fa_inv.T - 2 * FinvT)
    for _, k1, k2, a in _families(m, OMEGA_DEG):
        f, df = _fibre_term(k1, k2, a @ Ce @ a)
        b = Fa_inv @ a
        psi, P = psi + f, P + df * 2 * F @ np.outer(b, b)
    return Ja * psi, Ja * P


def assembled(F_value, g_l, g_c, reading):
    """(Psi, P) of the code on the unit cube at the homogeneous F_value: the integrals of
    the energy and of each component of dPsi/dF over the unit volume."""
    domain = cube(1)
    mesh = domain.mesh
    V = compat.function_space(mesh, "Lagrange", 1, (3,))
    u = fem.Function(V)
    u.interpolate(lambda x: (F_value - np.eye(3)) @ x)
    P1 = compat.function_space(mesh, "Lagrange", 1)
    gammas = {}
    for name, g in (("gamma_l", g_l), ("gamma_c", g_c)):
        gammas[name] = fem.Function(P1)
        gammas[name].x.array[:] = g
    strains = SimpleNamespace(**gammas)          # what forms.strain_energy reads
    cfg = mechanics_config(**{"activation.active_strain": reading})
    F = ufl.variable(kin.deformation_gradient(u))
    psi = forms.strain_energy(Material(mesh, None, cfg.material.healthy), cfg, F, strains,
                              fibres.uniform((1, 0, 0), (0, 1, 0), OMEGA_DEG))
    P = ufl.diff(psi, F)
    dx = ufl.dx(domain=mesh, metadata={"quadrature_degree": 1})

    def integral(e):
        return mesh.comm.allreduce(fem.assemble_scalar(fem.form(e * dx)), op=MPI.SUM)
    return integral(psi), np.array([[integral(P[i, j]) for j in range(3)] for i in range(3)])


@pytest.mark.mpi
@pytest.mark.parametrize("reading", ["fibres", "whole"])
def test_energy_and_stress_against_the_closed_form(reading):
    """Psi and the first Piola stress of each reading at a general F: the fibre-wise one has
    no J_a and its c fibre pulls though it is shorter than at rest; the default one is
    J_a Psi(C_e), as before the option existed."""
    I4_c = (F_TEST.T @ F_TEST)[1, 1]
    assert I4_c < 1.0 < I4_c / (1 + G_C)**2      # the case the switch's placement decides
    psi, P = assembled(F_TEST, G_L, G_C, reading)
    psi_exact, P_exact = closed_form(F_TEST, G_L, G_C, config.ZoneMaterial(), reading)
    assert psi == pytest.approx(psi_exact, rel=1e-12)
    assert np.max(np.abs(P - P_exact)) < 1e-12 * np.max(np.abs(P_exact))


@pytest.mark.mpi
def test_without_activation_the_two_readings_are_one():
    """gamma = 0: the same energy and stress to round-off (and the closed form's)."""
    psi_f, P_f = assembled(F_TEST, 0.0, 0.0, "fibres")
    psi_w, P_w = assembled(F_TEST, 0.0, 0.0, "whole")
    assert psi_f == pytest.approx(psi_w, rel=1e-14)
    assert np.max(np.abs(P_f - P_w)) < 1e-14 * np.max(np.abs(P_w))
    psi_w_active, _ = assembled(F_TEST, G_L, G_C, "whole")
    psi_f_active, _ = assembled(F_TEST, G_L, G_C, "fibres")
    assert abs(psi_f_active - psi_w_active) > 0.01 * abs(psi_w_active)   # they do differ


def _free_stretches_fibrewise(g_l, g_c, m):
    """The free cube's stretches and p under the fibre-wise reading: F = diag(lam),
    det = 1, lam_i dPsi/dlam_i = p (i = 1, 2, 3) with Psi = mu (I1 - 3 - 2 ln J) + the
    fibres, l and c on lam_1^2 / (1 + g_l)^2 and lam_2^2 / (1 + g_c)^2."""
    from scipy.optimize import fsolve
    w, c2 = math.sin(math.radians(OMEGA_DEG))**2, math.cos(math.radians(OMEGA_DEG))**2
    families = [(m.k1_l_kPa, m.k2_l, np.array([1 / (1 + g_l)**2, 0, 0])),
                (m.k1_c_kPa, m.k2_c, np.array([0, 1 / (1 + g_c)**2, 0]))] + \
        2 * [(m.k1_d_kPa, m.k2_d, np.array([w, c2, 0]))]

    def equations(z):
        lam = np.array([z[0], z[1], 1.0 / (z[0] * z[1])])
        dpsi = m.mu_kPa * (2 * lam - 2 / lam)
        for k1, k2, weights in families:
            _, df = _fibre_term(k1, k2, weights @ lam**2)
            dpsi = dpsi + df * 2 * weights * lam
        return lam * dpsi - z[2]

    z = fsolve(equations, [1 + g_l, 1 + g_c, 0.0], xtol=1e-14)
    assert np.max(np.abs(equations(z))) < 1e-12
    return np.array([z[0], z[1], 1.0 / (z[0] * z[1])]), z[2]


@pytest.mark.mpi
def test_fibrewise_free_cube_and_its_printed_pressure():
    """The free cube under uniform gamma_l, gamma_c in the fibre-wise reading: the solved
    stretches and p are the 3-equation balance's, and the printed pressure is p + 2 mu (no
    J_a: the energy's -2 mu ln J is on the total J)."""
    cfg = mechanics_config(**{"activation.active_strain": "fibres"})
    g_l, g_c = -0.2, -0.1
    domain, mech, X, u, p = _uniformly_activated_cube(cfg, g_l, g_c)
    lam, p_exact = _free_stretches_fibrewise(g_l, g_c, cfg.material.healthy)
    assert lam[0] < 0.95 and lam[2] > 1.0          # shortens along l, thickens along n
    assert np.max(np.abs(u - X * (lam - 1.0))) < 1e-9
    assert np.max(np.abs(p - p_exact)) < 1e-8
    probes = PointProbes(domain.mesh, np.array([[0.3, 0.4, 0.5], [0.9, 0.1, 0.2]]), ["a", "b"])
    printed = paper_pressure_at(probes, mech)[:, 0]
    assert np.allclose(printed, p_exact + 2 * cfg.material.healthy.mu_kPa, rtol=0, atol=1e-8)
    run_cfg = config.load("mechanics-activation", ["output.format=xdmf"])
    run_cfg.mechanics = cfg
    field_set = FieldSet(run_cfg, domain, mechanics=mech)
    field_set.update()
    field = next(f for f in field_set.point if f.name == "pressure")   # the output's field
    assert np.allclose(field.x.array, p_exact + 2 * cfg.material.healthy.mu_kPa, rtol=0,
                       atol=1e-8)


# --------------------------------------------------------------------------------------------
def _G(theta):
    p = config.RobinConfig()
    return bc.azimuthal_gaussian(theta, p.theta0_rad, p.sigma_rad)


def test_theta_from_x_on_both_limbs():
    """On the mesentery scene's U (limb A at x = -S/2 going up, limb B at +S/2 going down):
    'x' puts G = 1 on the +x side of each limb and 0 on the -x side, the cut-off at +-z;
    'z' (the default) the peak at +z and pi/2 at the facing walls."""
    cfg = config.load("mesentery")
    line = tube_centreline(cfg.geometry)
    half, R = 0.5 * cfg.geometry.tube.limb_spacing_cm, cfg.geometry.tube.outer_radius_cm
    points = np.array([[x0 + dx, 4.0, dz] for x0 in (-half, half)
                       for dx, dz in ((R, 0.0), (-R, 0.0), (0.0, R))])
    where = line.locate(points)
    theta_x = bc.azimuth(where["radial"], where["tangent"], "x")
    G_x = _G(theta_x)
    assert np.allclose(G_x[[0, 3]], 1.0) and np.allclose(G_x[[1, 4]], 0.0)
    assert np.allclose(np.abs(theta_x[[2, 5]]), 0.5 * np.pi)
    theta_z = bc.azimuth(where["radial"], where["tangent"], "z")
    assert np.allclose(theta_z, where["theta"], rtol=0, atol=1e-12)   # the default's theta
    assert np.allclose(_G(theta_z)[[2, 5]], 1.0)
    # limb A's +x side and limb B's -x side face each other: theta_z = pi/2 on both
    assert np.allclose(theta_z[[0, 4]], 0.5 * np.pi)


def test_theta_from_x_falls_back_to_z_where_the_tangent_is_along_x():
    """A slab's centreline runs along x: 'x' has no direction across it and is 'z'."""
    from parallel_gut.mesh.centreline import straight
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(0, 4, 20), rng.normal(size=20), rng.normal(size=20)])
    where = straight(4.0).locate(points)
    assert np.array_equal(bc.azimuth(where["radial"], where["tangent"], "x"),
                          bc.azimuth(where["radial"], where["tangent"], "z"))


@pytest.mark.mpi
@pytest.mark.parametrize("theta_from", ["z", "x"])
def test_mesentery_stiffness_follows_theta_from(theta_from):
    """On the meshed U-tube's outer nodes of the straight limbs, eta exceeds eta_min exactly
    on the side of the centreline that theta_from names: z >= 0 ('z'), x >= x_c ('x')."""
    cfg = config.load("ep-tube")
    domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
    rb = cfg.mechanics.robin
    rb.theta_from = theta_from
    eta = bc.mesentery_stiffness(domain, rb)
    Q = eta.function_space
    fdim = domain.mesh.topology.dim - 1
    domain.mesh.topology.create_connectivity(fdim, 0)
    outer = fem.locate_dofs_topological(Q, fdim, domain.facet_tags.find(OUTER))
    X = Q.tabulate_dof_coordinates()[outer]
    half, L = 0.5 * cfg.geometry.tube.limb_spacing_cm, cfg.geometry.tube.limb_length_cm
    on_limbs = (X[:, 1] > 0.5) & (X[:, 1] < L - 0.5)
    X, values = X[on_limbs], eta.x.array[outer][on_limbs]
    x_c = np.where(X[:, 0] < 0, -half, half)
    side = X[:, 2] if theta_from == "z" else X[:, 0] - x_c
    tol = 1e-9
    above = values > rb.eta_min_kPa_cm + 1e-12
    assert np.all(above[side > tol]) and not np.any(above[side < -tol])
    counts = domain.mesh.comm.allreduce(np.array([np.sum(side > tol), np.sum(side < -tol)]),
                                        op=MPI.SUM)
    assert counts.min() > 20                   # both sides hold nodes


def test_every_calibration_case_loads_for_both_scenes():
    """bench calibration's cases (issue 24's among them) are valid --set lists for both
    scenes, and the mesentery-only keys leave the unconfined run the default's."""
    from parallel_gut.bench import calibration
    for label, changes in calibration.CASES:
        for scene in calibration.PAPER:
            sets = calibration._sets(config.load(scene, []), changes, scene)
            config.load(scene, sets)
    sets = dict(calibration.CASES)["mesentery theta from +x"]
    assert calibration._sets(config.load("unconfined", []), sets, "unconfined") == []
    scaled = calibration._sets(config.load("mesentery", []),
                               dict(calibration.CASES)["tube x2 (R 2, wall 0.6, limbs 16 cm)"],
                               "mesentery")
    tube = config.load("mesentery", scaled).geometry.tube
    assert tube.limb_spacing_cm - 2 * tube.outer_radius_cm == pytest.approx(0.03)
