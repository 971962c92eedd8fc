"""Every dolfinx call whose spelling differs between 0.5.2 (Debian 12) and 0.9.0 (Debian 13).

Project code calls plain dolfinx for everything that is the same in both versions and these
wrappers for the rest; nothing else in the package looks at the dolfinx version. The
differences are listed, with how each was verified, in ``docs/compat.md``.
"""
from __future__ import annotations

import numpy as np
import dolfinx
import dolfinx.fem.petsc  # noqa: F401  (makes fem.petsc available on 0.5.2)
import ufl
from dolfinx import fem, geometry
from petsc4py import PETSc

# One feature flag: 0.5.2 has no fem.functionspace factory.
NEW_API = hasattr(fem, "functionspace")

if NEW_API:  # pragma: no cover - exercised inside the Debian 13 root
    import basix.ufl

DOLFINX_VERSION = dolfinx.__version__
scalar_type = getattr(dolfinx, "default_scalar_type", PETSc.ScalarType)


def element(mesh, family: str, degree: int, shape: tuple | None = None):
    """A UFL/basix element of ``family``/``degree`` with value ``shape`` on ``mesh``'s cell."""
    if NEW_API:
        return basix.ufl.element(family, mesh.topology.cell_name(), degree,
                                 shape=shape if shape else None)
    cell = mesh.ufl_cell()
    if not shape:
        return ufl.FiniteElement(family, cell, degree)
    if len(shape) == 1:
        return ufl.VectorElement(family, cell, degree, dim=shape[0])
    return ufl.TensorElement(family, cell, degree, shape=shape)


def function_space(mesh, family: str, degree: int, shape: tuple | None = None):
    """A (blocked, for vector ``shape``) Lagrange/DG space."""
    if NEW_API:
        return fem.functionspace(mesh, element(mesh, family, degree, shape))
    return fem.FunctionSpace(mesh, element(mesh, family, degree, shape))


def mixed_space(mesh, parts):
    """A mixed space from ``[(family, degree, shape), ...]``."""
    elements = [element(mesh, *part) for part in parts]
    if NEW_API:
        return fem.functionspace(mesh, basix.ufl.mixed_element(elements))
    return fem.FunctionSpace(mesh, ufl.MixedElement(elements))


def gmsh_initialize(gmsh) -> None:
    """``gmsh.initialize()`` without gmsh taking SIGINT, where it can be told not to: gmsh
    4.11 and later set SIGINT to its default action in ``initialize`` unless
    ``interruptible=False`` (and 4.13.1 never puts it back); 4.8 has no such argument and
    does it when its module is first imported, its ``finalize`` putting back the handler of
    that time (mesh/gmsh_build.py re-installs the run's handlers after both)."""
    import inspect
    if "interruptible" in inspect.signature(gmsh.initialize).parameters:
        gmsh.initialize(interruptible=False)
    else:
        gmsh.initialize()


def model_to_mesh(model, comm, rank: int = 0, gdim: int = 3):
    """gmsh model -> (mesh, cell_tags, facet_tags), ghosted by shared facet on both versions."""
    from dolfinx.io import gmshio
    if NEW_API:
        partitioner = dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet)
        mesh, cell_tags, facet_tags = gmshio.model_to_mesh(model, comm, rank, gdim=gdim,
                                                           partitioner=partitioner)[:3]
    else:
        mesh, cell_tags, facet_tags = gmshio.model_to_mesh(model, comm, rank, gdim=gdim)
    return mesh, cell_tags, facet_tags


def write_meshtags(xdmf, tags, mesh) -> None:
    if NEW_API:
        xdmf.write_meshtags(tags, mesh.geometry)
    else:
        xdmf.write_meshtags(tags)


#: package option (PETSc options database, not prefixed): the C compiler flags of the
#: JIT-compiled form kernels, e.g. ``-jit_cflags "-O3 -march=native"``; dolfinx's default
#: is "-O2 -g0". The flags are part of the JIT cache key, so each set compiles once.
JIT_CFLAGS_OPTION = "jit_cflags"


def form(expr):
    """``fem.form(expr)`` with the kernels compiled with the ``-jit_cflags`` option's flags
    (dolfinx's defaults without it)."""
    opts = PETSc.Options()
    if not opts.hasName(JIT_CFLAGS_OPTION):
        return fem.form(expr)
    flags = opts.getString(JIT_CFLAGS_OPTION).split()
    if NEW_API:
        return fem.form(expr, jit_options={"cffi_extra_compile_args": flags})
    return fem.form(expr, jit_params={"cffi_extra_compile_args": flags})


def has_vtx() -> bool:
    """Whether this dolfinx writes VTX (ADIOS2) files: ``dolfinx.io.VTXWriter`` exists only in
    a dolfinx built with ADIOS2 (Debian 13's 0.9; not Debian 12's 0.5.2)."""
    import dolfinx.io
    return hasattr(dolfinx.io, "VTXWriter")


def vtx_writer(comm, path, functions):
    """A VTX writer (``write(t)``, ``close()``) of ``functions``, all on one Lagrange element,
    into the folder ``path`` (``.bp``). The BP4 engine: ParaView's ADIOS2VTXReader reads it
    in every version that has the reader (BP5, ADIOS2's newer default, only in recent ones).
    Only call where :func:`has_vtx`."""
    from dolfinx.io import VTXWriter  # pragma: no cover - exercised inside the Debian 13 root
    return VTXWriter(comm, str(path), list(functions), engine="BP4")


def petsc_vec(u: fem.Function) -> PETSc.Vec:
    """The ghosted PETSc vector behind a Function."""
    return u.x.petsc_vec if NEW_API else u.vector


def apply_lifting(b, forms, bcs, x0=None, scale: float = 1.0) -> None:
    # Positional: 0.5.2 calls the factor ``scale``, 0.9 ``alpha``.
    fem.petsc.apply_lifting(b, forms, bcs, [] if x0 is None else x0, scale)


def set_bc(b, bcs, x0=None, scale: float = 1.0) -> None:
    fem.petsc.set_bc(b, bcs, x0, scale)


def as_array2d(adjacency) -> np.ndarray:
    """geometry.dofmap / dofmap.list as a 2-D array (AdjacencyList in 0.5.2)."""
    if isinstance(adjacency, np.ndarray):
        return adjacency
    return adjacency.array.reshape(-1, adjacency.offsets[1] - adjacency.offsets[0])


def bb_tree(mesh, dim: int | None = None):
    dim = mesh.topology.dim if dim is None else dim
    if NEW_API:
        return geometry.bb_tree(mesh, dim)
    return geometry.BoundingBoxTree(mesh, dim)


def colliding_cells(mesh, tree, points: np.ndarray):
    """For each of ``points`` (N, 3), a cell that contains it on this rank, or -1."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if NEW_API:
        candidates = geometry.compute_collisions_points(tree, points)
    else:
        candidates = geometry.compute_collisions(tree, points)
    colliding = geometry.compute_colliding_cells(mesh, candidates, points)
    cells = np.full(len(points), -1, dtype=np.int32)
    for i in range(len(points)):
        links = colliding.links(i)
        if len(links):
            cells[i] = links[0]
    return cells


def versions() -> dict:
    return {"dolfinx": DOLFINX_VERSION,
            "petsc": ".".join(str(v) for v in PETSc.Sys.getVersion()),
            "petsc4py": __import__("petsc4py").__version__,
            "ufl": ufl.__version__}


def create_mesh(comm, cells: np.ndarray, x: np.ndarray, cell_name: str):
    """A degree-1 mesh from vertex coordinates ``x`` (n, gdim) and ``cells`` (given on one
    rank, empty arrays elsewhere), ghosted by shared facet on both versions."""
    gdim = x.shape[1]
    cells = np.asarray(cells, dtype=np.int64)
    if NEW_API:
        domain = ufl.Mesh(basix.ufl.element("Lagrange", cell_name, 1, shape=(gdim,)))
        partitioner = dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet)
        return dolfinx.mesh.create_mesh(comm, cells, x, domain, partitioner=partitioner)
    domain = ufl.Mesh(ufl.VectorElement("Lagrange", ufl.Cell(cell_name, geometric_dimension=gdim),
                                        1, dim=gdim))
    return dolfinx.mesh.create_mesh(comm, cells, x, domain,
                                    ghost_mode=dolfinx.mesh.GhostMode.shared_facet)


def orthonormalize(vectors) -> None:
    """Modified Gram-Schmidt, in place, on PETSc vectors of one layout: 0.5.2's
    ``dolfinx.la.orthonormalize`` (VecDot, VecAXPY, VecNormalize on the PETSc vectors).
    0.9's takes ``dolfinx.la.Vector`` and reduces in C++ (std::transform_reduce dots, x / |x|),
    which rounds differently from PETSc (up to 1 ulp in about 45 % of the entries of the
    rigid-body modes) and moves the Krylov count of the default BoomerAMG fieldsplit, which
    uses the near-nullspace; so on 0.9 the same PETSc operations as 0.5.2's helper are
    spelled out here (docs/compat.md)."""
    if not NEW_API:
        from dolfinx import la
        la.orthonormalize(vectors)
        return
    for i, x in enumerate(vectors):  # pragma: no cover - exercised inside the Debian 13 root
        for y in vectors[:i]:
            x.axpy(-x.dot(y), y)
        x.normalize()


def meshtags_from_input(mesh, dim: int, entities: np.ndarray, values: np.ndarray):
    """MeshTags of ``mesh`` from entities given by the input indices of their nodes (any rank
    may hold any entity; each entity once over all ranks), as gmshio does it."""
    entities = np.ascontiguousarray(entities, dtype=np.int64).reshape(-1, dim + 1)
    values = np.ascontiguousarray(values, dtype=np.int32)
    if NEW_API:  # pragma: no cover - exercised inside the Debian 13 root
        from dolfinx.graph import adjacencylist
        from dolfinx.io.utils import distribute_entity_data
        local, local_values = distribute_entity_data(mesh, dim, entities, values)
        adjacency = adjacencylist(local)
    else:
        local, local_values = dolfinx.cpp.io.distribute_entity_data(mesh._mesh, dim, entities,
                                                                    values)
        adjacency = dolfinx.cpp.graph.AdjacencyList_int32(local)
    mesh.topology.create_connectivity(dim, 0)
    mesh.topology.create_connectivity(dim, mesh.topology.dim)
    return dolfinx.mesh.meshtags_from_entities(mesh, dim, adjacency,
                                               local_values.astype(np.int32, copy=False))


def form_kernels(form) -> list:
    """``[(integral type, subdomain id, tabulate_tensor address, needs facet permutations)]``
    of a compiled form's integrals (type 0 cell, 1 exterior facet, 2 interior facet): the
    generated UFCx struct lists them by type through functions in 0.5.2 and through one
    offset table in 0.9."""
    import cffi
    address = cffi.FFI().cast
    ufcx = form.ufcx_form
    if NEW_API:  # pragma: no cover - exercised inside the Debian 13 root
        offsets = ufcx.form_integral_offsets
        found = [(t, ufcx.form_integral_ids[i], ufcx.form_integrals[i])
                 for t in range(3) for i in range(offsets[t], offsets[t + 1])]
    else:
        found = [(t, ufcx.integral_ids(t)[i], ufcx.integrals(t)[i])
                 for t in range(3) for i in range(ufcx.num_integrals(t))]
    return [(t, int(i), int(address("uintptr_t", integral.tabulate_tensor_float64)),
             bool(integral.needs_facet_permutations)) for t, i, integral in found]


def form_cpp(form):
    """The C++ form (whose ``domains``, ``integral_ids`` and packing the assemblers use): 0.9
    wraps it, 0.5.2's Python form is one."""
    return getattr(form, "_cpp_object", form)
