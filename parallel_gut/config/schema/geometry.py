"""The geometry tables: the U-tube, the slab, the tissue zones, the mesh refinements.

Lengths in cm. Read by mesh/ (which builds the domain they describe and estimates its size).
"""
from __future__ import annotations

from dataclasses import dataclass

from parallel_gut.config.schema.settings import MAX_ARC_CM, MIN_LENGTH_CM, ZONE_KINDS, setting


@dataclass
class Zone:
    """A tissue zone: an interval of arc length s (``limb = ""``), or a band given by heights
    along one straight limb of the U (``limb = "A"`` or ``"B"``, ``y_start_cm``/``y_end_cm``),
    optionally with the facing part of the other limb (``facing``): the band is then mapped
    through the geometry (mesh.domain.zone_intervals), so it stays facing for any limb
    spacing, bend or mesh."""
    kind: str = setting("strangulation", "tissue zone", choices=ZONE_KINDS[1:])
    s_start_cm: float = setting(0.0, "start of the zone, arc length along the centreline [cm] "
                                "(limb = '')", min=0.0, max=MAX_ARC_CM)
    s_end_cm: float = setting(1.0, "end of the zone, arc length along the centreline [cm] "
                              "(limb = '')", min=0.0, max=MAX_ARC_CM)
    limb: str = setting("", "'' : the zone is s_start_cm..s_end_cm; 'A' (first straight limb) or "
                        "'B' (last straight limb): the zone is y_start_cm..y_end_cm on that limb",
                        choices=("", "A", "B"))
    y_start_cm: float = setting(0.0, "start of a limb zone: distance along the limb from its open "
                                "end (the y coordinate on the U) [cm]", min=0.0, max=MAX_ARC_CM)
    y_end_cm: float = setting(1.0, "end of a limb zone: distance along the limb from its open end "
                              "[cm]", min=0.0, max=MAX_ARC_CM)
    facing: bool = setting(False, "a limb zone also covers the part of the other limb that faces "
                           "it (the closest points of the other limb's centreline)")


@dataclass
class TubeGeometry:
    outer_radius_cm: float = setting(1.0, "outer radius of the wall [cm]", min=MIN_LENGTH_CM,
                                     max=100.0)
    wall_thickness_cm: float = setting(0.3, "wall thickness [cm]; the lumen's radius, "
                                       "outer_radius_cm - this, is a geometry length too",
                                       min=MIN_LENGTH_CM, max=100.0)
    limb_length_cm: float = setting(8.0, "length of each straight limb [cm]",
                                    min=MIN_LENGTH_CM, max=1000.0)
    limb_spacing_cm: float = setting(2.1, "distance between the two limbs' centrelines [cm]",
                                     min=MIN_LENGTH_CM, max=1000.0)
    bend_radius_cm: float = setting(1.3, "centreline radius of the two quarter bends [cm], "
                                    "<= limb_spacing/2 (a straight piece joins them); with "
                                    "neck_angle_deg > 0 the radius of the two neck arcs",
                                    min=MIN_LENGTH_CM, max=1000.0)
    neck_angle_deg: float = setting(30.0, "0: a plain U. > 0: each limb first turns outwards by "
                                    "this angle, then one loop (centred between the limbs) turns "
                                    "by 180 + 2 x this; lets the facing walls be closer than a "
                                    "plain U's bend allows [deg]", min=0.0, max=60.0)
    mesh_size_cm: float = setting(0.35, "target element size [cm]", min=MIN_LENGTH_CM,
                                  max=100.0)
    contact_mesh_size_cm: float = setting(0.25, "element size on the facing walls [cm]",
                                          min=MIN_LENGTH_CM, max=100.0)
    contact_half_angle_deg: float = setting(60.0, "half-angle of the facing-wall strip that forms "
                                            "the contact surfaces [deg]", min=5.0, max=90.0)
    facing_edge: bool = setting(False, "mesh the line where the two straight limbs face each "
                                "other most closely (theta = pi/2) as an edge, so that every mesh "
                                "has contact points exactly where the rest gap is smallest; "
                                "otherwise that gap depends on where the vertices fall, by up to "
                                "~h_contact^2 / (4 R) (docs/accuracy.md)")
    wall_layers: int = setting(0, "0: gmsh's unstructured mesh (about one element through the "
                               "wall at the default sizes); n >= 1: a structured mesh with n "
                               "element layers through the wall, swept along the centreline "
                               "(mesh/layered_u_tube.py; the same on every gmsh version, not "
                               "cached) [-]", min=0, max=64)


@dataclass
class SlabGeometry:
    length_cm: float = setting(10.0, "slab length along x (= arc length s) [cm]",
                               min=MIN_LENGTH_CM, max=1000.0)
    width_cm: float = setting(0.4, "slab width in y and z [cm]", min=MIN_LENGTH_CM, max=100.0)
    cells_along: int = setting(100, "cells along the length", min=1, max=10**7)
    cells_across: int = setting(2, "cells across the width (y and z)", min=1, max=10**4)


@dataclass
class GeometryConfig:
    kind: str = setting("u-tube", "geometry type: 'u-tube', 'slab', or 'straight-tube' (one "
                        "straight limb of the tube's cross-section, limb_length_cm long, no "
                        "contact surfaces; the inflation benchmark)",
                        choices=("u-tube", "slab", "straight-tube"))
    tube: TubeGeometry = setting(TubeGeometry(), "tube parameters (kind = 'u-tube'; "
                                 "'straight-tube' uses the radius, thickness, mesh size and "
                                 "limb length)")
    slab: SlabGeometry = setting(SlabGeometry(), "straight slab parameters (kind = 'slab')")
    zones: list[Zone] = setting([], "tissue zones along s; cells outside every zone are healthy")
    refinements: int = setting(0, "uniform refinements of the (cached) mesh, in parallel after "
                               "reading it: x8 cells each; new vertices are edge midpoints, so a "
                               "curved wall keeps the coarse mesh's facets (mesh/refine.py) [-]",
                               min=0, max=5)
