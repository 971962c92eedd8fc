"""The adhesion's tie: springs between material points of the two facing walls.

An adhesion binds the facing walls of a band to each other (paper Sec. 4.5; docs/model.md,
"Zones and the adhesion"). :class:`MaterialTie` takes the points of the band that the search
pairs in the reference configuration (rest gap g_ref at most ``cfg.tie_gap_cm`` where given)
and keeps, for each, its *reference* partner: the same partner sub-facet and barycentric
weights for the whole run, so that the partner y = P (X + u) is a material point of the other
wall. Each tied point x = X + u then carries the vector spring, per unit reference area,

    t = -K_tie (x - y - r),       r = (X - Y) - g_min n_Y,

with Y, n_Y the reference partner and its normal and g_min = min g_ref over the band. At
rest, x - y - r = g_min n_Y: the springs draw the band's walls across the limbs' rest gap
into touch where they are closest and hold every other point at its rest offset from its
partner, across the walls (tension and compression) and along them (shear). The contact
penalty keeps touching points d_tol K0 / (K0 + K_tie) apart as before. The springs act on
the facets whose points are all tied (:meth:`MaterialTie._tied_cells`).

Why material points and vectors: a spring along the closest point's normal (the previous
tie) holds the walls together across the gap but lets them slide past each other, and
re-pairs each point with whatever part of the other wall is nearest; the band's walls slid by
half the healthy amount (issue 10). The rest offset r is fixed in space: the springs assume
the band's rotation stays small (its walls are tied to each other and the band is held by the
mesentery springs); a rotation theta costs a spurious force K_tie theta |r|.

Like the penalty, the tie is unbiased (both walls' points carry their own springs) and its
tangent has an own-side part (UFL: K_tie I) and a partner side -K_tie I P
(:class:`~parallel_gut.contact.tangent.PartnerTangent` with P fixed). Units: cm, kPa,
K_tie in kPa/cm.
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.contact.penalty import total_forces
from parallel_gut.contact.search import Pairing
from parallel_gut.contact.tangent import PartnerTangent


class MaterialTie:
    """Springs K_tie between the flagged contact points and their reference partners.

    ``pairing``: a search at u = 0 (:class:`~parallel_gut.contact.search.Pairing`);
    ``penalty``: the :class:`~parallel_gut.contact.penalty.Penalty` whose nodal fields
    hold that search (partner, normal, gap); ``tied_nodes`` (bool per local node of V,
    ghosts included): the band. Collective."""

    def __init__(self, surface, penalty, pairing: Pairing, tied_nodes, cfg, numbering, timer):
        self.surface, self.comm, self.gdim = surface, surface.comm, surface.gdim
        V, gdim = surface.V, surface.gdim
        self.K_tie = float(cfg.tie_stiffness_kPa_per_cm)
        pts = pairing.points
        keep = np.asarray(tied_nodes, bool)[pts]
        gap = penalty.gap.x.array[penalty.v2q[pts]]
        if cfg.tie_gap_cm:                 # the strip the adhesion bridges
            keep &= gap <= cfg.tie_gap_cm
        self.g_min = self.comm.allreduce(float(np.min(gap[keep], initial=np.inf)), op=MPI.MIN)
        tied_pts = pts[keep]
        #: 1 at tied points, 0 elsewhere (on the penalty's nodal space)
        self.tied = fem.Function(penalty.Q, name="contact_tied")
        self.tied.x.array[penalty.v2q[tied_pts]] = 1.0
        self.tied.x.scatter_forward()
        #: the rest offset r = (X - Y) - g_min n_Y at tied points [cm]
        self.rest = fem.Function(V, name="contact_tie_rest_offset")
        Y = penalty.partner.x.array.reshape(-1, gdim)[tied_pts]
        n_Y = penalty.normal.x.array.reshape(-1, gdim)[tied_pts]
        g_min = self.g_min if np.isfinite(self.g_min) else 0.0
        self.rest.x.array.reshape(-1, gdim)[tied_pts] = surface.X[tied_pts] - Y - g_min * n_Y
        self.rest.x.scatter_forward()
        #: the partners y = P (X + u) of the tied points (refreshed with every displacement)
        self.anchor = fem.Function(V, name="contact_tie_partner")
        self.pairing = Pairing([], tied_pts, pairing.weights[keep], pairing.rows[keep],
                               pairing.cols[keep], pairing.rows_target[keep],
                               pairing.cols_target[keep])
        self.n_tied = self.comm.allreduce(len(tied_pts), op=MPI.SUM)
        self.tangent = PartnerTangent(surface, self.stiffness, self.anchor, numbering, timer)
        self.tangent.set_pairing(self.pairing)
        self._K = fem.Constant(surface.mesh, PETSc.ScalarType(self.K_tie))
        self._tags = surface.surface_tags
        self.ds = penalty.ds
        self.tied_cells = self._tied_cells(penalty)
        self._force_forms = None
        self._displacement = fem.Function(V)

    def _tied_cells(self, penalty):
        """1 on the cells whose contact facets are all fully tied (every dof tied), 0
        elsewhere (DG0): the springs act on those facets only.

        Why: on a facet between a tied and an untied point the interpolated partner would
        run from y to nothing, and x - y - r with it. (A measure of the tied facets alone is
        not possible: one form takes one set of facet tags.) The strip's edge facets, half
        tied, carry no springs, so its edge points have half their area's share."""
        surface = self.surface
        tied_node = self.tied.x.array[penalty.v2q] > 0.5
        full, partial = [], []
        for tag in self._tags:
            _, cells, dofs = surface.facet_closure(tag)
            whole = np.all(tied_node[dofs], axis=1)
            full.append(cells[whole])
            partial.append(cells[~whole])
        cells = np.setdiff1d(np.concatenate(full), np.concatenate(partial))
        DG0 = compat.function_space(surface.mesh, "DG", 0)
        indicator = fem.Function(DG0, name="contact_tied_cells")
        owned = cells[cells < surface.mesh.topology.index_map(surface.fdim + 1).size_local]
        indicator.x.array[compat.as_array2d(DG0.dofmap.list)[owned, 0]] = 1.0
        indicator.x.scatter_forward()
        return indicator

    @property
    def active(self) -> bool:
        return self.n_tied > 0 and self.K_tie > 0

    def stretch(self, u):
        """x - y - r (UFL vector): the springs' extension beyond their rest offset."""
        X = ufl.SpatialCoordinate(self.surface.mesh)
        return X + u - self.anchor - self.rest

    def residual(self, u, v):
        """+ int K_tie (x - y - r) . v dA_0 on the tied facets (to add to the residual)."""
        return self._K * self.tied_cells * ufl.dot(self.stretch(u), v) * self.ds(self._tags)

    def stiffness(self, u, v, du):
        """K_tie du . v dA_0 on the tied facets: the own-side tangent, and M_g of the partner
        side."""
        return self._K * self.tied_cells * ufl.dot(du, v) * self.ds(self._tags)

    def refresh(self, displacement: fem.Function) -> None:
        """y = P (X + u) for the tied points; collective."""
        self.tangent.refresh(displacement)
        self._displacement.x.array[:] = displacement.x.array

    def add_partner_tangent(self, A, u, test=None, trial=None, bc_global=None) -> None:
        self.tangent.add(A, u, test=test, trial=trial, bc_global=bc_global)

    def forces(self) -> list:
        """Total tie force vector on each surface at the last refresh, -int K_tie (x - y - r)
        dA_0 (collective)."""
        if self._force_forms is None:
            v = ufl.TestFunction(self.surface.V)
            stretch = self.stretch(self._displacement)
            integrand = -self._K * self.tied_cells * ufl.dot(stretch, v)
            self._force_forms = [fem.form(integrand * self.ds(tag)) for tag in self._tags]
        return total_forces(self._force_forms, self.comm, self.gdim)

    def offsets(self) -> np.ndarray:
        """x - y - r at this rank's owned tied points at the last refresh (n, gdim) [cm]."""
        pts, gdim = self.pairing.points, self.gdim
        x = self.surface.X[pts] + self._displacement.x.array.reshape(-1, gdim)[pts]
        return (x - self.anchor.x.array.reshape(-1, gdim)[pts]
                - self.rest.x.array.reshape(-1, gdim)[pts])

    def diagnostics(self) -> dict:
        """Tied points, the largest spring extension and the tie's rest gap; collective.
        (Nothing to checkpoint: the tie is rebuilt from the reference search.)"""
        ext = self.offsets()
        largest = self.comm.allreduce(float(np.max(np.linalg.norm(ext, axis=1), initial=0.0)),
                                      op=MPI.MAX)
        return {"tied_points": self.n_tied, "tie_max_extension_cm": largest,
                "tie_rest_gap_cm": self.g_min if np.isfinite(self.g_min) else None,
                "tie_force": [f.tolist() for f in self.forces()]}
