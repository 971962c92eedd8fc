"""The mechanics Jacobian of the default mesentery scene through the COO assembly
(solvers/coo_assembly.py: the kernels' cell and facet matrices in one compiled loop, then
one MatSetValuesCOO) against dolfinx's assembly (MatSetValuesLocal of each cell matrix):

    .venv/bin/python tests/regression/coo_insertion.py [KEY=VALUE ...]   # or mpirun -n 2

(KEY=VALUE: config overrides, e.g. mechanics.element=P2-P1 mechanics.quadrature_degree=2)

prints, per rank: the cells, the COO entries, the first COO assembly (with its one-off
MatSetPreallocationCOO), then the mean of 10 calls after one untimed call of: dolfinx's
Jacobian, the COO one, its two parts (the kernels' loop; MatSetValuesCOO), and the two
matrices' relative difference (Frobenius), at a state away from the reference, and the
peak resident memory before and after the COO assembler's first call."""
import ctypes
import resource
import sys
import time

import dolfinx.fem.petsc  # noqa: F401  (fem.petsc)
import numpy as np
from dolfinx import cpp as _cpp
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat, config
from parallel_gut.mechanics import Mechanics
from parallel_gut.mesh import build as build_domain
from parallel_gut.solvers.coo_assembly import COOAssembler

cfg = config.load("mesentery", ["output.fields=false", *sys.argv[1:]])
domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
mech = Mechanics(domain, cfg.mechanics)
state = mech.state
state.x.array[:] = 0.01 * np.sin(0.37 * np.arange(len(state.x.array)))
state.x.scatter_forward()
a, bcs = mech.problem.a, mech.problem.bcs


def mean_time(f, k=10):
    f()
    MPI.COMM_WORLD.barrier()
    t0 = time.perf_counter()
    for _ in range(k):
        f()
    return (time.perf_counter() - t0) / k


reference = fem.petsc.create_matrix(a)


def dolfinx_jacobian():
    reference.zeroEntries()
    fem.petsc.assemble_matrix(reference, a, bcs=bcs)
    reference.assemble()


dolfinx_jacobian()


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


rss_before = peak_rss_mib()
A = fem.petsc.create_matrix(a)
coo = COOAssembler(a, mech.W, bcs)
t0 = time.perf_counter()
coo.assemble(A)
first = time.perf_counter() - t0
rss_after = peak_rss_mib()


def coo_jacobian():
    coo.assemble(A)
    A.assemble()


cpp = compat.form_cpp(a)
coefficients = _cpp.fem.pack_coefficients(cpp)
constants = np.ascontiguousarray(_cpp.fem.pack_constants(cpp), dtype=np.float64)
values = np.zeros(sum(len(i.cells) for i in coo.integrals) * coo.size)


def kernels():      # the assembler's loop, on its own
    offset = 0
    for integral in coo.integrals:
        w = coefficients[integral.key]
        facets = integral.local_facets
        coo._loop.element_tensors(integral.kernel, len(integral.cells), coo.size,
                                  w.ctypes.data, w.shape[1], constants.ctypes.data,
                                  integral.x.ctypes.data, integral.x.shape[1],
                                  None if facets is None else facets.ctypes.data,
                                  values[offset:].ctypes.data)
        offset += len(integral.cells) * coo.size


def set_values():   # MatSetValuesCOO of the assembler's values, on its own
    coo._petsc.MatSetValuesCOO(ctypes.c_void_p(A.handle), coo._values.ctypes.data,
                               PETSc.InsertMode.INSERT_VALUES)


t_dolfinx, t_coo = mean_time(dolfinx_jacobian), mean_time(coo_jacobian)
t_kernels, t_set = mean_time(kernels), mean_time(set_values)
coo_jacobian()
D = A.copy()
D.axpy(-1.0, reference, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
difference = D.norm(PETSc.NormType.FROBENIUS) / reference.norm(PETSc.NormType.FROBENIUS)
print(f"rank {MPI.COMM_WORLD.rank}/{MPI.COMM_WORLD.size}: cells "
      f"{domain.mesh.topology.index_map(3).size_local}, COO entries {len(coo._values)}: "
      f"first COO assembly {first:.3f} s; dolfinx Jacobian {t_dolfinx:.4f} s, COO Jacobian "
      f"{t_coo:.4f} s ({t_dolfinx / t_coo:.2f}x; kernels {t_kernels:.4f} s, "
      f"MatSetValuesCOO {t_set:.4f} s); relative difference {difference:.1e}; peak RSS "
      f"{rss_before:.0f} -> {rss_after:.0f} MiB", flush=True)
