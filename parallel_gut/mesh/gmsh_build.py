"""A gmsh model built on rank 0 and distributed: the one place that runs gmsh collectively.

An exception inside the model builder is caught on rank 0 and reported on every rank as a
:class:`GeometryError` (a rank that raised inside a collective would hang the others).

gmsh takes SIGINT from its caller (on import in 4.8, in ``initialize`` in 4.11+), which would
let a Ctrl-C kill a run that is meant to stop cleanly (parallel_gut/io/signals.py): gmsh is
imported (:func:`gmsh_module`) and run (:func:`session`) here with the run's stop handlers
put back after each of those steps.
"""
from __future__ import annotations

from contextlib import contextmanager

from parallel_gut import compat
from parallel_gut.io import signals
from parallel_gut.mesh.domain import GeometryError


def gmsh_module():
    """The gmsh module, the run's stop-signal handlers kept (gmsh 4.8 sets SIGINT to its
    default action when first imported)."""
    import gmsh
    signals.reassert()
    return gmsh


@contextmanager
def session():
    """gmsh initialised (terminal output off) for the block and finalised after it, the
    run's stop-signal handlers kept through both."""
    gmsh = gmsh_module()
    compat.gmsh_initialize(gmsh)
    signals.reassert()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        yield gmsh
    finally:
        gmsh.finalize()
        signals.reassert()


def build_on_rank0(comm, name: str, build, what: str, gdim: int = 3):
    """(mesh, cell_tags, facet_tags) of the gmsh model ``build()`` makes on rank 0 (model
    ``name``), distributed on ``comm``; ``what`` names the geometry in the error."""
    with session() as gmsh:
        gmsh.model.add(name)
        error = None
        try:
            if comm.rank == 0:
                build()
        except Exception as exc:  # reported on every rank below, never inside a collective
            error = f"gmsh failed to build the {what}: {exc}"
        error = comm.bcast(error, root=0)
        if error:
            raise GeometryError(error)
        return compat.model_to_mesh(gmsh.model, comm, 0, gdim=gdim)


def add_surface_groups(groups: dict, names: dict) -> None:
    """One physical group per facet tag of ``groups`` {tag: [surfaces]} (rank 0, inside a
    builder); a tag with no surface is a :class:`GeometryError` naming it (``names``)."""
    import gmsh
    for tag, surfs in groups.items():
        if not surfs:
            raise GeometryError(f"no surface classified as {names[tag]}")
        gmsh.model.addPhysicalGroup(2, surfs, tag)


def generate_tets(size_max_cm: float) -> None:
    """Tetrahedra of at most ``size_max_cm``, sized by the background field (if any) rather
    than by points, boundaries or curvature; Delaunay 3-D, then optimised."""
    import gmsh
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", size_max_cm)
    gmsh.option.setNumber("Mesh.Algorithm3D", 1)
    gmsh.model.mesh.generate(3)
    gmsh.model.mesh.optimize("")
