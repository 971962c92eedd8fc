"""A straight slab [0, L] x [0, w]^2 of structured tetrahedra (dolfinx, identical on every
rank count): the EP cable and the quick mechanics tests. Tags: :mod:`parallel_gut.mesh.tags`
(END_PROXIMAL, END_DISTAL, OUTER; no contact surfaces, no lumen)."""
from __future__ import annotations

import numpy as np

from parallel_gut.config import GeometryConfig
from parallel_gut.mesh import centreline as cl
from parallel_gut.mesh.domain import Domain
from parallel_gut.mesh.tags import END_DISTAL, END_PROXIMAL, OUTER


def build_slab(cfg: GeometryConfig, comm) -> Domain:
    """The tagged slab ``cfg.slab`` describes, zones from ``cfg.zones`` along x."""
    import dolfinx.mesh as dmesh
    s = cfg.slab
    mesh = dmesh.create_box(comm, [np.zeros(3), np.array([s.length_cm, s.width_cm, s.width_cm])],
                            [s.cells_along, s.cells_across, s.cells_across],
                            dmesh.CellType.tetrahedron, ghost_mode=dmesh.GhostMode.shared_facet)
    line = cl.straight(s.length_cm, 0.5 * s.width_cm, 0.5 * s.width_cm)
    tdim = mesh.topology.dim
    eps = 1e-10 * s.length_cm
    facet_sets = [
        (END_PROXIMAL, lambda x: np.isclose(x[0], 0.0, atol=eps)),
        (END_DISTAL, lambda x: np.isclose(x[0], s.length_cm, atol=eps)),
        (OUTER, lambda x: (x[0] > eps) & (x[0] < s.length_cm - eps)),
    ]
    mesh.topology.create_connectivity(tdim - 1, tdim)
    idx, val = [], []
    for tag, marker in facet_sets:
        f = dmesh.locate_entities_boundary(mesh, tdim - 1, marker)
        idx.append(f)
        val.append(np.full(len(f), tag, dtype=np.int32))
    idx, val = np.concatenate(idx), np.concatenate(val)
    order = np.argsort(idx)
    facet_tags = dmesh.meshtags(mesh, tdim - 1, idx[order].astype(np.int32), val[order])
    n_cells = mesh.topology.index_map(tdim).size_local + mesh.topology.index_map(tdim).num_ghosts
    cells = np.arange(n_cells, dtype=np.int32)
    midpoints = dmesh.compute_midpoints(mesh, tdim, cells)
    domain = Domain(mesh, None, facet_tags, line, "slab", cfg)
    zones = domain.zone_of_s(midpoints[:, 0])
    domain.cell_tags = dmesh.meshtags(mesh, tdim, cells, zones.astype(np.int32))
    facet_tags.name, domain.cell_tags.name = "facet_tags", "cell_tags"
    return domain
