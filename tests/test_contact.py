"""Contact mechanics: pressed blocks against the series-spring solution, force balance,
augmented-Lagrangian convergence, rank independence, the contact loop in a mixed space."""
import numpy as np
import pytest
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import config
from parallel_gut.config import ContactConfig
from parallel_gut.contact import ContactLoop, ContactModel, SelfContact, snes_hooks
from parallel_gut.mechanics.linear_elasticity import ElasticContactProblem, lame
from parallel_gut.mesh.blocks import BOTTOM, FOUNDATION, SIDES, TOP, UPPER, two_blocks_mesh
from parallel_gut.mesh.hertz import hertz_mesh
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2
from parallel_gut.solvers.snes import SNESProblem
from parallel_gut.verification import hertz

E_U, NU_U, E_L, NU_L = 1000.0, 0.3, 3000.0, 0.25
GAP, DELTA, HEIGHT = 0.05, 0.1, 1.0


def constrained_modulus(E, nu):
    """sigma_zz / eps_zz under uniaxial strain (plane strain or 3-D) [kPa]."""
    return E * (1 - nu) / ((1 + nu) * (1 - 2 * nu))


def pressed_blocks(comm, gdim=2, degree=1, top_displacement=-DELTA, tie_region=None,
                   **contact_kw):
    """Two laterally confined blocks (rollers on the sides), the lower one on rollers at its
    bottom, the upper one's top moved by ``top_displacement`` (down by DELTA); the facing
    facets do not match. ``tie_region``: ElasticContactProblem's.

    Exact solution: uniaxial strain, uniform contact pressure p with
        DELTA - GAP = p (H/M_u + H/M_l) + penetration,   penetration = p / K0 (penalty);
    linear in x, so P1 and P2 reproduce it up to round-off."""
    cells = {2: ((5, 3), (7, 4)), 3: ((3, 3, 2), (4, 2, 2))}[gdim]
    mesh, ct, ft = two_blocks_mesh(comm, gdim, *cells, gap=GAP, height=HEIGHT)
    vertical = gdim - 1
    delta = fem.Constant(mesh, PETSc.ScalarType(top_displacement))
    bcs = [(BOTTOM, vertical, 0.0), (TOP, vertical, delta)]
    bcs += [(SIDES, c, 0.0) for c in range(gdim - 1)]
    bcs += [(TOP, c, 0.0) for c in range(gdim - 1)]
    cfg = ContactConfig(**contact_kw)
    problem = ElasticContactProblem(
        mesh, ct, ft, {UPPER: (E_U, NU_U), FOUNDATION: (E_L, NU_L)}, bcs, cfg,
        stiffness_kPa=E_U, degree=degree, tie_region=tie_region)
    info = problem.solve_step()
    return problem, info


def series_pressure(K0=None):
    compliance = HEIGHT / constrained_modulus(E_U, NU_U) + HEIGHT / constrained_modulus(E_L, NU_L)
    return (DELTA - GAP) / (compliance + (1.0 / K0 if K0 else 0.0))


@pytest.mark.mpi
@pytest.mark.parametrize("gdim,degree", [(2, 1), (2, 2), (3, 1)])
def test_pressed_blocks_penalty_matches_series_springs_and_balances(gdim, degree):
    problem, info = pressed_blocks(MPI.COMM_WORLD, gdim, degree, update="step")
    sc = problem.contact
    stats = sc.stats()
    p = series_pressure(sc.K0)
    area = 1.0  # unit width (and depth)
    upper, lower = (np.array(f) for f in stats["contact_force"])
    vertical = gdim - 1
    assert upper[vertical] == pytest.approx(p * area, rel=1e-9)
    assert np.allclose(upper + lower, 0.0, atol=1e-9 * p)  # action = reaction
    reaction = problem.reaction(TOP)
    assert np.allclose(reaction + upper, 0.0, atol=1e-9 * p)  # the upper block is in equilibrium
    # the penalty gap is uniform, -p/K0, on every paired point of both surfaces
    for s in (0, 1):
        data = sc.surface_data(s)
        assert np.all(data["paired"])
        assert np.allclose(data["gap"], -p / sc.K0, rtol=1e-8, atol=0)
    # with the partner tangent, Newton is exact on this piecewise-linear problem
    assert info["converged"] and info["newton_its"] <= 3


def test_a_fixed_penalty_length_gives_its_K0_on_any_mesh():
    """K0 = E / L from ``penalty_length_cm`` whatever the facet size, so that a mesh ladder
    solves one penalised problem: the pressed blocks' pressure is the series springs' with
    that K0 (and not with the facet size's, 4x softer here)."""
    length = 0.05
    problem, info = pressed_blocks(MPI.COMM_SELF, 2, 1, update="step",
                                   penalty_length_cm=length)
    upper, _ = (np.array(f) for f in problem.contact.stats()["contact_force"])
    assert problem.contact.h > 3 * length
    assert upper[1] == pytest.approx(series_pressure(E_U / length), rel=1e-9)
    assert upper[1] != pytest.approx(series_pressure(E_U / problem.contact.h), rel=1e-3)


def series_compliance():
    return HEIGHT / constrained_modulus(E_U, NU_U) + HEIGHT / constrained_modulus(E_L, NU_L)


@pytest.mark.mpi
@pytest.mark.parametrize("gdim", [2, 3])
def test_tied_blocks_pulled_apart_match_the_series_spring_with_the_tie(gdim):
    """The adhesion's tie (contact.tie_zone): every contact point tied, the upper block
    pulled up by DELTA. The flat faces are GAP apart everywhere, so the tie's rest offset is 0
    (the walls are drawn into touch) and it pulls with T = K_tie g: the blocks and the tie are springs in series,
        T = K_tie (GAP + DELTA) / (1 + K_tie C),   g = T / K_tie,   C = H/M_u + H/M_l,
    the contact penalty idle (g > d_tol = 0). Exact for P1; Newton exact (the tie is
    linear in g and its partner tangent is in the Jacobian)."""
    k_tie = 2000.0
    everywhere = lambda X: np.ones(len(X), bool)  # noqa: E731
    problem, info = pressed_blocks(MPI.COMM_WORLD, gdim, 1, top_displacement=DELTA,
                                   tie_region=everywhere, update="step",
                                   tie_stiffness_kPa_per_cm=k_tie)
    sc = problem.contact
    stats = sc.stats()
    tension = k_tie * (GAP + DELTA) / (1.0 + k_tie * series_compliance())
    upper, lower = (np.array(f) for f in stats["contact_force"])
    vertical = gdim - 1
    assert stats["tied_points"] == stats["paired_points"] > 0
    assert upper[vertical] == pytest.approx(-tension, rel=1e-9)   # pulls the upper block down
    assert np.allclose(upper + lower, 0.0, atol=1e-9 * tension)
    assert np.allclose(problem.reaction(TOP) + upper, 0.0, atol=1e-9 * tension)
    for s in (0, 1):
        data = sc.surface_data(s)
        assert np.allclose(data["gap"], tension / k_tie, rtol=1e-8, atol=0)
        assert np.all(data["pressure"] == 0.0)     # the penalty's part: no compression
    assert info["converged"] and info["newton_its"] <= 3


@pytest.mark.mpi
def test_tied_blocks_pressed_add_the_tie_to_the_penalty():
    """Pressed by DELTA, tied everywhere: below the tie's rest gap 0 the tie and the penalty
    act together, p = (K0 + K_tie)(-g), so the series solution has 1 / (K0 + K_tie) in
    place of 1 / K0; the recorded contact pressure is the penalty's part K0 (-g)."""
    k_tie = 2000.0
    problem, info = pressed_blocks(MPI.COMM_WORLD, 2, 1, tie_region=lambda X: np.ones(len(X), bool),
                                   update="step", tie_stiffness_kPa_per_cm=k_tie)
    sc = problem.contact
    p = (DELTA - GAP) / (series_compliance() + 1.0 / (sc.K0 + k_tie))
    assert sc.stats()["contact_force"][0][1] == pytest.approx(p, rel=1e-9)
    for s in (0, 1):
        data = sc.surface_data(s)
        assert np.allclose(data["gap"], -p / (sc.K0 + k_tie), rtol=1e-8, atol=0)
        assert np.allclose(data["pressure"], sc.K0 * p / (sc.K0 + k_tie), rtol=1e-8, atol=0)
    assert info["converged"] and info["newton_its"] <= 3


def shear_modulus(E, nu):
    return E / (2.0 * (1.0 + nu))


@pytest.mark.mpi
@pytest.mark.parametrize("gdim", [2, 3])
def test_tied_blocks_in_shear_match_the_series_springs(gdim):
    """The tie binds material points, so it carries shear: two touching blocks (gap 0),
    tied everywhere, the lower one's bottom held, the upper one's top moved sideways by S,
    the sides on rollers in the stacking direction only. Exact: simple shear in each block
    and a slip tau / K_tie between them, springs in series,
        tau = S / (H/G_u + H/G_l + 1/K_tie),
    uniform, so P1 reproduces it on non-matching facets. A tie along the closest point's
    normal alone (the previous model) carries no shear: the upper block would slide rigidly
    by S with tau = 0."""
    k_tie, shift = 500.0, 0.02
    cells = {2: ((5, 3), (7, 4)), 3: ((3, 3, 2), (4, 2, 2))}[gdim]
    comm = MPI.COMM_WORLD
    mesh, ct, ft = two_blocks_mesh(comm, gdim, *cells, gap=0.0, height=HEIGHT)
    vertical = gdim - 1
    bcs = [(BOTTOM, c, 0.0) for c in range(gdim)] + [(SIDES, vertical, 0.0)]
    bcs += [(TOP, c, shift if c == 0 else 0.0) for c in range(gdim)]
    cfg = ContactConfig(update="step", tie_stiffness_kPa_per_cm=k_tie)
    problem = ElasticContactProblem(
        mesh, ct, ft, {UPPER: (E_U, NU_U), FOUNDATION: (E_L, NU_L)}, bcs, cfg,
        stiffness_kPa=E_U, tie_region=lambda X: np.ones(len(X), bool))
    info = problem.solve_step()
    stats = problem.contact.stats()
    tau = shift / (HEIGHT / shear_modulus(E_U, NU_U) + HEIGHT / shear_modulus(E_L, NU_L)
                   + 1.0 / k_tie)
    upper, lower = (np.array(f) for f in stats["contact_force"])
    assert stats["tied_points"] > 0
    assert upper[0] == pytest.approx(-tau, rel=1e-9)      # holds the upper block back
    assert np.allclose(upper + lower, 0.0, atol=1e-9 * tau)
    assert np.allclose(problem.reaction(TOP) + upper, 0.0, atol=1e-9 * tau)
    assert np.allclose(upper[1:], 0.0, atol=1e-9 * tau)
    assert stats["tie_max_extension_cm"] == pytest.approx(tau / k_tie, rel=1e-8)
    assert info["converged"] and info["newton_its"] <= 3


@pytest.mark.mpi
def test_without_partner_tangent_newton_only_converges_linearly():
    """The own-side tangent alone (what a UFL-only linearisation gives) contracts the error
    by only about K0/(K0 + k) per iteration, so it takes many more iterations."""
    problem, info = pressed_blocks(MPI.COMM_WORLD, 2, 1, update="newton", partner_tangent=False,
                                   max_pairing_iterations=1)
    assert info["newton_its"] >= 20


@pytest.mark.mpi
def test_augmented_lagrangian_drives_penetration_down_monotonically():
    problem, info = pressed_blocks(MPI.COMM_WORLD, 2, 1, update="step", penalty_scale=0.1,
                                   augmented_lagrangian=True, al_max_iterations=30)
    sc = problem.contact
    history = np.array(info["al_history"])
    assert info["converged"] and info["al_converged"]
    assert len(history) >= 4  # a soft penalty needs several Uzawa steps
    assert np.all(np.diff(history) < 0)
    assert history[-1] <= sc.al_tolerance
    assert history[0] > 10 * sc.al_tolerance
    # the contact pressure tends to the rigid-contact value; what remains is the tolerance
    p_exact = series_pressure()
    force = sc.stats()["contact_force"][0][1]
    assert abs(force - p_exact) <= p_exact * history[-1] / (DELTA - GAP) * 1.01


@pytest.mark.mpi(min_size=2)
def test_one_and_two_ranks_give_the_same_hertz_solution():
    cfg = config.load("hertz", ["hertz.mesh_size_contact_cm=0.1", "hertz.mesh_size_far_cm=0.3",
                                "hertz.steps=2", "contact.update=step"])
    serial = hertz.simulate(cfg, MPI.COMM_SELF)
    parallel = hertz.simulate(cfg, MPI.COMM_WORLD)
    for key in ("load", "p0_MPa", "a_cm", "max_penetration_over_h"):
        assert parallel[key] == pytest.approx(serial[key], rel=1e-8, abs=1e-12), key
    for a, b in zip(serial["steps"], parallel["steps"]):
        assert b["foundation_uy_cm"] == pytest.approx(a["foundation_uy_cm"], rel=1e-8, abs=1e-12)
        assert b["load"] == pytest.approx(a["load"], rel=1e-8, abs=1e-10)
    ok = True
    if MPI.COMM_WORLD.rank == 0:
        for key in ("profile_foundation", "profile_upper"):
            s, p = serial[key], parallel[key]
            s = s[np.lexsort(np.round(s[:, :2], 9).T[::-1])]
            p = p[np.lexsort(np.round(p[:, :2], 9).T[::-1])]
            ok &= s.shape == p.shape and np.allclose(s, p, rtol=1e-8, atol=1e-10)
    assert MPI.COMM_WORLD.bcast(ok, root=0)


@pytest.mark.mpi
def test_partner_tangent_in_a_mixed_space():
    """The same blocks solved in a mixed (u, p) space (p decoupled: p = 0), the way the
    mechanics uses the contact: UFL split parts, the matrix numbering of W given at
    construction, Dirichlet rows in W, the SNES hooks and the loop of parallel_gut.contact.
    Newton stays exact and the pressure is the series-spring one."""
    import ufl
    from parallel_gut import compat

    comm = MPI.COMM_WORLD
    mesh, ct, ft = two_blocks_mesh(comm, 2, (5, 3), (7, 4), gap=GAP, height=HEIGHT)
    W = compat.mixed_space(mesh, [("Lagrange", 1, (2,)), ("Lagrange", 1)])
    state = fem.Function(W)
    V, u_map = W.sub(0).collapse()
    u_map = np.asarray(u_map)
    displacement = fem.Function(V)
    u, p = ufl.split(state)
    test, trial = ufl.TestFunction(W), ufl.TrialFunction(W)
    v, q = ufl.split(test)
    du, _ = ufl.split(trial)
    DG0 = compat.function_space(mesh, "DG", 0)
    lam, mu = fem.Function(DG0), fem.Function(DG0)
    for tag, (E, nu) in {UPPER: (E_U, NU_U), FOUNDATION: (E_L, NU_L)}.items():
        lam.x.array[ct.find(tag)], mu.x.array[ct.find(tag)] = lame(E, nu)
    eps = ufl.sym(ufl.grad(u))
    sigma = 2 * mu * eps + lam * ufl.tr(eps) * ufl.Identity(2)
    sc = SelfContact(mesh, ft, (CONTACT_1, CONTACT_2), V, ContactConfig(update="step"), E_U,
                     jacobian_numbering=W.dofmap.index_map.local_to_global(
                         u_map.astype(np.int32)))
    assert isinstance(sc, ContactModel)
    residual = ufl.inner(sigma, ufl.sym(ufl.grad(v))) * ufl.dx + p * q * ufl.dx + \
        sc.residual(u, v)
    fdim = 1
    bcs = []
    for tag, comp, value in ((BOTTOM, 1, 0.0), (TOP, 1, -DELTA), (TOP, 0, 0.0),
                             (SIDES, 0, 0.0)):
        sub = W.sub(0).sub(comp)
        dofs = fem.locate_dofs_topological(sub, fdim, ft.find(tag))
        bcs.append(fem.dirichletbc(fem.Constant(mesh, PETSc.ScalarType(value)), dofs, sub))
    n_own = W.dofmap.index_map.size_local
    bc_local = np.concatenate([b.dof_indices()[0] for b in bcs])
    bc_global = W.dofmap.index_map.local_to_global(bc_local[bc_local < n_own].astype(np.int32))

    def synced():
        displacement.x.array[:] = state.x.array[u_map]
        return displacement

    problem = SNESProblem(residual, state, bcs, prefix="mixedcontact_",
                          defaults={"snes_linesearch_type": "basic", "snes_rtol": 1e-10,
                                    "snes_atol": 1e-9, "ksp_type": "preonly", "pc_type": "lu",
                                    "pc_factor_mat_solver_type": "mumps"},
                          **snes_hooks(sc, synced, u, test=v, trial=du, bc_global=bc_global))
    rtol, atol = problem.snes.getTolerances()[:2]
    res = ContactLoop(sc, problem.solve, problem.residual_norm, synced, rtol, atol).solve()
    assert res.converged and res.pairing_rounds == 1  # flat surfaces: the first pairing holds
    force = sc.stats()["contact_force"]
    assert force[0][1] == pytest.approx(series_pressure(sc.K0), rel=1e-9)
    assert force[1][1] == pytest.approx(-series_pressure(sc.K0), rel=1e-9)
    assert res.newton_its <= 3  # exact Newton


@pytest.mark.slow
@pytest.mark.mpi
def test_loop_without_partner_tangent_reaches_the_same_state():
    """The own-side tangent alone (no partner refresh): the same loop (search before each
    solve, re-solve while the residual under the new pairing is not converged, Uzawa once
    it is) needs many more solves on a curved contact than with the partner tangent, but
    reaches the same state (load to 1e-6, penetration <= tol)."""
    comm = MPI.COMM_WORLD
    hc = config.load("hertz", ["hertz.mesh_size_contact_cm=0.1"]).hertz
    mesh, ct, ft = hertz_mesh(hc, comm)
    E_star = hertz.effective_modulus(7000.0, 0.3, 70000.0, 0.45)
    results = {}
    for tangent in (True, False):
        cfg = ContactConfig(partner_tangent=tangent, augmented_lagrangian=True,
                            al_max_iterations=60, max_pairing_iterations=60)
        delta = fem.Constant(mesh, PETSc.ScalarType(-0.125))
        problem = ElasticContactProblem(
            mesh, ct, ft, {UPPER: (7000.0, 0.3), FOUNDATION: (70000.0, 0.45)},
            [(BOTTOM, None, 0.0), (TOP, 0, 0.0), (TOP, 1, delta)], cfg,
            E_star, cell_size_cm=0.1, prefix=f"outer{int(tangent)}_")
        info = problem.solve_step()
        sc = problem.contact
        assert info["converged"] and info["al_converged"]
        assert sc.stats()["max_penetration_cm"] <= sc.al_tolerance
        results[tangent] = (-problem.reaction(TOP)[1], info["solves"])
    (load_t, solves_t), (load_n, solves_n) = results[True], results[False]
    assert load_n == pytest.approx(load_t, rel=1e-6)
    assert solves_n > solves_t


def test_pairing_rounds_after_the_first_stop_at_the_steps_target():
    """A round after a new search needs only reach the step's own target max(rtol ||F_0||,
    atol), F_0 being the first round's residual: the loop hands that to the Newton solve,
    and nothing to the first. Each search here leaves a residual 1/50 of the last solve's
    start (a pairing settling as on the U-tube); the loop stops at the first consistent one."""
    from types import SimpleNamespace
    from parallel_gut.contact.loop import ContactLoop

    rtol, atol = 1e-6, 1e-12
    state = {"residual": 16.0, "searches": 0}
    asked = []

    def newton(stop_below=None):
        asked.append(stop_below)
        start = state["residual"]
        target = max(rtol * start, atol, stop_below or 0.0)
        state["residual"] = 0.5 * target             # Newton lands just below its target
        state["kick"] = start / 50.0                  # what the next search will leave
        return SimpleNamespace(converged=True, newton_its=1, krylov_its=1)

    class Pairing:
        cfg = SimpleNamespace(max_pairing_iterations=20)

        def update(self, displacement):
            state["searches"] += 1
            if "kick" in state:
                state["residual"] = max(state["residual"], state.pop("kick"))

    loop = ContactLoop(Pairing(), newton, lambda: state["residual"], lambda: None, rtol, atol)
    res = loop.pairing_rounds()
    target = rtol * 16.0
    assert asked[0] is None and all(s == pytest.approx(target) for s in asked[1:])
    assert len(asked) >= 3                           # the pairing moved more than once
    assert res.consistent and state["residual"] <= target


def _tridiagonal(comm, n, offsets, value):
    """An n x n AIJ matrix with ``value`` on the given diagonal offsets, rows split over ranks."""
    A = PETSc.Mat().createAIJ([n, n], nnz=len(offsets), comm=comm)
    A.setUp()
    start, end = A.getOwnershipRange()
    for i in range(start, end):
        for k in offsets:
            if 0 <= i + k < n:
                A.setValue(i, i + k, value(i, i + k))
    A.assemble()
    return A


def _dense(A):
    """The whole matrix on every rank (small test matrices only)."""
    start, end = A.getOwnershipRange()
    n = A.getSize()[1]
    rows = np.zeros((end - start, n))
    indptr, indices, values = A.getValuesCSR()
    for i in range(end - start):
        rows[i, indices[indptr[i]:indptr[i + 1]]] = values[indptr[i]:indptr[i + 1]]
    return np.vstack(A.getComm().tompi4py().allgather(rows))


@pytest.mark.mpi
def test_add_into_merges_a_new_pattern_once_and_sums_exactly():
    """A += C where C's entries lie outside A's pattern (a new pairing): the sum is exact,
    A's cached pattern is refreshed after the merge, so a second C on the merged pattern is
    added in place (no further nonzeros), and zeros of C never enter the pattern."""
    from parallel_gut.contact import tangent
    comm, n = MPI.COMM_WORLD, 12
    A = _tridiagonal(comm, n, (-1, 0, 1), lambda i, j: 1.0 + i + 0.1 * j)
    expected = _dense(A)
    tangent._local_pattern(A)                     # cached before the pattern changes
    far = _tridiagonal(comm, n, (-3, 3), lambda i, j: 0.5 if i % 2 else 0.0)
    tangent.add_into(A, far)
    expected += _dense(far)
    assert np.array_equal(_dense(A), expected)
    merged = A.getInfo()["nz_used"]
    tangent.add_into(A, far)                      # inside the merged pattern now
    expected += _dense(far)
    assert np.array_equal(_dense(A), expected)
    assert A.getInfo()["nz_used"] == merged
    # the cache holds the merged pattern: every key of far's nonzero entries is in it
    indptr, indices, values = far.getValuesCSR()
    assert not tangent._outside_pattern(A, indptr, indices, values != 0.0)
