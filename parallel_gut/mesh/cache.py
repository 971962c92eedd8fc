"""The mesh cache: gmsh meshes are built once and stored as XDMF in ``meshes/<mesh_key>/``.

The key is a hash of the geometry parameters and, for gmsh meshes, the gmsh version
(different gmsh versions mesh differently). Warm-up checkpoints are keyed by it too, so the
key and the file layout must not change.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from pathlib import Path

from parallel_gut import compat
from parallel_gut.config import GeometryConfig

MESH_FILE = "mesh.xdmf"


def mesh_dir() -> Path:
    """Where meshes are cached: $PARALLEL_GUT_MESH_DIR, a checkout's ``meshes/``, or ~/.cache."""
    env = os.environ.get("PARALLEL_GUT_MESH_DIR")
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parents[2]
    if (checkout / "pyproject.toml").exists():
        return checkout / "meshes"
    return Path.home() / ".cache" / "parallel_gut" / "meshes"


def mesh_key(cfg: GeometryConfig) -> str:
    """Identifies a mesh: its parameters, and for gmsh meshes the gmsh version."""
    if cfg.kind == "slab":
        payload = {"slab": dataclasses.asdict(cfg.slab),
                   "zones": [dataclasses.asdict(z) for z in cfg.zones]}
        return "slab-" + hashlib.sha1(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]
    from parallel_gut.mesh.gmsh_build import gmsh_module
    gmsh = gmsh_module()            # (imported so that SIGINT stays the run's)
    tube = dataclasses.asdict(cfg.tube)
    for added_later in ("facing_edge", "wall_layers"):  # meshes without them keep their keys
        if not tube[added_later]:
            del tube[added_later]
    payload = {"tube": tube,
               "zones": [dataclasses.asdict(z) for z in cfg.zones], "format": 2}
    if not tube.get("wall_layers"):  # a structured tube does not depend on gmsh
        payload["gmsh"] = getattr(gmsh, "__version__", "?")
    digest = hashlib.sha1(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]
    # the kind as prefix: a straight tube and a U-tube of the same parameters differ
    # (U-tube keys are unchanged: existing caches and warm-ups stay valid)
    return f"{cfg.kind}-{digest}"


def cached(folder: Path) -> bool:
    return (folder / MESH_FILE).exists()


def write(folder: Path, mesh, cell_tags, facet_tags, cfg: GeometryConfig) -> None:
    """Store the tagged mesh in ``folder`` (collective; written to a temporary folder and
    renamed, so that concurrent runs never read a half-written cache)."""
    from dolfinx.io import XDMFFile
    comm = mesh.comm
    tmp = folder.with_name(folder.name + f".tmp{os.getpid() if comm.rank == 0 else 0}")
    tmp = Path(comm.bcast(str(tmp), root=0))
    if comm.rank == 0:
        tmp.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    mesh.topology.create_connectivity(2, 3)
    with XDMFFile(comm, str(tmp / MESH_FILE), "w") as xdmf:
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


def read(folder: Path, comm):
    """(mesh, cell_tags, facet_tags) stored in ``folder``, distributed on ``comm``."""
    from dolfinx.io import XDMFFile
    with XDMFFile(comm, str(folder / MESH_FILE), "r") as xdmf:
        mesh = xdmf.read_mesh(name="mesh")
        mesh.topology.create_connectivity(2, 3)
        cell_tags = xdmf.read_meshtags(mesh, name="cell_tags")
        facet_tags = xdmf.read_meshtags(mesh, name="facet_tags")
    return mesh, cell_tags, facet_tags
