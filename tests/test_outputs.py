"""The field file read back as ParaView would read it (parallel_gut/fields.py, docs/paraview.md).

One short run of the moderate hernia's mechanics (the ring closes the lumen,
a prescribed activation contracts the pre-strangulation zone: contact pressure on the closed
lumen, three zones), its fields written, then read from the files alone -- the XDMF's HDF5
datasets with h5py, the VTX folder with adios2 -- and compared with probes.csv and
summary.json: the field named like the probes' column holds the probes' quantity at the probe,
the contact fields are those the diagnostics report and vanish off the contact surfaces, the
zone field holds the scene's zone ids where the scene puts them; a P2-P1 displacement is
written at P2 in VTX. The VTX cases need a dolfinx with VTXWriter (0.9, the Debian 13 root:
.ci/run runs the ``mpi`` tests there); the XDMF case runs on both.
"""
from __future__ import annotations

import csv
import importlib.util
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from parallel_gut import compat, config, simulation
from parallel_gut.config import ConfigError
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2, LUMEN_HALF_1, LUMEN_HALF_2, ZONE_ID

# the mechanics of tests/test_hernia.py, on the scene's own mesh (on a coarser one the ring
# closes with the walls 20-30 % of h into each other and the solve after it can diverge)
SETS = ["scene.physics=['mechanics','contact']", "mechanics.prescribed.s_start_cm=3.5",
        "mechanics.prescribed.s_end_cm=6.0", "mechanics.prescribed.amplitude=0.8",
        "mechanics.prescribed.ramp_time_s=1.0", "mechanics.constriction.closing_steps=3",
        "warmup.duration_s=0", "time.end_time_s=1.0", "time.output_interval_s=1.0",
        "output.lumen_probes=0", "output.traces=false", "output.fields=true"]
CONTACT_TAGS = (CONTACT_1, CONTACT_2, LUMEN_HALF_1, LUMEN_HALF_2)
needs_h5py = pytest.mark.skipif(importlib.util.find_spec("h5py") is None,
                                reason="h5py not installed (make setup installs python3-h5py)")


def _contact_nodes(domain, V) -> np.ndarray:
    """Reference coordinates (N, 3) of every node of the displacement space V on a contact
    facet (the walls' and the closed lumen's), from all ranks."""
    from dolfinx import fem
    fdim = domain.mesh.topology.dim - 1
    facets = np.concatenate([domain.facet_tags.find(t) for t in CONTACT_TAGS])
    nodes = fem.locate_dofs_topological(V, fdim, facets.astype(np.int32))
    local = V.tabulate_dof_coordinates()[nodes]
    return np.concatenate(domain.mesh.comm.allgather(local))


def _run(tmp_path_factory, fmt: str):
    """The run (collective) and, on every rank, what the checks need from memory."""
    comm = MPI.COMM_WORLD
    out = comm.bcast(str(tmp_path_factory.mktemp(f"fields-{fmt}") / "run"), root=0)
    cfg = config.load("hernia-moderate", SETS + [f"output.format={fmt}"])
    sim = simulation.build(cfg, comm)
    contact_nodes = _contact_nodes(sim.domain, sim.mechanics.spaces.V)
    summary = simulation.run(sim, out)
    return Path(out), summary, contact_nodes


def _probes(folder: Path) -> dict:
    with open(folder / "probes.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {k: float(v) for k, v in rows[-1].items()}


# ------------------------------------------------------------------------------------------
# Readers: (points (N, 3), tetrahedra (M, 4) of vertex indices, {field: values at the last
# output}) from the files alone
def read_xdmf(folder: Path):
    import h5py
    root = ET.parse(folder / "fields.xdmf").getroot()
    last = {}
    for grid in root.iter("Grid"):
        for attribute in grid.findall("Attribute"):
            time = float(grid.find("Time").get("Value"))
            path = attribute.find("DataItem").text.split(":", 1)[1]
            name = attribute.get("Name")
            if name not in last or time > last[name][0]:
                last[name] = (time, path, attribute.get("Center"))
    with h5py.File(folder / "fields.h5", "r") as h5:
        x = h5["/Mesh/mesh/geometry"][:]
        cells = h5["/Mesh/mesh/topology"][:]
        fields = {name: h5[path][:] for name, (_, path, _) in last.items()}
    centres = {name: c for name, (_, _, c) in last.items()}
    return x, cells, {k: v.reshape(len(v), -1).squeeze(axis=1) if v.ndim > 1 and
                      v.shape[1] == 1 else v for k, v in fields.items()}, centres


def read_vtx(folder: Path, name: str):
    """Points, the cells' first four nodes (the vertices, also of a quadratic VTK tet), the
    {field: values} at the last step of one VTX folder, and which points are owned (not a
    rank's ghost copy). Each rank wrote its own block, numbered locally: the blocks are
    joined, the connectivity offset by the points before them."""
    import adios2
    with adios2.FileReader(str(folder / name)) as reader:
        last = [reader.num_steps() - 1, 1]
        names = [v for v in reader.available_variables()
                 if v not in {"geometry", "connectivity", "types", "step"}
                 and not v.startswith(("vtk", "Number"))]
        blocks = len(reader.all_blocks_info("geometry")[last[0]])
        parts = {"x": [], "cells": [], "owned": [], **{v: [] for v in names}}
        offset = 0
        for b in range(blocks):
            def block(variable):
                return np.asarray(reader.read(variable, step_selection=last, block_id=b))
            x = block("geometry").reshape(-1, 3)
            connectivity = block("connectivity").ravel()
            cells = connectivity.reshape(-1, int(connectivity[0]) + 1)[:, 1:5]
            parts["x"].append(x)
            parts["cells"].append(cells + offset)
            parts["owned"].append(block("vtkGhostType").ravel() == 0)
            for v in names:
                values = block(v)
                parts[v].append(values.reshape(len(values), -1))
            offset += len(x)
    joined = {k: np.concatenate(v) for k, v in parts.items()}
    fields = {v: joined[v][:, 0] if joined[v].shape[1] == 1 else joined[v] for v in names}
    return joined["x"], joined["cells"], fields, joined["owned"]


# ------------------------------------------------------------------------------------------
def _locate(x, cells, point):
    """(cell, barycentric weights) of ``point`` in the tetrahedra, or raise."""
    v = x[cells]                                       # (M, 4, 3)
    T = np.transpose(v[:, 1:] - v[:, :1], (0, 2, 1))   # (M, 3, 3)
    lam = np.linalg.solve(T, (point - v[:, 0])[..., None])[..., 0]
    weights = np.column_stack([1 - lam.sum(axis=1), lam])
    inside = np.flatnonzero(weights.min(axis=1) > -1e-9)
    assert len(inside), f"probe point {point} in no cell of the field file"
    return inside[0], weights[inside[0]]


def at_point(x, cells, values, point):
    """A P1 (vertex) field at ``point``, from the file's mesh."""
    cell, w = _locate(x, cells, point)
    return np.tensordot(w, values[cells[cell]], axes=1)


def check_fields(x, cells, point_fields, zone_per_cell, folder, summary, contact_nodes,
                 owned=None):
    """The checks of the module docstring, on one file's data (rank 0). ``owned``: the
    points that are not a copy of another (VTX files repeat a rank's ghost points)."""
    owned = np.ones(len(x), bool) if owned is None else owned
    probes, results = _probes(folder), summary["results"]
    cfg = summary["config"]
    expected = {"displacement", "pressure", "p_lagrange", "contact_pressure", "contact_gap",
                "contact_paired"}
    assert expected <= set(point_fields), sorted(point_fields)
    mu = cfg["mechanics"]["material"]
    for probe in results["probes"]:
        name, point = probe["name"], np.array(probe["point_cm"])
        u = at_point(x, cells, point_fields["displacement"], point)
        assert np.allclose(u, [probes[f"{name}.u_{c}"] for c in "xyz"], rtol=0, atol=1e-10)
        # the field "pressure" is the probes' "pressure", p + 2 mu J_a: equal to the
        # interpolation of J_a's product of nodal strains (a few Pa); p_lagrange is 2 mu J_a
        # (about 5 kPa) below it
        paper = at_point(x, cells, point_fields["pressure"], point)
        assert abs(paper - probes[f"{name}.pressure"]) < 0.02, (name, paper)
        # p_lagrange is p = p_paper - 2 mu J_a: 2 mu lower where the wall is not activated
        # (J_a = 1), less in the contracted muscle (J_a < 1)
        p = at_point(x, cells, point_fields["p_lagrange"], point)
        zone = zone_per_cell[_locate(x, cells, point)[0]]
        two_mu = 2.0 * mu[{v: k for k, v in ZONE_ID.items()}[int(round(zone))]]["mu_kPa"]
        assert 0.3 * two_mu < paper - p < two_mu * (1 + 1e-9), (name, paper - p, two_mu)
        relaxed = name == "facing_B"                      # on limb B, far from the band
        assert not relaxed or paper - p == pytest.approx(two_mu, rel=1e-9)
    # the contact fields: what the diagnostics of the last output report, and 0 off the
    # contact surfaces. XDMF on dolfinx 0.5.2 holds the P1 values evaluated at the vertices
    # (sums of basis values that are 0 or 1 up to round-off): zeros to round-off there.
    last = results["mechanics"]["history"][-1]
    pressure_field = point_fields["contact_pressure"]
    peak = last["max_contact_pressure_kPa"]
    assert peak > 0.0
    zero = 1e-12 * peak
    assert pressure_field.min() >= -zero
    assert pressure_field.max() == pytest.approx(peak, rel=1e-12)
    paired = point_fields["contact_paired"] > 0.5
    assert point_fields["contact_gap"][paired].min() == pytest.approx(
        last["smallest_gap_cm"], rel=1e-12)
    on_surface = _matches(x, contact_nodes)
    assert on_surface.any() and not on_surface.all()
    for name, scale in (("contact_pressure", peak), ("contact_gap", 1.0),
                        ("contact_paired", 1.0)):
        assert np.all(np.abs(point_fields[name][~on_surface]) <= 1e-12 * scale), name
    assert np.count_nonzero(pressure_field[owned] > zero) == last["active_contact_points"]
    # the zones: the scene's ids, each where the scene puts it
    assert set(np.unique(np.round(zone_per_cell)).astype(int)) == {
        ZONE_ID["healthy"], ZONE_ID["pre_strangulation"], ZONE_ID["strangulation"]}
    paper_1 = next(np.array(p["point_cm"]) for p in results["probes"] if p["name"] == "paper_1")
    assert zone_per_cell[_locate(x, cells, paper_1)[0]] == ZONE_ID["pre_strangulation"]


def _matches(x, nodes, tol=1e-9) -> np.ndarray:
    """Which rows of ``x`` are (to ``tol``) one of ``nodes``."""
    from scipy.spatial import cKDTree
    distance, _ = cKDTree(nodes).query(x)
    return distance < tol


def on_rank_0(check, *args) -> None:
    """Run ``check(*args)`` on rank 0 (the files are read there) and fail on every rank if it
    failed: a rank that went on alone to the next test would wait there for rank 0."""
    comm = MPI.COMM_WORLD
    failure = None
    if comm.rank == 0:
        try:
            check(*args)
        except Exception as err:          # noqa: BLE001 - reported on every rank
            failure = f"{type(err).__name__}: {err}"
            if comm.size == 1:
                raise
    failure = comm.bcast(failure, root=0)
    assert failure is None, failure


# ------------------------------------------------------------------------------------------
@pytest.mark.mpi
@needs_h5py
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_xdmf_fields_hold_the_probes_quantities(tmp_path_factory):
    on_rank_0(_check_xdmf, *_run(tmp_path_factory, "xdmf"))


def _check_xdmf(folder, summary, contact_nodes):
    assert not (folder / "fields.bp").exists()
    x, cells, fields, centres = read_xdmf(folder)
    # one dataset for ParaView: a single time series, each step's grid with every field
    series = ET.parse(folder / "fields.xdmf").getroot().findall("Domain/Grid")
    assert len(series) == 1 and series[0].get("CollectionType") == "Temporal"
    steps = series[0].findall("Grid")
    assert [float(g.find("Time").get("Value")) for g in steps] == [0.0, 1.0]
    assert all({a.get("Name") for a in g.findall("Attribute")} == set(fields)
               for g in steps)
    assert centres["zone"] == "Cell" and centres["pressure"] == "Node"
    assert len(fields["zone"]) == len(cells)
    check_fields(x, cells, fields, fields["zone"], folder, summary, contact_nodes)


needs_vtx = pytest.mark.skipif(not compat.has_vtx(), reason=f"dolfinx {compat.DOLFINX_VERSION} "
                               "has no VTXWriter (ADIOS2): VTX is checked in the Debian 13 root "
                               "(dolfinx 0.9)")


@pytest.mark.mpi
@needs_vtx
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_vtx_fields_hold_the_probes_quantities(tmp_path_factory):
    """'auto' is VTX here: fields.bp with the point fields, zones.bp with the cells' zones."""
    on_rank_0(_check_vtx, *_run(tmp_path_factory, "auto"))


def _check_vtx(folder, summary, contact_nodes):
    assert not (folder / "fields.xdmf").exists()
    x, cells, fields, owned = read_vtx(folder, "fields.bp")
    zone_x, zone_cells, zones, _ = read_vtx(folder, "zones.bp")
    assert len(zones["zone"]) == len(zone_cells) == len(cells)
    check_fields(x, cells, fields, _cellwise(x, cells, zone_x, zone_cells, zones["zone"]),
                 folder, summary, contact_nodes, owned)


@pytest.mark.mpi
@needs_vtx
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_vtx_writes_the_displacement_at_its_own_degree(tmp_path):
    """P2-P1: fields.bp has a point per P2 dof (vertices and edge midpoints), and its
    vertex values are the probes' displacement (the probes interpolate the P2 field's
    vertex values linearly)."""
    comm = MPI.COMM_WORLD
    out = Path(comm.bcast(str(tmp_path / "run"), root=0))
    cfg = config.load("mechanics-activation", [
        "mechanics.element=P2-P1", "geometry.tube.mesh_size_cm=0.5",
        "geometry.tube.contact_mesh_size_cm=0.35", "time.end_time_s=1.0",
        "time.output_interval_s=1.0", "output.format=vtx", "output.traces=false"])
    sim = simulation.build(cfg, comm)
    dofs = sim.mechanics.spaces.V.dofmap.index_map.size_global
    on_rank_0(_check_p2, out, simulation.run(sim, out), dofs)


def _check_p2(out, summary, dofs):
    x, cells, fields, owned = read_vtx(out, "fields.bp")
    assert np.count_nonzero(owned) == dofs and len(np.unique(cells)) < len(x)
    assert set(fields) == {"displacement", "pressure", "p_lagrange"}
    probes = _probes(out)
    moved = 0.0
    for probe in summary["results"]["probes"]:
        u = at_point(x, cells, fields["displacement"], np.array(probe["point_cm"]))
        expected = [probes[f"{probe['name']}.u_{c}"] for c in "xyz"]
        assert np.allclose(u, expected, rtol=0, atol=1e-10), probe["name"]
        moved = max(moved, float(np.linalg.norm(expected)))
    assert moved > 1e-3                      # the band contracted: not a zero field


def _cellwise(x, cells, other_x, other_cells, values) -> np.ndarray:
    """Cell values given on another file's mesh (zones.bp), on ``cells``: by the centroids."""
    from scipy.spatial import cKDTree
    distance, index = cKDTree(other_x[other_cells].mean(axis=1)).query(x[cells].mean(axis=1))
    assert distance.max() < 1e-9
    return np.asarray(values)[index]


def test_vtx_where_dolfinx_has_none_is_a_config_error():
    """Asking for VTX on a dolfinx without it fails when the scene is built, naming the key
    (the command line prints it as one ``error:`` line); 'auto' falls back to XDMF."""
    from parallel_gut import fields
    if compat.has_vtx():
        assert fields.resolve_format("auto") == "vtx"
        pytest.skip(f"dolfinx {compat.DOLFINX_VERSION} has VTXWriter: nothing to refuse")
    assert fields.resolve_format("auto") == "xdmf"
    cfg = config.load("ep-cable", ["output.format=vtx"])
    with pytest.raises(ConfigError, match="output.format"):
        simulation.build(cfg, MPI.COMM_SELF)


# ------------------------------------------------------------------------------------------
def _fake_run(folder: Path, scene: str) -> Path:
    """A run directory with two tract probes and one named probe over 3 outputs."""
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"scene": scene, "results": {}}))
    columns = ["t", "s1.00.pressure", "s2.00.pressure", "s1.00.smc_potential",
               "s2.00.smc_potential", "paper_1.u_x", "paper_1.u_z", "paper_1.smc_potential"]
    rows = [[t, 5.0 + t, 5.1, 0.1 * t, 0.2, 0.01 * t, -0.01 * t, 0.3] for t in (0.0, 1.0, 2.0)]
    (folder / "probes.csv").write_text("\n".join(
        [",".join(columns)] + [",".join(map(str, r)) for r in rows]) + "\n")
    return folder


def test_report_figures_are_named_by_scene(tmp_path):
    """``report``'s figures: <scene>-pressure/-smc_potential/-probes.png, numbered in the
    order given where a scene comes twice, and the page links those files."""
    from parallel_gut.post import report
    runs = [_fake_run(tmp_path / "a" / "mesentery", "mesentery"),
            _fake_run(tmp_path / "b" / "mesentery", "mesentery"),
            _fake_run(tmp_path / "adhesion", "adhesion")]
    page = report.write(runs, tmp_path / "page.md")
    made = sorted(p.name for p in (tmp_path / "page").iterdir())
    assert made == sorted(f"{stem}-{kind}.png" for stem in ("mesentery-1", "mesentery-2",
                                                             "adhesion")
                          for kind in ("pressure", "smc_potential", "probes"))
    text = page.read_text()
    assert all(f"(page/{name})" in text for name in made)
    assert text.index("mesentery-1-probes") < text.index("mesentery-2-probes") \
        < text.index("adhesion-probes")
