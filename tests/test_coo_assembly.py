"""The Jacobian through PETSc's COO assembly (solvers/coo_assembly.py) equals dolfinx's own
assembly: on the mechanics' mixed spaces (P1-P1 and P2-P1, cell and Robin-spring facet
integrals, clamped ends), on 1 and 2 ranks; a pattern grown by the contact tangent keeps its
nonzeros; forms it cannot take are named and left to dolfinx."""
from __future__ import annotations

import tempfile

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem.petsc  # noqa: F401
from parallel_gut import compat, config
from parallel_gut.contact.tangent import merge_pattern
from parallel_gut.mechanics import Mechanics
from parallel_gut.mesh import build as build_domain
from parallel_gut.solvers import coo_assembly


def _mechanics(element: str) -> Mechanics:
    geometry = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=4.0, width_cm=1.0, cells_along=8, cells_across=2))
    cfg = config.MechanicsConfig()
    cfg.element = element
    mech = Mechanics(build_domain(geometry, MPI.COMM_WORLD), cfg)
    # a state away from the reference, so that every term (fibres switched on and off, the
    # pressure, the springs) is nonzero and nonlinear: the same on any partition
    mech.state.sub(0).interpolate(lambda p: np.vstack([0.05 * np.sin(2.0 * p[0]) * p[1],
                                                       0.03 * np.cos(3.0 * p[2]) + 0.02 * p[0],
                                                       -0.04 * p[0] * p[2]]))
    mech.state.sub(1).interpolate(lambda p: 0.5 * np.sin(p[0]) + 0.1 * p[1])
    mech.state.x.scatter_forward()
    return mech


def _dolfinx_matrix(mech) -> PETSc.Mat:
    a, bcs = mech.problem.a, mech.problem.bcs
    A = fem.petsc.create_matrix(a)
    fem.petsc.assemble_matrix(A, a, bcs=bcs)
    A.assemble()
    return A


def _difference(A, B) -> float:
    D = A.copy()
    D.axpy(-1.0, B, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
    return D.norm(PETSc.NormType.FROBENIUS) / B.norm(PETSc.NormType.FROBENIUS)


@pytest.mark.mpi
@pytest.mark.parametrize("element", ["P1-P1", "P2-P1"])
def test_coo_jacobian_equals_dolfinx_assembly(element):
    """The same matrix to round-off, Dirichlet rows and columns (zero, 1 on the diagonal)
    included; the form has the cell and the Robin springs' facet integral; a second
    assembly at another state is again equal (the values are replaced, not added)."""
    mech = _mechanics(element)
    problem = mech.problem
    kinds = {kind for kind, *_ in compat.form_kernels(problem.a)}
    assert kinds == {coo_assembly.CELL, coo_assembly.EXTERIOR_FACET}
    assert problem.jacobian_assembly == "coo" and problem.bcs
    coo = coo_assembly.COOAssembler(problem.a, mech.W, problem.bcs)
    A = fem.petsc.create_matrix(problem.a)
    for scale in (1.0, 0.5):
        mech.state.x.array[:] *= scale
        coo.assemble(A)
        A.assemble()
        B = _dolfinx_matrix(mech)
        assert _difference(A, B) < 1e-13
        assert A.getInfo()["nz_used"] == B.getInfo()["nz_used"]
    bc_rows = mech.spaces.global_indices(
        np.concatenate([bc.dof_indices()[0] for bc in problem.bcs]))
    start, end = A.getOwnershipRange()
    row = int(next(iter(r for r in bc_rows if start <= r < end), -1))
    if row >= 0:       # a clamped row: the identity's
        cols, vals = A.getRow(row)
        assert np.allclose(vals[cols != row], 0.0) and vals[cols == row][0] == 1.0


@pytest.mark.mpi
def test_a_pattern_grown_by_the_contact_tangent_is_kept():
    """The contact tangent adds couplings outside the form's pattern (merge_pattern replaces
    the matrix storage, and with it PETSc's COO map): the next COO assembly keeps those
    entries, as zeros, and the form's part still equals dolfinx's."""
    mech = _mechanics("P1-P1")
    problem = mech.problem
    A = fem.petsc.create_matrix(problem.a)
    coo = coo_assembly.COOAssembler(problem.a, mech.W, problem.bcs)
    coo.assemble(A)
    A.assemble()
    nnz = A.getInfo()["nz_used"]
    # one coupling between the first and the last owned row: far apart on the slab
    start, end = A.getOwnershipRange()
    C = PETSc.Mat().createAIJ(A.getSizes(), nnz=2, comm=A.getComm())
    C.setValue(start, end - 1, 3.0)
    C.setValue(end - 1, start, 3.0)
    C.assemble()
    outside = end - 1 not in A.getRow(start)[0]
    assert A.getComm().tompi4py().allreduce(outside, op=MPI.LOR)
    merge_pattern(A, C)
    grown = A.getInfo()["nz_used"]
    assert grown > nnz
    coo.assemble(A)
    A.assemble()
    assert A.getInfo()["nz_used"] == grown
    assert A.getValue(start, end - 1) == 0.0
    assert _difference(A, _dolfinx_matrix(mech)) < 1e-13


def test_forms_it_cannot_take_are_named_and_left_to_dolfinx():
    """A blocked (vector) space and an interior-facet integral: COO assembly says why not,
    and a solver on such a form keeps dolfinx's assembly."""
    from dolfinx import mesh as dmesh
    from parallel_gut.solvers.snes import SNESProblem
    domain = dmesh.create_unit_cube(MPI.COMM_WORLD, 2, 2, 2)
    V = compat.function_space(domain, "Lagrange", 1, (3,))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    assert "block size 3" in coo_assembly.unsupported(
        compat.form(ufl.inner(u, v) * ufl.dx), V)
    Q = compat.function_space(domain, "Lagrange", 1)
    p, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
    assert "interior-facet" in coo_assembly.unsupported(
        compat.form(p * q * ufl.dx + ufl.avg(p) * ufl.avg(q) * ufl.dS), Q)
    state = fem.Function(V)
    problem = SNESProblem(ufl.inner(state, v) * ufl.dx, state, prefix="coo_test_")
    assert problem.jacobian_assembly.startswith("dolfinx (the space has block size 3")


def test_the_loop_is_built_in_the_temporary_directory_where_the_cache_cannot_be_written(
        tmp_path, monkeypatch):
    """A cache directory that cannot be made (here: under a file; on a cluster, a read-only
    home) leaves the loop to the temporary directory: it is built and loaded from there."""
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    lib = coo_assembly._loop_library()
    built = list((tmp_path / "tmp").glob("parallel_gut-*/element_tensors-*.so"))
    assert len(built) == 1 and lib._name == str(built[0])
