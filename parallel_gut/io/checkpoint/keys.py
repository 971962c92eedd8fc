"""Partition-independent keys: a name for every degree of freedom that no partition changes.

dolfinx keeps, for each geometry node, its index in the input mesh
(``mesh.geometry.input_global_indices``; the mesh is read from the XDMF mesh cache, whose node
order does not depend on the rank count that reads it). A Lagrange dof of degree 1 or 2 sits
on a vertex or on an edge of the mesh, so its key is built from the input indices of the
vertices of that entity -- ``(g, g)`` for a vertex, the sorted pair ``(g0, g1)`` for an edge
(a P2 edge dof) -- plus a small code: 16 x (sub-space of a mixed space) + (component + 1) for
a value per dof of a blocked space, 16 x sub-space for a value per node (block). The three
are packed into one int64: ``g0 << 35 | g1 << 7 | code`` (input indices below 2**28).
:func:`entry_keys` computes them from the cell dofmap, the element's dof layout and basix's
reference topology; nothing in it depends on the dolfinx version (``compat.as_array2d``
reads both dofmap types). The writer stores them next to the values; a restart looks its
own dofs' keys up among them.
"""
from __future__ import annotations

import weakref

import numpy as np

from parallel_gut.io.checkpoint.layout import CheckpointError

_SUB = 16
_KEY_CACHE: dict = {}     # (id(space), per) -> (weak reference to the space, keys)
_KEY_CACHE_SIZE = 32


def _pack(g0, g1, code):
    if len(g1) and (np.max(g1) >= 2 ** 28 or np.min(g0) < 0):
        raise CheckpointError("checkpoint keys: mesh input indices beyond 2**28 (or unset)")
    return (np.asarray(g0, np.int64) << 35) | (np.asarray(g1, np.int64) << 7) | code


def _node_entities(space) -> tuple[np.ndarray, np.ndarray]:
    """For each local dof block (owned and ghost) of a scalar or blocked Lagrange ``space``
    of degree <= 2: the input indices (g0 <= g1) of the vertex or edge it sits on."""
    import basix
    from parallel_gut import compat
    mesh = space.mesh
    topology = basix.topology(getattr(basix.CellType, mesh.topology.cell_name()))
    n_vertices = len(topology[0])
    inputs = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    cell_inputs = inputs[compat.as_array2d(mesh.geometry.dofmap)[:, :n_vertices]]
    cell_dofs = compat.as_array2d(space.dofmap.list)
    layout = space.dofmap.dof_layout
    imap = space.dofmap.index_map
    n_blocks = imap.size_local + imap.num_ghosts
    g0 = np.full(n_blocks, -1, dtype=np.int64)
    g1 = np.full(n_blocks, -1, dtype=np.int64)
    for dim, entities in enumerate(topology):
        for index, vertices in enumerate(entities):
            local = list(layout.entity_dofs(dim, index))
            if not local:
                continue
            if dim > 1 or len(local) > 1:
                raise CheckpointError("checkpoint keys: only Lagrange spaces of degree 1 and 2 "
                                      "are supported")
            g = cell_inputs[:, vertices]
            blocks = cell_dofs[:, local[0]]
            g0[blocks], g1[blocks] = g.min(axis=1), g.max(axis=1)
    if np.any(g0 < 0):
        raise CheckpointError("checkpoint keys: a dof of the space is on no vertex or edge")
    return g0, g1


def entry_keys(space, per: str = "dof") -> np.ndarray:
    """The partition-independent key (int64) of every local entry of ``space``, owned first:
    per unrolled dof (``per="dof"``) or per dof block (``per="node"``). Collective for mixed
    spaces (their sub-spaces are collapsed)."""
    cached = _KEY_CACHE.get((id(space), per))
    if cached is not None and cached[0]() is space:
        return cached[1]
    bs = space.dofmap.index_map_bs
    if bs == 1 and space.num_sub_spaces > 0:     # a mixed space: keys of its parts
        if per != "dof":
            raise CheckpointError("checkpoint keys: a mixed space has values per dof only")
        imap = space.dofmap.index_map
        keys = np.full(imap.size_local + imap.num_ghosts, -1, dtype=np.int64)
        for i in range(space.num_sub_spaces):
            sub, dofs = space.sub(i).collapse()
            keys[np.asarray(dofs)] = entry_keys(sub, "dof") + _SUB * i
    else:
        g0, g1 = _node_entities(space)
        if per == "node":
            keys = _pack(g0, g1, 0)
        else:
            keys = (_pack(g0, g1, 0)[:, None] + np.arange(1, bs + 1)[None, :]).ravel()
    for dead in [k for k, (ref, _) in _KEY_CACHE.items() if ref() is None]:
        del _KEY_CACHE[dead]
    if len(_KEY_CACHE) >= _KEY_CACHE_SIZE:
        _KEY_CACHE.pop(next(iter(_KEY_CACHE)))
    try:
        _KEY_CACHE[(id(space), per)] = (weakref.ref(space), keys)
    except TypeError:             # not weakly referenceable: no caching
        pass
    return keys
