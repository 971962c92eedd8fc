"""Contact search: closest points, k-d tree against brute force, exclusions, skip, ranks."""
import numpy as np
import pytest
from dolfinx import fem, mesh as dmesh
from mpi4py import MPI

from parallel_gut import compat
from parallel_gut.config import ContactConfig
from parallel_gut.contact import SelfContact
from parallel_gut.contact import closest_point as cp
from parallel_gut.mesh.blocks import two_blocks_mesh
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2

GAP = 0.05


def test_projection_satisfies_the_closest_point_condition():
    """y = P_K(x) for a convex K iff (x - y).(z - y) <= 0 for all z in K; for a simplex it
    suffices to check the vertices. Also: weights are barycentric and reproduce y."""
    rng = np.random.default_rng(0)
    for nv, gdim in ((2, 2), (2, 3), (3, 3)):
        verts = rng.standard_normal((4000, nv, gdim))
        x = 2.0 * rng.standard_normal((4000, gdim))
        y, w, d2 = cp.closest_point_on_simplices(x, verts)
        assert np.all(w >= -1e-12) and np.allclose(w.sum(axis=1), 1.0)
        assert np.allclose(np.einsum("ij,ijk->ik", w, verts), y)
        assert np.allclose(((x - y) ** 2).sum(axis=1), d2)
        for j in range(nv):
            assert np.all(np.einsum("ij,ij->i", x - y, verts[:, j] - y) <= 1e-9)


def _field(gdim, seed):
    """A random smooth displacement with features at about the mesh size (random surfaces)."""
    rng = np.random.default_rng(seed)
    k = rng.normal(0.0, 12.0, (6, gdim))
    phase = rng.uniform(0, 2 * np.pi, 6)
    amp = rng.normal(0.0, 0.012, (6, gdim))

    def f(x):
        x = np.asarray(x)[:gdim]
        u = sum(amp[i][:, None] * np.sin(k[i] @ x + phase[i])[None, :] for i in range(6))
        u[gdim - 1] -= np.where(x[gdim - 1] > 1.0 + 0.5 * GAP, 0.8 * GAP, 0.0)  # close in
        return u
    return f


def _surface_simplices(mesh, facet_tags, tag, f, degree):
    """The opposite surface as piecewise-linear simplices through its current dof positions,
    built from the mesh geometry (independently of the contact's dof bookkeeping)."""
    gdim = mesh.geometry.dim
    facets = facet_tags.find(tag)
    facets = facets[facets < mesh.topology.index_map(gdim - 1).size_local]
    mesh.topology.create_connectivity(gdim - 1, 0)
    f_to_v = mesh.topology.connectivity(gdim - 1, 0)
    vertices = np.array([f_to_v.links(f) for f in facets], dtype=np.int32)
    X = dmesh.compute_midpoints(mesh, 0, vertices.ravel())[:, :gdim].reshape(
        len(facets), gdim, gdim)
    if degree == 2:
        if gdim == 2:
            a, b = X[:, 0], X[:, 1]
            m = 0.5 * (a + b)
            X = np.concatenate([np.stack([a, m], 1), np.stack([m, b], 1)])
        else:
            a, b, c = X[:, 0], X[:, 1], X[:, 2]
            ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
            X = np.concatenate([np.stack(t, 1) for t in
                                ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    shape = X.shape
    flat = X.reshape(-1, gdim)
    return (flat + f(flat.T).T).reshape(shape)


def _search(comm, gdim, degree, seed=3, **cfg_kw):
    cells = {2: ((7, 3), (10, 3)), 3: ((4, 5, 2), (5, 3, 2))}[gdim]
    mesh, _, ft = two_blocks_mesh(comm, gdim, *cells, gap=GAP)
    V = compat.function_space(mesh, "Lagrange", degree, (gdim,))
    cfg = ContactConfig(search_radius_cm=0.25, normal_opposition_min=-1.0, **cfg_kw)
    sc = SelfContact(mesh, ft, (CONTACT_1, CONTACT_2), V, cfg, 1000.0)
    u = fem.Function(V)
    f = _field(gdim, seed)
    u.interpolate(f)
    u.x.scatter_forward()
    sc.update(u)
    return mesh, ft, sc, f


@pytest.mark.parametrize("gdim,degree", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_kdtree_gap_equals_brute_force_closest_point(gdim, degree):
    mesh, ft, sc, f = _search(MPI.COMM_SELF, gdim, degree)
    total_paired = 0
    for s, opposite in ((0, CONTACT_2), (1, CONTACT_1)):
        simplices = _surface_simplices(mesh, ft, opposite, f, degree)
        data = sc.surface_data(s)
        _, w, d = cp.brute_force_nearest_facets(data["x"], simplices)
        within = d <= sc.radius
        assert np.array_equal(data["paired"], within)
        y = np.einsum("ij,ijk->ik", w, simplices[cp.brute_force_nearest_facets(
            data["x"], simplices)[0]])
        ok = data["paired"]
        assert np.allclose(np.linalg.norm(data["x"][ok] - data["partner"][ok], axis=1), d[ok],
                           rtol=0, atol=1e-12)
        assert np.allclose(data["partner"][ok], y[ok], rtol=0, atol=1e-10)
        # signed gap along the interpolated normal: |g| = d cos(angle), never more than d
        assert np.all(np.abs(data["gap"][ok]) <= d[ok] + 1e-12)
        total_paired += ok.sum()
        if gdim == 2 and s == 0:
            # sign: an upper-surface point is inside the lower block iff it lies below the
            # lower block's (current, piecewise-linear) top surface at its x
            xs, ys = simplices[:, :, 0].ravel(), simplices[:, :, 1].ravel()
            order = np.argsort(xs)
            below = data["x"][:, 1] < np.interp(data["x"][:, 0], xs[order], ys[order])
            assert np.any(below[ok]) and not np.all(below[ok])
            assert np.array_equal(data["gap"][ok] < 0, below[ok])
    assert total_paired > 0


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("gdim", [2, 3])
def test_one_and_two_ranks_give_the_same_gaps(gdim):
    def gathered(comm):
        _, _, sc, _ = _search(comm, gdim, 1, seed=5)
        rows = []
        for s in (0, 1):
            d = sc.surface_data(s)
            rows.append(np.column_stack([np.full(len(d["X"]), s), d["X"], d["gap"],
                                         d["partner"], d["paired"]]))
        table = np.concatenate(comm.allgather(np.concatenate(rows)))
        keys = np.round(table[:, : 1 + gdim], 9)  # (surface, X): equal up to round-off
        return table[np.lexsort(keys.T[::-1])], sc.stats()

    serial, serial_stats = gathered(MPI.COMM_SELF)
    parallel, stats = gathered(MPI.COMM_WORLD)
    assert serial.shape == parallel.shape
    assert np.allclose(serial, parallel, rtol=0, atol=1e-12)
    assert stats["paired_points"] == serial_stats["paired_points"] > 0
    # pruning: never more than the unpruned exchange
    assert stats["records_sent"] <= stats["records_unpruned"]


def test_search_is_skipped_when_the_surfaces_are_apart_and_resumes_when_they_meet():
    comm = MPI.COMM_SELF
    mesh, _, ft = two_blocks_mesh(comm, 2, (6, 2), (8, 2), gap=1.0)
    V = compat.function_space(mesh, "Lagrange", 1, (2,))
    sc = SelfContact(mesh, ft, (CONTACT_1, CONTACT_2), V,
                             ContactConfig(search_radius_cm=0.2), 1000.0)
    u = fem.Function(V)
    sc.update(u)
    stats = sc.stats()
    assert stats["skipped"] == 1 and stats["paired_points"] == 0
    # move the upper block down rigidly: 0.95 of the 1.0 gap
    u.interpolate(lambda x: np.vstack([np.zeros(x.shape[1]), np.where(x[1] > 1.5, -0.95, 0.0)]))
    sc.update(u)
    stats = sc.stats()
    assert stats["skipped"] == 1 and stats["paired_points"] == 7 + 9
    assert np.isclose(stats["smallest_gap_cm"], 0.05, atol=1e-12)
    for s in (0, 1):
        assert np.allclose(sc.surface_data(s)["gap"], 0.05, atol=1e-12)


def _corner_contact(comm, **cfg_kw):
    """One block whose top face (tag 3) and right face (tag 4) meet at an edge: every pair
    found there is a false self-pair (the surfaces touch in the reference configuration)."""
    mesh, _, ft = two_blocks_mesh(comm, 2, (6, 6), (2, 2), gap=0.5)
    fdim = 1
    top = dmesh.locate_entities_boundary(mesh, fdim, lambda x: np.isclose(x[1], 1.0))
    right = dmesh.locate_entities_boundary(mesh, fdim, lambda x: np.isclose(x[0], 1.0) &
                                           (x[1] < 1.0 + 1e-9))
    idx = np.concatenate([top, right]).astype(np.int32)
    val = np.concatenate([np.full(len(top), 3), np.full(len(right), 4)]).astype(np.int32)
    order = np.argsort(idx)
    tags = dmesh.meshtags(mesh, fdim, idx[order], val[order])
    V = compat.function_space(mesh, "Lagrange", 1, (2,))
    sc = SelfContact(mesh, tags, (3, 4), V, ContactConfig(search_radius_cm=0.8, **cfg_kw),
                             1000.0)
    sc.update(fem.Function(V))
    return sc


def test_false_self_pairs_are_excluded():
    h = 1.0 / 6
    naive = _corner_contact(MPI.COMM_SELF, normal_opposition_min=-1.0)
    data = [naive.surface_data(s) for s in (0, 1)]
    # without exclusion the two faces of one corner "penetrate" each other
    assert naive.stats()["active_points"] > 0
    assert min(d["gap"][d["paired"]].min() for d in data) <= 0.0
    by_normals = _corner_contact(MPI.COMM_SELF, normal_opposition_min=0.2)
    assert by_normals.stats()["paired_points"] == 0
    by_distance = _corner_contact(MPI.COMM_SELF, normal_opposition_min=-1.0,
                                  reference_exclusion_cm=2.5 * h)
    assert by_distance.stats()["paired_points"] > 0
    for s in (0, 1):
        d = by_distance.surface_data(s)
        ref_dist = np.linalg.norm(d["X"] - d["partner"], axis=1)  # reference = current here
        assert np.all(ref_dist[d["paired"]] >= 2.5 * h - 1e-12)
        assert np.all(~d["paired"][ref_dist < 2.5 * h - 1e-12])
