"""The U-shaped tube of the paper's Sec. 4.1, meshed with gmsh on rank 0.

The tube is an annulus (outer radius R_o, wall thickness) swept along the centreline of
:mod:`parallel_gut.mesh.centreline`: limb A up, two quarter bends, limb B down. The sweep is
cut at every zone boundary, so each tissue zone is a union of whole gmsh volumes and its cells
carry the zone tag exactly. The outer circle of the cross-section is split into arcs so that
the strip of wall facing the other limb (half-angle ``contact_half_angle_deg`` about
theta = pi/2) is a surface of its own on the straight limbs: those strips are the contact
surfaces. With ``facing_edge`` the strip is split at theta = pi/2 too, so that a line of
vertices lies where the limbs' rest gap is smallest. Tags: :mod:`parallel_gut.mesh.tags`.

The element size is finer on and near those strips: :func:`contact_size_field` is the one
statement of it, read both by the gmsh background field here and by the cell estimate made
before meshing (:mod:`parallel_gut.mesh.estimate`), so that the two cannot drift apart.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from parallel_gut.config import GeometryConfig
from parallel_gut.mesh import centreline as cl
from parallel_gut.mesh.domain import zone_intervals
from parallel_gut.mesh.gmsh_build import add_surface_groups, build_on_rank0, generate_tets
from parallel_gut.mesh.tags import (CONTACT_1, CONTACT_2, END_DISTAL, END_PROXIMAL, FACET_NAMES,
                                    LUMEN, OUTER, ZONE_ID)


@dataclass(frozen=True)
class ContactSizeField:
    """The element size [cm] of the tube's mesh against the distance d [cm] to the nearest
    contact strip: ``size_min_cm`` within ``dist_min_cm``, growing linearly to
    ``size_max_cm`` at ``dist_max_cm`` and beyond (gmsh's Threshold field of a Distance
    field), and never above ``size_max_cm`` (gmsh's Mesh.MeshSizeMax, so a contact size
    coarser than the mesh size means the mesh size everywhere)."""
    size_min_cm: float
    size_max_cm: float
    dist_min_cm: float
    dist_max_cm: float

    def size_at(self, d_cm):
        """The target element size [cm] at distances ``d_cm`` from the strips (arrays)."""
        hc, h = min(self.size_min_cm, self.size_max_cm), self.size_max_cm
        ramp = np.clip((d_cm - self.dist_min_cm) / (self.dist_max_cm - self.dist_min_cm),
                       0.0, 1.0)
        return hc + (h - hc) * ramp


def contact_size_field(tube) -> ContactSizeField:
    """The size field of the tube ``tube`` (a TubeGeometry): the contact size within half a
    wall thickness of the strips, the mesh size from two outer radii on."""
    return ContactSizeField(size_min_cm=tube.contact_mesh_size_cm, size_max_cm=tube.mesh_size_cm,
                            dist_min_cm=0.5 * tube.wall_thickness_cm,
                            dist_max_cm=2.0 * tube.outer_radius_cm)


def strip_half_angle_rad(tube) -> float:
    """Half-angle of the facing-wall strip about theta = pi/2 [rad] (at most 85 deg, so that
    the strip and the rest of the outer circle are both arcs)."""
    return math.radians(min(tube.contact_half_angle_deg, 85.0))


def tube_centreline(cfg: GeometryConfig) -> cl.Centreline:
    """The centreline of the tube ``cfg.tube`` describes (U, or Omega with a neck angle)."""
    t = cfg.tube
    if t.neck_angle_deg > 0:
        return cl.omega_tube(t.limb_length_cm, t.limb_spacing_cm, t.bend_radius_cm,
                             np.deg2rad(t.neck_angle_deg))
    return cl.u_tube(t.limb_length_cm, t.limb_spacing_cm, t.bend_radius_cm)


def gmsh_u_tube(cfg: GeometryConfig, line: cl.Centreline, comm):
    """(mesh, cell_tags, facet_tags) of the tube, built on rank 0 and distributed on ``comm``."""
    t = cfg.tube
    r_out, r_in = t.outer_radius_cm, t.outer_radius_cm - t.wall_thickness_cm
    mesh, cell_tags, facet_tags = build_on_rank0(
        comm, "u_tube", lambda: _gmsh_model(cfg, line, r_out, r_in), "U-tube")
    cell_tags.name, facet_tags.name = "cell_tags", "facet_tags"
    return mesh, cell_tags, facet_tags


def section_breaks(cfg: GeometryConfig, line: cl.Centreline) -> np.ndarray:
    """The arc lengths where the mesh must have a cross-section: the centreline's segment
    ends and every zone's ends (so that each cell lies in one zone)."""
    breaks = [*line.segment_breaks()]
    for _, s0, s1 in zone_intervals(cfg.zones, line):
        breaks += [s0, s1]
    breaks = np.unique(np.clip(breaks, 0.0, line.length))
    keep = np.concatenate([[True], np.diff(breaks) > 1e-6])
    return breaks[keep]


def _gmsh_model(cfg: GeometryConfig, line: cl.Centreline, r_out: float, r_in: float) -> None:
    """The tagged gmsh model and its mesh (rank 0 only)."""
    half_angle = strip_half_angle_rad(cfg.tube)
    volumes, mids = _sweep(cfg, line, r_out, r_in, half_angle)
    _tag_zones(cfg, line, volumes, mids)
    groups = _tag_boundary(line, volumes, r_out, r_in, half_angle)
    _generate(cfg, groups)


def _sweep(cfg, line, r_out, r_in, half_angle):
    """The cross-section swept piecewise along the centreline: (volumes, their mid s)."""
    import gmsh
    occ = gmsh.model.occ
    # Cross-section at s = 0 in the plane (e1, e2) = (z, x), centred on the first point.
    p0 = line.point(0.0)[0]
    e1, e2 = cl.E1, np.array([1.0, 0.0, 0.0])

    def ring(radius, angles):
        centre = occ.addPoint(*p0)
        pts = [occ.addPoint(*(p0 + radius * (np.cos(a) * e1 + np.sin(a) * e2))) for a in angles]
        arcs = [occ.addCircleArc(pts[i], centre, pts[(i + 1) % len(pts)]) for i in range(len(pts))]
        return occ.addCurveLoop(arcs)

    # The facing strip's edges, and optionally its middle (the line of smallest rest gap).
    facing = [0.5 * np.pi] if cfg.tube.facing_edge else []
    outer = ring(r_out, [0.5 * np.pi - half_angle, *facing, 0.5 * np.pi + half_angle,
                         1.5 * np.pi])
    inner = ring(r_in, [0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    face = occ.addPlaneSurface([outer, inner])

    breaks = section_breaks(cfg, line)
    volumes, mids = [], []
    for s0, s1 in zip(breaks[:-1], breaks[1:]):
        seg_index = int(np.searchsorted(line.offsets, 0.5 * (s0 + s1), side="right") - 1)
        seg = line.segments[seg_index]
        if isinstance(seg, cl.Line):
            d = line.point(s1)[0] - line.point(s0)[0]
            out = occ.extrude([(2, face)], *d)
        else:
            angle = (s1 - s0) / seg.radius * np.sign(seg.sweep)
            out = occ.revolve([(2, face)], *seg.centre, 0.0, 0.0, 1.0, angle)
        face = out[0][1]
        volumes.append(out[1][1])
        mids.append(0.5 * (s0 + s1))
    occ.synchronize()
    return volumes, mids


def _tag_zones(cfg, line, volumes, mids) -> None:
    """Cell tags: each swept piece lies in one zone."""
    import gmsh
    zone_of = {}
    intervals = zone_intervals(cfg.zones, line)
    for vol, s_mid in zip(volumes, mids):
        zone = ZONE_ID["healthy"]
        for kind, s0, s1 in intervals:
            if s0 - 1e-9 <= s_mid <= s1 + 1e-9:
                zone = ZONE_ID[kind]
        zone_of.setdefault(zone, []).append(vol)
    for zone, vols in zone_of.items():
        gmsh.model.addPhysicalGroup(3, vols, zone)


def _tag_boundary(line, volumes, r_out, r_in, half_angle) -> dict:
    """Facet tags: classify every boundary surface by a point on it; {tag: [surfaces]}."""
    import gmsh
    occ = gmsh.model.occ
    boundary = gmsh.model.getBoundary([(3, v) for v in volumes], combined=True, oriented=False)
    groups = {tag: [] for tag in FACET_NAMES}
    straight = {0: (line.offsets[0], line.offsets[1]),
                1: (line.offsets[-2], line.offsets[-1])}
    for dim, surf in boundary:
        lo, hi = gmsh.model.getParametrizationBounds(dim, surf)
        xyz = np.array(gmsh.model.getValue(dim, surf, 0.5 * (np.array(lo) + np.array(hi))))
        com = np.array(occ.getCenterOfMass(dim, surf))
        where = line.locate(np.vstack([xyz, com]))
        s, r, theta = where["s"][0], where["r"][0], where["theta"][0]
        # An end face is the flat annulus at s = 0 or s = L: its parametric mid-point (the
        # centre of its plane) and its centre of mass both lie on the centreline's end. (The
        # centre of mass alone is not enough: a lumen strip around the loop has it near the
        # centreline too.)
        at_end = min(s, line.length - s) < 1e-6 * line.length
        if at_end and where["r"][1] < 0.5 * r_in:
            groups[END_PROXIMAL if where["s"][1] < 0.5 * line.length else END_DISTAL].append(surf)
        elif abs(r - r_in) < abs(r - r_out):
            groups[LUMEN].append(surf)
        else:
            facing = abs(np.angle(np.exp(1j * (theta - 0.5 * np.pi)))) < half_angle
            if facing and straight[0][0] <= s <= straight[0][1]:
                groups[CONTACT_1].append(surf)
            elif facing and straight[1][0] <= s <= straight[1][1]:
                groups[CONTACT_2].append(surf)
            else:
                groups[OUTER].append(surf)
    add_surface_groups(groups, FACET_NAMES)
    return groups


def _generate(cfg, groups) -> None:
    """Mesh, with finer elements on and near the facing walls, where contact happens
    (:func:`contact_size_field`)."""
    import gmsh
    sizes = contact_size_field(cfg.tube)
    field = gmsh.model.mesh.field
    dist = field.add("Distance")
    field.setNumbers(dist, "FacesList", groups[CONTACT_1] + groups[CONTACT_2])
    thr = field.add("Threshold")
    field.setNumber(thr, "InField", dist)
    field.setNumber(thr, "SizeMin", sizes.size_min_cm)
    field.setNumber(thr, "SizeMax", sizes.size_max_cm)
    field.setNumber(thr, "DistMin", sizes.dist_min_cm)
    field.setNumber(thr, "DistMax", sizes.dist_max_cm)
    field.setAsBackgroundMesh(thr)
    generate_tets(sizes.size_max_cm)
