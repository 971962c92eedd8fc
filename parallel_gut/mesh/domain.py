"""The tagged domain every model is built on, and the error raised when it cannot be built."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parallel_gut.config import GeometryConfig
from parallel_gut.mesh.centreline import Centreline
from parallel_gut.mesh.tags import ZONE_ID


class GeometryError(RuntimeError):
    """The geometry could not be built (bad dimensions, gmsh failure, unreadable cache)."""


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
        """Zone id of arc lengths ``s`` from the configured zones (later zones win)."""
        zone = np.full(np.shape(s), ZONE_ID["healthy"], dtype=np.int32)
        for z in self.config.zones:
            zone[(s >= z.s_start_cm) & (s <= z.s_end_cm)] = ZONE_ID[z.kind]
        return zone
