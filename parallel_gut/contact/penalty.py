"""The penalty law on the contact points: nodal state, UFL forms, multipliers, diagnostics.

For each owned contact point the last search stored, in nodal Functions frozen within a
linearisation, its partner position y, the partner normal n_y, the gap g and whether it is
paired; in the forms they are interpolated and

    g(u) = (X + u - y_h) . n_h,    p = < lambda + K0 (d_tol - g(u)) >_+,
    residual(u, v) = - int_{Gamma_1 u Gamma_2} p n_h . v da

is differentiated with y_h, n_h frozen (ufl.derivative gives each point's own stiffness
K0 H n (x) n). da is the current area element J |F^-T N| dA_0 (Nanson), or dA_0 with
``traction_area = 'reference'``. A point without a partner gets a virtual partner far along
its own normal (gap G = 10 R + d_tol), so the penalty is off there and stays off on facets
shared with paired points. The augmented-Lagrangian (Uzawa) step is
lambda <- < lambda + K0 (d_tol - g) >_+ at every paired point (0 elsewhere).

P2 surfaces: the penalty acts only at the quadrature points whose interpolated gap is made
of paired points alone (the unpaired points' basis functions sum to less than 1e-6 in
magnitude there: :meth:`Penalty.paired_region`). On P1 the virtual gap alone switches the
penalty off on a facet with an unpaired vertex: P1 basis functions are >= 0, so G enters a
Gauss point's gap with a weight >= 1/6 and the gap there is > d_tol. The P2 vertex
functions are negative between the nodes (down to -1/8; -1/9 at the degree-2 Gauss points,
-0.05 to -0.085 at the degree-4 ones), so G entered the gap there with a weight down to
-0.12 (two unpaired vertices of a facet): a penetration on the facets where the paired
strip ends, though no node is near contact (coarse mesentery: G = 5.2 cm, paired gaps
<= R = 0.52 cm). That spurious force came and went with the pairing: the mesentery's
pairing rounds cycled between two states; on the Hertz mesh (h = 0.06, P2) it was 63 MPa
cm with no active node (40 % of the final load), and 4 Newton iterations where there is no
contact. The P1 path is left as it was (the mask would be 1 wherever its penalty is not
already 0).

The adhesion's tie is not part of the penalty: :mod:`~parallel_gut.contact.tie`.
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.io import checkpoint


def total_forces(forms, comm, gdim: int) -> list:
    """The total force vector of each traction form int t . v (v a test function on V),
    summed over the components of every node and over the ranks (partition of unity)."""
    forces = []
    for form in forms:
        b = fem.petsc.assemble_vector(form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        local = b.array_r.reshape(-1, gdim).sum(axis=0)
        total = np.empty_like(local)
        comm.Allreduce(local, total, op=MPI.SUM)
        forces.append(total)
        b.destroy()
    return forces


class Penalty:
    """Nodal contact fields and the penalty/Uzawa law on a
    :class:`~parallel_gut.contact.surface.ContactSurface`.

    Parameters from ``cfg`` (ContactConfig): K0 = penalty_kPa_per_cm, or penalty_scale
    ``stiffness_kPa`` / L with L = penalty_length_cm, else h = ``cell_size_cm`` (default:
    the mean contact facet size);
    the search radius R (default d_tol + 2 h) and the AL tolerance (default 1 % of h)."""

    def __init__(self, surface, cfg, stiffness_kPa: float, cell_size_cm: float | None = None):
        self.surface, self.cfg = surface, cfg
        mesh, V = surface.mesh, surface.V
        self.comm, self.gdim = surface.comm, surface.gdim
        self.h = float(cell_size_cm) if cell_size_cm else surface.h_mean
        # the penalty's length is a model choice (it sets the penalised problem), the facet
        # size h a numerical one (search radius, AL tolerance)
        length = cfg.penalty_length_cm or self.h
        self.K0 = cfg.penalty_kPa_per_cm or cfg.penalty_scale * float(stiffness_kPa) / length
        self.d_tol = cfg.d_tol_cm
        self.radius = cfg.search_radius_cm or (cfg.d_tol_cm + 2.0 * self.h)
        self.al_tolerance = cfg.al_tolerance_cm or 0.01 * self.h
        self.virtual_gap = 10.0 * self.radius + self.d_tol

        self.partner = fem.Function(V, name="contact_partner")
        self.normal = fem.Function(V, name="contact_normal")
        self.Q = compat.function_space(mesh, "Lagrange", surface.degree)
        self.multiplier = fem.Function(self.Q, name="contact_multiplier")
        self.gap = fem.Function(self.Q, name="contact_gap")
        self.paired = fem.Function(self.Q, name="contact_paired")
        self.pressure = fem.Function(self.Q, name="contact_pressure")
        q_dofs = compat.as_array2d(self.Q.dofmap.list)
        self.v2q = np.full(surface.n_local, -1, dtype=np.int64)
        self.v2q[surface.cell_dofs.ravel()] = q_dofs.ravel()
        #: the displacement of the last search
        self.displacement = fem.Function(V)
        self._K0 = fem.Constant(mesh, PETSc.ScalarType(self.K0))
        self._d_tol = fem.Constant(mesh, PETSc.ScalarType(self.d_tol))
        qdeg = cfg.quadrature_degree or 2 * surface.degree
        self.ds = ufl.Measure("ds", domain=mesh, subdomain_data=surface.facet_tags,
                              metadata={"quadrature_degree": qdeg})
        self._force_forms = None

    def positions(self) -> np.ndarray:
        """Current positions X + u of every local dof at the last search (n_local, gdim)."""
        u = self.displacement.x.array.reshape(-1, self.gdim)[: self.surface.n_local]
        return self.surface.X + u

    def set_displacement(self, displacement: fem.Function) -> None:
        self.displacement.x.array[:] = displacement.x.array
        self.displacement.x.scatter_forward()

    # ----------------------------------------------------------------------------------------
    # Nodal state
    def store(self, pairs, virtual_normal) -> None:
        """Write the owned points' partner data of one surface's
        :class:`~parallel_gut.contact.search.SurfacePairs`; unpaired points get a virtual
        partner along ``virtual_normal`` (n_pts, gdim)."""
        gdim = self.gdim
        part = self.partner.x.array.reshape(-1, gdim)
        norm = self.normal.x.array.reshape(-1, gdim)
        pts, ok = pairs.pts, pairs.ok
        q = self.v2q[pts]
        y_all = pairs.x - self.virtual_gap * virtual_normal
        n_all = virtual_normal.copy()
        g_all = np.full(len(pts), self.virtual_gap)
        if pairs.y is not None:
            y_all[ok], n_all[ok], g_all[ok] = pairs.y[ok], pairs.n[ok], pairs.g[ok]
        part[pts] = y_all
        norm[pts] = n_all
        self.gap.x.array[q] = g_all
        self.paired.x.array[q] = ok.astype(float)
        lam = self.multiplier.x.array
        lam[q] = np.where(ok, lam[q], 0.0)
        self.pressure.x.array[q] = np.where(
            ok, np.maximum(lam[q] + self.K0 * (self.d_tol - g_all), 0.0), 0.0)

    def forward(self) -> None:
        """Owners' nodal data to the ghosts."""
        for f in (self.partner, self.normal, self.gap, self.paired, self.multiplier,
                  self.pressure):
            f.x.scatter_forward()

    def _owned(self):
        return np.concatenate([self.v2q[p] for p in self.surface.points])

    # ----------------------------------------------------------------------------------------
    # Forms
    def paired_region(self):
        """P2: 1 where the interpolated gap is made of paired points alone (the unpaired
        points' basis functions sum to less than 1e-6 in magnitude), 0 elsewhere; None on P1,
        whose virtual gap already switches the penalty off there (module doc). UFL."""
        if self.surface.degree == 1:
            return None
        return ufl.conditional(ufl.lt(abs(1.0 - self.paired), 1e-6), 1.0, 0.0)

    def traction_magnitude(self, u):
        """< lambda + K0 (d_tol - g(u)) >_+ with g(u) = (X + u - y) . n (UFL), on P2 only in
        the :meth:`paired_region`."""
        X = ufl.SpatialCoordinate(self.surface.mesh)
        g = ufl.dot(X + u - self.partner, self.normal)
        p = ufl.max_value(self.multiplier + self._K0 * (self._d_tol - g), 0.0)
        region = self.paired_region()
        return p if region is None else region * p

    def area_ratio(self, u):
        """da / dA_0 = J |F^-T N| (Nanson) with F = I + grad u, or 1 for tractions per
        reference area."""
        if self.cfg.traction_area == "reference":
            return 1.0
        F = ufl.Identity(self.gdim) + ufl.grad(u)
        FinvT_N = ufl.inv(F).T * ufl.FacetNormal(self.surface.mesh)
        return ufl.det(F) * ufl.sqrt(ufl.dot(FinvT_N, FinvT_N))

    def residual(self, u, v):
        """- int_{Gamma_1 u Gamma_2} p n . v da (see the module doc)."""
        p = self.traction_magnitude(u)
        return -p * self.area_ratio(u) * ufl.dot(self.normal, v) * \
            self.ds(self.surface.surface_tags)

    def gap_stiffness(self, u, v, du):
        """M_g = dF/dg dg/du_own: the part of the own-side tangent that comes through g (not
        the area term), the factor of the partner-side tangent -M_g P (UFL bilinear form)."""
        X = ufl.SpatialCoordinate(self.surface.mesh)
        g = ufl.dot(X + u - self.partner, self.normal)
        arg = self.multiplier + self._K0 * (self._d_tol - g)
        stiffness = ufl.conditional(ufl.gt(arg, 0.0), 1.0, 0.0) * self._K0
        region = self.paired_region()
        if region is not None:
            stiffness = region * stiffness
        return stiffness * self.area_ratio(u) * ufl.dot(self.normal, du) * \
            ufl.dot(self.normal, v) * self.ds(self.surface.surface_tags)

    # ----------------------------------------------------------------------------------------
    # Augmented Lagrangian
    def _uzawa(self):
        q = self._owned()
        lam = self.multiplier.x.array
        ok = self.paired.x.array[q] > 0.5
        new = np.where(ok, np.maximum(lam[q] + self.K0 * (self.d_tol - self.gap.x.array[q]),
                                      0.0), 0.0)
        return q, new

    def multiplier_change(self) -> float:
        """Size max |lambda_new - lambda| / K0 [cm] of the Uzawa step from the gaps of the last
        search: the penetration, or the separation of a point that still carries pressure
        (collective)."""
        q, new = self._uzawa()
        step = float(np.max(np.abs(new - self.multiplier.x.array[q]), initial=0.0)) / self.K0
        return self.comm.allreduce(step, op=MPI.MAX)

    def update_multipliers(self) -> None:
        """Apply the Uzawa step (collective)."""
        q, new = self._uzawa()
        self.multiplier.x.array[q] = new
        self.pressure.x.array[q] = new
        self.multiplier.x.scatter_forward()
        self.pressure.x.scatter_forward()

    def checkpoint_arrays(self) -> dict:
        """The owned multiplier values, a checkpoint Field on Q (all other state is rebuilt
        by the next search)."""
        m = self.multiplier
        owned = m.x.array[:m.function_space.dofmap.index_map.size_local].copy()
        return {"contact_multiplier": checkpoint.on_dofs(owned, self.Q)}

    def restore_arrays(self, arrays) -> None:
        """From :meth:`checkpoint_arrays` or a checkpoint read back (io.checkpoint)."""
        if "contact_multiplier" in arrays:
            self.multiplier.x.array[:] = checkpoint.restored(arrays, "contact_multiplier",
                                                             self.Q, ghosts=True)

    # ----------------------------------------------------------------------------------------
    # Diagnostics
    def contact_forces(self):
        """Total contact force vector on each surface, int t dA_0 (partition of unity)."""
        if self._force_forms is None:
            v = ufl.TestFunction(self.surface.V)
            u = self.displacement
            p = self.traction_magnitude(u) * self.area_ratio(u)
            self._force_forms = [fem.form(p * ufl.dot(self.normal, v) * self.ds(tag))
                                 for tag in self.surface.surface_tags]
        return total_forces(self._force_forms, self.comm, self.gdim)

    def diagnostics(self) -> dict:
        """Gaps, pressures, paired/active counts and contact forces of the last search;
        collective."""
        q = self._owned()
        g, ok, p = self.gap.x.array[q], self.paired.x.array[q] > 0.5, self.pressure.x.array[q]
        forces = self.contact_forces()
        local = np.array([np.min(g[ok], initial=np.inf), np.max(-g[ok], initial=0.0),
                          np.max(self.d_tol - g[ok], initial=0.0), np.max(p, initial=0.0)])
        glob = np.empty_like(local)
        self.comm.Allreduce(local * np.array([-1, 1, 1, 1]), glob, op=MPI.MAX)
        glob[0] = -glob[0]
        counts = np.array([ok.sum(), (p > 0).sum()], dtype=np.int64)
        gcounts = np.empty_like(counts)
        self.comm.Allreduce(counts, gcounts, op=MPI.SUM)
        return {
            "smallest_gap_cm": float(glob[0]) if np.isfinite(glob[0]) else None,
            "max_penetration_cm": max(float(glob[1]), 0.0),
            "max_violation_cm": max(float(glob[2]), 0.0),
            "max_pressure_kPa": float(glob[3]),
            "paired_points": int(gcounts[0]),
            "active_points": int(gcounts[1]),
            "contact_force": [f.tolist() for f in forces],
            "contact_force_norm": [float(np.linalg.norm(f)) for f in forces],
            "K0_kPa_per_cm": self.K0, "h_cm": self.h, "search_radius_cm": self.radius}

    def surface_data(self, s: int) -> dict:
        """Owned contact points of surface 0 or 1: their local node (block) indices in V,
        reference and current positions, gap, pressure, paired flag, partner, normal (local
        arrays, not gathered)."""
        pts = self.surface.points[s]
        q = self.v2q[pts]
        return {"nodes": pts.copy(), "X": self.surface.X[pts].copy(), "x": self.positions()[pts],
                "gap": self.gap.x.array[q].copy(),
                "pressure": self.pressure.x.array[q].copy(),
                "paired": self.paired.x.array[q] > 0.5,
                "partner": self.partner.x.array.reshape(-1, self.gdim)[pts].copy(),
                "normal": self.normal.x.array.reshape(-1, self.gdim)[pts].copy()}
