"""Unbiased penalty self-contact with a parallel k-d tree gap (paper Sec. 2.4).

The contact law
---------------
Two contact surfaces Gamma_1 and Gamma_2 (facet tags). A point with reference position X on
one of them is at x = X + u(X). Its *partner* y is the closest point of the *opposite*
surface in the current configuration,

    y(x) = argmin_{z in Gamma_opposite(t)} |x - z|,      d = |x - y|,

and the signed gap is measured along the opposite surface's outward unit normal n_y there,

    g = (x - y) . n_y          (= +d outside the opposite body, -d inside it).

The paper writes the gap as a Euclidean distance d >= 0 (model notes, typo 5); a distance
cannot tell touching from overlapping, so the sign comes from n_y. Both surfaces carry the
penalty traction (no master and slave: the method is *unbiased*), per unit area,

    t = < lambda + K0 (d_tol - g) >_+  n_y,      <a>_+ = max(a, 0),

with K0 the penalty stiffness [kPa/cm], d_tol the tolerance below which the penalty acts
and lambda an augmented-Lagrangian multiplier (0 for the pure penalty method). The virtual
work of contact enters the weak form as ``residual(u, v) = - int_{Gamma_1 u Gamma_2} t.v da``.

Area measure: by default t is a Cauchy traction, per unit *current* area da = J |F^-T N| dA_0
(Nanson). The paper writes the penalty as a first Piola traction P_N (per reference area);
then two points in contact at the same spatial place carry equal pressures but the forces on
the two surfaces differ by the surfaces' tangential stretch -- 2.3 % in the Hertz benchmark,
not shrinking with h. With the current area, action = reaction up to discretisation error.
``traction_area = 'reference'`` keeps the paper's reading.

Each surface's traction comes from its own gaps (two "half passes"): momentum balance between
the two surfaces holds only up to discretisation error. Measured in the Hertz benchmark:
0.1-1.8 % for 4-30 facets across the contact half-width, 11-21 % with only 2.

Direction choice: the traction acts along the opposite surface's normal n_y, not along
(x - y)/d. At a closest point inside a facet the two agree up to sign; at contact d -> 0 and
(x - y)/d is undefined, while n_y stays well defined. n_y is interpolated from area-weighted
nodal normals of the opposite surface, so it (and the gap) varies continuously as a point
slides from one facet to the next, which keeps Newton from chattering.

The parts
---------
:mod:`~parallel_gut.contact.surface` (contact points = displacement dofs, P1 sub-facets,
nodal normals), :mod:`~parallel_gut.contact.search` (the parallel search, collective),
:mod:`~parallel_gut.contact.penalty` (nodal fields, UFL residual, multipliers,
diagnostics), :mod:`~parallel_gut.contact.tangent` (the partner side of the linearisation),
:mod:`~parallel_gut.contact.loop` (when to search, the Uzawa loop). :class:`SelfContact`
composes them and implements :class:`~parallel_gut.contact.protocol.ContactModel`.

Units: cm, kPa; K0 in kPa/cm; tractions in kPa; forces in kPa cm^(d-1) (per unit thickness in
2-D plane strain).
"""
from __future__ import annotations

import numpy as np
from dolfinx import fem
from mpi4py import MPI

from parallel_gut.config import ContactConfig
from parallel_gut.contact.penalty import Penalty
from parallel_gut.contact.search import ParallelSearch, Pairing, SurfacePairs
from parallel_gut.contact.surface import ContactSurface
from parallel_gut.contact.tangent import PartnerTangent
from parallel_gut.contact.tie import MaterialTie
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2
from parallel_gut.timing import Timer

PHASES = ("contact.update", "contact.search", "contact.exchange")


class SelfContact:
    """Unbiased penalty contact between two tagged surfaces of one mesh, in parallel.

    ``V_positions`` is the (collapsed, blocked) vector displacement space, P1 or P2, whose
    dofs are the contact points and on which displacements are given; ``stiffness_kPa`` the
    solid's stiffness E for the automatic penalty K0 = penalty_scale E / h; ``cell_size_cm`` h
    (default: the mean contact facet size). ``jacobian_numbering``: the global index in the
    solver's matrix of every local unrolled dof of V (owned and ghost, n_local * gdim), e.g.
    ``W.dofmap.index_map.local_to_global(u_map)`` for a mixed (u, p) space W with
    ``V, u_map = W.sub(0).collapse()``; default V's own numbering. ``timer``: phases
    contact.update (whole search), contact.search, contact.exchange, contact.refresh,
    contact.tangent."""

    #: surfaces of :meth:`surface_data` (0 and 1), as ContactPairs.n_surfaces
    n_surfaces = 2

    def __init__(self, mesh, facet_tags, surface_tags=(CONTACT_1, CONTACT_2), V_positions=None,
                 cfg: ContactConfig | None = None, stiffness_kPa: float | None = None,
                 cell_size_cm: float | None = None, *, jacobian_numbering=None,
                 timer: Timer | None = None):
        if V_positions is None or stiffness_kPa is None:
            raise TypeError("SelfContact needs V_positions and stiffness_kPa")
        self.cfg = cfg = cfg or ContactConfig()
        self.timer = timer or Timer(mesh.comm)
        self.surface = sf = ContactSurface(mesh, facet_tags, surface_tags, V_positions)
        self.mesh, self.comm, self.V, self.gdim = mesh, mesh.comm, V_positions, sf.gdim
        self.penalty = Penalty(sf, cfg, stiffness_kPa, cell_size_cm)
        numbering = sf.own_numbering if jacobian_numbering is None else np.asarray(
            jacobian_numbering, dtype=np.int64).reshape(sf.n_local, sf.gdim)
        self.search = ParallelSearch(sf, cfg, self.penalty.radius, numbering, self.timer)
        self.tangent = PartnerTangent(sf, self.penalty.gap_stiffness, self.penalty.partner,
                                      numbering, self.timer, cfg.pattern_envelope_nodes)
        self._numbering = numbering
        #: the adhesion's springs between material points (:meth:`tie`), or None
        self.bond: MaterialTie | None = None
        self._last = dict.fromkeys(PHASES, 0.0)  # wall of the last update per phase
        self._mark_all_unpaired(sf.nodal_normals(sf.X))

    # The penalty parameters (the nodal fields are ``penalty.partner``, ``.gap``, ...).
    K0 = property(lambda self: self.penalty.K0)
    h = property(lambda self: self.penalty.h)
    radius = property(lambda self: self.penalty.radius)
    al_tolerance = property(lambda self: self.penalty.al_tolerance)
    points = property(lambda self: self.surface.points)

    # ----------------------------------------------------------------------------------------
    def update(self, displacement: fem.Function) -> None:
        """Contact search at ``displacement`` (a Function on V_positions); collective."""
        totals = {name: self.timer.total(name) for name in PHASES}
        with self.timer.phase("contact.update"):
            sf = self.surface
            sf.check_space(displacement)
            self.penalty.set_displacement(displacement)
            x = self.penalty.positions()
            normals = sf.nodal_normals(x)
            pairing = self.search(x, normals)
            if pairing is None:
                self._mark_all_unpaired(normals)
            else:
                for s, pairs in enumerate(pairing.surfaces):
                    self.penalty.store(pairs, -normals[sf.points[s]])
                self.tangent.set_pairing(pairing)
                with self.timer.phase("contact.exchange"):
                    self.penalty.forward()
            if self.bond is not None:      # the tie's partners are material: no search
                self.bond.refresh(displacement)
        self._last = {name: self.timer.total(name) - totals[name] for name in PHASES}

    def rest_pairing(self) -> Pairing:
        """The search at u = 0, without changing the contact's state (the pairing of the
        last :meth:`update` stays; the search's counters count it); collective. E.g. the
        rest gaps a mesh resolves: ``pairs.paired()`` for each of its ``surfaces``."""
        x = self.surface.X
        pairing = self.search(x, self.surface.nodal_normals(x))
        return pairing if pairing is not None else Pairing.empty(self.gdim)

    def _mark_all_unpaired(self, normals) -> None:
        x = self.penalty.positions()
        for pts in self.surface.points:
            self.penalty.store(SurfacePairs(pts, x[pts], np.zeros(len(pts), bool), None, None,
                                            None), -normals[pts])
        self.tangent.set_pairing(Pairing.empty(self.gdim))
        self.penalty.forward()

    def tie(self, tied_nodes: np.ndarray) -> None:
        """Bind the contact points among the flagged local nodes of V (bool per node, ghosts
        included) to their partners of the reference configuration, material points of the
        other wall, with the springs K_tie of ``cfg``
        (:class:`~parallel_gut.contact.tie.MaterialTie`). Searches at u = 0 first, out to
        ``cfg.tie_gap_cm`` (plus the contact radius' margin) where that is beyond the
        contact's search radius; before the forms are built. Collective."""
        cfg, contact_radius = self.cfg, self.search.radius
        if cfg.tie_gap_cm:
            self.search.radius = max(contact_radius,
                                     cfg.tie_gap_cm + cfg.d_tol_cm + 2.0 * self.h)
        try:
            self.update(fem.Function(self.V))
        finally:
            self.search.radius = contact_radius
        self.bond = MaterialTie(self.surface, self.penalty, self.tangent.pairing, tied_nodes,
                                cfg, self._numbering, self.timer)
        self.bond.refresh(self.penalty.displacement)
        if not self.bond.active:
            self.bond = None

    def refresh_partners(self, displacement: fem.Function) -> None:
        """Move the partner points with the displacement, y = P (X + u), keeping the pairing
        (partner facets, weights, normals) of the last update: what makes the residual
        consistent with :meth:`add_partner_tangent` inside one linearisation. Collective."""
        self.tangent.refresh(displacement)
        if self.bond is not None:
            self.bond.refresh(displacement)

    def add_partner_tangent(self, A, u, test=None, trial=None, bc_global=None) -> None:
        """Add -M_g P (see :mod:`~parallel_gut.contact.tangent`) to the assembled Jacobian
        ``A``; calls A.assemble().

        ``u``: the displacement as used in :meth:`residual` (a Function on V_positions, or
        ``ufl.split(w)[0]`` of a mixed state, then ``test``/``trial`` are the matching
        ``ufl.split`` parts of the mixed test and trial functions and the contact was built
        with the matching ``jacobian_numbering``). Dirichlet rows and columns ``bc_global``
        (global indices in A's numbering, owned by this rank) stay untouched."""
        self.tangent.add(A, u, test=test, trial=trial, bc_global=bc_global)
        if self.bond is not None:
            self.bond.add_partner_tangent(A, u, test=test, trial=trial, bc_global=bc_global)

    def residual(self, u, v):
        """The contact term to ADD to a residual of the form int P : grad v - ...:
        - int_{Gamma_1 u Gamma_2} p n . v da,  p = <lambda + K0 (d_tol - g)>_+, with da the
        current area element (``traction_area = 'current'``: p is a Cauchy pressure and the
        forces on the two sides of a contact patch are equal and opposite) or dA_0; plus
        the adhesion's tie, + int K_tie (x - y - r) . v dA_0 at tied points."""
        form = self.penalty.residual(u, v)
        return form if self.bond is None else form + self.bond.residual(u, v)

    def traction_magnitude(self, u):
        return self.penalty.traction_magnitude(u)

    def area_ratio(self, u):
        return self.penalty.area_ratio(u)

    def multiplier_change(self) -> float:
        """Size max |lambda_new - lambda| / K0 [cm] of the Uzawa step from the gaps of the
        last update (collective)."""
        return self.penalty.multiplier_change()

    def update_multipliers(self) -> None:
        """lambda <- <lambda + K0 (d_tol - g)>_+ at every paired point (collective)."""
        self.penalty.update_multipliers()

    def checkpoint_arrays(self) -> dict:
        """{"contact_multiplier": the owned multiplier values, a checkpoint Field}."""
        return self.penalty.checkpoint_arrays()

    def restore_arrays(self, arrays) -> None:
        self.penalty.restore_arrays(arrays)

    def positions(self) -> np.ndarray:
        """Current positions of the local dofs at the last update (n_local, gdim)."""
        return self.penalty.positions()

    def surface_data(self, surface: int) -> dict:
        """Owned contact points (the surface's owned nodes of V) of surface 0 or 1: reference
        and current positions, gap, pressure, paired flag, partner, normal (local arrays,
        one row per node, not gathered)."""
        return self.penalty.surface_data(surface)

    def partner_coupling_matrix(self):
        """P = dy/du for the pairing of the last update, over V's unrolled global dofs."""
        return self.tangent.partner_matrix()

    def stats(self) -> dict:
        """Diagnostics of the last update, search counts and wall times; collective."""
        stats = self.penalty.diagnostics()
        stats["tied_points"] = 0
        if self.bond is not None:      # the contact force: the penalty's and the tie's
            tie = self.bond.diagnostics()
            stats["contact_force"] = [(np.array(f) + t).tolist()
                                      for f, t in zip(stats["contact_force"], tie["tie_force"])]
            stats["contact_force_norm"] = [float(np.linalg.norm(f))
                                           for f in stats["contact_force"]]
            stats.update(tie)
        last = np.array([self._last[k] for k in ("contact.search", "contact.exchange",
                                                 "contact.update")])
        tmax = np.empty_like(last)
        self.comm.Allreduce(last, tmax, op=MPI.MAX)
        total = self.timer.total
        stats.update({
            "search_wall_s": float(tmax[0]), "gather_scatter_wall_s": float(tmax[1]),
            "update_wall_s": float(tmax[2]),
            "search_wall_total_s": total("contact.search"),
            "update_wall_total_s": total("contact.update"),
            "refresh_wall_total_s": total("contact.refresh"),
            "tangent_wall_total_s": total("contact.tangent"),
            **self.search.counts, **self.search.per_rank_counts(), **self.tangent.counts})
        return stats


class ContactPairs:
    """Several contact pairs on one displacement space as one
    :class:`~parallel_gut.contact.protocol.ContactModel` (e.g. the facing walls and the closed
    lumen of a hernia, pathology/hernia_ring.py).

    ``pairs``: {name: SelfContact}, the first the primary pair, whose ``cfg`` the contact
    loop reads (when to search, pairing rounds, Uzawa). The residual is the sum of the
    pairs' terms; each search, refresh, partner tangent and Uzawa step runs on every pair.
    :meth:`stats` gives the pairs' diagnostics reduced over the pairs (smallest gap, largest
    penetration and pressure, point counts; ``h_cm`` the smallest facet size, so that the
    penetration tolerance of 1 % of h holds for every pair) and each pair's own under
    ``"pairs"``. ``cfg``: the settings the contact loop reads, default the first pair's.
    Surfaces are numbered over the pairs: 2 k and 2 k + 1 are pair k's
    (:meth:`surface_data`). Checkpoint keys: the first pair's as they are, the others'
    prefixed with ``<name>_``."""

    def __init__(self, pairs: dict, cfg: ContactConfig | None = None):
        if not pairs:
            raise ValueError("ContactPairs needs at least one pair")
        self.names, self.pairs = list(pairs), list(pairs.values())
        first = self.pairs[0]
        self.cfg = cfg or first.cfg
        self.comm, self.V = first.comm, first.V
        self.n_surfaces = 2 * len(self.pairs)

    def pair(self, name: str) -> SelfContact:
        return self.pairs[self.names.index(name)]

    al_tolerance = property(lambda self: min(p.al_tolerance for p in self.pairs))
    K0 = property(lambda self: self.pairs[0].K0)
    h = property(lambda self: min(p.h for p in self.pairs))

    def residual(self, u, v):
        terms = [p.residual(u, v) for p in self.pairs]
        return sum(terms[1:], terms[0])

    def update(self, displacement) -> None:
        for p in self.pairs:
            p.update(displacement)

    def refresh_partners(self, displacement) -> None:
        for p in self.pairs:
            p.refresh_partners(displacement)

    def add_partner_tangent(self, A, u, test=None, trial=None, bc_global=None) -> None:
        for p in self.pairs:
            p.add_partner_tangent(A, u, test=test, trial=trial, bc_global=bc_global)

    def multiplier_change(self) -> float:
        return max(p.multiplier_change() for p in self.pairs)

    def update_multipliers(self) -> None:
        for p in self.pairs:
            p.update_multipliers()

    def _prefix(self, k: int) -> str:
        return "" if k == 0 else f"{self.names[k]}_"

    def checkpoint_arrays(self) -> dict:
        arrays = {}
        for k, p in enumerate(self.pairs):
            arrays.update({self._prefix(k) + key: v for key, v in p.checkpoint_arrays().items()})
        return arrays

    def restore_arrays(self, arrays) -> None:
        for k, p in enumerate(self.pairs):
            prefix = self._prefix(k)
            if not prefix:
                p.restore_arrays(arrays)
            elif hasattr(arrays, "sub"):       # a checkpoint read back (io.checkpoint)
                p.restore_arrays(arrays.sub(prefix))
            else:                              # a dict of checkpoint_arrays()
                p.restore_arrays({key[len(prefix):]: v for key, v in arrays.items()
                                  if key.startswith(prefix)})

    def positions(self) -> np.ndarray:
        return self.pairs[0].positions()

    def surface_data(self, surface: int) -> dict:
        """Owned points of surface ``surface`` (0 .. n_surfaces - 1; 2 k, 2 k + 1: pair k)."""
        return self.pairs[surface // 2].surface_data(surface % 2)

    def stats(self) -> dict:
        """The pairs' diagnostics reduced over the pairs, each pair's under "pairs";
        collective."""
        each = {name: p.stats() for name, p in zip(self.names, self.pairs)}
        stats = dict(each[self.names[0]])
        gaps = [s["smallest_gap_cm"] for s in each.values() if s["smallest_gap_cm"] is not None]
        stats.update({
            "smallest_gap_cm": min(gaps) if gaps else None,
            "max_penetration_cm": max(s["max_penetration_cm"] for s in each.values()),
            "max_violation_cm": max(s["max_violation_cm"] for s in each.values()),
            "max_pressure_kPa": max(s["max_pressure_kPa"] for s in each.values()),
            "paired_points": sum(s["paired_points"] for s in each.values()),
            "active_points": sum(s["active_points"] for s in each.values()),
            "tied_points": sum(s["tied_points"] for s in each.values()),
            "h_cm": min(s["h_cm"] for s in each.values()),
            "pairs": each})
        return stats
