r"""Boundary conditions of the wall (paper Sec. 4.1-4.4): ends, mesentery, adhesions, lumen.

* Gamma_D1, Gamma_D2 (END_PROXIMAL, END_DISTAL): clamped, u = 0.
* Gamma (OUTER; the contact strips only if asked): distributed mesentery springs, the Robin
  condition P N + eta(r, s) F^-T u = 0 (paper eq. robequ), i.e. the residual term

      + int_Gamma eta(r, s) (F^-T u) . v dA

  with the paper's stiffness (eq. eta, Table 2)

      eta(r, s) = eta_min + (eta_max - eta_min) (1 + beta |s - s_min| / |s_max - s_min|)
                  exp(-gamma (r - R) / R) G(theta),
      G(theta)  = exp(-(theta - theta0)^2 / (2 sigma^2))  if |theta - theta0| <= pi/2, else 0,

  r, theta, s from the centreline (:mod:`centreline`): s the arc length (s_min = 0,
  s_max = its length), r the distance from the foot point, theta the angle around the
  tangent t. theta - theta0 is taken in (-pi, pi] (angles wrap; the paper's theta0 = 0
  never needs it). R is not given in the paper: default the outer radius, so that the
  radial factor is 1 on the outer surface.
* Where theta = 0 points (``theta_from``, :func:`azimuth`): 'z' (the default) from +z, the
  normal of the U's plane, towards t x e_z: the same side of every cross-section, and
  theta = pi/2 points from each limb at the other. 'x' keeps the paper's theta =
  arctan2(y - y_c, x - x_c), theta0 = 0 along +x, in this model's coordinates. That formula
  is written for a cross-section in the x-y plane (a tangent along z); on this U, whose
  tangent lies in the x-y plane, it is read as the angle from e_1 = +x projected across the
  tube, e_1 = (e_x - (e_x . t) t) / |...|, towards t x e_1. On the limbs (t = +-y)
  that is +x itself: the side of limb A that faces limb B, the outer side of limb B. Where
  the tangent is along x (the top of the loop; the whole top piece of a plain U; a slab)
  +x has no direction across the tube: theta is measured from +z there, as for 'z'. Across
  the top of the loop e_1 flips between the loop's inner and outer side, as the printed
  formula does.
* Adhesions (paper eq. robequA): + int eta_a (F^-T (u - u_ref)) . v dA on the outer wall
  (OUTER and the contact strips) of the cells tagged "adhesion". u_ref is the paper's
  u_ref = 0 (``adhesion_reference = 'rest'``), or the bound configuration ('bound',
  :func:`adhesion_reference`): the band translated towards the facing limb until the facing
  walls' gap is ``adhesion_bound_gap_cm``. The springs then pull the band's walls onto each
  other and the self-contact keeps them from crossing: the walls stay attached, pressed
  together by the springs (the paper's "slight constant pressure ... forcing the intestinal
  walls to remain in contact", Sec. 4.5). docs/model.md, "Zones and the adhesion".
* Lumen (optional): follower pressure p_0 [kPa] acting on the deformed lumen surface,
  traction -p_0 J F^-T N (N the outward normal of the wall, pointing into the lumen), i.e.
  the residual term + int_lumen p_0 J (F^-T N) . v dA; p_0 > 0 inflates.

eta is a P1 field sampled at the nodes (the centreline frame is not a UFL expression on the
U-tube); the integrals are exact for it.
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem

from parallel_gut import compat
from parallel_gut.config import RobinConfig


# --------------------------------------------------------------------------------------------
# Dirichlet: clamped ends
def clamped(W, facet_tags, tags) -> list:
    """u = 0 on the facets with ``tags`` (the displacement sub-space of mixed space W)."""
    mesh = W.mesh
    fdim = mesh.topology.dim - 1
    W0 = W.sub(0)
    V0, _ = W0.collapse()
    zero = fem.Function(V0)
    facets = np.concatenate([facet_tags.find(t) for t in tags]).astype(np.int32)
    dofs = fem.locate_dofs_topological((W0, V0), fdim, facets)
    return [fem.dirichletbc(zero, dofs, W0)]


# --------------------------------------------------------------------------------------------
# Robin: the mesentery stiffness eta(r, s)
# The cut-off |theta - theta0| = pi/2 is the tube's plane z = 0 for theta0 = 0, where gmsh
# puts a whole row of nodes. Their coordinates come out of tabulate_dof_coordinates with
# roundoff (1e-15) that depends on the cell that computed them, i.e. on the partition, so
# without a tolerance eta jumps between eta_min and its inside value on some of them and
# 1 and 2 ranks solve different problems. Nodes within this angle count as inside.
CUTOFF_TOLERANCE_RAD = 1e-9


def azimuthal_gaussian(theta, theta0: float, sigma: float):
    """G(theta) of the paper: a Gaussian in theta - theta0, zero beyond pi/2 (the boundary
    itself, to within ``CUTOFF_TOLERANCE_RAD``, is inside)."""
    dtheta = np.angle(np.exp(1j * (np.asarray(theta) - theta0)))
    inside = np.abs(dtheta) <= 0.5 * np.pi + CUTOFF_TOLERANCE_RAD
    return np.where(inside, np.exp(-dtheta**2 / (2.0 * sigma**2)), 0.0)


#: below this |e_x - (e_x . t) t| the tangent counts as along x: 'x' then measures theta
#: from +z (module docstring). Exact zeros (straight pieces along x) and round-off of the
#: loop's top node fall below it, so the fallback does not depend on the partition.
DEGENERATE_REFERENCE = 1e-9


def azimuth(radial, tangent, reference: str):
    """theta [rad] of the unit radial directions ``radial`` (N, 3) around the unit tangents
    ``tangent`` (N, 3): from e_1 = +z ('z') or +x projected across the tube ('x'), towards
    t x e_1 (module docstring)."""
    radial, tangent = np.asarray(radial, float), np.asarray(tangent, float)
    e1 = np.zeros_like(tangent)
    e1[:, 2] = 1.0
    if reference == "x":
        across = np.array([1.0, 0.0, 0.0]) - tangent[:, :1] * tangent
        size = np.linalg.norm(across, axis=1)
        ok = size > DEGENERATE_REFERENCE
        e1[ok] = across[ok] / size[ok, None]
    e2 = np.cross(tangent, e1)
    return np.arctan2(np.einsum("ij,ij->i", radial, e2), np.einsum("ij,ij->i", radial, e1))


def eta_formula(s, r, theta, p: RobinConfig, s_min: float, s_max: float, R: float):
    """eta(r, s) [kPa/cm] of paper eq. (eta) at arc lengths s, radii r, azimuths theta."""
    along = 1.0 + p.beta * np.abs(np.asarray(s) - s_min) / abs(s_max - s_min)
    radial = np.exp(-p.gamma * (np.asarray(r) - R) / R)
    return p.eta_min_kPa_cm + (p.eta_max_kPa_cm - p.eta_min_kPa_cm) * along * radial * (
        azimuthal_gaussian(theta, p.theta0_rad, p.sigma_rad))


def influence_radius(domain, p: RobinConfig) -> float:
    """R [cm]: the configured value, else the tube's outer radius (half the slab width)."""
    if p.R_cm > 0:
        return p.R_cm
    if domain.kind == "slab":
        return 0.5 * domain.config.slab.width_cm
    return domain.config.tube.outer_radius_cm


def mesentery_stiffness(domain, p: RobinConfig) -> fem.Function:
    """eta(r, s) as a P1 Function, nodal values from the centreline frame."""
    Q = compat.function_space(domain.mesh, "Lagrange", 1)
    where = domain.centreline.locate(Q.tabulate_dof_coordinates())
    theta = where["theta"] if p.theta_from == "z" else azimuth(where["radial"],
                                                                 where["tangent"], "x")
    eta = fem.Function(Q, name="mesentery_stiffness")
    eta.x.array[:] = eta_formula(where["s"], where["r"], theta, p, 0.0,
                                 domain.centreline.length, influence_radius(domain, p))
    return eta


def zone_indicator(mesh, cell_tags, zone_id: int) -> fem.Function:
    """DG0 field: 1 on the cells tagged ``zone_id``, 0 elsewhere (e.g. the adhesion zone)."""
    chi = fem.Function(compat.function_space(mesh, "DG", 0), name="zone_indicator")
    if cell_tags is not None:
        chi.x.array[cell_tags.find(zone_id)] = 1.0
    return chi


def adhesion_reference(domain, V, p: RobinConfig):
    """u_ref of the adhesion springs on the displacement space ``V``: None for 'rest'
    (u_ref = 0); for 'bound' the Function that translates every node of an adhesion band on
    a straight limb towards the facing limb by (g_rest - g_bound)/2, g_rest = the distance
    between the two limbs' centrelines there minus twice the outer radius, g_bound =
    ``adhesion_bound_gap_cm``: the two facing bands, moved half-way each, meet at that gap.
    The direction and distance come from the centreline, so any limb spacing or bend works."""
    if p.adhesion_reference == "rest":
        return None
    from parallel_gut.mesh.domain import GeometryError, zone_intervals
    if domain.kind != "u-tube":
        raise GeometryError("mechanics.robin.adhesion_reference = 'bound' needs the U-tube "
                            "(two facing limbs)")
    line = domain.centreline
    r_out = domain.config.tube.outer_radius_cm
    bands = [(s0, s1) for kind, s0, s1 in zone_intervals(domain.config.zones, line)
             if kind == "adhesion"]
    X = V.tabulate_dof_coordinates()
    where = line.locate(X)
    s, foot = where["s"], where["foot"]
    u_ref = fem.Function(V, name="adhesion_reference")
    values = u_ref.x.array.reshape(-1, 3)
    tol = 1e-9 * max(1.0, line.length)
    for name, other in (("A", "B"), ("B", "A")):
        _, lo, hi = line.limb(name)
        in_band = np.zeros(len(s), dtype=bool)
        for s0, s1 in bands:
            in_band |= (s >= s0 - tol) & (s <= s1 + tol)
        nodes = np.flatnonzero(in_band & (s >= lo - tol) & (s <= hi + tol))
        if len(nodes) == 0:
            continue
        other_line = line.limb(other)[0]
        _, facing_foot, _ = other_line.closest(foot[nodes])
        across = facing_foot - foot[nodes]
        spacing = np.linalg.norm(across, axis=1)
        shift = 0.5 * np.maximum(spacing - 2.0 * r_out - p.adhesion_bound_gap_cm, 0.0)
        values[nodes] = (shift / spacing)[:, None] * across
    u_ref.x.scatter_forward()
    return u_ref


# --------------------------------------------------------------------------------------------
# Residual terms
def spring_residual(stiffness, F, u, v, ds):
    """+ int stiffness (F^-T u) . v dA: the Robin/adhesion springs in the residual (``u``:
    the displacement, or u - u_ref for springs towards a reference)."""
    return stiffness * ufl.dot(ufl.inv(F).T * u, v) * ds


def follower_pressure_residual(pressure, F, v, ds, mesh):
    """+ int p_0 J (F^-T N) . v dA: lumen pressure on the deformed surface (p_0 > 0 inflates)."""
    N = ufl.FacetNormal(mesh)
    return pressure * ufl.det(F) * ufl.dot(ufl.inv(F).T * N, v) * ds
