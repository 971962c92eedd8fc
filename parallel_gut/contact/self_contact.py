"""Unbiased penalty self-contact with a parallel k-d tree gap (paper Sec. 2.4).

The contact law
---------------
Two contact surfaces Gamma_1 and Gamma_2 (facet tags). A point with reference position X on
one of them is at x = X + u(X). Its *partner* y is the closest point of the *opposite*
surface in the current configuration,

    y(x) = argmin_{z in Gamma_opposite(t)} |x - z|,      d = |x - y|,

and the signed gap is measured along the opposite surface's outward unit normal n_y there,

    g = (x - y) . n_y          (= +d outside the opposite body, -d inside it).

The paper writes the gap as a Euclidean distance d >= 0 (model notes, typo 5); a distance
cannot tell touching from overlapping, so the sign comes from n_y. Both surfaces carry the
penalty traction (no master and slave: the method is *unbiased*), per unit reference area
like the paper's P_N,

    t = < lambda + K0 (d_tol - g) >_+  n_y,      <a>_+ = max(a, 0),

with K0 the penalty stiffness [kPa/cm], d_tol the tolerance below which the penalty acts
and lambda an augmented-Lagrangian multiplier (0 for the pure penalty method). The virtual
work of contact enters the weak form as ``residual(u, v) = - int_{Gamma_1 u Gamma_2} t.v da``.

Area measure: by default t is a Cauchy traction, per unit *current* area da = J |F^-T N| dA_0
(Nanson). The paper writes the penalty as a first Piola traction P_N (per reference area);
then two points in contact at the same spatial place carry equal pressures but the forces on
the two surfaces differ by the surfaces' tangential stretch -- 2.3 % in the Hertz benchmark,
not shrinking with h. With the current area, action = reaction up to discretisation error.
``traction_area = 'reference'`` keeps the paper's reading.

Each surface's traction comes from its own gaps (two "half passes"): momentum balance between
the two surfaces holds only up to discretisation error. Measured in the Hertz benchmark:
0.1-1.8 % for 4-30 facets across the contact half-width, 11-21 % with only 2.

Direction choice: the traction acts along the opposite surface's normal n_y, not along
(x - y)/d. At a closest point inside a facet the two agree up to sign; at contact d -> 0 and
(x - y)/d is undefined, while n_y stays well defined. n_y is interpolated from area-weighted
nodal normals of the opposite surface, so it (and the gap) varies continuously as a point
slides from one facet to the next, which keeps Newton from chattering.

Discretisation
--------------
The contact points are the degrees of freedom of the displacement space V on the contact
facets (vertices for P1, vertices and edge midpoints for P2). For each owned contact point
``update`` stores its partner position y, the normal n_y and (for the diagnostics) the gap
in nodal Functions; inside the forms they are interpolated, and g(u) = (X + u - y_h) . n_h
is differentiated with y_h, n_h frozen: ufl.derivative gives each point's own penalty
stiffness K0 H n (x) n (H: active). The partner side of the linearisation, -dF/du_partner =
-M P (M: that own-side tangent, P: the interpolation of the partner displacement from the
partner facet's nodes, M_g the part of the own-side tangent that comes through g), is not
expressible in UFL; :meth:`SelfContact.add_partner_tangent`
adds it to an assembled Jacobian for solvers that can take it (without it Newton converges
only linearly, at a rate that approaches 1 as K0 h grows against the elastic stiffness).

A P2 facet is split into P1 sub-facets through its vertex and midpoint dofs (2 segments in
2-D, 4 triangles in 3-D), so the opposite surface is the piecewise-linear surface through all
its dofs, and the partner is a convex combination of sub-facet nodes.

Search (``update``), collective
-------------------------------
1. Current positions of the contact dofs (reference dof coordinates + displacement), nodal
   normals of both surfaces (sums of sub-facet area vectors, completed across ranks with a
   reverse ghost update).
2. If the two surfaces' global bounding boxes are farther apart than the search radius R,
   nothing can touch: the search is skipped.
3. Every rank sends each other rank only the sub-facets of the opposite surface whose box
   meets the box of that rank's contact points grown by R (MPI Alltoallv). What the pruning
   saves against sending every facet everywhere is counted in ``stats()``.
4. On each rank a scipy cKDTree of the received sub-facet centroids gives, for each owned
   point, the k nearest facets (``distance_upper_bound`` = R + the largest centroid-to-vertex
   radius); the point is projected onto each (point-to-segment / point-to-triangle closest
   point), the nearest projection wins. A point is finished when the k-th centroid is too far
   for any unvisited facet to be closer (centroid distance - facet radius >= best distance or
   >= R); otherwise k doubles. The result is the exact closest point on the opposite
   surface, not only the nearest node -- a coarse mesh gets an accurate gap.
5. False self-pairs are dropped: pairs closer than ``reference_exclusion_cm`` in the reference
   configuration, and pairs whose normals do not oppose (-n_x . n_y < normal_opposition_min).
6. Owned results go into the nodal Functions, a forward ghost update brings them to the
   ghosts (the owner of a point computes its data, so "scatter back" is a ghost update).

A point without a partner gets a virtual partner far along its own normal (gap G = 10 R + d_tol)
so that the penalty is off there and stays off on facets shared with paired points.

Units: cm, kPa; K0 in kPa/cm; tractions in kPa; forces in kPa cm^(d-1) (per unit thickness in
2-D plane strain).
"""
from __future__ import annotations

import time

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc
from scipy.spatial import cKDTree

from parallel_gut import compat
from parallel_gut.config import ContactConfig

CONTACT_1, CONTACT_2 = 3, 4  # the facet tags of parallel_gut.geometry


# --------------------------------------------------------------------------------------------
# Closest points on simplices (vectorised over pairs)
def closest_point_on_segments(x, a, b):
    """Closest points of segments [a, b] to points x, all (n, gdim).

    Returns (y, w, dist2): w (n, 2) are the barycentric weights of y on (a, b)."""
    e = b - a
    length2 = np.einsum("ij,ij->i", e, e)
    t = np.einsum("ij,ij->i", x - a, e) / np.where(length2 > 0, length2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    y = a + t[:, None] * e
    r = x - y
    return y, np.stack([1.0 - t, t], axis=1), np.einsum("ij,ij->i", r, r)


def closest_point_on_triangles(x, a, b, c):
    """Closest points of triangles (a, b, c) to points x, all (n, 3).

    If the projection onto the triangle's plane has non-negative barycentric coordinates it
    is the answer; otherwise the closest point lies on the boundary, the nearest of the
    three edge projections. Returns (y, w (n, 3), dist2)."""
    n = len(x)
    e0, e1, v = b - a, c - a, x - a
    d00 = np.einsum("ij,ij->i", e0, e0)
    d01 = np.einsum("ij,ij->i", e0, e1)
    d11 = np.einsum("ij,ij->i", e1, e1)
    d20 = np.einsum("ij,ij->i", v, e0)
    d21 = np.einsum("ij,ij->i", v, e1)
    denom = d00 * d11 - d01 * d01
    ok = denom > 1e-300
    safe = np.where(ok, denom, 1.0)
    beta = (d11 * d20 - d01 * d21) / safe
    gamma = (d00 * d21 - d01 * d20) / safe
    alpha = 1.0 - beta - gamma
    inside = ok & (alpha >= 0) & (beta >= 0) & (gamma >= 0)
    best_w = np.zeros((n, 3))
    best_w[:, 0], best_w[:, 1], best_w[:, 2] = alpha, beta, gamma
    best_y = a + beta[:, None] * e0 + gamma[:, None] * e1
    r = x - best_y
    best_d2 = np.where(inside, np.einsum("ij,ij->i", r, r), np.inf)
    out = np.nonzero(~inside)[0]  # only these can have their closest point on an edge
    xo, verts = x[out], (a[out], b[out], c[out])
    for i, j in ((0, 1), (1, 2), (2, 0)):
        y, w, d2 = closest_point_on_segments(xo, verts[i], verts[j])
        better = d2 < best_d2[out]
        if np.any(better):
            rows = out[better]
            best_y[rows] = y[better]
            wfull = np.zeros((len(rows), 3))
            wfull[:, i], wfull[:, j] = w[better, 0], w[better, 1]
            best_w[rows] = wfull
            best_d2[rows] = d2[better]
    return best_y, best_w, best_d2


def closest_point_on_simplices(x, vertices):
    """Closest points of simplices ``vertices`` (n, nv, gdim), nv = 2 or 3, to x (n, gdim)."""
    if vertices.shape[1] == 2:
        return closest_point_on_segments(x, vertices[:, 0], vertices[:, 1])
    return closest_point_on_triangles(x, vertices[:, 0], vertices[:, 1], vertices[:, 2])


def simplex_area_vectors(vertices):
    """Outward-ordered area vectors of (n, nv, gdim) simplices: length (2-D) or area (3-D)
    times the unit normal given by the vertex order."""
    if vertices.shape[1] == 2:
        t = vertices[:, 1] - vertices[:, 0]
        return np.stack([t[:, 1], -t[:, 0]], axis=1)
    return 0.5 * np.cross(vertices[:, 1] - vertices[:, 0], vertices[:, 2] - vertices[:, 0])


def nearest_facets(queries, simplices, radius, k_start=None):
    """Exact closest points on a simplex surface within ``radius`` (no MPI).

    queries (n, gdim); simplices (m, nv, gdim). Returns (facet, weights, dist): facet index
    (-1 where nothing lies within radius), barycentric weights (n, nv), distance (inf where
    none). A k-d tree of the facet centroids proposes the k nearest facets; a point is
    finished once its k-th centroid is farther than (best distance or radius) + the largest
    centroid-to-vertex radius, so no unvisited facet can be closer."""
    n = len(queries)
    m = len(simplices)
    nv = simplices.shape[1] if simplices.ndim == 3 else 2
    facet = np.full(n, -1, dtype=np.int64)
    weights = np.zeros((n, nv))
    dist = np.full(n, np.inf)
    if n == 0 or m == 0:
        return facet, weights, dist
    centroids = simplices.mean(axis=1)
    r_max = float(np.sqrt(((simplices - centroids[:, None, :]) ** 2).sum(-1)).max())
    tree = cKDTree(centroids)
    k = k_start or (4 if nv == 2 else 8)
    todo = np.arange(n)
    bound = radius + r_max
    k_done = 0  # candidates 0..k_done-1 of the points in todo were projected already
    while todo.size:
        kk = min(k, m)
        cdist, idx = tree.query(queries[todo], k=kk, distance_upper_bound=bound)
        cdist, idx = cdist.reshape(len(todo), kk), idx.reshape(len(todo), kk)
        fresh = idx.copy()
        fresh[:, :k_done] = m  # sorted by distance: only the new candidates need projecting
        rows, cols = np.nonzero(fresh < m)
        if rows.size:
            pts, fac = todo[rows], idx[rows, cols]
            _, w, d2 = closest_point_on_simplices(queries[pts], simplices[fac])
            # nearest candidate of each point: argmin over its row of a dense table
            table = np.full((len(todo), kk), np.inf)
            table[rows, cols] = d2
            pair = np.full((len(todo), kk), -1, dtype=np.int64)
            pair[rows, cols] = np.arange(len(rows))
            best = np.argmin(table, axis=1)
            has = np.isfinite(table[np.arange(len(todo)), best])
            sel = pair[np.arange(len(todo)), best][has]
            p_sel = pts[sel]
            d_sel = np.sqrt(d2[sel])
            better = d_sel < dist[p_sel]
            dist[p_sel[better]] = d_sel[better]
            facet[p_sel[better]] = fac[sel][better]
            weights[p_sel[better]] = w[sel][better]
        last = cdist[:, -1]
        done = (kk >= m) | ~np.isfinite(last) | (last - r_max >= np.minimum(dist[todo], radius))
        todo = todo[~done]
        k_done = kk
        k *= 2
    outside = dist > radius
    facet[outside] = -1
    dist[outside] = np.inf
    weights[outside] = 0.0
    return facet, weights, dist


def brute_force_nearest_facets(queries, simplices, chunk: int = 256):
    """Reference closest points: every query against every facet (O(n m)); tests only."""
    n, m = len(queries), len(simplices)
    facet = np.full(n, -1, dtype=np.int64)
    weights = np.zeros((n, simplices.shape[1]))
    dist = np.full(n, np.inf)
    for start in range(0, n, chunk):
        q = queries[start:start + chunk]
        pts = np.repeat(np.arange(len(q)), m)
        fac = np.tile(np.arange(m), len(q))
        _, w, d2 = closest_point_on_simplices(q[pts], simplices[fac])
        d2 = d2.reshape(len(q), m)
        best = np.argmin(d2, axis=1)
        facet[start:start + len(q)] = best
        dist[start:start + len(q)] = np.sqrt(d2[np.arange(len(q)), best])
        weights[start:start + len(q)] = w.reshape(len(q), m, -1)[np.arange(len(q)), best]
    return facet, weights, dist


def brute_force_nearest_nodes(queries, nodes, chunk: int = 256):
    """Nearest node by brute force, |x|^2 - 2 x.y + |y|^2 in chunks (the paper's O(N^2))."""
    nodes2 = np.einsum("ij,ij->i", nodes, nodes)
    dist = np.empty(len(queries))
    index = np.empty(len(queries), dtype=np.int64)
    for start in range(0, len(queries), chunk):
        q = queries[start:start + chunk]
        d2 = nodes2[None, :] - 2.0 * q @ nodes.T
        best = np.argmin(d2, axis=1)
        index[start:start + len(q)] = best
        dist[start:start + len(q)] = np.sqrt(np.maximum(
            d2[np.arange(len(q)), best] + np.einsum("ij,ij->i", q, q), 0.0))
    return index, dist


def box_distance(lo_a, hi_a, lo_b, hi_b) -> float:
    """Euclidean distance between two axis-aligned boxes (inf if one is empty)."""
    if np.any(lo_a > hi_a) or np.any(lo_b > hi_b):
        return np.inf
    gap = np.maximum(0.0, np.maximum(lo_a - hi_b, lo_b - hi_a))
    return float(np.sqrt((gap ** 2).sum()))


# --------------------------------------------------------------------------------------------
class SelfContact:
    """Unbiased penalty contact between two tagged surfaces of one mesh, in parallel.

    ``V_positions`` is the (collapsed, blocked) vector displacement space, P1 or P2, whose
    dofs are the contact points; ``stiffness_kPa`` the solid's stiffness E for the automatic
    penalty K0 = penalty_scale E / h; ``cell_size_cm`` h (default: the mean contact facet
    size)."""

    def __init__(self, mesh, facet_tags, surface_tags=(CONTACT_1, CONTACT_2), V_positions=None,
                 cfg: ContactConfig | None = None, stiffness_kPa: float | None = None,
                 cell_size_cm: float | None = None):
        if V_positions is None or stiffness_kPa is None:
            raise TypeError("SelfContact needs V_positions and stiffness_kPa")
        self.cfg = cfg = cfg or ContactConfig()
        self.mesh = mesh
        self.comm = mesh.comm
        self.V = V = V_positions
        self.facet_tags = facet_tags
        self.surface_tags = tuple(int(t) for t in surface_tags)
        self.gdim = gdim = mesh.geometry.dim
        tdim = mesh.topology.dim
        self.fdim = fdim = tdim - 1
        if V.dofmap.index_map_bs != gdim:
            raise ValueError("V_positions must be a blocked vector space of the mesh's dimension")
        imap = V.dofmap.index_map
        self.n_owned = imap.size_local
        self.n_local = imap.size_local + imap.num_ghosts
        self.X = V.tabulate_dof_coordinates()[:, :gdim].copy()
        self.global_dofs = np.asarray(imap.local_to_global(
            np.arange(self.n_local, dtype=np.int32)), dtype=np.int64)
        cell_dofs = compat.as_array2d(V.dofmap.list)
        self.degree = {(2, 3): 1, (2, 6): 2, (3, 4): 1, (3, 10): 2}.get((tdim, cell_dofs.shape[1]))
        if self.degree is None:
            raise ValueError("contact supports P1/P2 on triangles and tetrahedra")

        mesh.topology.create_connectivity(fdim, tdim)
        mesh.topology.create_connectivity(tdim, fdim)
        f_to_c = mesh.topology.connectivity(fdim, tdim)
        c_to_f = compat.as_array2d(mesh.topology.connectivity(tdim, fdim))
        n_owned_facets = mesh.topology.index_map(fdim).size_local
        layout = V.dofmap.dof_layout
        closure = np.array([layout.entity_closure_dofs(fdim, i) for i in range(c_to_f.shape[1])])

        self.points, self.sub_facets, self.surface_nodes = [], [], []
        facet_sizes = []
        for tag in self.surface_tags:
            facets = np.asarray(facet_tags.find(tag), dtype=np.int32)
            cells = f_to_c.array[f_to_c.offsets[facets]]
            local = np.argmax(c_to_f[cells] == facets[:, None], axis=1)
            dofs = cell_dofs[cells[:, None], closure[local]]  # (nf, closure) block dofs
            # A contact dof may be owned by a rank that holds none of its contact facets
            # (shared-facet ghosting): mark locally, complete the marks across ranks.
            mark = fem.Function(V)
            mark.x.array.reshape(-1, gdim)[np.unique(dofs), 0] = 1.0
            self._ghost_sum(mark)
            nodes = np.nonzero(mark.x.array.reshape(-1, gdim)[:, 0] > 0.5)[0].astype(np.int32)
            self.surface_nodes.append(nodes)
            self.points.append(nodes[nodes < self.n_owned])
            owned = facets < n_owned_facets
            dofs, cells = dofs[owned], cells[owned]
            verts = self.X[dofs[:, :gdim]]
            if gdim == 2:
                facet_sizes.append(np.linalg.norm(verts[:, 1] - verts[:, 0], axis=1))
            else:
                facet_sizes.append(np.max([np.linalg.norm(verts[:, i] - verts[:, j], axis=1)
                                           for i, j in ((0, 1), (1, 2), (2, 0))], axis=0))
            sub = self._split(dofs)
            centre = self.X[cell_dofs[cells]].mean(axis=1)
            nsub = sub.shape[0] // max(len(dofs), 1)
            centre = np.repeat(centre, nsub, axis=0)
            area = simplex_area_vectors(self.X[sub])
            inward = np.einsum("ij,ij->i", area, self.X[sub].mean(axis=1) - centre) < 0
            sub[inward] = sub[inward][:, ::-1] if gdim == 2 else sub[inward][:, [0, 2, 1]]
            self.sub_facets.append(sub)
        sizes = np.concatenate(facet_sizes)
        totals = np.array([sizes.sum(), len(sizes), sizes.max(initial=0.0)])
        glob = np.array([self.comm.allreduce(totals[0]), self.comm.allreduce(totals[1]),
                         self.comm.allreduce(totals[2], op=MPI.MAX)])
        if glob[1] == 0:
            raise ValueError(f"no facets with tags {self.surface_tags}")
        self.h = float(cell_size_cm) if cell_size_cm else float(glob[0] / glob[1])
        self.h_max = float(glob[2])
        self.K0 = cfg.penalty_kPa_per_cm or cfg.penalty_scale * float(stiffness_kPa) / self.h
        self.d_tol = cfg.d_tol_cm
        self.radius = cfg.search_radius_cm or (cfg.d_tol_cm + 2.0 * self.h)
        self.al_tolerance = cfg.al_tolerance_cm or 0.01 * self.h
        self.pairing_tolerance = cfg.pairing_tolerance_cm or 1e-4 * self.h
        self.virtual_gap = 10.0 * self.radius + self.d_tol

        # Nodal data, frozen within a linearisation.
        self.partner = fem.Function(V, name="contact_partner")
        self.normal = fem.Function(V, name="contact_normal")
        self.Q = compat.function_space(mesh, "Lagrange", self.degree)
        self.multiplier = fem.Function(self.Q, name="contact_multiplier")
        self.gap = fem.Function(self.Q, name="contact_gap")
        self.paired = fem.Function(self.Q, name="contact_paired")
        self.pressure = fem.Function(self.Q, name="contact_pressure")
        q_dofs = compat.as_array2d(self.Q.dofmap.list)
        self.v2q = np.full(self.n_local, -1, dtype=np.int64)
        self.v2q[cell_dofs.ravel()] = q_dofs.ravel()
        self._u = fem.Function(V)  # the displacement of the last update
        self._K0 = fem.Constant(mesh, PETSc.ScalarType(self.K0))
        self._d_tol = fem.Constant(mesh, PETSc.ScalarType(self.d_tol))
        qdeg = cfg.quadrature_degree or 2 * self.degree
        self.ds = ufl.Measure("ds", domain=mesh, subdomain_data=facet_tags,
                              metadata={"quadrature_degree": qdeg})
        self._force_forms = None
        self._tangent_forms: dict = {}
        self._coupling = None  # (rows, cols, weights) of P, global block dofs
        # global index in the solver's matrix of every local unrolled V dof (n_local, gdim)
        self._numbering = self.global_dofs[:, None] * gdim + np.arange(gdim)
        self._coupling_target = (np.zeros((0, gdim), np.int64), np.zeros((0, gdim, gdim),
                                                                          np.int64))
        self._P = None
        self._work_x, self._work_y = fem.Function(V), fem.Function(V)
        self._outer_iterations = 0
        self._checked_spaces: set = set()
        self.al_history: list[float] = []
        self.al_converged = True
        self._times = {"search_s": 0.0, "gather_scatter_s": 0.0, "update_s": 0.0,
                       "search_total_s": 0.0, "gather_scatter_total_s": 0.0,
                       "update_total_s": 0.0, "refresh_total_s": 0.0, "tangent_total_s": 0.0}
        self._counts = {"updates": 0, "skipped": 0, "records_sent": 0, "records_unpruned": 0,
                        "refreshes": 0, "tangents": 0}
        self._mark_all_unpaired(self._nodal_normals(self.X))

    @property
    def update_each_newton_iteration(self) -> bool:
        """For solvers: search before every Newton iteration (``cfg.update == 'newton'``) or
        only between solves."""
        return self.cfg.update == "newton"

    # ----------------------------------------------------------------------------------------
    def _split(self, dofs):
        """Facet closure dofs (nf, n) -> P1 sub-simplices (nf * nsub, nv) of block dofs."""
        gdim = self.gdim
        if self.degree == 1:
            return dofs.copy()
        if gdim == 2:  # closure = (v0, v1, midpoint)
            return np.concatenate([dofs[:, [0, 2]], dofs[:, [2, 1]]], axis=1).reshape(-1, 2)
        # 3-D: which midpoint lies between which two vertices (reference coordinates)
        verts, mids = dofs[:, :3], dofs[:, 3:]
        pairs = ((0, 1), (1, 2), (0, 2))
        pair_mid = np.stack([0.5 * (self.X[verts[:, i]] + self.X[verts[:, j]])
                             for i, j in pairs], axis=1)  # (nf, 3 pairs, 3)
        d = np.linalg.norm(self.X[mids][:, :, None, :] - pair_mid[:, None, :, :], axis=-1)
        which = np.argmin(d, axis=1)  # (nf, 3 pairs) -> midpoint slot
        m01, m12, m02 = (np.take_along_axis(mids, which[:, k:k + 1], axis=1)[:, 0]
                         for k in range(3))
        v0, v1, v2 = verts[:, 0], verts[:, 1], verts[:, 2]
        sub = np.stack([np.stack([v0, m01, m02], 1), np.stack([m01, v1, m12], 1),
                        np.stack([m02, m12, v2], 1), np.stack([m01, m12, m02], 1)], axis=1)
        return sub.reshape(-1, 3)

    def _check_space(self, function) -> None:
        """A displacement must use V_positions' dof numbering (a freshly created or
        differently collapsed space numbers its dofs differently)."""
        space = function.function_space
        if space is self.V or id(space) in self._checked_spaces:
            return
        same = np.array_equal(compat.as_array2d(space.dofmap.list),
                              compat.as_array2d(self.V.dofmap.list)) and \
            space.dofmap.index_map_bs == self.V.dofmap.index_map_bs
        if not self.comm.allreduce(same, op=MPI.LAND):
            raise ValueError("the displacement's dof numbering differs from V_positions': "
                             "build SelfContact on the solver's (collapsed) displacement space")
        self._checked_spaces.add(id(space))

    def _drop_P(self):
        if getattr(self, "_P", None) is not None:
            self._P.destroy()
        self._P = None

    def _positions(self):
        u = self._u.x.array.reshape(-1, self.gdim)[: self.n_local]
        return self.X + u

    def _ghost_sum(self, function):
        vec = compat.petsc_vec(function)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)

    def _forward(self, *functions):
        for f in functions:
            f.x.scatter_forward()

    def _nodal_normals(self, x):
        """Unit outward normals at every local dof of both surfaces (sum of adjacent
        sub-facet area vectors, over all ranks)."""
        acc = fem.Function(self.V)
        arr = acc.x.array.reshape(-1, self.gdim)
        for sub in self.sub_facets:
            if len(sub):
                area = simplex_area_vectors(x[sub])
                for j in range(sub.shape[1]):
                    np.add.at(arr, sub[:, j], area)
        self._ghost_sum(acc)
        arr = acc.x.array.reshape(-1, self.gdim)[: self.n_local]
        norm = np.linalg.norm(arr, axis=1)
        return arr / np.where(norm > 0, norm, 1.0)[:, None]

    def _mark_all_unpaired(self, normals):
        x = self._positions()
        for s in (0, 1):
            pts = self.points[s]
            self._store(s, pts, x[pts], np.zeros(len(pts), bool), None, None, None,
                        -normals[pts])
        self._coupling = (np.zeros(0, np.int64), np.zeros((0, self.gdim), np.int64),
                          np.zeros((0, self.gdim)))
        self._coupling_target = (np.zeros((0, self.gdim), np.int64),
                                 np.zeros((0, self.gdim, self.gdim), np.int64))
        self._drop_P()
        self._forward(self.partner, self.normal, self.gap, self.paired, self.multiplier,
                      self.pressure)

    def _store(self, s, pts, x_pts, ok, y, n, g, virtual_normal):
        """Write the owned points' partner data; unpaired points get a virtual partner."""
        gdim = self.gdim
        part = self.partner.x.array.reshape(-1, gdim)
        norm = self.normal.x.array.reshape(-1, gdim)
        q = self.v2q[pts]
        y_all = x_pts - self.virtual_gap * virtual_normal
        n_all = virtual_normal.copy()
        g_all = np.full(len(pts), self.virtual_gap)
        if y is not None:
            y_all[ok], n_all[ok], g_all[ok] = y[ok], n[ok], g[ok]
        part[pts] = y_all
        norm[pts] = n_all
        self.gap.x.array[q] = g_all
        self.paired.x.array[q] = ok.astype(float)
        lam = self.multiplier.x.array
        lam[q] = np.where(ok, lam[q], 0.0)
        self.pressure.x.array[q] = np.where(
            ok, np.maximum(lam[q] + self.K0 * (self.d_tol - g_all), 0.0), 0.0)

    # ----------------------------------------------------------------------------------------
    def update(self, displacement: fem.Function) -> None:
        """Contact search at ``displacement`` (a Function on V_positions); collective."""
        t_start = time.perf_counter()
        comm, gdim = self.comm, self.gdim
        self._check_space(displacement)
        self._u.x.array[:] = displacement.x.array
        self._u.x.scatter_forward()
        x = self._positions()
        normals = self._nodal_normals(x)
        t_gather = 0.0

        # Bounding boxes of the owned contact points, then of each surface.
        boxes = np.empty((2, 2, gdim))
        for s in (0, 1):
            pts = x[self.points[s]]
            boxes[s, 0] = pts.min(axis=0) if len(pts) else np.inf
            boxes[s, 1] = pts.max(axis=0) if len(pts) else -np.inf
        t0 = time.perf_counter()
        all_boxes = np.empty((comm.size, 2, 2, gdim))
        comm.Allgather(boxes, all_boxes)
        t_gather += time.perf_counter() - t0
        glo = all_boxes[:, :, 0].min(axis=0)
        ghi = all_boxes[:, :, 1].max(axis=0)
        self._counts["updates"] += 1
        if box_distance(glo[0], ghi[0], glo[1], ghi[1]) > self.radius:
            self._counts["skipped"] += 1
            self._mark_all_unpaired(normals)
            self._finish_timing(t_start, t_gather, 0.0)
            return

        # Pack the owned sub-facets of each surface: current x, reference X, nodal normals,
        # global dofs of the nodes; send each rank those near its points of the other surface.
        nv = gdim  # sub-facets are segments (2-D) or triangles (3-D)
        width = nv * (4 * gdim + 1)
        records, send_index = [], []
        for s_fac in (0, 1):
            sub = self.sub_facets[s_fac]
            rec = np.concatenate([x[sub].reshape(len(sub), -1), self.X[sub].reshape(len(sub), -1),
                                  normals[sub].reshape(len(sub), -1),
                                  self.global_dofs[sub].astype(float),
                                  self._numbering[sub].reshape(len(sub), -1).astype(float)],
                                 axis=1) \
                if len(sub) else np.zeros((0, width))
            records.append(rec)
            flo = x[sub].min(axis=1) if len(sub) else np.zeros((0, gdim))
            fhi = x[sub].max(axis=1) if len(sub) else np.zeros((0, gdim))
            per_rank = []
            for q in range(comm.size):
                lo = all_boxes[q, 1 - s_fac, 0] - self.radius  # q's points of the other surface
                hi = all_boxes[q, 1 - s_fac, 1] + self.radius
                near = np.all((fhi >= lo) & (flo <= hi), axis=1)
                per_rank.append(np.nonzero(near)[0])
            send_index.append(per_rank)
        t0 = time.perf_counter()
        received = self._exchange(records, send_index, width)
        t_gather += time.perf_counter() - t0

        # Local search: owned points of surface s against the received facets of 1 - s.
        t_search0 = time.perf_counter()
        rows, cols, wts, rows_t, cols_t = [], [], [], [], []
        for s in (0, 1):
            pts = self.points[s]
            rec = received[1 - s]
            x_pts = x[pts]
            if len(rec) == 0 or len(pts) == 0:
                self._store(s, pts, x_pts, np.zeros(len(pts), bool), None, None, None,
                            -normals[pts])
                continue
            fx = rec[:, : nv * gdim].reshape(-1, nv, gdim)
            fX = rec[:, nv * gdim: 2 * nv * gdim].reshape(-1, nv, gdim)
            fn = rec[:, 2 * nv * gdim: 3 * nv * gdim].reshape(-1, nv, gdim)
            fdofs = np.rint(rec[:, 3 * nv * gdim: 3 * nv * gdim + nv]).astype(np.int64)
            ftarget = np.rint(rec[:, 3 * nv * gdim + nv:]).astype(np.int64).reshape(-1, nv, gdim)
            facet, w, d = nearest_facets(x_pts, fx, self.radius)
            found = facet >= 0
            fi = np.where(found, facet, 0)
            y = np.einsum("ij,ijk->ik", w, fx[fi])
            n = np.einsum("ij,ijk->ik", w, fn[fi])
            n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
            Y = np.einsum("ij,ijk->ik", w, fX[fi])
            g = np.einsum("ij,ij->i", x_pts - y, n)
            ok = found & (-np.einsum("ij,ij->i", normals[pts], n) >= self.cfg.normal_opposition_min)
            if self.cfg.reference_exclusion_cm > 0:
                ok &= np.linalg.norm(self.X[pts] - Y, axis=1) >= self.cfg.reference_exclusion_cm
            self._store(s, pts, x_pts, ok, y, n, g, -normals[pts])
            rows.append(self.global_dofs[pts[ok]])
            cols.append(fdofs[fi[ok]])
            wts.append(w[ok])
            rows_t.append(self._numbering[pts[ok]])
            cols_t.append(ftarget[fi[ok]])
        t_search = time.perf_counter() - t_search0
        self._drop_P()
        self._coupling_target = (
            np.concatenate(rows_t) if rows_t else np.zeros((0, gdim), np.int64),
            np.concatenate(cols_t) if cols_t else np.zeros((0, nv, gdim), np.int64))
        self._coupling = (np.concatenate(rows) if rows else np.zeros(0, np.int64),
                          np.concatenate(cols) if cols else np.zeros((0, nv), np.int64),
                          np.concatenate(wts) if wts else np.zeros((0, nv)))
        t0 = time.perf_counter()
        self._forward(self.partner, self.normal, self.gap, self.paired, self.multiplier,
                      self.pressure)
        t_gather += time.perf_counter() - t0
        self._finish_timing(t_start, t_gather, t_search)

    def _exchange(self, records, send_index, width):
        """Alltoallv of facet records; returns the received records per facet surface."""
        comm = self.comm
        size = comm.size
        blocks, counts = [], np.zeros(size, dtype=np.int64)
        for q in range(size):
            part = [np.concatenate([records[s][send_index[s][q]],
                                    np.full((len(send_index[s][q]), 1), float(s))], axis=1)
                    for s in (0, 1)]
            block = np.concatenate(part, axis=0)
            blocks.append(block)
            counts[q] = len(block)
        self._counts["records_sent"] += int(counts.sum())
        self._counts["records_unpruned"] += size * (len(records[0]) + len(records[1]))
        send = np.ascontiguousarray(np.concatenate(blocks, axis=0)).ravel() if blocks else \
            np.zeros(0)
        if size == 1:
            recv = send.reshape(-1, width + 1)
        else:
            rcounts = np.empty(size, dtype=np.int64)
            comm.Alltoall(counts, rcounts)
            recv = np.empty(int(rcounts.sum()) * (width + 1))
            sc, rc = counts * (width + 1), rcounts * (width + 1)
            sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
            rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
            comm.Alltoallv([send, (sc, sd), MPI.DOUBLE], [recv, (rc, rd), MPI.DOUBLE])
            recv = recv.reshape(-1, width + 1)
        surface = np.rint(recv[:, -1]).astype(int)
        return [recv[surface == s, :-1] for s in (0, 1)]

    def _finish_timing(self, t_start, t_gather, t_search):
        total = time.perf_counter() - t_start
        t = self._times
        t["search_s"], t["gather_scatter_s"], t["update_s"] = t_search, t_gather, total
        t["search_total_s"] += t_search
        t["gather_scatter_total_s"] += t_gather
        t["update_total_s"] += total

    # ----------------------------------------------------------------------------------------
    def traction_magnitude(self, u):
        """< lambda + K0 (d_tol - g(u)) >_+ with g(u) = (X + u - y) . n (UFL)."""
        X = ufl.SpatialCoordinate(self.mesh)
        g = ufl.dot(X + u - self.partner, self.normal)
        return ufl.max_value(self.multiplier + self._K0 * (self._d_tol - g), 0.0)

    def area_ratio(self, u):
        """da / dA_0 = J |F^-T N| (Nanson) with F = I + grad u, or 1 for tractions per
        reference area."""
        if self.cfg.traction_area == "reference":
            return 1.0
        F = ufl.Identity(self.gdim) + ufl.grad(u)
        FinvT_N = ufl.inv(F).T * ufl.FacetNormal(self.mesh)
        return ufl.det(F) * ufl.sqrt(ufl.dot(FinvT_N, FinvT_N))

    def residual(self, u, v):
        """The contact term to ADD to a residual of the form int P : grad v - ...:
        - int_{Gamma_1 u Gamma_2} p n . v da,  p = <lambda + K0 (d_tol - g)>_+, with da the
        current area element (``traction_area = 'current'``: p is a Cauchy pressure and the
        forces on the two sides of a contact patch are equal and opposite) or dA_0."""
        p = self.traction_magnitude(u)
        return -p * self.area_ratio(u) * ufl.dot(self.normal, v) * self.ds(self.surface_tags)

    # ----------------------------------------------------------------------------------------
    @property
    def max_outer_iterations(self) -> int:
        """Most outer iterations (solves after the first) a solver should allow per step."""
        cfg = self.cfg
        return cfg.al_max_iterations if cfg.augmented_lagrangian else cfg.max_pairing_iterations

    def augmented_lagrangian_update(self, displacement: fem.Function) -> bool:
        """The outer loop around converged solves; returns True while another solve is needed.

        1. Search at the converged ``displacement``. If the new pairing changes a gap that
           carries (or would carry) traction by more than ``pairing_tolerance`` against the
           gap the solve converged with, the solve used a stale pairing: solve again.
        2. With ``augmented_lagrangian``, once the pairing is consistent: the Uzawa step
           lambda <- <lambda + K0 (d_tol - g)>_+ at every paired point, unless its size max |new lambda - lambda| / K0 (in cm: the
           penetration, or the separation of a point that still carries pressure) is within
           the AL tolerance; ``al_history`` records that size. Without it the multipliers
           stay zero (pure penalty).
        After ``max_outer_iterations`` it returns False (``al_converged`` says whether the
        loop had converged)."""
        gdim = self.gdim
        pts = np.concatenate(self.points)
        q = self.v2q[pts]
        self._check_space(displacement)
        x = self.X[pts] + displacement.x.array.reshape(-1, gdim)[pts]
        frozen = np.einsum("ij,ij->i", x - self.partner.x.array.reshape(-1, gdim)[pts],
                           self.normal.x.array.reshape(-1, gdim)[pts])
        self.update(displacement)
        g_new = self.gap.x.array[q]
        acting = np.minimum(frozen, g_new) < self.d_tol + self.al_tolerance
        change = float(np.max(np.abs(g_new - frozen)[acting], initial=0.0))
        pairing_changed = self.comm.allreduce(change, op=MPI.MAX) > self.pairing_tolerance
        lam = self.multiplier.x.array
        ok = self.paired.x.array[q] > 0.5
        new_lam = np.where(ok, np.maximum(lam[q] + self.K0 * (self.d_tol - g_new), 0.0), 0.0)
        step = float(np.max(np.abs(new_lam - lam[q]), initial=0.0)) / self.K0
        step = self.comm.allreduce(step, op=MPI.MAX)
        multipliers_changed = False
        if self.cfg.augmented_lagrangian and not pairing_changed:
            # Uzawa only on a solve with a consistent pairing: multipliers taken from gaps
            # of a stale pairing overshoot and the loop oscillates
            self.al_history.append(step)
            if step > self.al_tolerance:
                lam[q] = new_lam
                self.pressure.x.array[q] = new_lam
                self._forward(self.multiplier, self.pressure)
                multipliers_changed = True
        need = pairing_changed or multipliers_changed
        if need and self._outer_iterations >= self.max_outer_iterations:
            self.al_converged = False
            self._outer_iterations = 0
            return False
        if not need:
            self.al_converged = True
            self._outer_iterations = 0
            return False
        self._outer_iterations += 1
        return True

    def reset_multipliers(self) -> None:
        self.multiplier.x.array[:] = 0.0
        self._outer_iterations = 0

    def _owned_values(self):
        q = np.concatenate([self.v2q[p] for p in self.points])
        return self.gap.x.array[q], self.paired.x.array[q] > 0.5, self.pressure.x.array[q]

    # ----------------------------------------------------------------------------------------
    def _contact_forces(self):
        """Total contact force vector on each surface, int t dA_0 (partition of unity)."""
        if self._force_forms is None:
            v = ufl.TestFunction(self.V)
            p = self.traction_magnitude(self._u) * self.area_ratio(self._u)
            self._force_forms = [fem.form(p * ufl.dot(self.normal, v) * self.ds(tag))
                                 for tag in self.surface_tags]
        forces = []
        for form in self._force_forms:
            b = fem.petsc.assemble_vector(form)
            b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            local = b.array_r.reshape(-1, self.gdim).sum(axis=0)
            total = np.empty_like(local)
            self.comm.Allreduce(local, total, op=MPI.SUM)
            forces.append(total)
            b.destroy()
        return forces

    def stats(self) -> dict:
        """Diagnostics of the last update; collective."""
        g, ok, p = self._owned_values()
        comm = self.comm
        forces = self._contact_forces()
        local = np.array([np.min(g[ok], initial=np.inf), np.max(-g[ok], initial=0.0),
                          np.max(self.d_tol - g[ok], initial=0.0), np.max(p, initial=0.0)])
        glob = np.empty_like(local)
        comm.Allreduce(local * np.array([-1, 1, 1, 1]), glob, op=MPI.MAX)
        glob[0] = -glob[0]
        counts = np.array([ok.sum(), (p > 0).sum()], dtype=np.int64)
        gcounts = np.empty_like(counts)
        comm.Allreduce(counts, gcounts, op=MPI.SUM)
        t = np.array([self._times[k] for k in ("search_s", "gather_scatter_s", "update_s")])
        tmax = np.empty_like(t)
        comm.Allreduce(t, tmax, op=MPI.MAX)
        return {
            "smallest_gap_cm": float(glob[0]) if np.isfinite(glob[0]) else None,
            "max_penetration_cm": max(float(glob[1]), 0.0),
            "max_violation_cm": max(float(glob[2]), 0.0),
            "max_pressure_kPa": float(glob[3]),
            "paired_points": int(gcounts[0]),
            "active_points": int(gcounts[1]),
            "contact_force": [f.tolist() for f in forces],
            "contact_force_norm": [float(np.linalg.norm(f)) for f in forces],
            "K0_kPa_per_cm": self.K0, "h_cm": self.h, "search_radius_cm": self.radius,
            "search_wall_s": float(tmax[0]), "gather_scatter_wall_s": float(tmax[1]),
            "update_wall_s": float(tmax[2]),
            "search_wall_total_s": self._times["search_total_s"],
            "update_wall_total_s": self._times["update_total_s"],
            "refresh_wall_total_s": self._times["refresh_total_s"],
            "tangent_wall_total_s": self._times["tangent_total_s"],
            **self._counts,
        }

    def surface_data(self, surface: int) -> dict:
        """Owned contact points of surface 0 or 1: reference and current positions, gap,
        pressure, paired flag (local arrays, not gathered)."""
        pts = self.points[surface]
        q = self.v2q[pts]
        x = self._positions()[pts]
        return {"X": self.X[pts].copy(), "x": x, "gap": self.gap.x.array[q].copy(),
                "pressure": self.pressure.x.array[q].copy(),
                "paired": self.paired.x.array[q] > 0.5,
                "partner": self.partner.x.array.reshape(-1, self.gdim)[pts].copy(),
                "normal": self.normal.x.array.reshape(-1, self.gdim)[pts].copy()}

    # ----------------------------------------------------------------------------------------
    def partner_coupling_matrix(self) -> PETSc.Mat:
        """P = dy/du for the pairing of the last update, over V's unrolled global dofs: rows
        of paired points, columns the nodes of their partner sub-facets, entries the
        barycentric weights (one copy per component). Built once per update."""
        if self._P is not None:
            return self._P
        rows, cols, wts = self._coupling
        gdim = self.gdim
        n_rows = self.n_owned * gdim
        N = self.V.dofmap.index_map.size_global * gdim
        rstart = self.V.dofmap.index_map.local_range[0]
        nv = cols.shape[1] if cols.ndim == 2 and len(cols) else gdim
        counts = np.zeros(n_rows, dtype=np.int64)
        local_rows = ((rows - rstart)[:, None] * gdim + np.arange(gdim)).ravel()
        counts[local_rows] = nv
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        order = np.argsort(local_rows, kind="stable")
        col = (cols[:, None, :] * gdim + np.arange(gdim)[None, :, None]).reshape(-1, nv)
        val = np.repeat(wts[:, None, :], gdim, axis=1).reshape(-1, nv)
        indices = col[order].ravel().astype(PETSc.IntType)
        values = val[order].ravel().astype(PETSc.ScalarType)
        # PETSc wants sorted column indices within a row
        for_sort = np.argsort(indices.reshape(-1, nv), axis=1) if len(indices) else None
        if for_sort is not None:
            indices = np.take_along_axis(indices.reshape(-1, nv), for_sort, 1).ravel()
            values = np.take_along_axis(values.reshape(-1, nv), for_sort, 1).ravel()
        self._P = PETSc.Mat().createAIJ(((n_rows, N), (n_rows, N)),
                                        csr=(indptr, indices, values), comm=self.comm)
        self._P.assemble()
        return self._P

    def refresh_partners(self, displacement: fem.Function) -> None:
        """Move the partner points with the displacement, y = P (X + u), keeping the pairing
        (partner facets, weights, normals) of the last update: what makes the residual
        consistent with :meth:`add_partner_tangent` inside one linearisation. One MatMult;
        collective."""
        t0 = time.perf_counter()
        P = self.partner_coupling_matrix()
        position = self._work_x
        position.x.array[:] = self.X.ravel() + displacement.x.array
        y = self._work_y
        P.mult(compat.petsc_vec(position), compat.petsc_vec(y))
        rows = self._coupling[0] - self.V.dofmap.index_map.local_range[0]
        part = self.partner.x.array.reshape(-1, self.gdim)
        part[rows] = y.x.array.reshape(-1, self.gdim)[rows]
        self.partner.x.scatter_forward()
        self._times["refresh_total_s"] += time.perf_counter() - t0
        self._counts["refreshes"] += 1

    def set_jacobian_numbering(self, global_indices) -> None:
        """Where each local unrolled dof of V_positions (owned and ghost, n_local * gdim) sits
        in the solver's matrix, as global indices: e.g. for a mixed (u, p) space W with
        ``V, u_map = W.sub(0).collapse()``, ``W.dofmap.index_map.local_to_global(u_map)``.
        Takes effect at the next update. Default: V's own numbering."""
        self._numbering = np.asarray(global_indices, dtype=np.int64).reshape(self.n_local,
                                                                             self.gdim)

    def _target_coupling_matrix(self, A: PETSc.Mat) -> PETSc.Mat:
        """P in the numbering of ``A`` (see :meth:`set_jacobian_numbering`)."""
        rows_t, cols_t = self._coupling_target
        wts = self._coupling[2]
        (n_rows, N), (n_cols, M) = A.getSizes()
        rstart = A.getOwnershipRange()[0]
        nv = cols_t.shape[1] if len(cols_t) else self.gdim
        local = (rows_t - rstart).ravel()  # (n * gdim,) component rows
        if len(local) and (local.min() < 0 or local.max() >= n_rows):
            raise ValueError("contact points must be owned rows of the Jacobian")
        counts = np.zeros(n_rows, dtype=np.int64)
        counts[local] = nv
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        col = cols_t.transpose(0, 2, 1).reshape(-1, nv)  # (n * gdim, nv): component k of nodes
        val = np.repeat(wts[:, None, :], self.gdim, axis=1).reshape(-1, nv)
        order = np.argsort(local, kind="stable")
        col, val = col[order], val[order]
        srt = np.argsort(col, axis=1)
        col = np.take_along_axis(col, srt, 1).ravel().astype(PETSc.IntType)
        val = np.take_along_axis(val, srt, 1).ravel().astype(PETSc.ScalarType)
        P = PETSc.Mat().createAIJ(((n_rows, N), (n_cols, M)), csr=(indptr, col, val),
                                  comm=self.comm)
        P.assemble()
        return P

    def _add_into(self, A: PETSc.Mat, C: PETSc.Mat) -> None:
        """A += C, C's entries possibly outside A's pattern; calls A.assemble().

        Only C's nonzero entries are inserted (M_g has the whole surface's pattern but is
        zero where no point is active); new locations are allowed. Each row that overflows
        A's storage costs a reallocation, once: zeroEntries keeps the grown pattern. Not an
        AXPY with DIFFERENT_NONZERO_PATTERN: it replaces the matrix internals, which in
        parallel loses dolfinx's off-process assembly setup and on PETSc 3.22 leaves the
        preconditioner on its old factorisation (silently wrong LU solves)."""
        A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        indptr, indices, values = C.getValuesCSR()
        rstart = C.getOwnershipRange()[0]
        nonzero = values != 0.0
        running = np.concatenate([[0], np.cumsum(nonzero)])
        counts = running[indptr[1:]] - running[indptr[:-1]]  # nonzeros per row
        for i in np.nonzero(counts)[0]:
            sl = slice(indptr[i], indptr[i + 1])
            keep = nonzero[sl]
            A.setValues(rstart + int(i), indices[sl][keep], values[sl][keep],
                        addv=PETSc.InsertMode.ADD_VALUES)
        A.assemble()

    def add_partner_tangent(self, A: PETSc.Mat, u, bc_dofs=None, test=None, trial=None,
                            bc_global=None) -> None:
        """Add -M_g P (see the module docstring) to the assembled Jacobian ``A``; calls
        A.assemble().

        ``u``: the displacement as used in ``residual`` (a Function on V_positions, or
        ``ufl.split(w)[0]`` of a mixed state, then ``test``/``trial`` are the matching
        ``ufl.split`` parts of the mixed test and trial functions and
        :meth:`set_jacobian_numbering` must have been called). Dirichlet rows and columns
        stay untouched: ``bc_dofs`` local unrolled V dofs, or ``bc_global`` global indices
        (owned by this rank) in A's numbering."""
        t0 = time.perf_counter()
        key = id(u)
        if key not in self._tangent_forms:
            # the partner enters only through g: M_g = dF/dg dg/du_own (not the area term)
            v = test if test is not None else ufl.TestFunction(self.V)
            du = trial if trial is not None else ufl.TrialFunction(self.V)
            X = ufl.SpatialCoordinate(self.mesh)
            g = ufl.dot(X + u - self.partner, self.normal)
            arg = self.multiplier + self._K0 * (self._d_tol - g)
            active = ufl.conditional(ufl.gt(arg, 0.0), 1.0, 0.0)
            M_g = active * self._K0 * self.area_ratio(u) * ufl.dot(self.normal, du) * \
                ufl.dot(self.normal, v) * self.ds(self.surface_tags)
            self._tangent_forms[key] = fem.form(M_g)
        M = fem.petsc.assemble_matrix(self._tangent_forms[key])
        M.assemble()
        P = self._target_coupling_matrix(A)
        C = M.matMult(P)
        C.scale(-1.0)
        if bc_dofs is not None and len(bc_dofs):
            bc_dofs = np.asarray(bc_dofs)
            owned = bc_dofs[bc_dofs < self.n_owned * self.gdim]
            bc_global = self._numbering.ravel()[owned]
        if bc_global is not None:
            mask = C.createVecLeft()
            mask.set(1.0)
            mask.setValues(np.asarray(bc_global, dtype=PETSc.IntType),
                           np.zeros(len(bc_global)))
            mask.assemble()
            C.diagonalScale(mask, mask)
            mask.destroy()
        self._add_into(A, C)
        for m in (M, P, C):
            m.destroy()
        self._times["tangent_total_s"] += time.perf_counter() - t0
        self._counts["tangents"] += 1
