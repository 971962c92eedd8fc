"""Structured test meshes of two stacked blocks with non-matching facets (contact tests,
benchmarks).

Facet tags: CONTACT_1 (the upper block's bottom), CONTACT_2 (the lower block's top), TOP,
BOTTOM, SIDES; cell tags UPPER and FOUNDATION (the lower block). The Hertz mesh
(:mod:`parallel_gut.mesh.hertz`) uses the same tags.
"""
from __future__ import annotations

import numpy as np
from dolfinx import mesh as dmesh

from parallel_gut import compat
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2

TOP, BOTTOM, SIDES = 1, 2, 5  # facet tags besides CONTACT_1 (upper) and CONTACT_2 (lower)
UPPER, FOUNDATION = 1, 2      # cell tags


def _structured_block(lo, hi, cells):
    """Vertices and simplices (triangles / Kuhn tetrahedra) of a structured box."""
    dim = len(lo)
    axes = [np.linspace(lo[d], hi[d], cells[d] + 1) for d in range(dim)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    shape = [c + 1 for c in cells]
    idx = np.arange(len(grid)).reshape(shape)
    if dim == 2:
        v00, v10 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        v01, v11 = idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
        simplices = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
        return grid, simplices
    corner = {}
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                corner[(i, j, k)] = idx[i:idx.shape[0] - 1 + i, j:idx.shape[1] - 1 + j,
                                        k:idx.shape[2] - 1 + k].ravel()
    tets = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        path = [(0, 0, 0)]
        for axis in perm:
            step = list(path[-1])
            step[axis] = 1
            path.append(tuple(step))
        tets.append(np.stack([corner[p] for p in path], 1))
    return grid, np.concatenate(tets)



def two_blocks_mesh(comm, gdim=2, lower_cells=(5, 3), upper_cells=(7, 3), width=1.0,
                    height=1.0, gap=0.05, depth=None):
    """Two stacked blocks: lower [0, w] x [0, H] (x [0, depth] in 3-D), upper starting ``gap``
    above it, with different cell counts so the facing facets do not match.

    Facet tags: CONTACT_1 upper block's bottom, CONTACT_2 lower block's top, TOP, BOTTOM,
    SIDES; cell tags UPPER, FOUNDATION (the lower block)."""
    depth = width if depth is None else depth
    if comm.rank == 0:
        lo_l = [0.0, 0.0] if gdim == 2 else [0.0, 0.0, 0.0]
        hi_l = [width, height] if gdim == 2 else [width, depth, height]
        axis = gdim - 1  # the stacking direction: y in 2-D, z in 3-D
        lo_u, hi_u = list(lo_l), list(hi_l)
        lo_u[axis], hi_u[axis] = height + gap, 2 * height + gap
        x1, c1 = _structured_block(lo_l, hi_l, lower_cells)
        x2, c2 = _structured_block(lo_u, hi_u, upper_cells)
        x = np.concatenate([x1, x2])
        cells = np.concatenate([c1, c2 + len(x1)])
    else:
        x = np.zeros((0, gdim))
        cells = np.zeros((0, gdim + 1), dtype=np.int64)
    mesh = compat.create_mesh(comm, cells, x, "triangle" if gdim == 2 else "tetrahedron")
    tdim = mesh.topology.dim
    axis = gdim - 1
    top, eps = 2 * height + gap, 1e-9 * max(width, height)
    markers = [
        (CONTACT_1, lambda p: np.isclose(p[axis], height + gap, atol=eps)),
        (CONTACT_2, lambda p: np.isclose(p[axis], height, atol=eps)),
        (TOP, lambda p: np.isclose(p[axis], top, atol=eps)),
        (BOTTOM, lambda p: np.isclose(p[axis], 0.0, atol=eps)),
    ]
    # cells first: with gap = 0 the two contact planes coincide, and a contact facet is told
    # apart by the block its cell belongs to
    upper = dmesh.locate_entities(mesh, tdim, lambda p: p[axis] >= height + 0.5 * gap - eps)
    all_cells = np.arange(mesh.topology.index_map(tdim).size_local +
                          mesh.topology.index_map(tdim).num_ghosts, dtype=np.int32)
    in_upper = np.isin(all_cells, upper)
    cvalues = np.where(in_upper, UPPER, FOUNDATION).astype(np.int32)
    cell_tags = dmesh.meshtags(mesh, tdim, all_cells, cvalues)
    mesh.topology.create_connectivity(tdim - 1, tdim)
    f2c = mesh.topology.connectivity(tdim - 1, tdim)
    boundary = dmesh.locate_entities_boundary(mesh, tdim - 1, lambda p: np.full(p.shape[1], True))
    on_upper = np.array([in_upper[f2c.links(f)[0]] for f in boundary], dtype=bool)
    values = np.full(len(boundary), SIDES, dtype=np.int32)
    for tag, marker in markers:
        hits = np.isin(boundary, dmesh.locate_entities_boundary(mesh, tdim - 1, marker))
        if tag in (CONTACT_1, CONTACT_2):
            hits &= on_upper if tag == CONTACT_1 else ~on_upper
        values[hits] = tag
    order = np.argsort(boundary)
    facet_tags = dmesh.meshtags(mesh, tdim - 1, boundary[order].astype(np.int32), values[order])
    return mesh, cell_tags, facet_tags
