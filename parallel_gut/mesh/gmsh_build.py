"""A gmsh model built on rank 0 and distributed: the one place that runs gmsh collectively.

An exception inside the model builder is caught on rank 0 and reported on every rank as a
:class:`GeometryError` (a rank that raised inside a collective would hang the others).
"""
from __future__ import annotations

from parallel_gut import compat
from parallel_gut.mesh.domain import GeometryError


def build_on_rank0(comm, name: str, build, what: str, gdim: int = 3):
    """(mesh, cell_tags, facet_tags) of the gmsh model ``build()`` makes on rank 0 (model
    ``name``), distributed on ``comm``; ``what`` names the geometry in the error."""
    import gmsh
    error = None
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add(name)
    try:
        if comm.rank == 0:
            build()
    except Exception as exc:  # reported on every rank below, never raised inside a collective
        error = f"gmsh failed to build the {what}: {exc}"
    error = comm.bcast(error, root=0)
    if error:
        gmsh.finalize()
        raise GeometryError(error)
    mesh, cell_tags, facet_tags = compat.model_to_mesh(gmsh.model, comm, 0, gdim=gdim)
    gmsh.finalize()
    return mesh, cell_tags, facet_tags
