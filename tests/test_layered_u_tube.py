"""The structured U-tube (geometry.tube.wall_layers = n, mesh/layered_u_tube.py): its layers,
its flat faces' exact areas and volumes, its tags and zones, and its size known before
meshing. Flat faces are exact: the ends are the polygonal annulus, the strips on the
straight limbs are prisms of the outer polygon's chords, a zone on a straight limb is the
polygonal annulus times its length."""
import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import compat
from parallel_gut.config import load
from parallel_gut.mesh import build, tube_centreline
from parallel_gut.mesh.estimate import estimate_cells
from parallel_gut.mesh.layered_u_tube import grid
from parallel_gut.mesh.tags import (CONTACT_1, CONTACT_2, END_DISTAL, END_PROXIMAL, LUMEN, OUTER,
                                    ZONE_ID)
from parallel_gut.mesh.u_tube import section_breaks

LAYERS = 2


def _total(comm, form):
    return comm.allreduce(fem.assemble_scalar(fem.form(form)), op=MPI.SUM)


@pytest.fixture(scope="module")
def layered():
    cfg = load("hernia-moderate", [f"geometry.tube.wall_layers={LAYERS}"])
    return cfg, build(cfg.geometry, MPI.COMM_WORLD)


@pytest.mark.mpi
def test_layered_tube_faces_zones_and_size_are_exact(layered):
    cfg, domain = layered
    mesh, comm, t = domain.mesh, domain.comm, cfg.geometry.tube
    line = tube_centreline(cfg.geometry)
    g = grid(cfg.geometry, line, section_breaks(cfg.geometry, line))
    r_out, r_in = t.outer_radius_cm, t.outer_radius_cm - t.wall_thickness_cm
    dtheta = np.diff(np.concatenate([g.theta, [g.theta[0] + 2 * math.pi]]))
    annulus = 0.5 * np.sin(dtheta).sum() * (r_out**2 - r_in**2)   # the polygonal annulus
    half = math.radians(t.contact_half_angle_deg)
    in_strip = np.abs(g.theta + 0.5 * dtheta - 0.5 * math.pi) < half
    strip_width = (2 * r_out * np.sin(0.5 * dtheta[in_strip])).sum()
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=domain.facet_tags)
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=domain.cell_tags)
    rel = 1e-12
    assert _total(comm, 1.0 * ds(END_PROXIMAL)) == pytest.approx(annulus, rel=rel)
    assert _total(comm, 1.0 * ds(END_DISTAL)) == pytest.approx(annulus, rel=rel)
    for tag in (CONTACT_1, CONTACT_2):
        assert _total(comm, 1.0 * ds(tag)) == pytest.approx(strip_width * t.limb_length_cm,
                                                            rel=rel)
    # the first pre-strangulation zone, s = 4.5..6 cm, lies on limb A (8 cm long): its
    # volume is the polygonal annulus times its length
    zone = cfg.geometry.zones[0]
    assert zone.kind == "pre_strangulation" and zone.s_end_cm <= t.limb_length_cm
    Q0 = compat.function_space(mesh, "DG", 0)
    n_cells = mesh.topology.index_map(3).size_local
    s_mid = line.locate(Q0.tabulate_dof_coordinates()[:n_cells])["s"]
    on_limb = fem.Function(Q0)
    tagged = np.zeros(n_cells, bool)
    zone_cells = domain.cell_tags.find(ZONE_ID["pre_strangulation"])
    tagged[zone_cells[zone_cells < n_cells]] = True
    on_limb.x.array[:n_cells] = tagged & (s_mid < t.limb_length_cm)
    assert _total(comm, on_limb * ufl.dx(domain=mesh)) == pytest.approx(
        annulus * (zone.s_end_cm - zone.s_start_cm), rel=rel)
    assert _total(comm, 1.0 * dx(ZONE_ID["strangulation"])) > 0.0
    # every boundary facet is tagged; lumen and outer are the polygons' prisms, less the
    # chords of the bends
    lumen, outer = _total(comm, 1.0 * ds(LUMEN)), _total(comm, 1.0 * ds(OUTER))
    assert _total(comm, 1.0 * ds) == pytest.approx(
        lumen + outer + sum(_total(comm, 1.0 * ds(tag)) for tag in
                            (CONTACT_1, CONTACT_2, END_PROXIMAL, END_DISTAL)), rel=rel)
    chords_in = (2 * r_in * np.sin(0.5 * dtheta)).sum()
    assert lumen == pytest.approx(chords_in * line.length, rel=5e-3)
    # the size is known before meshing, exactly
    cells = comm.allreduce(mesh.topology.index_map(3).size_local, op=MPI.SUM)
    assert cells == g.cells == estimate_cells(cfg)


@pytest.mark.mpi
def test_layered_tube_has_its_layers_through_the_wall(layered):
    """Every vertex lies on one of the LAYERS + 1 radii, and each radius carries the same
    number of vertices (one per (theta, s) grid point)."""
    cfg, domain = layered
    t = cfg.geometry.tube
    x = domain.mesh.geometry.x
    n_owned = domain.mesh.topology.index_map(0).size_local
    r = domain.centreline.locate(x[:n_owned])["r"]
    radii = np.linspace(t.outer_radius_cm - t.wall_thickness_cm, t.outer_radius_cm, LAYERS + 1)
    nearest = np.argmin(np.abs(r[:, None] - radii[None, :]), axis=1)
    assert np.abs(r - radii[nearest]).max() < 1e-12
    counts = domain.comm.allreduce(np.bincount(nearest, minlength=LAYERS + 1), op=MPI.SUM)
    assert len(set(counts.tolist())) == 1
