"""Meshes: the tagged domains the models live on.

* :mod:`~parallel_gut.mesh.tags` -- facet and cell tags (the one source);
* :mod:`~parallel_gut.mesh.centreline` -- arc length and local frame along the tract;
* :mod:`~parallel_gut.mesh.domain` -- :class:`Domain` (mesh, tags, centreline), GeometryError;
* :mod:`~parallel_gut.mesh.u_tube` -- the gmsh U-tube; :mod:`~parallel_gut.mesh.slab` -- the slab;
* :mod:`~parallel_gut.mesh.cache` -- the XDMF mesh cache (:func:`mesh_dir`, :func:`mesh_key`);
* :mod:`~parallel_gut.mesh.geometry` -- :func:`build`: the domain a GeometryConfig describes;
* :mod:`~parallel_gut.mesh.estimate` -- the mesh's cells and memory, estimated before meshing.
"""
from parallel_gut.mesh.cache import mesh_dir, mesh_key
from parallel_gut.mesh.domain import Domain, GeometryError
from parallel_gut.mesh.geometry import build
from parallel_gut.mesh.tags import (CONTACT_1, CONTACT_2, END_DISTAL, END_PROXIMAL, FACET_NAMES,
                                    LUMEN, OUTER, ZONE_ID)
from parallel_gut.mesh.u_tube import tube_centreline

__all__ = ["build", "Domain", "GeometryError", "mesh_dir", "mesh_key", "tube_centreline",
           "END_PROXIMAL", "END_DISTAL", "CONTACT_1", "CONTACT_2", "OUTER", "LUMEN",
           "FACET_NAMES", "ZONE_ID"]
