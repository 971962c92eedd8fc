"""Closest points on simplices and a k-d tree surface search, vectorised over points (numpy
and scipy only, no MPI, no dolfinx).

A contact surface here is an array of P1 simplices (m, nv, gdim): segments (nv = 2) in 2-D,
triangles (nv = 3) in 3-D. :func:`nearest_facets` finds, for each query point, the exact
closest point on such a surface within a radius, with its barycentric weights;
the brute-force functions are references for tests and benchmarks.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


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
