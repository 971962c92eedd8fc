"""Uniform refinement in parallel (geometry.refinements, mesh/refine.py): the refined mesh
has 8^n times the cells and 4^n times the tagged facets, the coarse mesh's volume, zone
volumes and tagged areas (exact for straight-sided P1 cells, so up to round-off), and its
input numbering -- what checkpoints are keyed by -- does not depend on the partition."""
import dataclasses

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import compat
from parallel_gut.config import GeometryConfig, SlabGeometry, TubeGeometry, Zone
from parallel_gut.mesh import build, tags
from parallel_gut.mesh.refine import uniform

TUBE = TubeGeometry(mesh_size_cm=0.5, contact_mesh_size_cm=0.4)
ZONES = [Zone("pre_strangulation", 2.0, 4.0), Zone("strangulation", 4.0, 5.5)]


def measures(mesh, cell_tags, facet_tags):
    comm = mesh.comm
    one = fem.Constant(mesh, 1.0)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=facet_tags)
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=cell_tags)

    def total(form):
        return comm.allreduce(fem.assemble_scalar(fem.form(form)), op=MPI.SUM)

    def owned_count(mt, dim):
        size = mesh.topology.index_map(dim).size_local
        return {int(v): comm.allreduce(int(np.sum(mt.values[mt.indices < size] == v)),
                                       op=MPI.SUM) for v in np.unique(list(tags.FACET_NAMES))}

    return {"cells": mesh.topology.index_map(3).size_global,
            "volume": total(one * ufl.dx(domain=mesh)),
            "zones": {z: total(one * dx(z)) for z in tags.ZONE_ID.values()},
            "areas": {t: total(one * ds(t)) for t in tags.FACET_NAMES},
            "tagged_facets": owned_count(facet_tags, 2)}


@pytest.mark.mpi
def test_refined_tube_keeps_volume_zones_and_tagged_areas():
    comm = MPI.COMM_WORLD
    coarse = build(GeometryConfig(tube=TUBE, zones=ZONES), comm, use_cache=False)
    before = measures(coarse.mesh, coarse.cell_tags, coarse.facet_tags)
    after = measures(*uniform(coarse.mesh, coarse.cell_tags, coarse.facet_tags, 1))
    assert after["cells"] == 8 * before["cells"]
    assert after["volume"] == pytest.approx(before["volume"], rel=1e-12)
    for kind in ("healthy", "pre_strangulation", "strangulation"):   # there to be carried
        assert before["zones"][tags.ZONE_ID[kind]] > 0, kind
    for zone, volume in before["zones"].items():
        assert after["zones"][zone] == pytest.approx(volume, rel=1e-12), zone
    for tag, area in before["areas"].items():          # contact, clamped ends, springs, lumen
        assert area > 0
        assert after["areas"][tag] == pytest.approx(area, rel=1e-12), tags.FACET_NAMES[tag]
        assert after["tagged_facets"][tag] == 4 * before["tagged_facets"][tag]


@pytest.mark.mpi
def test_refinements_key_refines_twice_through_build():
    comm = MPI.COMM_WORLD
    cfg = GeometryConfig(kind="slab", slab=SlabGeometry(length_cm=2.0, width_cm=0.4,
                                                        cells_along=6, cells_across=2),
                         zones=[Zone("strangulation", 0.5, 1.2)])
    before = measures(*_parts(build(cfg, comm)))
    after = measures(*_parts(build(dataclasses.replace(cfg, refinements=2), comm)))
    assert before["cells"] == 6 * 6 * 2 * 2
    assert after["cells"] == 64 * before["cells"]
    assert after["volume"] == pytest.approx(2.0 * 0.4 * 0.4, rel=1e-12)
    for zone, volume in before["zones"].items():
        assert after["zones"][zone] == pytest.approx(volume, rel=1e-12, abs=1e-14)
    for tag in (tags.END_PROXIMAL, tags.END_DISTAL, tags.OUTER):
        assert after["areas"][tag] == pytest.approx(before["areas"][tag], rel=1e-12)
        assert after["tagged_facets"][tag] == 16 * before["tagged_facets"][tag]
    # Children keep the quality of the shortest-diagonal split: no flat tetrahedra.
    mesh = build(dataclasses.replace(cfg, refinements=2), comm).mesh
    nodes = compat.as_array2d(mesh.geometry.dofmap)[:mesh.topology.index_map(3).size_local]
    x = mesh.geometry.x[nodes]
    vol = np.abs(np.einsum("ij,ij->i", x[:, 1] - x[:, 0],
                           np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]))) / 6.0
    assert comm.allreduce(vol.min(), op=MPI.MIN) > 0.1 * (2.0 * 0.4 * 0.4) / after["cells"]


@pytest.mark.mpi
def test_refined_numbering_is_partition_independent():
    """The refined mesh on all ranks and on one rank: the same node coordinates and the same
    cells for every input index (so checkpoints restart on another rank count)."""
    comm = MPI.COMM_WORLD
    cfg = GeometryConfig(kind="slab", refinements=1,
                         slab=SlabGeometry(length_cm=1.0, width_cm=0.3, cells_along=5,
                                           cells_across=2))
    parallel = _numbering(build(cfg, comm).mesh)
    serial = _numbering(build(cfg, MPI.COMM_SELF).mesh)
    assert parallel[0].shape == serial[0].shape
    np.testing.assert_array_equal(parallel[0], serial[0])     # x by input index, bitwise
    np.testing.assert_array_equal(parallel[1], serial[1])     # sorted cells of input indices


def _parts(domain):
    return domain.mesh, domain.cell_tags, domain.facet_tags


def _numbering(mesh):
    """(coordinates ordered by input index, sorted list of cells as input-index tuples),
    gathered on every rank."""
    comm = mesh.comm
    inputs = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    n_owned = mesh.topology.index_map(3).size_local
    cells = np.sort(inputs[compat.as_array2d(mesh.geometry.dofmap)[:n_owned]], axis=1)
    all_inputs = np.concatenate(comm.allgather(inputs))
    all_x = np.concatenate(comm.allgather(mesh.geometry.x))
    order = np.unique(all_inputs, return_index=True)[1]
    all_cells = np.concatenate(comm.allgather(cells))
    all_cells = all_cells[np.lexsort(all_cells.T[::-1])]
    return all_x[order], all_cells


def test_weak_scaling_family_keeps_cells_per_rank():
    """Sizes from the rank count: the estimated cells per rank stay those of one rank, and
    gmsh never meshes more than 8x the base mesh."""
    from parallel_gut.config import load
    from parallel_gut.mesh.estimate import estimate_cells
    from parallel_gut.mesh.refine import weak_scaling_sizes
    base = load("mesentery")
    tube = base.geometry.tube
    one = estimate_cells(base)
    for ranks in (1, 2, 4, 8, 16, 64, 100, 512):
        h, hc, r = weak_scaling_sizes(base, ranks)
        assert 8 ** r <= ranks < 8 ** (r + 1)
        cfg = load("mesentery", [f"geometry.tube.mesh_size_cm={h}",
                                 f"geometry.tube.contact_mesh_size_cm={hc}",
                                 f"geometry.refinements={r}"])
        assert estimate_cells(cfg) / ranks == pytest.approx(one, rel=1e-6), ranks
        assert h <= tube.mesh_size_cm and hc / h == pytest.approx(
            tube.contact_mesh_size_cm / tube.mesh_size_cm)
        assert estimate_cells(cfg) / 8 ** r < 8 * one       # what rank 0 meshes
