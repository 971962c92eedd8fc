r"""Inflation of a thick incompressible neo-Hookean tube in plane strain (Rivlin 1949): the
mechanics' accuracy and incompressibility against a closed form.

The wall's isotropic law is Psi = mu (I1 - 3) (:mod:`parallel_gut.mechanics.material`: mu,
not mu/2), i.e. a neo-Hookean solid of shear modulus G = 2 mu, Cauchy stress
sigma = G B - pi I. A tube of reference radii A < B, axial stretch 1 (plane strain), lumen
pressure P: incompressibility maps a radius R to

    r(R)^2 = a^2 + R^2 - A^2          (a = r(A), b = r(B)),

with the stretches lambda_r = R / r, lambda_theta = r / R, and equilibrium
d sigma_rr / dr + (sigma_rr - sigma_tt) / r = 0 with sigma_rr(a) = -P, sigma_rr(b) = 0 gives

    P = int_a^b (sigma_tt - sigma_rr) / r dr = G int_a^b (r^2/R^2 - R^2/r^2) dr / r
      = G [ ln(B/A) - ln(b/a) + (c/2)(1/a^2 - 1/b^2) ],   c = a^2 - A^2,

solved for a by a scalar root find: P increases with a towards G ln(B/A) as a -> infinity,
so every pressure below that limit has one root, and none above it inflates the tube to
equilibrium. For small P it is the linear incompressible Lame solution u_r = C / R,
C = P / (2 G (1/A^2 - 1/B^2)).

The discrete problem (:func:`simulate`): the straight tube of
:mod:`parallel_gut.mesh.straight_tube` (gmsh, meshed like the U-tube, or structured with a
given number of layers through the wall), the wall's mechanics
(:class:`parallel_gut.mechanics.Mechanics`) with fibres, springs and activation off, the
follower lumen pressure P, and plane strain: u_x = 0 on both end faces; the rigid in-plane
motions are held by u_z = 0 on the nodes of the plane z = 0 and u_y = 0 on those of y = 0
(both are symmetry planes of the exact solution, so these constraints do not perturb it).

Measured: the radial displacement at the lumen (mean over the lumen surface) and at
mid-wall (mean over points on the mid-radius circle at mid-length), the displacement's
relative L2 error over the wall, the volume defect ||J - 1||_L2 / |Omega|^(1/2) (the runs'
``volume_defect``) and the mean volume change, dofs and wall time of the solve.

Its parts serve a comparison on one mesh with another code (scaling/pulse_inflation.py):
:func:`inflation_domain` builds the tube, :func:`inflate` solves it, and
:func:`displacement_errors` measures any displacement field on it against
:func:`exact_solution`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from scipy.optimize import brentq

from parallel_gut import config
from parallel_gut.io.probes import PointProbes
from parallel_gut.mechanics import Mechanics
from parallel_gut.mechanics import fibres as fibre_fields
from parallel_gut.mechanics.material import Material
from parallel_gut.mesh import END_DISTAL, END_PROXIMAL, LUMEN, build as build_domain
from parallel_gut.mesh.straight_tube import layered_straight_tube
from parallel_gut.timing import Timer


# --------------------------------------------------------------------------------------------
# The closed form
def inflation_pressure(a: float, A: float, B: float, shear_modulus: float) -> float:
    """Lumen pressure P [kPa] that inflates the reference annulus A < B to inner radius a."""
    c = a * a - A * A
    b = np.sqrt(B * B + c)
    return shear_modulus * (np.log(B / A) - np.log(b / a) + 0.5 * c * (1 / a**2 - 1 / b**2))


@dataclass(frozen=True)
class RivlinTube:
    """The deformed inner radius ``a`` of the tube (A, B) under ``pressure`` [kPa]."""
    A: float
    B: float
    shear_modulus: float
    pressure: float
    a: float

    def radius(self, R):
        """r(R) = sqrt(a^2 + R^2 - A^2) [cm]."""
        return np.sqrt(self.a**2 + np.asarray(R)**2 - self.A**2)

    def radial_displacement(self, R):
        """u_r(R) = r(R) - R [cm]."""
        return self.radius(R) - np.asarray(R)


def rivlin_tube(pressure: float, A: float, B: float, shear_modulus: float) -> RivlinTube:
    """Solve P(a) = ``pressure`` for a (root bracketed between A and a radius at which the
    pressure exceeds it)."""
    if not 0 < A < B:
        raise ValueError(f"need 0 < A < B, got A = {A}, B = {B}")
    limit = shear_modulus * np.log(B / A)
    if pressure >= limit:
        raise ValueError(f"a lumen pressure of {pressure:g} kPa is at or above the limit "
                         f"G ln(B/A) = {limit:.4g} kPa of the plane-strain tube: no equilibrium")
    if pressure == 0:
        return RivlinTube(A, B, shear_modulus, 0.0, A)
    if pressure < 0:
        lo, hi = A * 1e-6, A
    else:
        lo, hi = A, 2 * A
        while inflation_pressure(hi, A, B, shear_modulus) < pressure:
            hi *= 2
    a = brentq(lambda a: inflation_pressure(a, A, B, shear_modulus) - pressure, lo, hi,
               xtol=1e-15, rtol=1e-15, maxiter=200)
    return RivlinTube(A, B, shear_modulus, pressure, a)


def lame_constant(pressure: float, A: float, B: float, shear_modulus: float) -> float:
    """C of the linear incompressible plane-strain solution u_r = C / R [cm^2]."""
    return pressure / (2.0 * shear_modulus * (1.0 / A**2 - 1.0 / B**2))


# --------------------------------------------------------------------------------------------
# The discrete problem
@dataclass
class InflationCase:
    """One inflation run. Lengths in cm, pressure in kPa."""
    mesh_size_cm: float = 0.35          # the U-tube's default
    wall_layers: int = 0                # 0: gmsh, as the U-tube; n: structured, n through the wall
    element: str = "P1-P1"              # mechanics.element
    zeta_factor: float = 0.1            # mechanics.zeta_factor (P1-P1)
    pressure_kPa: float = 0.5           # the U-tube measurement
    outer_radius_cm: float = 1.0        # the U-tube's cross-section
    wall_thickness_cm: float = 0.3
    length_cm: float = 0.0              # 0: max(1, 2 h) (plane strain: any length is exact)
    linear_solver: str = "fieldsplit"   # mechanics.linear_solver
    quadrature_degree: int = 0          # mechanics.quadrature_degree (0: the default)
    mid_wall_points: int = 32

    @property
    def length(self) -> float:
        return self.length_cm if self.length_cm > 0 else max(1.0, 2.0 * self.mesh_size_cm)


def _geometry(case: InflationCase) -> config.GeometryConfig:
    tube = config.TubeGeometry(outer_radius_cm=case.outer_radius_cm,
                               wall_thickness_cm=case.wall_thickness_cm,
                               limb_length_cm=case.length, mesh_size_cm=case.mesh_size_cm,
                               contact_mesh_size_cm=case.mesh_size_cm)
    return config.GeometryConfig(kind="straight-tube", tube=tube)


def _mechanics_config(case: InflationCase) -> config.MechanicsConfig:
    cfg = config.MechanicsConfig()
    cfg.element, cfg.zeta_factor = case.element, case.zeta_factor
    cfg.linear_solver, cfg.quadrature_degree = case.linear_solver, case.quadrature_degree
    cfg.robin.enabled = False
    cfg.robin.eta_adhesion_kPa_cm = 0.0
    cfg.fixed_ends = False          # plane strain instead (see _plane_strain)
    cfg.lumen_pressure_kPa = case.pressure_kPa
    return cfg


def _isotropic(material: config.ZoneMaterial) -> config.ZoneMaterial:
    """The zone's neo-Hookean matrix alone: fibres off (k1 = 0)."""
    return dataclasses.replace(material, k1_l_kPa=0.0, k1_c_kPa=0.0, k1_d_kPa=0.0)


def _plane_strain(facet_tags):
    """W -> Dirichlet conditions: u_x = 0 on the end faces, u_z = 0 on z = 0, u_y = 0 on y = 0."""
    def make(W):
        mesh = W.mesh
        fdim = mesh.topology.dim - 1
        out = []
        Wx = W.sub(0).sub(0)
        Vx = Wx.collapse()[0]
        ends = np.concatenate([facet_tags.find(END_PROXIMAL),
                               facet_tags.find(END_DISTAL)]).astype(np.int32)
        dofs = fem.locate_dofs_topological((Wx, Vx), fdim, ends)
        out.append(fem.dirichletbc(fem.Function(Vx), dofs, Wx))
        for component, plane in ((2, 2), (1, 1)):   # u_z on z = 0, u_y on y = 0
            Wi = W.sub(0).sub(component)
            Vi = Wi.collapse()[0]
            dofs = fem.locate_dofs_geometrical(
                (Wi, Vi), lambda x, k=plane: np.abs(x[k]) < 1e-9)
            out.append(fem.dirichletbc(fem.Function(Vi), dofs, Wi))
        return out
    return make


def integral(form, comm) -> float:
    """The form assembled to a scalar and summed over the ranks."""
    return comm.allreduce(fem.assemble_scalar(fem.form(form)), op=MPI.SUM)


def inflation_domain(case: InflationCase, comm=MPI.COMM_WORLD):
    """The straight tube of ``case`` (gmsh, or structured with ``case.wall_layers``)."""
    if case.wall_layers:
        return layered_straight_tube(_geometry(case), comm, case.wall_layers)
    return build_domain(_geometry(case), comm)


def exact_solution(case: InflationCase, zone: config.ZoneMaterial) -> RivlinTube:
    """Rivlin's tube for ``case`` and the zone's neo-Hookean matrix (G = 2 mu)."""
    B = case.outer_radius_cm
    return rivlin_tube(case.pressure_kPa, B - case.wall_thickness_cm, B, 2.0 * zone.mu_kPa)


def inflate(case: InflationCase, domain, timer: Timer | None = None):
    """(mechanics, step report, zone material): the wall's mechanics of ``case`` on
    ``domain`` (fibres, springs and activation off, plane strain), solved for the lumen
    pressure."""
    mcfg = _mechanics_config(case)
    zone = _isotropic(mcfg.material.healthy)
    mech = Mechanics(domain, mcfg, fibres=fibre_fields.uniform((1, 0, 0), (0, 1, 0), 0.0),
                     material=Material(domain.mesh, None, zone),
                     dirichlet=_plane_strain(domain.facet_tags), timer=timer)
    mech.set_lumen_pressure(case.pressure_kPa)
    return mech, mech.solve(), zone


def displacement_errors(case: InflationCase, domain, u, exact: RivlinTube, comm) -> dict:
    """Of a displacement ``u`` [cm] on ``domain``: the relative L2 error against ``exact``,
    the mean radial displacement over the lumen and at the mid-wall probes."""
    mesh = domain.mesh
    A = exact.A
    X = ufl.SpatialCoordinate(mesh)
    R = ufl.sqrt(X[1]**2 + X[2]**2)
    e_R = ufl.as_vector([0.0, X[1] / R, X[2] / R])
    u_exact = (ufl.sqrt(exact.a**2 + R**2 - A**2) - R) * e_R
    high = {"quadrature_degree": 6}
    dx = ufl.Measure("dx", domain=mesh, metadata=high)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=domain.facet_tags, metadata=high)
    l2_error = np.sqrt(integral(ufl.inner(u - u_exact, u - u_exact) * dx, comm)
                       / integral(ufl.inner(u_exact, u_exact) * dx, comm))
    lumen_area = integral(1.0 * ds(LUMEN), comm)
    inner_ur = integral(ufl.dot(u, e_R) * ds(LUMEN), comm) / lumen_area

    R_mid = 0.5 * (A + exact.B)
    phi = 2 * np.pi * (np.arange(case.mid_wall_points) + 0.5) / case.mid_wall_points
    points = np.column_stack([np.full_like(phi, 0.5 * case.length), R_mid * np.cos(phi),
                              R_mid * np.sin(phi)])
    values = PointProbes(mesh, points, [f"p{i}" for i in range(len(points))]).evaluate(u)
    mid_ur = float(np.nanmean(np.einsum("ij,ij->i", values[:, 1:], points[:, 1:]) / R_mid))
    inner_exact = float(exact.radial_displacement(A))
    mid_exact = float(exact.radial_displacement(R_mid))
    return {"inner_ur_cm": inner_ur, "mid_wall_ur_cm": mid_ur,
            # signed: < 0 means too stiff
            "inner_ur_rel_error": (inner_ur - inner_exact) / inner_exact,
            "mid_wall_ur_rel_error": (mid_ur - mid_exact) / mid_exact,
            "l2_rel_error": float(l2_error)}


def simulate(case: InflationCase, comm=MPI.COMM_WORLD, domain=None) -> dict:
    """Inflate the straight tube of ``case`` (or the given ``domain``, built by
    :func:`inflation_domain`) and compare with :func:`rivlin_tube`."""
    timer = Timer(comm)
    with timer.phase("geometry"):
        if domain is None:
            domain = inflation_domain(case, comm)
    mech, report, zone = inflate(case, domain, timer)
    exact = exact_solution(case, zone)
    errors = displacement_errors(case, domain, mech.displacement, exact, comm)
    mesh = domain.mesh
    volume = integral(1.0 * mech.forms.dx, comm)
    mean_volume_change = integral((mech.forms.J - 1.0) * mech.forms.dx, comm) / volume
    tdim = mesh.topology.dim
    return {
        "case": dataclasses.asdict(case), "length_cm": case.length,
        "elements_through_wall": (case.wall_layers if case.wall_layers
                                  else case.wall_thickness_cm / case.mesh_size_cm),
        "exact": {"a_cm": exact.a, "inner_ur_cm": float(exact.radial_displacement(exact.A)),
                  "mid_wall_ur_cm": float(exact.radial_displacement(
                      0.5 * (exact.A + exact.B))),
                  "shear_modulus_kPa": exact.shear_modulus},
        **errors,
        "volume_defect": mech.volume_change(),
        "mean_volume_change": float(mean_volume_change),
        "dofs": mech.dofs(), "cells": mesh.topology.index_map(tdim).size_global,
        "newton_its": report.newton_its, "krylov_its": report.krylov_its,
        "increments": report.increments, "solve_wall_s": report.wall_s,
        "geometry_wall_s": timer.total("geometry"), "ranks": comm.size,
    }


def observed_rates(sizes, errors) -> list[float]:
    """log(e_i / e_{i+1}) / log(h_i / h_{i+1}) for consecutive levels."""
    h, e = np.asarray(sizes, float), np.abs(np.asarray(errors, float))
    return list(np.log(e[:-1] / e[1:]) / np.log(h[:-1] / h[1:]))
