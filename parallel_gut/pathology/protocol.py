"""What an imposed pathology may do to a run: the :class:`Pathology` protocol.

The places where a pathology enters, in the order a run reaches them
(:func:`parallel_gut.simulation.build` and :func:`parallel_gut.simulation.run` call them):

1. :meth:`~Pathology.retag` -- after meshing: new facet tags (the hernia's lumen halves);
2. :meth:`~Pathology.contact_pairs` and :meth:`~Pathology.contact_settings` -- when the
   facing walls' self-contact is built: act on it (the adhesion's tie), add pairs of its own
   (the hernia's closed lumen; they combine in one
   :class:`~parallel_gut.contact.self_contact.ContactPairs`), change what the contact loop
   reads;
3. :meth:`~Pathology.residual_terms` -- when the mechanics' residual is built: terms added
   after the lumen pressure, before the contact (the hernia ring's jaws);
4. :meth:`~Pathology.prepare` -- once, before the coupled window: e.g. the ring closes;
5. :meth:`~Pathology.checkpoint` / :meth:`~Pathology.restore` -- a state of its own, saved
   with the run's (``<name>_`` arrays, ``meta["pathology"][name]``; only when not empty).

The methods here are the no-ops a pathology that does not need one inherits (subclass this
Protocol explicitly). Arguments are the run's parts: ``domain`` a
:class:`parallel_gut.mesh.Domain`, ``spaces`` the mechanics'
:class:`~parallel_gut.mechanics.spaces.MixedSpaces`, ``walls`` the facing walls'
:class:`~parallel_gut.contact.SelfContact`, ``mechanics`` the
:class:`~parallel_gut.mechanics.problem.Mechanics`.
"""
from __future__ import annotations

from typing import Protocol


class Pathology(Protocol):
    """An imposed pathology (module doc): its name and its five entry points."""

    #: its key among the run's pathologies (checkpoint prefix, meta key)
    name: str = ""

    def retag(self, domain):
        """The domain the run continues with (default: the same)."""
        return domain

    def contact_pairs(self, walls, domain, spaces, stiffness_kPa: float, timer) -> dict:
        """{name: contact pair} to add beside the walls (default none); may act on ``walls``.
        ``stiffness_kPa``: the solid's E the walls' automatic penalty scales with."""
        return {}

    def contact_settings(self, cfg):
        """The :class:`~parallel_gut.config.ContactConfig` the contact loop reads once this
        pathology's pairs are in (default: ``cfg`` unchanged)."""
        return cfg

    def residual_terms(self, domain, F, u, v, ds) -> list:
        """UFL forms added to the mechanics' residual in this order (default none); ``F`` the
        deformation gradient, ``u``/``v`` the displacement and its test function, ``ds``
        the facet measure with the domain's tags."""
        return []

    def prepare(self, mechanics, t: float, first: bool) -> None:
        """Before the coupled window, at ``t``; ``first``: the window starts here (False: a
        restart inside it, whose checkpoint holds what the preparation did)."""

    def checkpoint(self) -> tuple[dict, dict]:
        """(arrays, meta) of its own state (io.checkpoint Fields); default none."""
        return {}, {}

    def restore(self, arrays, meta: dict) -> None:
        """From :meth:`checkpoint`'s arrays and meta, or a checkpoint read back."""
