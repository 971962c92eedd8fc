"""Facet and cell tags of every domain: the one source of these numbers.

  facets  END_PROXIMAL (s = 0, Gamma_D1), END_DISTAL (s = end, Gamma_D2),
          CONTACT_1 / CONTACT_2 (Gamma_c1 on limb A, Gamma_c2 on limb B),
          OUTER (the remaining outer surface, Robin springs), LUMEN;
          derived after meshing (never in the cached meshes): LUMEN_HALF_1 / LUMEN_HALF_2,
          the two facing halves of the lumen wall in the strangulation zone
          (pathology/hernia_ring.py), the inner-wall contact pair of the hernia
  cells   ZONE_ID[kind] for healthy, pre_strangulation, strangulation, adhesion

The values are stored in the cached meshes (``meshes/``): do not renumber.
"""
from __future__ import annotations

from parallel_gut.config import ZONE_KINDS

END_PROXIMAL, END_DISTAL, CONTACT_1, CONTACT_2, OUTER, LUMEN = 1, 2, 3, 4, 5, 6
FACET_NAMES = {END_PROXIMAL: "end_proximal", END_DISTAL: "end_distal", CONTACT_1: "contact_1",
               CONTACT_2: "contact_2", OUTER: "outer", LUMEN: "lumen"}
#: the lumen wall of the strangulation zone split into two facing halves (not meshed: retagged
#: from LUMEN by parallel_gut.pathology.hernia_ring.with_lumen_halves)
LUMEN_HALF_1, LUMEN_HALF_2 = 7, 8
LUMEN_TAGS = (LUMEN, LUMEN_HALF_1, LUMEN_HALF_2)
ZONE_ID = {kind: i + 1 for i, kind in enumerate(ZONE_KINDS)}
