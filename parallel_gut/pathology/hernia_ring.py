r"""The strangulating hernia (paper Sec. 4.4): the hernia ring that closes the lumen of the
strangulation zone, the inner-wall contact pair that makes the closed lumen a contact, and
the abdomen's load on the herniated loop -- an imposed pathology
(:class:`StrangulatingHernia`, the :class:`~parallel_gut.pathology.protocol.Pathology` of a
scene with ``mechanics.constriction.enabled``).

The ring
--------
Two rigid jaws pinch the tube flat along the in-plane normal a(S) = t x e_z of the
centreline (theta = pi/2, towards the other limb): a penalty obstacle on the outer wall of
the strangulation zone's cells. With c(S) the centreline point and a(S) the pinch axis at the
reference arc length S of a wall point, x = X + u its position and

    xi = (x - c(S)) . a(S),      w(S) = R_o - f (R_o - w_min) b(S),

the jaws stand at xi = +-w; b(S) = 1 inside the zone, falling to 0 at its ends over
``taper_cm`` (cosine), f in [0, 1] the closing fraction. The jaws push back with

    t = - K_r ( <xi - w>_+ - <-xi - w>_+ ) a        per unit reference area,
    residual += int_{outer wall of the zone} K_r ( <xi - w>_+ - <-xi - w>_+ ) a . v dA_0.

A flattened tube, not a round ring: an incompressible annulus cannot be squeezed to a
closed disc (its inner circumference would shrink to a point); real bowel closes as a slit,
the two halves of the lumen wall pressed together. The ring closes (f: 0 -> 1 in
``closing_steps`` steps, each cut back on divergence) at the start of the coupled window,
before the muscle contracts (:meth:`HerniaRing.close`, the pathology's ``prepare``; a run
restarted inside the window starts with the ring closed); below w_min = wall thickness the
halves press on each other.

The closed lumen
----------------
The lumen wall of the strangulation zone is retagged after meshing into two facing halves
(:func:`with_lumen_halves`: LUMEN_HALF_1 where xi_ref > 0, LUMEN_HALF_2 where xi_ref < 0):
:func:`lumen_contact` makes them a second self-contact pair (the same unbiased penalty law as
the facing walls, contact/self_contact.py), with a stiffer penalty (``lumen_penalty_scale``)
so that the ring's pressure stays within the penetration tolerance, and a reference exclusion
(``lumen_reference_exclusion_cm``) that keeps the points near the two folds, where the halves
meet, from pairing with their own neighbours. With the walls' pair it makes a
:class:`~parallel_gut.contact.self_contact.ContactPairs` whose loop takes at most
``pairing_rounds`` search + solve rounds per load step.

The abdomen (severe case)
-------------------------
The herniated loop is held by the abdominal wall: springs eta_ab F^-T u (u_ref = 0, like the
mesentery's) on the outer wall of the pre-strangulation zones, ``abdomen_eta_kPa_cm``.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh

from parallel_gut import compat
from parallel_gut.config.loading import check_hernia_ring
from parallel_gut.config.schema import ConstrictionConfig
from parallel_gut.failures import MechanicsDivergence, NumericalFailure
from parallel_gut.mechanics import boundary_conditions as bc
from parallel_gut.mesh.centreline import E1
from parallel_gut.mesh.tags import (CONTACT_1, CONTACT_2, LUMEN, LUMEN_HALF_1, LUMEN_HALF_2,
                                    OUTER, ZONE_ID)
from parallel_gut.pathology.protocol import Pathology

OUTER_WALL = (OUTER, CONTACT_1, CONTACT_2)


def strangulation_ranges(domain) -> list[tuple[float, float]]:
    """(s_start, s_end) of every strangulation zone [cm]."""
    return [(z.s_start_cm, z.s_end_cm) for z in domain.config.zones
            if z.kind == "strangulation"]


def closure_profile(s: np.ndarray, ranges, taper_cm: float) -> np.ndarray:
    """b(s): 1 inside each zone, a cosine to 0 over ``taper_cm`` inside its ends, 0 outside."""
    b = np.zeros_like(np.asarray(s, float))
    for s0, s1 in ranges:
        taper = min(taper_cm, 0.5 * (s1 - s0))
        inside = np.minimum(s - s0, s1 - s)        # distance to the nearer end, < 0 outside
        ramp = np.clip(inside / taper, 0.0, 1.0) if taper > 0 else (inside >= 0).astype(float)
        b = np.maximum(b, np.where(inside >= 0, 0.5 * (1.0 - np.cos(np.pi * ramp)), 0.0))
    return b


def pinch_frame(centreline, x: np.ndarray):
    """(centreline foot point c, pinch axis a = t x e_z, arc length s) of the points x."""
    where = centreline.locate(x)
    axis = np.cross(where["tangent"], E1)
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    return where["foot"], axis, where["s"]


def with_lumen_halves(domain):
    """The domain with the lumen facets of the strangulation zone retagged LUMEN_HALF_1
    (xi_ref > 0) and LUMEN_HALF_2 (xi_ref < 0) by their midpoints (all other tags kept)."""
    mesh, tags = domain.mesh, domain.facet_tags
    fdim = mesh.topology.dim - 1
    lumen = tags.find(LUMEN)
    mid = dmesh.compute_midpoints(mesh, fdim, lumen)
    foot, axis, s = pinch_frame(domain.centreline, mid)
    in_zone = np.zeros(len(lumen), bool)
    for s0, s1 in strangulation_ranges(domain):
        in_zone |= (s >= s0) & (s <= s1)
    side = np.einsum("ij,ij->i", mid - foot, axis)
    values = tags.values.copy()
    where = np.searchsorted(tags.indices, lumen)
    values[where[in_zone & (side > 0)]] = LUMEN_HALF_1
    values[where[in_zone & (side <= 0)]] = LUMEN_HALF_2
    retagged = dmesh.meshtags(mesh, fdim, tags.indices, values.astype(np.int32))
    retagged.name = tags.name
    return dataclasses.replace(domain, facet_tags=retagged)


def lumen_contact(domain, spaces, contact_cfg, cfg: ConstrictionConfig, stiffness_kPa: float,
                  timer=None):
    """The inner-wall contact pair of the strangulation zone (a SelfContact between
    LUMEN_HALF_1 and LUMEN_HALF_2 of a domain from :func:`with_lumen_halves`)."""
    from parallel_gut.contact import SelfContact
    # its own K0 = lumen_penalty_scale E / h of the lumen facets: the walls' penalty length
    # is the walls' (their facets are finer)
    lumen_cfg = dataclasses.replace(contact_cfg, penalty_scale=cfg.lumen_penalty_scale,
                                    penalty_kPa_per_cm=0.0, penalty_length_cm=0.0,
                                    reference_exclusion_cm=cfg.lumen_reference_exclusion_cm)
    return SelfContact(domain.mesh, domain.facet_tags, (LUMEN_HALF_1, LUMEN_HALF_2),
                       spaces.displacement_space, lumen_cfg, stiffness_kPa=stiffness_kPa,
                       jacobian_numbering=spaces.displacement_jacobian_numbering(),
                       timer=timer)


class RingClosureFailed(NumericalFailure):
    def __init__(self, message: str, fraction: float):
        super().__init__(message, step="hernia ring closure", time_s=float("nan"),
                         quantity=f"closing fraction {fraction:.3g}")


class HerniaRing:
    """The jaws' obstacle and the abdominal springs as residual terms (module doc), and the
    closing of the ring."""

    def __init__(self, domain, cfg: ConstrictionConfig):
        check_hernia_ring(cfg, domain.config)
        ranges = strangulation_ranges(domain)
        self.cfg, self.domain = cfg, domain
        mesh = domain.mesh
        V1 = compat.function_space(mesh, "Lagrange", 1, (3,))
        Q1 = compat.function_space(mesh, "Lagrange", 1)
        foot, axis, s = pinch_frame(domain.centreline, V1.tabulate_dof_coordinates())
        self.centre = fem.Function(V1, name="ring_centre")
        self.axis = fem.Function(V1, name="ring_axis")
        self.centre.x.array[:] = foot.ravel()
        self.axis.x.array[:] = axis.ravel()
        s_q = domain.centreline.locate(Q1.tabulate_dof_coordinates())["s"]
        r_out = domain.config.tube.outer_radius_cm
        self.depth = fem.Function(Q1, name="ring_depth")  # (R_o - w_min) b(S)
        self.depth.x.array[:] = (r_out - cfg.half_width_cm) * closure_profile(
            s_q, ranges, cfg.taper_cm)
        self.r_out = r_out
        #: the closing fraction f (0: open, 1: closed); 1 unless :meth:`close` ramps it
        self.fraction = fem.Constant(mesh, compat.scalar_type(1.0))
        self._K = fem.Constant(mesh, compat.scalar_type(cfg.penalty_kPa_per_cm))
        self.in_zone = bc.zone_indicator(mesh, domain.cell_tags, ZONE_ID["strangulation"])
        self.pre_zone = bc.zone_indicator(mesh, domain.cell_tags, ZONE_ID["pre_strangulation"])
        self.closing_report = {}

    def half_width(self):
        """w(S) = R_o - f depth(S) (UFL)."""
        return self.r_out - self.fraction * self.depth

    def overlap(self, u):
        """(<xi - w>_+, <-xi - w>_+): how far the wall is past each jaw (UFL)."""
        X = ufl.SpatialCoordinate(self.domain.mesh)
        xi = ufl.dot(X + u - self.centre, self.axis)
        w = self.half_width()
        return ufl.max_value(xi - w, 0.0), ufl.max_value(-xi - w, 0.0)

    def residual(self, F, u, v, ds):
        """+ int K_r (<xi - w>_+ - <-xi - w>_+) a . v dA_0 on the zone's outer wall, and the
        abdominal springs on the pre-strangulation zones' outer wall."""
        upper, lower = self.overlap(u)
        R = self.in_zone * self._K * (upper - lower) * ufl.dot(self.axis, v) * ds(OUTER_WALL)
        if self.cfg.abdomen_eta_kPa_cm > 0:
            R = R + bc.spring_residual(self.cfg.abdomen_eta_kPa_cm * self.pre_zone, F, u, v,
                                       ds(OUTER_WALL))
        return R

    def set_closed(self) -> None:
        """The ring at full closure (a run restarted from a checkpoint after the closing)."""
        self.fraction.value = 1.0

    def close(self, mechanics) -> dict:
        """Ramp f from 0 to 1 in ``closing_steps`` mechanics solves from the current state,
        halving a step whose solve fails (at most 6 times in a row), then one more solve at
        f = 1; returns (and keeps in
        ``closing_report``) the steps, cut-backs and Newton iterations. Collective."""
        step = 1.0 / self.cfg.closing_steps
        report = {"steps": 0, "cutbacks": 0, "newton_its": 0}
        # the step's own cut-backs halve the activation increment, which does not move here
        no_cutbacks = dataclasses.replace(mechanics.cfg.increments, max_cutbacks=0)
        self._ramp(mechanics, step, report, no_cutbacks)
        # once more at full closure: the last step's capped pairing rounds may end on an
        # inconsistent pairing of the newly closed lumen (one extra set of rounds fixes it)
        report["newton_its"] += mechanics.solve(increments=no_cutbacks).newton_its
        self.closing_report = report
        return report

    def _ramp(self, mechanics, step: float, report: dict, increments) -> None:
        done, halvings = 0.0, 0
        while done < 1.0 - 1e-12:
            trial = min(1.0, done + step)
            saved = mechanics.state.x.array.copy()
            self.fraction.value = trial
            try:
                solved = mechanics.solve(increments=increments)
            except MechanicsDivergence as failure:
                mechanics.state.x.array[:] = saved
                report["cutbacks"] += 1
                halvings += 1
                if halvings > 6:
                    self.fraction.value = done
                    raise RingClosureFailed(f"the hernia ring did not close past fraction "
                                            f"{done:.3g}: {failure}", done) from failure
                step *= 0.5
                continue
            report["steps"] += 1
            report["newton_its"] += solved.newton_its
            done, halvings = trial, 0
            step = min(2.0 * step, 1.0 / self.cfg.closing_steps)


# --------------------------------------------------------------------------------------------
# The pathology
def from_config(cfg) -> "StrangulatingHernia | None":
    """The hernia of a scene with mechanics and ``mechanics.constriction.enabled``."""
    if "mechanics" in cfg.scene.physics and cfg.mechanics.constriction.enabled:
        return StrangulatingHernia(cfg.mechanics.constriction, cfg.contact)
    return None


class StrangulatingHernia(Pathology):
    """The hernia as an imposed pathology: the lumen halves (retag), the closed lumen's
    contact pair and its loop's pairing rounds, the ring's residual terms (its jaws and the
    abdomen's springs, one term), the ring's closing before the coupled window. ``ring``:
    the :class:`HerniaRing`, once the residual terms are built."""

    name = "hernia_ring"

    def __init__(self, cfg: ConstrictionConfig, contact_cfg):
        self.cfg, self.contact_cfg = cfg, contact_cfg
        self.ring: HerniaRing | None = None

    def retag(self, domain):
        return with_lumen_halves(domain)

    def contact_pairs(self, walls, domain, spaces, stiffness_kPa: float, timer) -> dict:
        if not self.cfg.lumen_contact:
            return {}
        return {"lumen": lumen_contact(domain, spaces, self.contact_cfg, self.cfg,
                                       stiffness_kPa, timer)}

    def contact_settings(self, cfg):
        if not self.cfg.lumen_contact:
            return cfg
        return dataclasses.replace(cfg, max_pairing_iterations=self.cfg.pairing_rounds)

    def residual_terms(self, domain, F, u, v, ds) -> list:
        self.ring = HerniaRing(domain, self.cfg)
        return [self.ring.residual(F, u, v, ds)]

    def prepare(self, mechanics, t: float, first: bool) -> None:
        """The ring closes from the current state (``first``), or is closed already (a
        restart inside the window)."""
        if first:
            self.ring.close(mechanics)
        else:
            self.ring.set_closed()
