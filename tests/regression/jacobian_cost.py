"""The cost of one mechanics Jacobian of a scene, split into its parts (docs/mechanics.md):

    .venv/bin/python tests/regression/jacobian_cost.py [--set KEY=VALUE ...]

prints the cells and dofs, the Jacobian assembly [s], the assembly of a mass matrix on the
same mixed space (the insertion of the cell matrices with a trivial kernel), the residual
assembly, and the Jacobian's cell integrals alone, its facet integrals alone and each facet
integral (by facet tag: mesh/tags.py) alone, each the mean of 5 after one untimed call, for
the mesentery scene."""
import sys
import time

import dolfinx.fem.petsc  # noqa: F401  (fem.petsc)
import ufl
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import config, compat
from parallel_gut.mechanics import Mechanics
from parallel_gut.mesh import build as build_domain

sets = [a for a in sys.argv[1:] if a != "--set"]
cfg = config.load("mesentery", ["output.fields=false"] + sets)
domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
mech = Mechanics(domain, cfg.mechanics)
mesh = domain.mesh
print("cells", mesh.topology.index_map(3).size_global, "dofs", mech.dofs())
forms = mech.forms
a = compat.form(forms.jacobian)
A = fem.petsc.create_matrix(a)
def t(f, n=5):
    f(); t0 = time.perf_counter()
    for _ in range(n): f()
    return (time.perf_counter() - t0) / n
def into_A(form):
    """Assembly of ``form`` into the Jacobian's matrix A (its pattern), as a callable."""
    def assemble():
        A.zeroEntries(); fem.petsc.assemble_matrix(A, form); A.assemble()
    return assemble
print("jacobian %.4f s" % t(into_A(a)))
W = mech.state.function_space
du, v = ufl.TrialFunction(W), ufl.TestFunction(W)
simple = compat.form(ufl.inner(du, v) * ufl.dx(metadata={"quadrature_degree": 2}))
print("mass on W (insertion + trivial kernel) %.4f s" % t(into_A(simple)))
L = compat.form(forms.residual)
b = fem.petsc.create_vector(L)
def res():
    with b.localForm() as l: l.set(0)
    fem.petsc.assemble_vector(b, L)
print("residual %.4f s" % t(res))
for kind in ("cell", "exterior_facet"):
    part = ufl.Form([i for i in forms.jacobian.integrals() if i.integral_type() == kind])
    if part.empty():
        continue
    print(f"jacobian, {kind} integrals only %.4f s" % t(into_A(compat.form(part))))
for i in forms.jacobian.integrals():
    if i.integral_type() != "exterior_facet":
        continue
    print("  facet integral on", i.subdomain_id(),
          "%.4f s" % t(into_A(compat.form(ufl.Form([i])))))
