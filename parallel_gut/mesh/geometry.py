"""Geometry: the U-shaped tube of the paper's Sec. 4.1 (gmsh) and a straight slab (dolfinx).

The U-tube is an annulus (outer radius R_o, wall thickness) swept along the centreline of
:mod:`parallel_gut.centreline`: limb A up, two quarter bends, limb B down. The sweep is cut at
every zone boundary, so each tissue zone is a union of whole gmsh volumes and its cells carry
the zone tag exactly. The outer circle of the cross-section is split into arcs so that the
strip of wall facing the other limb (half-angle ``contact_half_angle_deg`` about theta = pi/2)
is a surface of its own on the straight limbs: those strips are the contact surfaces.

Tags (both geometries):
  facets  END_PROXIMAL (s = 0, Gamma_D1), END_DISTAL (s = end, Gamma_D2),
          CONTACT_1 / CONTACT_2 (Gamma_c1 on limb A, Gamma_c2 on limb B),
          OUTER (the remaining outer surface, Robin springs), LUMEN
  cells   ZONE_ID[kind] for healthy, pre_strangulation, strangulation, adhesion

The model is built on rank 0, distributed by dolfinx and cached as XDMF in ``meshes/``, keyed
by a hash of the parameters and the gmsh version (different gmsh versions mesh differently).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mpi4py import MPI

from parallel_gut.mesh import centreline as cl
from parallel_gut import compat
from parallel_gut.config import GeometryConfig, ZONE_KINDS

END_PROXIMAL, END_DISTAL, CONTACT_1, CONTACT_2, OUTER, LUMEN = 1, 2, 3, 4, 5, 6
FACET_NAMES = {END_PROXIMAL: "end_proximal", END_DISTAL: "end_distal", CONTACT_1: "contact_1",
               CONTACT_2: "contact_2", OUTER: "outer", LUMEN: "lumen"}
ZONE_ID = {kind: i + 1 for i, kind in enumerate(ZONE_KINDS)}


class GeometryError(RuntimeError):
    """The geometry could not be built (bad dimensions, gmsh failure, unreadable cache)."""


@dataclass
class Domain:
    """A tagged mesh and the centreline that goes with it."""
    mesh: object
    cell_tags: object
    facet_tags: object
    centreline: cl.Centreline
    kind: str
    config: GeometryConfig

    @property
    def comm(self):
        return self.mesh.comm

    def zone_of_s(self, s: np.ndarray) -> np.ndarray:
        """Zone id of arc lengths ``s`` from the configured zones (later zones win)."""
        zone = np.full(np.shape(s), ZONE_ID["healthy"], dtype=np.int32)
        for z in self.config.zones:
            zone[(s >= z.s_start_cm) & (s <= z.s_end_cm)] = ZONE_ID[z.kind]
        return zone


def mesh_dir() -> Path:
    env = os.environ.get("PARALLEL_GUT_MESH_DIR")
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parents[2]
    if (checkout / "pyproject.toml").exists():
        return checkout / "meshes"
    return Path.home() / ".cache" / "parallel_gut" / "meshes"


# --------------------------------------------------------------------------------------------
def build(cfg: GeometryConfig, comm=MPI.COMM_WORLD, use_cache: bool = True) -> Domain:
    """The tagged domain described by ``cfg`` on ``comm``."""
    if cfg.kind == "slab":
        return _slab(cfg, comm)
    line = tube_centreline(cfg)
    key = mesh_key(cfg)
    folder = mesh_dir() / key
    if use_cache and (folder / "mesh.xdmf").exists():
        mesh, cell_tags, facet_tags = _read_xdmf(folder / "mesh.xdmf", comm)
    else:
        mesh, cell_tags, facet_tags = _gmsh_u_tube(cfg, line, comm)
        if use_cache:
            _write_cache(folder, mesh, cell_tags, facet_tags, cfg)
            # Continue with the mesh as read back, so that the first run and every later run
            # (which read the cache) number cells and dofs alike: checkpoints rely on it.
            mesh, cell_tags, facet_tags = _read_xdmf(folder / "mesh.xdmf", comm)
    return Domain(mesh, cell_tags, facet_tags, line, cfg.kind, cfg)


def tube_centreline(cfg: GeometryConfig) -> cl.Centreline:
    t = cfg.tube
    if t.neck_angle_deg > 0:
        return cl.omega_tube(t.limb_length_cm, t.limb_spacing_cm, t.bend_radius_cm,
                             np.deg2rad(t.neck_angle_deg))
    return cl.u_tube(t.limb_length_cm, t.limb_spacing_cm, t.bend_radius_cm)


def mesh_key(cfg: GeometryConfig) -> str:
    """Identifies a mesh: its parameters, and for gmsh meshes the gmsh version."""
    if cfg.kind == "slab":
        payload = {"slab": dataclasses.asdict(cfg.slab),
                   "zones": [dataclasses.asdict(z) for z in cfg.zones]}
        return "slab-" + hashlib.sha1(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]
    import gmsh
    payload = {"tube": dataclasses.asdict(cfg.tube),
               "zones": [dataclasses.asdict(z) for z in cfg.zones],
               "gmsh": getattr(gmsh, "__version__", "?"), "format": 2}
    digest = hashlib.sha1(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]
    return f"u-tube-{digest}"


def _zone_breaks(cfg: GeometryConfig, line: cl.Centreline) -> np.ndarray:
    breaks = [*line.segment_breaks()]
    for z in cfg.zones:
        breaks += [z.s_start_cm, z.s_end_cm]
    breaks = np.unique(np.clip(breaks, 0.0, line.length))
    keep = np.concatenate([[True], np.diff(breaks) > 1e-6])
    return breaks[keep]


def _gmsh_u_tube(cfg: GeometryConfig, line: cl.Centreline, comm):
    import gmsh
    t = cfg.tube
    r_out, r_in = t.outer_radius_cm, t.outer_radius_cm - t.wall_thickness_cm
    error = None
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("u_tube")
    try:
        if comm.rank == 0:
            _gmsh_model(cfg, line, r_out, r_in)
    except Exception as exc:  # reported on every rank below, never raised inside a collective
        error = f"gmsh failed to build the U-tube: {exc}"
    error = comm.bcast(error, root=0)
    if error:
        gmsh.finalize()
        raise GeometryError(error)
    mesh, cell_tags, facet_tags = compat.model_to_mesh(gmsh.model, comm, 0, gdim=3)
    gmsh.finalize()
    cell_tags.name, facet_tags.name = "cell_tags", "facet_tags"
    return mesh, cell_tags, facet_tags


def _gmsh_model(cfg: GeometryConfig, line: cl.Centreline, r_out: float, r_in: float) -> None:
    import gmsh
    occ = gmsh.model.occ
    t = cfg.tube
    half_angle = np.deg2rad(min(t.contact_half_angle_deg, 85.0))

    # Cross-section at s = 0 in the plane (e1, e2) = (z, x), centred on the first point.
    p0 = line.point(0.0)[0]
    e1, e2 = cl.E1, np.array([1.0, 0.0, 0.0])

    def ring(radius, angles):
        centre = occ.addPoint(*p0)
        pts = [occ.addPoint(*(p0 + radius * (np.cos(a) * e1 + np.sin(a) * e2))) for a in angles]
        arcs = [occ.addCircleArc(pts[i], centre, pts[(i + 1) % len(pts)]) for i in range(len(pts))]
        return occ.addCurveLoop(arcs)

    outer = ring(r_out, [0.5 * np.pi - half_angle, 0.5 * np.pi + half_angle, 1.5 * np.pi])
    inner = ring(r_in, [0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    face = occ.addPlaneSurface([outer, inner])

    breaks = _zone_breaks(cfg, line)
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

    # Cell tags: each swept piece lies in one zone.
    zone_of = {}
    for vol, s_mid in zip(volumes, mids):
        zone = ZONE_ID["healthy"]
        for z in cfg.zones:
            if z.s_start_cm - 1e-9 <= s_mid <= z.s_end_cm + 1e-9:
                zone = ZONE_ID[z.kind]
        zone_of.setdefault(zone, []).append(vol)
    for zone, vols in zone_of.items():
        gmsh.model.addPhysicalGroup(3, vols, zone)

    # Facet tags: classify every boundary surface by a point on it.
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
    for tag, surfs in groups.items():
        if not surfs:
            raise GeometryError(f"no surface classified as {FACET_NAMES[tag]}")
        gmsh.model.addPhysicalGroup(2, surfs, tag)

    # Finer elements on and near the facing walls, where contact happens.
    field = gmsh.model.mesh.field
    dist = field.add("Distance")
    field.setNumbers(dist, "FacesList", groups[CONTACT_1] + groups[CONTACT_2])
    thr = field.add("Threshold")
    field.setNumber(thr, "InField", dist)
    field.setNumber(thr, "SizeMin", t.contact_mesh_size_cm)
    field.setNumber(thr, "SizeMax", t.mesh_size_cm)
    field.setNumber(thr, "DistMin", 0.5 * t.wall_thickness_cm)
    field.setNumber(thr, "DistMax", 2.0 * t.outer_radius_cm)
    field.setAsBackgroundMesh(thr)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", t.mesh_size_cm)
    gmsh.option.setNumber("Mesh.Algorithm3D", 1)
    gmsh.model.mesh.generate(3)
    gmsh.model.mesh.optimize("")


# --------------------------------------------------------------------------------------------
def _write_cache(folder: Path, mesh, cell_tags, facet_tags, cfg: GeometryConfig) -> None:
    from dolfinx.io import XDMFFile
    comm = mesh.comm
    tmp = folder.with_name(folder.name + f".tmp{os.getpid() if comm.rank == 0 else 0}")
    tmp = Path(comm.bcast(str(tmp), root=0))
    if comm.rank == 0:
        tmp.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    mesh.topology.create_connectivity(2, 3)
    with XDMFFile(comm, str(tmp / "mesh.xdmf"), "w") as xdmf:
        xdmf.write_mesh(mesh)
        compat.write_meshtags(xdmf, cell_tags, mesh)
        compat.write_meshtags(xdmf, facet_tags, mesh)
    comm.barrier()
    if comm.rank == 0:
        (tmp / "parameters.json").write_text(json.dumps(
            {"tube": dataclasses.asdict(cfg.tube),
             "zones": [dataclasses.asdict(z) for z in cfg.zones]}, indent=1))
        try:
            tmp.rename(folder)          # atomic; another process may have won the race
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
    comm.barrier()


def _read_xdmf(path: Path, comm):
    from dolfinx.io import XDMFFile
    with XDMFFile(comm, str(path), "r") as xdmf:
        mesh = xdmf.read_mesh(name="mesh")
        mesh.topology.create_connectivity(2, 3)
        cell_tags = xdmf.read_meshtags(mesh, name="cell_tags")
        facet_tags = xdmf.read_meshtags(mesh, name="facet_tags")
    return mesh, cell_tags, facet_tags


# --------------------------------------------------------------------------------------------
def _slab(cfg: GeometryConfig, comm) -> Domain:
    """A structured box [0, L] x [0, w]^2 of tetrahedra (identical on every stack)."""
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
