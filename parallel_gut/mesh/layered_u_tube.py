"""The U-tube as a structured mesh with a chosen number of element layers through the wall.

Why: gmsh's U-tube at the default size has about one element through the 0.3 cm wall, and
the incompressible wall's volume defect and part of its stiffness are set by the layers
through the wall, not by the size along it (docs/mechanics.md, the inflation ladder: P1-P1's
defect is 2.4, 1.3 and 0.65 % for 1, 2 and 4 layers at any size along the wall). Refining
gmsh's isotropic elements until there are four through the wall costs about 60 times the
cells; layers cost only their number.

The mesh: the annulus r_in <= r <= r_out (``tube.outer_radius_cm``, ``wall_thickness_cm``)
swept along the centreline of :func:`~parallel_gut.mesh.u_tube.tube_centreline`, a
structured grid in (theta, r, s) mapped to X = C(s) + r (cos theta e1 + sin theta e2(s)),
with C, e1 = +z and e2 = t x e1 the centreline's point and frame (theta as
:meth:`~parallel_gut.mesh.centreline.Centreline.locate` measures it). Each grid brick is
split into six tetrahedra around its diagonal (Kuhn), which conform across bricks.

- through the wall: ``wall_layers`` equal layers;
- around: the facing strip (half-angle ``contact_half_angle_deg`` about theta = pi/2) at
  ``contact_mesh_size_cm`` on the outer circle, an even number of cells so that a line of
  nodes lies at theta = pi/2 (where the rest gap is smallest, as gmsh's ``facing_edge``),
  the rest of the circle at ``mesh_size_cm`` on the mid-wall circle;
- along: ``contact_mesh_size_cm`` on the straight limbs (which carry the strips),
  ``mesh_size_cm`` on the loop; node planes at every segment and zone boundary
  (:func:`~parallel_gut.mesh.u_tube.section_breaks`), so each cell lies in one zone.

Tags as gmsh's U-tube (:mod:`parallel_gut.mesh.tags`). The mesh depends on the
configuration alone, not on the gmsh version: the same mesh on every stack. It is built on
the fly (about a second), not cached.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from parallel_gut import compat
from parallel_gut.config import GeometryConfig
from parallel_gut.mesh import centreline as cl
from parallel_gut.mesh.domain import zone_of_s
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2, END_DISTAL, END_PROXIMAL, LUMEN, OUTER

# Kuhn's split of the unit brick (corner 4 di + 2 dj + dk) into six tetrahedra around its
# diagonal 0-7: every face is split the same way from both sides, so neighbouring bricks
# conform.
KUHN = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7],
                 [0, 4, 6, 7]])


@dataclass(frozen=True)
class Grid:
    """The structured grid's node coordinates in (theta [rad], r [cm], s [cm]); theta is
    periodic (its last cell closes the circle)."""
    theta: np.ndarray
    r: np.ndarray
    s: np.ndarray

    @property
    def cells(self) -> int:
        """The number of tetrahedra."""
        return 6 * len(self.theta) * (len(self.r) - 1) * (len(self.s) - 1)


def _pieces(a: float, b: float, size: float) -> np.ndarray:
    """Nodes from a to b (both included) at most ``size`` apart, equally spaced."""
    n = max(1, math.ceil((b - a) / size - 1e-9))
    return np.linspace(a, b, n + 1)


def grid(cfg: GeometryConfig, line: cl.Centreline, breaks: np.ndarray) -> Grid:
    """The grid of the tube ``cfg.tube`` along ``line``, with node planes at ``breaks``."""
    t = cfg.tube
    r_out, r_in = t.outer_radius_cm, t.outer_radius_cm - t.wall_thickness_cm
    half = math.radians(min(t.contact_half_angle_deg, 85.0))
    strip = 2 * max(1, math.ceil(half * r_out / t.contact_mesh_size_cm - 1e-9))
    rest = max(3, math.ceil((2 * math.pi - 2 * half) * 0.5 * (r_in + r_out) / t.mesh_size_cm
                            - 1e-9))
    theta = np.concatenate([
        np.linspace(0.5 * math.pi - half, 0.5 * math.pi + half, strip + 1)[:-1],
        np.linspace(0.5 * math.pi + half, 2.5 * math.pi - half, rest + 1)[:-1]])
    limbs = ((line.offsets[0], line.offsets[1]), (line.offsets[-2], line.offsets[-1]))
    s = [breaks[:1]]
    for a, b in zip(breaks[:-1], breaks[1:]):
        on_limb = any(lo - 1e-9 <= 0.5 * (a + b) <= hi + 1e-9 for lo, hi in limbs)
        s.append(_pieces(a, b, t.contact_mesh_size_cm if on_limb else t.mesh_size_cm)[1:])
    return Grid(theta, np.linspace(r_in, r_out, t.wall_layers + 1), np.concatenate(s))


def _nodes_and_cells(line: cl.Centreline, g: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Node coordinates (theta-major, then r, then s) and Kuhn tetrahedra of the grid."""
    n_t, n_r, n_s = len(g.theta), len(g.r), len(g.s)
    foot = line.point(g.s)
    tangent = line.locate(foot)["tangent"]
    e2 = np.cross(tangent, cl.E1)
    T, R = np.meshgrid(g.theta, g.r, indexing="ij")                       # (n_t, n_r)
    offset = (R * np.cos(T))[:, :, None, None] * cl.E1 + \
        (R * np.sin(T))[:, :, None, None] * e2[None, None, :, :]         # (n_t, n_r, n_s, 3)
    x = (foot[None, None] + offset).reshape(-1, 3)

    def node(i, j, k):
        return ((i % n_t) * n_r + j) * n_s + k

    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(n_t), np.arange(n_r - 1),
                                               np.arange(n_s - 1), indexing="ij"))
    corners = np.column_stack([node(i + di, j + dj, k + dk)
                               for di in (0, 1) for dj in (0, 1) for dk in (0, 1)])
    return x, corners[:, KUHN].reshape(-1, 4)


def layered_u_tube(cfg: GeometryConfig, line: cl.Centreline, breaks: np.ndarray, comm):
    """(mesh, cell_tags, facet_tags) of the structured tube (built on rank 0, distributed)."""
    import dolfinx.mesh as dmesh
    t = cfg.tube
    g = grid(cfg, line, breaks)
    if comm.rank == 0:
        x, cells = _nodes_and_cells(line, g)
    else:
        x, cells = np.zeros((0, 3)), np.zeros((0, 4), dtype=np.int64)
    mesh = compat.create_mesh(comm, cells, x, "tetrahedron")
    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    all_cells = np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32)
    s_mid = line.locate(dmesh.compute_midpoints(mesh, tdim, all_cells))["s"]
    zones = zone_of_s(cfg.zones, line, s_mid)
    cell_tags = dmesh.meshtags(mesh, tdim, all_cells, zones.astype(np.int32))

    mesh.topology.create_connectivity(tdim - 1, tdim)
    boundary = dmesh.locate_entities_boundary(mesh, tdim - 1,
                                              lambda p: np.full(p.shape[1], True))
    where = line.locate(dmesh.compute_midpoints(mesh, tdim - 1, boundary))
    s, r, theta = where["s"], where["r"], where["theta"]
    r_out, r_in = t.outer_radius_cm, t.outer_radius_cm - t.wall_thickness_cm
    half = math.radians(min(t.contact_half_angle_deg, 85.0))
    facing = np.abs(np.angle(np.exp(1j * (theta - 0.5 * math.pi)))) < half
    values = np.full(len(boundary), OUTER, dtype=np.int32)
    values[facing & (s <= line.offsets[1])] = CONTACT_1
    values[facing & (s >= line.offsets[-2])] = CONTACT_2
    values[np.abs(r - r_in) < np.abs(r - r_out)] = LUMEN
    eps = 1e-9 * line.length
    values[s < eps] = END_PROXIMAL
    values[s > line.length - eps] = END_DISTAL
    order = np.argsort(boundary)
    facet_tags = dmesh.meshtags(mesh, tdim - 1, boundary[order].astype(np.int32),
                                values[order])
    cell_tags.name, facet_tags.name = "cell_tags", "facet_tags"
    return mesh, cell_tags, facet_tags
