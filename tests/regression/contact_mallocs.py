"""What the first contact tangent costs the Jacobian (docs/contact.md, issue 23's note):

    .venv/bin/python tests/regression/contact_mallocs.py [--degree 2]

Two blocks pressed together (the pressed-blocks problem of tests/test_contact.py, 3-D,
P1 or P2); every ``contact.tangent.add_into`` call prints the Jacobian's mallocs, used and
allocated nonzeros before and after, and its wall time. The partner coupling lies outside
the Jacobian's preallocation, so the first insertion reallocates row by row."""
import argparse
import time

from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut.config import ContactConfig
from parallel_gut.contact import tangent
from parallel_gut.mechanics.linear_elasticity import ElasticContactProblem
from parallel_gut.mesh.blocks import BOTTOM, FOUNDATION, SIDES, TOP, UPPER, two_blocks_mesh

parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
parser.add_argument("--degree", type=int, default=2)
degree = parser.parse_args().degree
comm = MPI.COMM_WORLD
mesh, ct, ft = two_blocks_mesh(comm, 3, (8, 8, 4), (9, 7, 4), gap=0.05, height=1.0)
top = fem.Constant(mesh, PETSc.ScalarType(-0.1))
bcs = [(BOTTOM, 2, 0.0), (TOP, 2, top), (SIDES, 0, 0.0), (SIDES, 1, 0.0), (TOP, 0, 0.0),
       (TOP, 1, 0.0)]
problem = ElasticContactProblem(mesh, ct, ft, {UPPER: (1000.0, 0.3), FOUNDATION: (3000.0, 0.25)},
                                bcs, ContactConfig(), stiffness_kPa=1000.0, degree=degree)
plain_add_into = tangent.add_into


def timed_add_into(A, C):
    before = A.getInfo()
    t0 = time.perf_counter()
    plain_add_into(A, C)
    wall = time.perf_counter() - t0
    after = A.getInfo()
    if comm.rank == 0:
        print(f"add_into: mallocs {before['mallocs']:.0f} -> {after['mallocs']:.0f}, nonzeros "
              f"used {before['nz_used']:.0f} -> {after['nz_used']:.0f} (allocated "
              f"{after['nz_allocated']:.0f}), {wall:.4f} s", flush=True)


tangent.add_into = timed_add_into
info = problem.solve_step()
if comm.rank == 0:
    print(f"P{degree}: {info['newton_its']} Newton iterations, converged {info['converged']}")
