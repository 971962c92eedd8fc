"""Uniform refinement in parallel of a tagged tetrahedral mesh (``geometry.refinements``).

Each tetrahedron is split into 8 (the four corner tetrahedra and the inner octahedron cut
along its shortest diagonal); each tagged triangle into 4. Every rank refines the cells it
owns; no rank ever holds the whole refined mesh, so the largest meshes of a weak-scaling
family are made without rank 0 meshing them with gmsh (it meshes, and caches, the coarse one).

Numbering: the refined mesh's input node indices are the ranks of the keys (a, a) of the
coarse nodes and (a, b), a < b, of the coarse edges' midpoints in one global sort, where
a, b are the coarse input indices. They are independent of the partition, so checkpoints
(keyed by input indices, io/checkpoint/) restart on any rank count, as on a coarse mesh.
The sort is a bucket sort (bucket = range of a) with two Alltoallv; the refined mesh is then
partitioned anew by dolfinx (``compat.create_mesh``), and the tags are carried over as
entities given by their input indices (``compat.meshtags_from_input``): a child cell takes
its parent's zone, a child triangle its parent's facet tag.

Geometry: new nodes are edge midpoints, so the refined mesh has the coarse mesh's straight
facets. Volumes and tagged areas are those of the coarse mesh exactly (up to round-off);
a curved wall stays the coarse polygon and does not converge to the true circle. For a
weak-scaling family (constant dofs per rank) that is what is wanted: the same body at every
size. It is not a convergence study of the geometry.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from parallel_gut import compat

# Edges of a tetrahedron (local vertex pairs) and of a triangle.
TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
TRI_EDGES = np.array([[0, 1], [0, 2], [1, 2]])
# Children of a tetrahedron with nodes [v0..v3, m01, m02, m03, m12, m13, m23] (indices 0-9).
CORNERS = np.array([[0, 4, 5, 6], [1, 4, 7, 8], [2, 5, 7, 9], [3, 6, 8, 9]])
# Inner octahedron, for each of its three diagonals (m01-m23, m02-m13, m03-m12): 4 tetrahedra
# around it, the other four midpoints taken in cyclic order.
OCTAHEDRON = {
    0: np.array([[4, 9, 5, 6], [4, 9, 6, 8], [4, 9, 8, 7], [4, 9, 7, 5]]),
    1: np.array([[5, 8, 4, 6], [5, 8, 6, 9], [5, 8, 9, 7], [5, 8, 7, 4]]),
    2: np.array([[6, 7, 4, 5], [6, 7, 5, 9], [6, 7, 9, 8], [6, 7, 8, 4]]),
}
# Children of a triangle with nodes [v0, v1, v2, m01, m02, m12].
TRI_CHILDREN = np.array([[0, 3, 4], [1, 3, 5], [2, 4, 5], [3, 4, 5]])


def uniform(mesh, cell_tags, facet_tags, times: int):
    """(mesh, cell_tags, facet_tags) refined ``times`` times (collective)."""
    for _ in range(times):
        mesh, cell_tags, facet_tags = refine_once(mesh, cell_tags, facet_tags)
    return mesh, cell_tags, facet_tags


def refine_once(mesh, cell_tags, facet_tags):
    comm, tdim = mesh.comm, mesh.topology.dim
    if tdim != 3 or compat.as_array2d(mesh.geometry.dofmap).shape[1] != 4:
        raise ValueError("uniform refinement needs a mesh of linear tetrahedra")
    inputs = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    x = mesh.geometry.x
    n_inputs = comm.allreduce(int(inputs.max(initial=-1)) + 1, op=MPI.MAX)
    cell_nodes = compat.as_array2d(mesh.geometry.dofmap)
    n_owned = mesh.topology.index_map(tdim).size_local

    # Owned cells, their vertices sorted by input index (a partition-independent order).
    cells = cell_nodes[:n_owned]
    cells = np.take_along_axis(cells, np.argsort(inputs[cells], axis=1), axis=1)
    facets, facet_values = _owned_tagged_facets(mesh, facet_tags, cell_nodes, inputs)
    cell_values, cell_tagged = _owned_cell_values(cell_tags, n_owned)

    # Keys of the refined nodes this rank needs: (a, a) for a coarse node, (a, b) for a midpoint.
    edge_nodes = np.concatenate([cells[:, TET_EDGES].reshape(-1, 2),
                                 facets[:, TRI_EDGES].reshape(-1, 2)])
    pair_a = np.concatenate([inputs[cells].ravel(), inputs[edge_nodes[:, 0]]])
    pair_b = np.concatenate([inputs[cells].ravel(), inputs[edge_nodes[:, 1]]])
    coords = np.concatenate([x[cells].reshape(-1, 3),
                             0.5 * (x[edge_nodes[:, 0]] + x[edge_nodes[:, 1]])])
    lo, hi = np.minimum(pair_a, pair_b), np.maximum(pair_a, pair_b)
    keys, first = np.unique(lo * n_inputs + hi, return_index=True)
    new_index, x_block = _number(comm, keys, coords[first], n_inputs)

    def refined(nodes_a, nodes_b=None):
        a = inputs[nodes_a]
        b = a if nodes_b is None else inputs[nodes_b]
        k = np.minimum(a, b) * n_inputs + np.maximum(a, b)
        return new_index[np.searchsorted(keys, k)]

    # Children of the owned cells, with their parents' zones.
    tet = np.concatenate([refined(cells)] + [refined(cells[:, i], cells[:, j])[:, None]
                                             for i, j in TET_EDGES], axis=1)
    mid = x[cells[:, TET_EDGES[:, 0]]] + x[cells[:, TET_EDGES[:, 1]]]      # 2 x midpoints
    diagonal = np.argmin(np.stack([np.sum((mid[:, 5 - d] - mid[:, d]) ** 2, axis=1)
                                   for d in range(3)]), axis=0)
    children = [tet[:, CORNERS].reshape(-1, 4)]
    values, tagged = [np.repeat(cell_values, 4)], [np.repeat(cell_tagged, 4)]
    for d, pattern in OCTAHEDRON.items():
        chosen = diagonal == d
        children.append(tet[chosen][:, pattern].reshape(-1, 4))
        values.append(np.repeat(cell_values[chosen], 4))
        tagged.append(np.repeat(cell_tagged[chosen], 4))
    children, values = np.concatenate(children), np.concatenate(values).astype(np.int32)
    tagged = np.concatenate(tagged)

    new_mesh = compat.create_mesh(comm, children, x_block, "tetrahedron")
    new_cell_tags = compat.meshtags_from_input(new_mesh, tdim, children[tagged], values[tagged])

    tri = np.concatenate([refined(facets)] + [refined(facets[:, i], facets[:, j])[:, None]
                                              for i, j in TRI_EDGES], axis=1)
    new_facet_tags = compat.meshtags_from_input(
        new_mesh, tdim - 1, tri[:, TRI_CHILDREN].reshape(-1, 3),
        np.repeat(facet_values, 4).astype(np.int32))
    new_cell_tags.name, new_facet_tags.name = "cell_tags", "facet_tags"
    return new_mesh, new_cell_tags, new_facet_tags


def _owned_cell_values(cell_tags, n_owned: int):
    """(tag of each owned cell, whether it has one)."""
    values = np.zeros(n_owned, dtype=np.int32)
    tagged = np.zeros(n_owned, dtype=bool)
    keep = cell_tags.indices < n_owned
    values[cell_tags.indices[keep]] = cell_tags.values[keep]
    tagged[cell_tags.indices[keep]] = True
    return values, tagged


def _owned_tagged_facets(mesh, facet_tags, cell_nodes, inputs):
    """(geometry nodes (n, 3), values) of the tagged facets this rank owns: every tagged facet
    once over all ranks."""
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, 0)
    # topology vertex -> geometry node, from the cells (P1: the same local order)
    c2v = compat.as_array2d(mesh.topology.connectivity(tdim, 0))
    node_of_vertex = np.empty(c2v.max(initial=-1) + 1, dtype=np.int64)
    node_of_vertex[c2v.ravel()] = cell_nodes[:, :c2v.shape[1]].ravel()
    f2v = compat.as_array2d(mesh.topology.connectivity(tdim - 1, 0))
    owned = facet_tags.indices < mesh.topology.index_map(tdim - 1).size_local
    facets = node_of_vertex[f2v[facet_tags.indices[owned]]]
    facets = np.take_along_axis(facets, np.argsort(inputs[facets], axis=1), axis=1)
    return facets, facet_tags.values[owned]


def _number(comm, keys: np.ndarray, coords: np.ndarray, n_inputs: int):
    """Global indices of ``keys`` (sorted, unique on this rank) = their ranks in the sorted
    union over all ranks; and this rank's block of the refined node coordinates, in that
    order (what ``create_mesh`` expects: rank r holds rows offset_r ... offset_r + n_r - 1)."""
    size = comm.size
    owner = np.minimum((keys // n_inputs) * size // max(n_inputs, 1), size - 1)
    # keys are sorted, so owners are sorted: contiguous send blocks
    counts = np.bincount(owner, minlength=size).astype(np.int64)
    recv_keys = _alltoallv(comm, keys, counts)
    recv_coords = _alltoallv(comm, np.ascontiguousarray(coords).ravel(), 3 * counts)
    recv_counts = np.array(comm.alltoall(counts.tolist()), dtype=np.int64)
    unique, first, inverse = np.unique(recv_keys, return_index=True, return_inverse=True)
    offset = comm.exscan(len(unique)) or 0
    x_block = recv_coords.reshape(-1, 3)[first]
    reply = (offset + inverse).astype(np.int64)
    new_index = _alltoallv(comm, reply, recv_counts)
    return new_index, x_block


def _alltoallv(comm, data: np.ndarray, send_counts: np.ndarray) -> np.ndarray:
    """Send block i of ``data`` (sizes ``send_counts``, in rank order) to rank i."""
    send_counts = np.asarray(send_counts, dtype=np.int64)
    recv_counts = np.array(comm.alltoall(send_counts.tolist()), dtype=np.int64)
    send_displs = np.concatenate([[0], np.cumsum(send_counts)[:-1]])
    recv_displs = np.concatenate([[0], np.cumsum(recv_counts)[:-1]])
    data = np.ascontiguousarray(data)
    out = np.empty(int(recv_counts.sum()), dtype=data.dtype)
    mpi_type = {np.dtype(np.int64): MPI.INT64_T, np.dtype(np.float64): MPI.DOUBLE}[data.dtype]
    comm.Alltoallv([data, (send_counts, send_displs), mpi_type],
                   [out, (recv_counts, recv_displs), mpi_type])
    return out


def weak_scaling_sizes(cfg, ranks: int):
    """(mesh_size_cm, contact_mesh_size_cm, refinements) of the weak-scaling mesh of the U-tube
    of Config ``cfg`` for ``ranks`` ranks: about ``ranks`` times its cells. Refinement
    multiplies the cells by 8, so it takes the whole powers of 8 (r = floor(log8 ranks), made
    in parallel) and gmsh the rest, a factor f = ranks / 8^r in [1, 8) on the cells: both
    sizes are scaled by the factor s for which the calibrated cell estimate
    (mesh.estimate.estimate_cells) grows by f (cells do not go as h^-3: the default wall is one or
    two cells thick). Rank 0 never meshes more than 8x the base mesh, however many ranks."""
    import dataclasses

    from parallel_gut.mesh.estimate import estimate_cells
    if ranks < 1:
        raise ValueError("ranks must be >= 1")
    r = 0
    while 8 ** (r + 1) <= ranks:
        r += 1
    tube = cfg.geometry.tube
    if ranks == 8 ** r:
        return tube.mesh_size_cm, tube.contact_mesh_size_cm, r

    def scaled(s):
        geometry = dataclasses.replace(cfg.geometry, refinements=0, tube=dataclasses.replace(
            tube, mesh_size_cm=tube.mesh_size_cm * s,
            contact_mesh_size_cm=tube.contact_mesh_size_cm * s))
        return dataclasses.replace(cfg, geometry=geometry)

    target = ranks / 8 ** r * estimate_cells(scaled(1.0))
    lo, hi = 0.25, 1.0                  # estimate_cells falls as s grows
    for _ in range(30):            # s to ~1e-9
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if estimate_cells(scaled(mid)) > target else (lo, mid)
    s = 0.5 * (lo + hi)
    return tube.mesh_size_cm * s, tube.contact_mesh_size_cm * s, r

