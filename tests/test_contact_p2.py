"""Contact on P2 (and P1) surfaces: the Jacobian is the derivative of the residual (a Taylor
test with the pairing frozen), and the penalty is off where no contact point is near
contact, also on the facets where the strip of paired points ends (the P2 vertex functions
are negative between the nodes, so the virtual gap of an unpaired vertex used to enter a
Gauss point's gap with a negative weight: a penetration with no point near contact)."""
import numpy as np
import pytest
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat, config
from parallel_gut.config import ContactConfig
from parallel_gut.mechanics.linear_elasticity import ElasticContactProblem
from parallel_gut.mesh.blocks import BOTTOM, FOUNDATION, SIDES, TOP, UPPER, two_blocks_mesh
from parallel_gut.mesh.hertz import GAP_CM, hertz_mesh
from parallel_gut.verification import hertz

E_U, NU_U, E_L, NU_L = 1000.0, 0.3, 3000.0, 0.25


def tilted_blocks(gdim: int, degree: int):
    """Two stacked blocks (non-matching facets), the upper one tilted and rippled into the
    lower one: its bottom overlaps the lower block on one side and is lifted off on the other,
    beyond the search radius (0.06 cm), so the pairing has active points, paired inactive
    ones and unpaired ones, on facets shared with paired points. The state is not an
    equilibrium; it is where the Jacobian is tested (the pairing searched there, frozen)."""
    cells = {2: ((5, 3), (7, 4)), 3: ((4, 4, 2), (5, 3, 2))}[gdim]
    mesh, ct, ft = two_blocks_mesh(MPI.COMM_WORLD, gdim, *cells, gap=0.05, height=1.0)
    vertical = gdim - 1
    bcs = [(BOTTOM, vertical, 0.0), (TOP, vertical, -0.1)]
    bcs += [(SIDES, c, 0.0) for c in range(gdim - 1)]
    cfg = ContactConfig(update="step", search_radius_cm=0.06)
    problem = ElasticContactProblem(
        mesh, ct, ft, {UPPER: (E_U, NU_U), FOUNDATION: (E_L, NU_L)}, bcs, cfg,
        stiffness_kPa=E_U, degree=degree, prefix=f"taylor{gdim}{degree}_")
    X = problem.V.tabulate_dof_coordinates()[:, :gdim]
    upper = X[:, vertical] > 1.0 + 1e-9
    u = problem.u.x.array.reshape(-1, gdim)
    u[upper, vertical] = -0.03 - 0.12 * (X[upper, 0] - 0.5) + 0.01 * np.sin(7.0 * X[upper, 0])
    u[upper, 0] = 0.01 * X[upper, vertical]
    fem.set_bc(problem.u.x.array, problem.bcs)
    problem.u.x.scatter_forward()
    problem.contact.update(problem.u)
    return problem


def taylor_orders(problem, scale=1e-3, steps=5) -> list:
    """Orders of |F(x + e d) - F(x) - e J(x) d| as e halves, d random and 0 on the Dirichlet
    dofs (Newton keeps those at their values: a partner tangent column there is not
    needed), the pairing frozen; F and J as the SNES evaluates them (partner refresh and
    partner tangent included)."""
    snes, A = problem.problem.snes, problem.problem.A
    x0 = compat.petsc_vec(problem.u).copy()
    F0, F, x, d, Jd = (x0.duplicate() for _ in range(5))
    snes.computeFunction(x0, F0)
    snes.computeJacobian(x0, A, A)
    values = np.random.default_rng(MPI.COMM_WORLD.rank).standard_normal(d.getLocalSize())
    bc = problem.bc_dofs
    values[bc[bc < len(values)]] = 0.0
    d.setArray(scale * values)
    A.mult(d, Jd)
    remainders = []
    for k in range(steps):
        eps = 0.5 ** k
        x0.copy(x)
        x.axpy(eps, d)
        snes.computeFunction(x, F)
        F.axpy(-1.0, F0)
        F.axpy(-eps, Jd)
        remainders.append(F.norm())
    for vec in (x0, F0, F, x, d, Jd):
        vec.destroy()
    return [float(np.log2(a / b)) for a, b in zip(remainders, remainders[1:])]


def mixed_facets(contact) -> int:
    """Contact facets (owned and ghost, summed over ranks) with both paired and unpaired
    points."""
    surface, penalty = contact.surface, contact.penalty
    paired = penalty.paired.x.array[penalty.v2q] > 0.5
    count = 0
    for tag in surface.surface_tags:
        _, _, dofs = surface.facet_closure(tag)
        flags = paired[dofs]
        count += int(np.sum(flags.any(axis=1) & ~flags.all(axis=1)))
    return MPI.COMM_WORLD.allreduce(count, op=MPI.SUM)


@pytest.mark.mpi
@pytest.mark.parametrize("gdim,degree", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_contact_jacobian_passes_the_taylor_test(gdim, degree):
    """The assembled Jacobian (own-side UFL derivative with the area element, partner tangent
    -M_g P, the P2 paired-region mask) is the derivative of the residual: the Taylor
    remainder falls at order 2 (measured 1.99-2.05; an inconsistent term gives 1)."""
    problem = tilted_blocks(gdim, degree)
    stats = problem.contact.stats()
    assert stats["active_points"] > 0 and stats["paired_points"] > stats["active_points"]
    assert mixed_facets(problem.contact) > 0
    orders = taylor_orders(problem)
    assert min(orders) >= 1.9, orders


@pytest.mark.mpi
def test_p2_penalty_is_off_next_to_unpaired_points():
    """Hertz mesh, P2, the pairing found at rest (the paired strip ends on facets with
    unpaired vertices), then the upper body lowered by half the 0.1 cm gap: no point comes
    within d_tol, so there is no contact force and the (linear elastic) step takes one Newton
    iteration in one solve. Before the paired-region mask the virtual gap of the unpaired
    vertices made Gauss-point penetrations there: a contact force and 4 + 1 Newton
    iterations in 2 solves."""
    cfg = config.load("hertz", ["hertz.mesh_size_contact_cm=0.1", "hertz.degree=2"])
    hc = cfg.hertz
    mesh, ct, ft = hertz_mesh(hc, MPI.COMM_WORLD)
    E_star = hertz.effective_modulus(hc.upper_E_MPa, hc.upper_nu, hc.foundation_E_MPa,
                                     hc.foundation_nu)
    delta = fem.Constant(mesh, PETSc.ScalarType(0.0))
    problem = ElasticContactProblem(
        mesh, ct, ft, {UPPER: (hc.upper_E_MPa, hc.upper_nu),
                       FOUNDATION: (hc.foundation_E_MPa, hc.foundation_nu)},
        [(BOTTOM, None, 0.0), (TOP, 0, 0.0), (TOP, 1, delta)], cfg.contact, E_star, degree=2,
        cell_size_cm=hc.mesh_size_contact_cm, prefix="p2rest_")
    contact = problem.contact
    contact.update(problem.u)
    assert contact.stats()["paired_points"] > 0 and mixed_facets(contact) > 0
    delta.value = -0.5 * GAP_CM
    info = problem.solve_step()
    stats = contact.stats()
    assert info["converged"] and info["solves"] == 1 and info["newton_its"] == 1, info
    assert stats["active_points"] == 0 and stats["smallest_gap_cm"] > contact.cfg.d_tol_cm
    assert np.all(np.array(stats["contact_force"]) == 0.0), stats["contact_force"]
