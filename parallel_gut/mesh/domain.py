"""The tagged domain every model is built on, and the error raised when it cannot be built."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parallel_gut.config import GeometryConfig
from parallel_gut.mesh.centreline import Centreline
from parallel_gut.mesh.tags import ZONE_ID

#: how far past its ends a zone still claims a node [cm]; far below any mesh size, far above
#: the round-off of coordinates (1e-15 cm)
ZONE_END_TOLERANCE_CM = 1e-9


class GeometryError(RuntimeError):
    """The geometry could not be built (bad dimensions, gmsh failure, unreadable cache)."""


def zone_intervals(zones, line: Centreline) -> list[tuple[str, float, float]]:
    """(kind, s_start, s_end) of every configured zone, in order (later zones win where they
    overlap). A zone along a limb (``limb = "A"``/``"B"``) is placed by the centreline's
    geometry and, with ``facing``, gets a second interval on the other limb: the part
    closest to it, so the two bands face each other whatever the limb spacing or bend."""
    out = []
    for i, z in enumerate(zones):
        if not z.limb:
            out.append((z.kind, z.s_start_cm, z.s_end_cm))
            continue
        try:
            s0, s1 = line.limb_interval(z.limb, z.y_start_cm, z.y_end_cm)
            out.append((z.kind, s0, s1))
            if z.facing:
                out.append((z.kind, *line.facing_interval(z.limb, s0, s1)))
        except ValueError as exc:
            raise GeometryError(f"geometry.zones[{i}]: {exc}") from None
    return out


def zone_of_s(zones, line: Centreline, s: np.ndarray) -> np.ndarray:
    """Zone id of arc lengths ``s`` on ``line`` from the configured ``zones`` (later zones
    win; a zone's ends belong to it within ``ZONE_END_TOLERANCE_CM``)."""
    zone = np.full(np.shape(s), ZONE_ID["healthy"], dtype=np.int32)
    tol = ZONE_END_TOLERANCE_CM
    for kind, s0, s1 in zone_intervals(zones, line):
        zone[(s >= s0 - tol) & (s <= s1 + tol)] = ZONE_ID[kind]
    return zone


@dataclass
class Domain:
    """A tagged mesh and the centreline that goes with it."""
    mesh: object
    cell_tags: object
    facet_tags: object
    centreline: Centreline
    kind: str
    config: GeometryConfig

    @property
    def comm(self):
        return self.mesh.comm

    def zone_of_s(self, s: np.ndarray) -> np.ndarray:
        """Zone id of arc lengths ``s`` from the configured zones (later zones win). A zone's
        ends belong to it within ``ZONE_END_TOLERANCE_CM``: the mesh has node layers on them,
        whose coordinates (and so s) differ in the last bits with the partition, and a node's
        zone (its contractility, a tie) must not."""
        return zone_of_s(self.config.zones, self.centreline, s)

    def zone_of_points(self, X: np.ndarray) -> np.ndarray:
        """Zone ids of reference points ``X`` (N, 3), by the arc length of their foot point."""
        X = np.asarray(X, float).reshape(-1, 3)
        if len(X) == 0:
            return np.zeros(0, dtype=np.int32)
        return self.zone_of_s(self.centreline.locate(X)["s"])
