"""The centreline of the tract: arc length s and a local frame at every point.

Every module that needs "where along the gut" or "which way is longitudinal" asks this one
object: the electrophysiology for epsilon_i(s), the mechanics for the fibre directions, the
Robin springs for r, theta and s of eta(r, s), the probes and the manometry for positions.

For a point X the centreline gives the foot point C(s) (closest point on the centreline), the
unit tangent t(s) (longitudinal direction l), the radial unit vector e_r = (X - C)/|X - C|,
the circumferential direction c = t x e_r, the radial distance r = |X - C| and the angle
theta = atan2((X - C).e2, (X - C).e1) around t, measured from e1 = the normal of the plane of
the U (+z) towards e2 = t x e1. On both limbs of the U, theta = pi/2 points at the other limb.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

E1 = np.array([0.0, 0.0, 1.0])  # normal of the plane that holds the centreline


@dataclass(frozen=True)
class Line:
    start: np.ndarray
    end: np.ndarray

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    def closest(self, x):
        d = self.end - self.start
        length = np.linalg.norm(d)
        t = d / length
        s = np.clip((x - self.start) @ t, 0.0, length)
        return s, self.start + s[:, None] * t, np.broadcast_to(t, x.shape)

    def point(self, s):
        return self.start + np.asarray(s)[..., None] * (self.end - self.start) / self.length


@dataclass(frozen=True)
class Arc:
    """A circular arc in the z = const plane: centre, radius, start angle, signed sweep."""
    centre: np.ndarray
    radius: float
    angle0: float
    sweep: float

    @property
    def length(self) -> float:
        return abs(self.sweep) * self.radius

    def _at(self, phi):
        return self.centre + self.radius * np.stack([np.cos(phi), np.sin(phi),
                                                     np.zeros_like(phi)], axis=-1)

    def closest(self, x):
        rel = x - self.centre
        phi = np.arctan2(rel[:, 1], rel[:, 0])
        # signed angular position along the sweep, wrapped into (-pi, pi] around the midpoint
        mid = self.angle0 + 0.5 * self.sweep
        dphi = np.angle(np.exp(1j * (phi - mid)))
        frac = np.clip(dphi / self.sweep + 0.5, 0.0, 1.0)
        phi_c = self.angle0 + frac * self.sweep
        sign = np.sign(self.sweep)
        tangent = sign * np.stack([-np.sin(phi_c), np.cos(phi_c), np.zeros_like(phi_c)], axis=-1)
        return frac * self.length, self._at(phi_c), tangent

    def point(self, s):
        return self._at(self.angle0 + np.asarray(s) / self.radius * np.sign(self.sweep))


class Centreline:
    """A chain of lines and arcs, parametrised by arc length s from its first point."""

    def __init__(self, segments):
        self.segments = [seg for seg in segments if seg.length > 1e-12]
        self.offsets = np.concatenate([[0.0], np.cumsum([seg.length for seg in self.segments])])

    @property
    def length(self) -> float:
        return float(self.offsets[-1])

    def segment_breaks(self) -> np.ndarray:
        return self.offsets.copy()

    # The two straight limbs of a U (or Omega): limb A is the first segment, run from its
    # open end (s = 0) inwards; limb B is the last segment, run inwards to its open end
    # (s = length). Zones given along a limb (config Zone.limb) are placed through these.
    def limb(self, name: str) -> tuple[Line, float, float]:
        """(segment, s at its start, s at its end) of limb ``name`` ('A' or 'B')."""
        i = {"A": 0, "B": len(self.segments) - 1}[name]
        seg = self.segments[i]
        if not isinstance(seg, Line):
            raise ValueError(f"limb {name} of this centreline is not straight")
        return seg, float(self.offsets[i]), float(self.offsets[i + 1])

    def limb_interval(self, name: str, d_start: float, d_end: float) -> tuple[float, float]:
        """Arc-length interval of the part of limb ``name`` that lies ``d_start`` to
        ``d_end`` from the limb's open end (on the U: the heights y)."""
        seg, s_lo, s_hi = self.limb(name)
        if not 0.0 <= d_start < d_end <= seg.length + 1e-9:
            raise ValueError(f"{d_start:g}..{d_end:g} cm is not within limb {name} "
                             f"(0..{seg.length:g} cm)")
        if name == "A":
            return s_lo + d_start, s_lo + d_end
        return s_hi - d_end, s_hi - d_start

    def facing_interval(self, name: str, s_start: float, s_end: float) -> tuple[float, float]:
        """The arc-length interval of the other limb facing the part ``s_start``..``s_end``
        of limb ``name``: the closest points of the other limb's centreline to its ends."""
        other, s_lo, _ = self.limb({"A": "B", "B": "A"}[name])
        ends = self.point([s_start, s_end])
        s, _, _ = other.closest(ends)
        return float(s_lo + s.min()), float(s_lo + s.max())

    def point(self, s) -> np.ndarray:
        """Centreline points C(s) for an array of arc lengths."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.empty((len(s), 3))
        idx = np.clip(np.searchsorted(self.offsets, s, side="right") - 1, 0, len(self.segments) - 1)
        for i, seg in enumerate(self.segments):
            m = idx == i
            if m.any():
                out[m] = seg.point(s[m] - self.offsets[i])
        return out

    def locate(self, x: np.ndarray) -> dict:
        """Arc length, foot point, frame, r and theta of the points ``x`` (N, 3)."""
        x = np.asarray(x, dtype=float).reshape(-1, 3)
        best = np.full(len(x), np.inf)
        s = np.zeros(len(x))
        foot = np.zeros_like(x)
        tangent = np.zeros_like(x)
        for i, seg in enumerate(self.segments):
            si, ci, ti = seg.closest(x)
            dist = np.linalg.norm(x - ci, axis=1)
            better = dist < best - 1e-13
            best[better] = dist[better]
            s[better] = si[better] + self.offsets[i]
            foot[better] = ci[better]
            tangent[better] = ti[better]
        rel = x - foot
        r = np.linalg.norm(rel, axis=1)
        e2 = np.cross(tangent, E1)
        theta = np.arctan2(np.einsum("ij,ij->i", rel, e2), rel @ E1)
        e_r = np.where(r[:, None] > 1e-14, rel / np.maximum(r, 1e-300)[:, None], e2)
        circumferential = np.cross(tangent, e_r)
        return {"s": s, "foot": foot, "tangent": tangent, "radial": e_r,
                "circumferential": circumferential, "r": r, "theta": theta}


def u_tube(limb_length: float, limb_spacing: float, bend_radius: float) -> Centreline:
    """The U: limb A up x = -S/2, two quarter bends joined by a straight piece, limb B down."""
    half = 0.5 * limb_spacing
    top = limb_length + bend_radius
    return Centreline([
        Line(np.array([-half, 0.0, 0.0]), np.array([-half, limb_length, 0.0])),
        Arc(np.array([-half + bend_radius, limb_length, 0.0]), bend_radius, np.pi, -0.5 * np.pi),
        Line(np.array([-half + bend_radius, top, 0.0]), np.array([half - bend_radius, top, 0.0])),
        Arc(np.array([half - bend_radius, limb_length, 0.0]), bend_radius, 0.5 * np.pi, -0.5 * np.pi),
        Line(np.array([half, limb_length, 0.0]), np.array([half, 0.0, 0.0])),
    ])


def _turn(start: np.ndarray, heading: float, radius: float, angle: float) -> tuple[Arc, np.ndarray, float]:
    """An arc from ``start`` with direction angle ``heading`` turning by ``angle`` (>0: left)."""
    side = heading + np.sign(angle) * 0.5 * np.pi      # towards the centre
    centre = start + radius * np.array([np.cos(side), np.sin(side), 0.0])
    angle0 = side + np.pi                              # polar angle of start seen from centre
    arc = Arc(centre, radius, angle0, angle)
    return arc, arc.point(abs(angle) * radius), heading + angle


def omega_tube(limb_length: float, limb_spacing: float, neck_radius: float,
               neck_angle: float) -> Centreline:
    """Limbs at ``limb_spacing`` joined through a wider loop: each limb first turns outwards
    by ``neck_angle`` [rad] on an arc of ``neck_radius``, then one arc (centred on x = 0)
    turns by pi + 2 neck_angle. The facing walls of the limbs can then be much closer than
    the loop's inner radius allows for a plain U."""
    half = 0.5 * limb_spacing
    p0 = np.array([-half, 0.0, 0.0])
    p1 = np.array([-half, limb_length, 0.0])
    neck1, p2, heading = _turn(p1, 0.5 * np.pi, neck_radius, neck_angle)
    loop_radius = (half + neck_radius * (1 - np.cos(neck_angle))) / np.cos(neck_angle)
    loop, p3, heading = _turn(p2, heading, loop_radius, -(np.pi + 2 * neck_angle))
    neck2, p4, heading = _turn(p3, heading, neck_radius, neck_angle)
    return Centreline([Line(p0, p1), neck1, loop, neck2,
                       Line(np.array([half, limb_length, 0.0]), np.array([half, 0.0, 0.0]))])


def straight(length: float, centre_y: float = 0.0, centre_z: float = 0.0) -> Centreline:
    """A straight centreline along +x from x = 0 (slab or straight tube)."""
    return Centreline([Line(np.array([0.0, centre_y, centre_z]),
                            np.array([length, centre_y, centre_z]))])
