"""Imposed pathologies: what a scene does to the healthy wall from outside.

The paper's model of the wall -- its material zones, the mesentery and adhesion springs
(eta, eta_a), the lumen pressure -- is in :mod:`parallel_gut.mechanics`. A pathology imposed
on it lives here, one module each, behind one small protocol
(:class:`~parallel_gut.pathology.protocol.Pathology`: retag the domain, add contact pairs,
add residual terms, prepare before the coupled window, checkpoint):

  hernia_ring    the strangulating hernia's ring that pinches the lumen shut, the closed
                 lumen's contact pair, the abdomen's springs (``mechanics.constriction``)
  adhesion_tie   the adhesion's tie of the band's facing walls to each other
                 (``contact.tie_zone``; the tie itself is contact/tie.py)

:func:`configured` gives the pathologies a scene's configuration asks for; the simulation
calls them and names none. A new pathology (a stricture, a volvulus) is a module here with
a ``from_config(cfg) -> Pathology | None``, its entry in :func:`configured`, its table in the
configuration schema and a scene file.
"""
from __future__ import annotations

from parallel_gut.pathology.protocol import Pathology

__all__ = ["Pathology", "configured"]


def configured(cfg) -> list[Pathology]:
    """The pathologies the scene ``cfg`` (a :class:`parallel_gut.config.Config`) asks for,
    in the order the run applies them."""
    from parallel_gut.pathology import adhesion_tie, hernia_ring
    found = (module.from_config(cfg) for module in (adhesion_tie, hernia_ring))
    return [p for p in found if p is not None]
