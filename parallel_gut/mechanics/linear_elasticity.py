"""Small-strain linear elasticity, one material per cell tag, with self-contact.

    sigma = lambda tr(eps) I + 2 mu eps,   eps = sym(grad u),

on a vector space V (P1 or P2), Dirichlet conditions per facet tag, and the unbiased penalty
contact of :class:`parallel_gut.contact.SelfContact` between two tagged surfaces. Newton is
:class:`parallel_gut.solvers.snes.SNESProblem` (prefix ``hertz_`` by default; MUMPS LU);
the contact takes part through the SNES hooks of :func:`parallel_gut.contact.snes_hooks`
(search per Newton iteration with ``update = "newton"``, partner refresh and partner
tangent with ``partner_tangent``) and a load step is :mod:`parallel_gut.contact.loop`'s
pairing rounds and Uzawa loop. The solver of the Hertz benchmark and of the contact tests.
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.config import ContactConfig
from parallel_gut.contact import SelfContact, snes_hooks, solve_with_contact
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2
from parallel_gut.mechanics.solver import DIRECT_LU
from parallel_gut.solvers.snes import SNESProblem

#: the relative and absolute residual tolerance of the pairing test (see contact.loop)
PAIRING_RTOL, PAIRING_ATOL = 1e-9, 1e-9


def lame(E, nu):
    """(lambda, mu) [kPa]; plane strain uses the 3-D constants directly."""
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


class ElasticContactProblem:
    """Linear elasticity (one material per cell tag) with unbiased penalty contact.

    ``materials``: {cell_tag: (E_kPa, nu)}; ``dirichlet``: [(facet_tag, component or None,
    value)], value a float or fem.Constant (component None: all components, value a float);
    the contact is :class:`SelfContact` with ``contact_cfg`` (``timer`` goes to it);
    ``tie_region(X) -> bool`` (X: node coordinates, (n, gdim)) ties the contact points it
    flags (:meth:`SelfContact.tie`, K_tie from ``contact_cfg``). One load step is solved by
    :meth:`solve_step`."""

    def __init__(self, mesh, cell_tags, facet_tags, materials: dict, dirichlet: list,
                 contact_cfg: ContactConfig, stiffness_kPa: float, degree: int = 1,
                 prefix: str = "hertz_", surface_tags=(CONTACT_1, CONTACT_2),
                 cell_size_cm=None, petsc_options: dict | None = None, timer=None,
                 tie_region=None):
        self.mesh, self.comm, self.facet_tags = mesh, mesh.comm, facet_tags
        self.gdim = gdim = mesh.geometry.dim
        self.contact_cfg = contact_cfg
        self.V = V = compat.function_space(mesh, "Lagrange", degree, (gdim,))
        self.u = fem.Function(V, name="displacement")
        self.lam, self.mu = self._lame_fields(cell_tags, materials)
        self.bcs, self.bc_dofs = self._dirichlet(dirichlet)

        self.contact = SelfContact(mesh, facet_tags, surface_tags, V, contact_cfg,
                                   stiffness_kPa, cell_size_cm, timer=timer)
        if tie_region is not None:
            self.contact.tie(tie_region(V.tabulate_dof_coordinates()[:, :gdim]))
        v = ufl.TestFunction(V)
        eps = lambda w: ufl.sym(ufl.grad(w))  # noqa: E731
        sigma = 2 * self.mu * eps(self.u) + self.lam * ufl.tr(eps(self.u)) * ufl.Identity(gdim)
        self.sigma = sigma
        self.internal = ufl.inner(sigma, eps(v)) * ufl.dx
        residual = self.internal + self.contact.residual(self.u, v)
        owned = self.bc_dofs[self.bc_dofs < V.dofmap.index_map.size_local * gdim]
        bc_global = V.dofmap.index_map.local_range[0] * gdim + owned if len(owned) else None
        defaults = {"snes_linesearch_type": "basic", "snes_rtol": 1e-10, "snes_atol": 1e-9,
                    "snes_stol": 0.0, "snes_max_it": 60, **DIRECT_LU,
                    **(petsc_options or {})}
        self.problem = SNESProblem(residual, self.u, self.bcs, prefix=prefix, defaults=defaults,
                                   **snes_hooks(self.contact, lambda: self.u, self.u,
                                                bc_global=bc_global))
        self._internal_form = fem.form(self.internal)

    def _lame_fields(self, cell_tags, materials):
        DG0 = compat.function_space(self.mesh, "DG", 0)
        lam, mu = fem.Function(DG0), fem.Function(DG0)
        for tag, (E, nu) in materials.items():
            cells = cell_tags.find(tag)
            lam.x.array[cells], mu.x.array[cells] = lame(E, nu)
        lam.x.scatter_forward()
        mu.x.scatter_forward()
        return lam, mu

    def _dirichlet(self, dirichlet):
        V, mesh, gdim = self.V, self.mesh, self.gdim
        fdim = mesh.topology.dim - 1
        bcs, bc_dofs = [], []
        for tag, comp, value in dirichlet:
            facets = self.facet_tags.find(tag)
            if comp is None:
                dofs = fem.locate_dofs_topological(V, fdim, facets)
                bc = fem.dirichletbc(np.full(gdim, float(value), dtype=PETSc.ScalarType), dofs, V)
            else:
                dofs = fem.locate_dofs_topological(V.sub(comp), fdim, facets)
                const = value if isinstance(value, fem.Constant) else \
                    fem.Constant(mesh, PETSc.ScalarType(value))
                bc = fem.dirichletbc(const, dofs, V.sub(comp))
            bcs.append(bc)
            bc_dofs.append(bc.dof_indices()[0])
        return bcs, (np.unique(np.concatenate(bc_dofs)) if bc_dofs else np.zeros(0, np.int32))

    def solve_step(self) -> dict:
        """Solve the current load step (:func:`parallel_gut.contact.solve_with_contact`);
        returns Newton iterations, solves, Uzawa iterations and their step sizes, whether the
        last solve converged with a consistent pairing and whether the multipliers did."""
        res = solve_with_contact(self.contact, self.problem.solve, self.problem.residual_norm,
                                 lambda: self.u, PAIRING_RTOL, PAIRING_ATOL)
        if not res.solved:
            # the failed solve restored u, but the pairing is that of a rejected iterate
            # (searches per iteration, partner refreshes): diagnostics describe u again
            self.contact.update(self.u)
        return {"newton_its": res.newton_its, "solves": res.pairing_rounds,
                "al_iterations": res.outer_iterations,
                "converged": res.solved and res.consistent, "al_converged": res.al_converged,
                "al_history": res.al_history}

    def reaction(self, tag: int) -> np.ndarray:
        """Discrete reaction force on the Dirichlet dofs of facet ``tag``: the sum of the
        internal-force vector there (per unit thickness in 2-D) [kPa cm^(d-1)]."""
        b = fem.petsc.assemble_vector(self._internal_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fdim = self.mesh.topology.dim - 1
        dofs = fem.locate_dofs_topological(self.V, fdim, self.facet_tags.find(tag))
        dofs = dofs[dofs < self.V.dofmap.index_map.size_local]
        arr = b.array_r.reshape(-1, self.gdim)
        local = arr[dofs].sum(axis=0)
        total = np.empty_like(local)
        self.comm.Allreduce(local, total, op=MPI.SUM)
        b.destroy()
        return total
