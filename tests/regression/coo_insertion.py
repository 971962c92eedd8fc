"""What inserting the mechanics Jacobian's cell matrices would cost through PETSc's COO
assembly (MatSetPreallocationCOO once per pattern, MatSetValuesCOO per Jacobian) against
dolfinx's MatSetValuesLocal path, on the default mesentery scene's mixed space:

    .venv/bin/python tests/regression/coo_insertion.py            # or under mpirun -n 2

prints the cells, the COO entries (16 x 16 per cell), the one-off COO preallocation, one
MatSetValuesCOO of that many values, the dolfinx assembly of a mass matrix on the same space
(its insertion with a trivial kernel) and of the Jacobian, each the mean of 5 after one
untimed call. Neither petsc4py 3.18 (Debian 12) nor 3.22 (Debian 13) wraps the COO calls,
so they are called from libpetsc through ctypes. The values are random: this measures the
insertion only, not a way to get the cell matrices (docs/mechanics.md)."""
import ctypes
import ctypes.util
import time

import dolfinx.fem.petsc  # noqa: F401  (fem.petsc)
import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat, config
from parallel_gut.mechanics import Mechanics
from parallel_gut.mesh import build as build_domain

INSERT_VALUES = 1   # PETSc's InsertMode: the COO entries of one (i, j) are summed, then set

cfg = config.load("mesentery", ["output.fields=false"])
domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
mech = Mechanics(domain, cfg.mechanics)
W = mech.state.function_space
n_cells = domain.mesh.topology.index_map(3).size_local
dofmap = W.dofmap.list
cell_dofs = np.asarray(getattr(dofmap, "array", dofmap)).reshape(-1, 16)[:n_cells]
index_map = W.dofmap.index_map
to_global = index_map.local_to_global(
    np.arange(index_map.size_local + index_map.num_ghosts, dtype=np.int32))[cell_dofs]
rows = np.repeat(to_global, 16, axis=1).ravel().astype(PETSc.IntType)
cols = np.tile(to_global, (1, 16)).ravel().astype(PETSc.IntType)

lib = ctypes.CDLL(ctypes.util.find_library("petsc_real") or ctypes.util.find_library("petsc"))
A = PETSc.Mat().create(MPI.COMM_WORLD)
A.setSizes(((index_map.size_local, PETSc.DECIDE), (index_map.size_local, PETSc.DECIDE)))
A.setType("aij")
handle = ctypes.c_void_p(A.handle)
t0 = time.perf_counter()
assert lib.MatSetPreallocationCOO(handle, ctypes.c_int64(len(rows)),
                                  rows.ctypes.data_as(ctypes.c_void_p),
                                  cols.ctypes.data_as(ctypes.c_void_p)) == 0
preallocation = time.perf_counter() - t0
values = np.random.default_rng(0).random(len(rows))


def mean_time(f, k=5):
    f()
    t0 = time.perf_counter()
    for _ in range(k):
        f()
    return (time.perf_counter() - t0) / k


def coo():
    assert lib.MatSetValuesCOO(handle, values.ctypes.data_as(ctypes.c_void_p),
                               ctypes.c_int(INSERT_VALUES)) == 0


def into(matrix, form):
    def assemble():
        matrix.zeroEntries()
        fem.petsc.assemble_matrix(matrix, form)
        matrix.assemble()
    return assemble


du, v = ufl.TrialFunction(W), ufl.TestFunction(W)
mass = compat.form(ufl.inner(du, v) * ufl.dx(metadata={"quadrature_degree": 2}))
jacobian = compat.form(mech.forms.jacobian)
line = (f"rank {MPI.COMM_WORLD.rank}/{MPI.COMM_WORLD.size}: cells {n_cells}, COO entries "
        f"{len(rows)}: preallocation {preallocation:.4f} s, MatSetValuesCOO "
        f"{mean_time(coo):.4f} s, dolfinx mass (insertion + trivial kernel) "
        f"{mean_time(into(fem.petsc.create_matrix(mass), mass)):.4f} s, dolfinx Jacobian "
        f"{mean_time(into(fem.petsc.create_matrix(jacobian), jacobian)):.4f} s")
print(line, flush=True)
