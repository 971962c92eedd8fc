"""Build the tagged domain a :class:`~parallel_gut.config.GeometryConfig` describes.

``kind = "slab"``: a structured box (:mod:`parallel_gut.mesh.slab`), built on the fly.
``kind = "u-tube"``: the gmsh U-tube (:mod:`parallel_gut.mesh.u_tube`), built on rank 0,
distributed by dolfinx and cached as XDMF (:mod:`parallel_gut.mesh.cache`); with
``tube.wall_layers = n`` the structured tube of :mod:`parallel_gut.mesh.layered_u_tube`
instead (n element layers through the wall), built on the fly.
``kind = "straight-tube"``: one straight limb of the tube (:mod:`parallel_gut.mesh.straight_tube`),
gmsh on rank 0, small enough to be built on the fly (not cached).
``refinements = n``: the domain is then refined n times in parallel
(:mod:`parallel_gut.mesh.refine`); the cache holds the coarse mesh only.
"""
from __future__ import annotations

from mpi4py import MPI

from parallel_gut.config import GeometryConfig
from parallel_gut.mesh import cache
from parallel_gut.mesh.cache import mesh_dir, mesh_key
from parallel_gut.mesh.domain import Domain
from parallel_gut.mesh.refine import uniform
from parallel_gut.mesh.slab import build_slab
from parallel_gut.mesh.straight_tube import build_straight_tube
from parallel_gut.mesh.layered_u_tube import layered_u_tube
from parallel_gut.mesh.u_tube import gmsh_u_tube, section_breaks, tube_centreline


def build(cfg: GeometryConfig, comm=MPI.COMM_WORLD, use_cache: bool = True) -> Domain:
    """The tagged domain described by ``cfg`` on ``comm``."""
    if cfg.kind == "slab":
        return _refined(build_slab(cfg, comm), cfg)
    if cfg.kind == "straight-tube":
        return _refined(build_straight_tube(cfg, comm), cfg)
    line = tube_centreline(cfg)
    if cfg.tube.wall_layers:
        mesh, cell_tags, facet_tags = layered_u_tube(cfg, line, section_breaks(cfg, line), comm)
        return _refined(Domain(mesh, cell_tags, facet_tags, line, cfg.kind, cfg), cfg)
    folder = mesh_dir() / mesh_key(cfg)
    if use_cache and cache.cached(folder):
        mesh, cell_tags, facet_tags = cache.read(folder, comm)
    else:
        mesh, cell_tags, facet_tags = gmsh_u_tube(cfg, line, comm)
        if use_cache:
            cache.write(folder, mesh, cell_tags, facet_tags, cfg)
            # Continue with the mesh as read back, so that the first run and every later run
            # (which read the cache) number cells and dofs alike: checkpoints rely on it.
            mesh, cell_tags, facet_tags = cache.read(folder, comm)
    return _refined(Domain(mesh, cell_tags, facet_tags, line, cfg.kind, cfg), cfg)


def _refined(domain: Domain, cfg: GeometryConfig) -> Domain:
    if cfg.refinements:
        domain.mesh, domain.cell_tags, domain.facet_tags = uniform(
            domain.mesh, domain.cell_tags, domain.facet_tags, cfg.refinements)
    return domain
