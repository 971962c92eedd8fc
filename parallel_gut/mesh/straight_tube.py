"""A straight tube of the U-tube's cross-section, meshed with gmsh on rank 0: the inflation
benchmark's domain (:mod:`parallel_gut.verification.inflation`).

The annulus (outer radius R_o = ``tube.outer_radius_cm``, inner R_o - ``tube.wall_thickness_cm``)
lies in the plane x = 0, centred on the x axis, and is extruded along +x by
``tube.limb_length_cm`` (one straight limb). It is meshed like the U-tube (same gmsh options,
target size ``tube.mesh_size_cm``, so the same number of elements through the wall), without
the U-tube's finer strip (a straight tube has no contact surfaces).

Both circles are split at the angles 0, 90, 180, 270 degrees, so nodes lie on the lines
y = 0 and z = 0 of both surfaces: the inflation benchmark holds the rigid in-plane motions
there. Tags (:mod:`parallel_gut.mesh.tags`): END_PROXIMAL (x = 0), END_DISTAL (x = L), LUMEN,
OUTER; one cell zone (healthy, or the configured zones along x = s).

:func:`layered_straight_tube` is the same tube as a structured mesh with a chosen number of
element layers through the wall (each (theta, R, x) brick split into six tetrahedra), to
measure what the layers through the wall buy independently of the size along the wall.
"""
from __future__ import annotations

import numpy as np

from parallel_gut import compat
from parallel_gut.config import GeometryConfig
from parallel_gut.mesh import centreline as cl
from parallel_gut.mesh.domain import Domain, GeometryError
from parallel_gut.mesh.gmsh_build import add_surface_groups, build_on_rank0, generate_tets
from parallel_gut.mesh.layered_u_tube import KUHN
from parallel_gut.mesh.tags import END_DISTAL, END_PROXIMAL, FACET_NAMES, LUMEN, OUTER, ZONE_ID

#: the tags a straight tube carries (no contact surfaces)
TAGS = (END_PROXIMAL, END_DISTAL, OUTER, LUMEN)


def build_straight_tube(cfg: GeometryConfig, comm) -> Domain:
    """The tagged straight tube ``cfg.tube`` describes (built on rank 0, distributed)."""
    t = cfg.tube
    mesh, _, facet_tags = build_on_rank0(
        comm, "straight_tube", lambda: _gmsh_model(
            t.outer_radius_cm, t.outer_radius_cm - t.wall_thickness_cm, t.limb_length_cm,
            t.mesh_size_cm), "straight tube")
    return _with_zones(mesh, facet_tags, cfg)


def _with_zones(mesh, facet_tags, cfg: GeometryConfig) -> Domain:
    import dolfinx.mesh as dmesh
    line = cl.straight(cfg.tube.limb_length_cm)
    domain = Domain(mesh, None, facet_tags, line, "straight-tube", cfg)
    # Zones along x = s (cell midpoints), as on the slab.
    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    cells = np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32)
    midpoints = dmesh.compute_midpoints(mesh, tdim, cells)
    domain.cell_tags = dmesh.meshtags(mesh, tdim, cells,
                                      domain.zone_of_s(midpoints[:, 0]).astype(np.int32))
    domain.cell_tags.name, facet_tags.name = "cell_tags", "facet_tags"
    return domain


def _gmsh_model(r_out: float, r_in: float, length: float, size: float) -> None:
    """The tagged gmsh model and its mesh (rank 0 only)."""
    import gmsh
    occ = gmsh.model.occ
    angles = 0.5 * np.pi * np.arange(4)

    def ring(radius):
        centre = occ.addPoint(0.0, 0.0, 0.0)
        pts = [occ.addPoint(0.0, radius * np.cos(a), radius * np.sin(a)) for a in angles]
        arcs = [occ.addCircleArc(pts[i], centre, pts[(i + 1) % 4]) for i in range(4)]
        return occ.addCurveLoop(arcs)

    face = occ.addPlaneSurface([ring(r_out), ring(r_in)])
    out = occ.extrude([(2, face)], length, 0.0, 0.0)
    volume = [tag for dim, tag in out if dim == 3]
    occ.synchronize()
    gmsh.model.addPhysicalGroup(3, volume, ZONE_ID["healthy"])
    groups = {tag: [] for tag in TAGS}
    for dim, surf in gmsh.model.getBoundary([(3, v) for v in volume], combined=True,
                                            oriented=False):
        lo, hi = gmsh.model.getParametrizationBounds(dim, surf)
        x, y, z = gmsh.model.getValue(dim, surf, 0.5 * (np.array(lo) + np.array(hi)))
        com = occ.getCenterOfMass(dim, surf)
        if abs(com[0]) < 1e-9 * length:
            groups[END_PROXIMAL].append(surf)
        elif abs(com[0] - length) < 1e-9 * length:
            groups[END_DISTAL].append(surf)
        elif abs(np.hypot(y, z) - r_in) < abs(np.hypot(y, z) - r_out):
            groups[LUMEN].append(surf)
        else:
            groups[OUTER].append(surf)
    add_surface_groups(groups, FACET_NAMES)
    generate_tets(size)     # the U-tube's meshing options, with a uniform target size


def layered_straight_tube(cfg: GeometryConfig, comm, wall_layers: int) -> Domain:
    """The straight tube ``cfg.tube`` describes as a structured mesh: ``wall_layers`` elements
    through the wall, the circumferential (at mid-wall) and axial spacing about
    ``tube.mesh_size_cm``; the number of cells around is a multiple of 4 (nodes on y = 0
    and z = 0). Same tags as :func:`build_straight_tube`."""
    import dolfinx.mesh as dmesh
    t = cfg.tube
    r_out, r_in, length, h = (t.outer_radius_cm, t.outer_radius_cm - t.wall_thickness_cm,
                              t.limb_length_cm, t.mesh_size_cm)
    if wall_layers < 1:
        raise GeometryError(f"wall_layers must be >= 1, got {wall_layers}")
    n_theta = 4 * max(1, int(np.ceil(0.5 * np.pi * 0.5 * (r_in + r_out) / h)))
    n_x = max(1, int(np.ceil(length / h)))
    if comm.rank == 0:
        theta = 2 * np.pi * np.arange(n_theta) / n_theta
        radius = np.linspace(r_in, r_out, wall_layers + 1)
        xs = np.linspace(0.0, length, n_x + 1)
        T, Rr, Xx = np.meshgrid(theta, radius, xs, indexing="ij")
        x = np.column_stack([Xx.ravel(), (Rr * np.cos(T)).ravel(), (Rr * np.sin(T)).ravel()])
        # clean round-off so that the nodes of the planes y = 0 and z = 0 lie on them exactly
        x[np.abs(x) < 1e-14 * r_out] = 0.0

        def node(i, j, k):
            return ((i % n_theta) * (wall_layers + 1) + j) * (n_x + 1) + k

        i, j, k = np.meshgrid(np.arange(n_theta), np.arange(wall_layers), np.arange(n_x),
                              indexing="ij")
        i, j, k = i.ravel(), j.ravel(), k.ravel()
        corners = np.column_stack([node(i + di, j + dj, k + dk)
                                   for di in (0, 1) for dj in (0, 1) for dk in (0, 1)])
        cells = corners[:, KUHN].reshape(-1, 4)
    else:
        x = np.zeros((0, 3))
        cells = np.zeros((0, 4), dtype=np.int64)
    mesh = compat.create_mesh(comm, cells, x, "tetrahedron")
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    eps = 1e-9 * length
    boundary = dmesh.locate_entities_boundary(mesh, tdim - 1,
                                              lambda p: np.full(p.shape[1], True))
    mid = dmesh.compute_midpoints(mesh, tdim - 1, boundary)
    r = np.hypot(mid[:, 1], mid[:, 2])
    values = np.where(np.abs(r - r_in) < np.abs(r - r_out), LUMEN, OUTER)
    values[mid[:, 0] < eps] = END_PROXIMAL
    values[mid[:, 0] > length - eps] = END_DISTAL
    order = np.argsort(boundary)
    facet_tags = dmesh.meshtags(mesh, tdim - 1, boundary[order].astype(np.int32),
                                values[order].astype(np.int32))
    facet_tags.name = "facet_tags"
    return _with_zones(mesh, facet_tags, cfg)
