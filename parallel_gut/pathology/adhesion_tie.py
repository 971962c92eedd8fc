"""The adhesion's tie (paper Sec. 4.5; docs/model.md "Adhesion"): the band of scar tissue
binds the two limbs' facing walls to each other.

The contact points of the facing walls inside the zone ``contact.tie_zone`` are tied to their
partners of the reference configuration, material points of the other wall, by the springs
``contact.tie_stiffness_kPa_per_cm`` (across and along the walls; out to
``contact.tie_gap_cm`` of rest gap). The springs themselves are
:class:`parallel_gut.contact.tie.MaterialTie`, set up by
:meth:`parallel_gut.contact.SelfContact.tie`; this module only says where: on the walls'
pair, at the nodes of the displacement space inside the zone, before the forms are built.
The adhesion's springs to the surroundings (eta_a) are the paper's model, in
mechanics/forms.py.
"""
from __future__ import annotations

from parallel_gut.mesh.tags import ZONE_ID
from parallel_gut.pathology.protocol import Pathology


def from_config(cfg) -> "AdhesionTie | None":
    """The tie of a scene with mechanics, self-contact and a ``contact.tie_zone``."""
    physics = set(cfg.scene.physics)
    if {"mechanics", "contact"} <= physics and cfg.contact.enabled and cfg.contact.tie_zone:
        return AdhesionTie(cfg.contact.tie_zone)
    return None


class AdhesionTie(Pathology):
    """The facing walls tied to each other in the zone ``zone`` (module doc)."""

    name = "adhesion_tie"

    def __init__(self, zone: str):
        self.zone = zone

    def contact_pairs(self, walls, domain, spaces, stiffness_kPa: float, timer) -> dict:
        """Ties the walls' points in the zone (collective); no pair of its own."""
        nodes = spaces.displacement_space.tabulate_dof_coordinates()
        walls.tie(domain.zone_of_points(nodes) == ZONE_ID[self.zone])
        return {}
