"""Inflation of a thick incompressible neo-Hookean tube in plane strain: the closed form
(Rivlin) checked on its own, and the mechanics converging to it (parallel_gut.verification.
inflation; the element ladder is ``bench inflation``)."""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI
from scipy.integrate import quad, solve_ivp

from parallel_gut import config
from parallel_gut.mesh import END_DISTAL, END_PROXIMAL, LUMEN, OUTER, build as build_domain
from parallel_gut.verification import inflation

A, B, G = 0.7, 1.0, 5.0     # the U-tube's radii [cm]; G = 2 mu for the default mu = 2.5 kPa


def test_closed_form_small_pressure_is_lame():
    """For P -> 0 the inflation is the linear incompressible Lame solution u_r = C / R."""
    for P in (1e-3, 1e-4):
        tube = inflation.rivlin_tube(P, A, B, G)
        C = inflation.lame_constant(P, A, B, G)
        for R in (A, 0.85, B):
            assert tube.radial_displacement(R) == pytest.approx(C / R, rel=20 * P / G)


def test_closed_form_satisfies_equilibrium_and_incompressibility():
    """The root a of the closed form against an independent integration of the radial
    equilibrium d sigma_rr/dr = (sigma_tt - sigma_rr)/r from sigma_rr(a) = -P: the radial
    stress vanishes at r = b; and r(R) conserves the wall's area."""
    P = 1.0
    tube = inflation.rivlin_tube(P, A, B, G)
    assert tube.a > A
    b = float(tube.radius(B))
    assert b**2 - tube.a**2 == pytest.approx(B**2 - A**2, rel=1e-12)

    def rhs(r, sigma_rr):
        R2 = r * r - tube.a**2 + A * A
        return [G * (r * r / R2 - R2 / (r * r)) / r]

    sol = solve_ivp(rhs, (tube.a, b), [-P], rtol=1e-11, atol=1e-12)
    assert abs(sol.y[0, -1]) < 1e-8 * P
    # and the closed-form integral against quadrature of the same integrand
    integrand = lambda r: rhs(r, None)[0]                        # noqa: E731
    assert inflation.inflation_pressure(tube.a, A, B, G) == pytest.approx(
        quad(integrand, tube.a, b, epsabs=1e-13)[0], rel=1e-10)
    # the pressure approaches G ln(B/A) as a grows; at and above it there is no equilibrium
    assert inflation.inflation_pressure(1e4 * A, A, B, G) == pytest.approx(G * np.log(B / A),
                                                                           rel=1e-6)
    with pytest.raises(ValueError, match="limit"):
        inflation.rivlin_tube(G * np.log(B / A), A, B, G)


def test_straight_tube_tags():
    """The gmsh straight tube: end faces of area pi (B^2 - A^2), lumen and outer surfaces of
    about 2 pi R L (faceted circles: a little less)."""
    import ufl
    from dolfinx import fem
    tube = config.TubeGeometry(outer_radius_cm=B, wall_thickness_cm=B - A, limb_length_cm=1.0,
                               mesh_size_cm=0.25)
    domain = build_domain(config.GeometryConfig(kind="straight-tube", tube=tube), MPI.COMM_WORLD)
    ds = ufl.Measure("ds", domain=domain.mesh, subdomain_data=domain.facet_tags)
    area = {tag: MPI.COMM_WORLD.allreduce(fem.assemble_scalar(fem.form(1.0 * ds(tag))))
            for tag in (END_PROXIMAL, END_DISTAL, LUMEN, OUTER)}
    for tag in (END_PROXIMAL, END_DISTAL):
        assert area[tag] == pytest.approx(np.pi * (B**2 - A**2), rel=0.02)
    assert area[LUMEN] == pytest.approx(2 * np.pi * A, rel=0.02)
    assert area[OUTER] == pytest.approx(2 * np.pi * B, rel=0.02)
    assert area[LUMEN] < 2 * np.pi * A and area[OUTER] < 2 * np.pi * B


def _ladder(element, levels):
    """Uniform refinement of the structured tube, 0.7 cm long (plane strain: the length is
    free): layers through the wall doubled, spacing halved (16, 32, 64 cells around, 2, 4, 8
    along)."""
    return [inflation.simulate(inflation.InflationCase(
        mesh_size_cm=h, wall_layers=n, element=element, linear_solver="direct",
        length_cm=0.7), MPI.COMM_WORLD) for n, h in levels]


@pytest.mark.slow
@pytest.mark.mpi
@pytest.mark.parametrize("element,levels,rate,finest_ur,finest_l2", [
    # measured: L2 errors 11.8, 3.37, 0.93 %, rates 1.80, 1.86; u_r at the lumen -0.80 %
    ("P1-P1", ((1, 0.35), (2, 0.175), (4, 0.0875)), 1.6, 0.015, 0.015),
    # measured: L2 errors 2.64, 0.63 %, rate 2.06; u_r at the lumen -0.34 %
    ("P2-P1", ((1, 0.35), (2, 0.175)), 1.7, 0.006, 0.01),
])
def test_inflation_converges_to_rivlin(element, levels, rate, finest_ur, finest_l2):
    """Lumen pressure 0.5 kPa on the plane-strain tube: the displacement's relative L2 error
    falls at the expected order 2 (P1's L2 order; for P2 the straight-sided facets of the
    circles limit it to 2), the lumen's radial displacement is within the bound at the
    finest level, the discrete solution is too stiff (the locking of a thin layer of
    tetrahedra, not too soft), and the volume defect falls (like h for P1-P1)."""
    runs = _ladder(element, levels)
    h = [lev[1] for lev in levels]
    l2 = [r["l2_rel_error"] for r in runs]
    rates = inflation.observed_rates(h, l2)
    assert min(rates) > rate, (l2, rates)
    assert abs(runs[-1]["inner_ur_rel_error"]) < finest_ur, runs[-1]["inner_ur_rel_error"]
    assert l2[-1] < finest_l2
    assert all(r["inner_ur_rel_error"] < 0 for r in runs)
    defects = [r["volume_defect"] for r in runs]
    assert all(np.diff(defects) < 0), defects
    assert all(abs(r["mean_volume_change"]) < 1e-9 for r in runs)   # int q (J - 1) = 0, q = 1


@pytest.mark.mpi
def test_inflation_is_independent_of_the_partition():
    """The gmsh tube on all ranks and on each rank alone give the same errors (1e-8)."""
    case = inflation.InflationCase(mesh_size_cm=0.35, element="P1-P1")
    world = inflation.simulate(case, MPI.COMM_WORLD)
    alone = inflation.simulate(case, MPI.COMM_SELF)
    assert world["dofs"] == alone["dofs"]
    for key in ("inner_ur_rel_error", "mid_wall_ur_rel_error", "l2_rel_error", "volume_defect"):
        assert world[key] == pytest.approx(alone[key], rel=1e-8, abs=1e-12), key


@pytest.mark.mpi
def test_inflation_on_a_given_domain_equals_the_whole_run():
    """simulate on a domain built beforehand by inflation_domain (what a comparison with
    another code on the same mesh does) gives the numbers of simulate building its own, and
    displacement_errors of Rivlin's field interpolated in P2 is at the interpolation level."""
    from dolfinx import fem
    from parallel_gut import compat
    case = inflation.InflationCase(mesh_size_cm=0.35, element="P1-P1")
    domain = inflation.inflation_domain(case, MPI.COMM_WORLD)
    given = inflation.simulate(case, MPI.COMM_WORLD, domain=domain)
    whole = inflation.simulate(case, MPI.COMM_WORLD)
    assert given["dofs"] == whole["dofs"]
    for key in ("inner_ur_cm", "mid_wall_ur_cm", "l2_rel_error", "volume_defect"):
        # the two meshes are the same tube, distributed anew (round-off across ranks)
        assert given[key] == pytest.approx(whole[key], rel=1e-9), key
    exact = inflation.rivlin_tube(case.pressure_kPa, A, B, given["exact"]["shear_modulus_kPa"])
    u = fem.Function(compat.function_space(domain.mesh, "Lagrange", 2, (3,)))

    def rivlin(x):
        R = np.sqrt(x[1]**2 + x[2]**2)
        ur = exact.radial_displacement(R)
        return np.vstack([0.0 * R, ur * x[1] / R, ur * x[2] / R])
    u.interpolate(rivlin)
    errors = inflation.displacement_errors(case, domain, u, exact, MPI.COMM_WORLD)
    assert errors["l2_rel_error"] < 0.01, errors
    assert abs(errors["mid_wall_ur_rel_error"]) < 0.01, errors
    # the lumen mean sees the faceted circle (facet midpoints lie inside it): a few percent
    assert abs(errors["inner_ur_rel_error"]) < 0.05, errors
