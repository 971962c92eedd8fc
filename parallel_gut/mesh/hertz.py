"""The plane-strain mesh of the Hertz-type benchmark (paper Sec. 3.1, after Wriggers,
Schroeder, Schwarz 2013): an upper body with the parabolic bottom y = 1.1 + 0.3 x^2
(x in [-1, 1], up to y = 2; apex radius R = 1 / (2 * 0.3) = 5/3 cm) 0.1 cm above a
foundation [-2, 2] x [0, 1]. Tags as in :mod:`parallel_gut.mesh.blocks` (upper bottom =
CONTACT_1, foundation top = CONTACT_2).
"""
from __future__ import annotations

import numpy as np

from parallel_gut import compat
from parallel_gut.config import HertzConfig
from parallel_gut.mesh.blocks import BOTTOM, FOUNDATION, SIDES, TOP, UPPER
from parallel_gut.mesh.gmsh_build import session
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2

GAP_CM = 0.1                  # initial apex-to-foundation gap
CURVATURE = 0.3               # y = 1.1 + CURVATURE x^2
RADIUS_CM = 1.0 / (2.0 * CURVATURE)


def hertz_mesh(hc: HertzConfig, comm):
    """gmsh plane-strain model of the two bodies -> (mesh, cell_tags, facet_tags).

    The element size is mesh_size_contact_cm within refine_radius_cm of (0, 1.05) and grows
    linearly to mesh_size_far_cm over the same distance again."""
    with session() as gmsh:     # (the run's stop-signal handlers kept)
        if comm.rank == 0:
            gmsh.model.add("hertz")
            geo = gmsh.model.geo
            # foundation [-2, 2] x [0, 1]
            f = [geo.addPoint(x, y, 0) for x, y in ((-2, 0), (2, 0), (2, 1), (-2, 1))]
            f_bottom, f_right = geo.addLine(f[0], f[1]), geo.addLine(f[1], f[2])
            f_top, f_left = geo.addLine(f[2], f[3]), geo.addLine(f[3], f[0])
            foundation = geo.addPlaneSurface([geo.addCurveLoop([f_bottom, f_right, f_top, f_left])])
            # upper body: parabola from (-1, 1.4) to (1, 1.4), sides, top at y = 2
            xs = np.linspace(-1.0, 1.0, 81)
            para = [geo.addPoint(x, 1.0 + GAP_CM + CURVATURE * x * x, 0) for x in xs]
            t_right, t_left = geo.addPoint(1, 2, 0), geo.addPoint(-1, 2, 0)
            u_bottom = geo.addSpline(para)
            u_right, u_top = geo.addLine(para[-1], t_right), geo.addLine(t_right, t_left)
            u_left = geo.addLine(t_left, para[0])
            upper = geo.addPlaneSurface([geo.addCurveLoop([u_bottom, u_right, u_top, u_left])])
            geo.synchronize()
            gmsh.model.addPhysicalGroup(2, [upper], UPPER)
            gmsh.model.addPhysicalGroup(2, [foundation], FOUNDATION)
            gmsh.model.addPhysicalGroup(1, [u_top], TOP)
            gmsh.model.addPhysicalGroup(1, [f_bottom], BOTTOM)
            gmsh.model.addPhysicalGroup(1, [u_bottom], CONTACT_1)
            gmsh.model.addPhysicalGroup(1, [f_top], CONTACT_2)
            gmsh.model.addPhysicalGroup(1, [f_left, f_right, u_left, u_right], SIDES)
            hc_, hf, r = hc.mesh_size_contact_cm, hc.mesh_size_far_cm, hc.refine_radius_cm
            field = gmsh.model.mesh.field
            field.add("MathEval", 1)
            field.setString(1, "F", f"Min({hf}, Max({hc_}, {hc_} + ({hf} - {hc_}) * "
                                    f"(Sqrt(x*x + (y - 1.05)*(y - 1.05)) - {r}) / {r}))")
            field.setAsBackgroundMesh(1)
            for opt in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints",
                        "Mesh.MeshSizeFromCurvature"):
                gmsh.option.setNumber(opt, 0)
            gmsh.model.mesh.generate(2)
        return compat.model_to_mesh(gmsh.model, comm, 0, gdim=2)
