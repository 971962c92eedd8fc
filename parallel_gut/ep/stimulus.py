r"""Where the proximal ICC stimulus acts: its nodal weights w in I_stim = amplitude * w.

The stimulus is the indicator chi of the region s < s_extent. The reaction is nodal and
enters the system as M R(U) (:mod:`parallel_gut.ep.model`), so the stimulus needs nodal
values; two choices (``ep.stimulus.discretisation``):

* ``"integrated"`` (default): the lumped L2 projection of chi,
  w_i = int chi phi_i dx / int phi_i dx, with the integral over each tetrahedron cut by the
  level set s_h = s_extent computed exactly (s_h: the P1 interpolant of s; the cut piece is
  split into sub-tetrahedra, on which phi_i is linear). Sum_i w_i int phi_i = |region|
  exactly and the stimulus's first moment is right to O(h^2), so activation times converge at
  second order (measured in docs/ep.md).
* ``"nodal"``: w_i = 1 where s_i < s_extent, else 0, the hard switch at the nodes. M w then
  stimulates the P1 interpolant of that switch, whose integral misses the true region by a
  fraction of a cell (h/2 on a mesh with a node plane at s_extent): an O(h) error in the
  stimulated length that makes activation times first order.
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from parallel_gut import compat

#: the three tetrahedra of a triangular prism (a0 a1 a2 | b0 b1 b2), by position 0..5
_PRISM_TETS = ((0, 1, 2, 3), (1, 2, 3, 4), (2, 3, 4, 5))


def _edge_point(bary_from, bary_to, g_from, g_to, level):
    """Barycentric coordinates of the point where g (linear) reaches ``level`` on an edge."""
    t = (level - g_from) / (g_to - g_from)
    return (1.0 - t) * bary_from + t * bary_to


def _sub_tets_below(g: np.ndarray, level: float) -> list:
    """Sub-tetrahedra (4 x 4 barycentric vertex rows each) that tile {g < level} in one
    tetrahedron whose vertex values of the linear g are ``g`` (4,); vertices with
    g == level count as outside, so no edge point divides by zero."""
    e = np.eye(4)
    inside = [k for k in range(4) if g[k] < level]
    outside = [k for k in range(4) if g[k] >= level]
    if len(inside) == 4:
        return [e]
    if not inside:
        return []
    if len(inside) == 1:
        a = inside[0]
        return [np.array([e[a]] + [_edge_point(e[a], e[x], g[a], g[x], level) for x in outside])]
    if len(inside) == 3:
        # the whole tetrahedron minus the corner at the outside vertex: the corner's
        # volume enters with a negative sign (see _moments)
        d = outside[0]
        corner = np.array([e[d]] + [_edge_point(e[d], e[x], g[d], g[x], level) for x in inside])
        return [e, ("minus", corner)]
    a, b = inside
    c, d = outside
    prism = [e[a], _edge_point(e[a], e[c], g[a], g[c], level),
             _edge_point(e[a], e[d], g[a], g[d], level),
             e[b], _edge_point(e[b], e[c], g[b], g[c], level),
             _edge_point(e[b], e[d], g[b], g[d], level)]
    return [np.array([prism[i] for i in tet]) for tet in _PRISM_TETS]


def _moments(g: np.ndarray, level: float) -> np.ndarray:
    """int_{T, g < level} lambda_k dx / |T| for k = 0..3 (lambda_k: barycentric coordinates,
    i.e. the P1 hat functions restricted to T)."""
    out = np.zeros(4)
    for piece in _sub_tets_below(g, level):
        sign = 1.0
        if isinstance(piece, tuple):
            sign, piece = -1.0, piece[1]
        volume_ratio = abs(np.linalg.det(piece))
        out += sign * volume_ratio * piece.mean(axis=0)
    return out


def region_weights(V_scalar, s_dofs: np.ndarray, s_extent: float, n_owned: int) -> np.ndarray:
    """w_i = int_{s_h < s_extent} phi_i dx / int phi_i dx at the owned nodes of the scalar P1
    space ``V_scalar`` (tetrahedra), ``s_dofs`` the arc length at all its local dofs."""
    mesh = V_scalar.mesh
    tdim = mesh.topology.dim
    cells = compat.as_array2d(V_scalar.dofmap.list)
    n_cells = mesh.topology.index_map(tdim).size_local   # owned cells; ghosts are others'
    if tdim != 3 or cells.shape[1] != 4:
        raise ValueError("ep.stimulus.discretisation = 'integrated' needs a P1 tetrahedral mesh")
    cells = cells[:n_cells]
    x = V_scalar.tabulate_dof_coordinates()
    p = x[cells]                                                   # (n, 4, 3)
    volume = np.abs(np.linalg.det(p[:, 1:] - p[:, :1])) / 6.0
    g = s_dofs[cells]
    moments = np.zeros((n_cells, 4))
    moments[np.all(g < s_extent, axis=1)] = 0.25                   # whole cells inside
    cut = np.flatnonzero(np.any(g < s_extent, axis=1) & np.any(g >= s_extent, axis=1))
    for c in cut:
        moments[c] = _moments(g[c], s_extent)
    region, hat = (_assembled(V_scalar, cells, volume[:, None] * m, n_owned)
                   for m in (moments, np.full((n_cells, 4), 0.25)))
    return np.clip(region / hat, 0.0, 1.0)


def _assembled(V_scalar, cells, element_values, n_owned) -> np.ndarray:
    """Sum of per-cell, per-vertex values into the owned dofs (ghost contributions added
    to their owners)."""
    from dolfinx import fem
    f = fem.Function(V_scalar)
    f.x.array[:] = 0.0
    np.add.at(f.x.array, cells.ravel(), element_values.ravel())
    vec = compat.petsc_vec(f)
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD_VALUES, mode=PETSc.ScatterMode.REVERSE)
    return f.x.array[:n_owned].copy()
