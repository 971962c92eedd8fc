"""Self-contact: the unbiased penalty contact of two tagged surfaces, its parallel search and
THE contact loop (pairing rounds + Uzawa) that every solver with contact uses.

* :mod:`~parallel_gut.contact.closest_point` -- closest points on simplices (numpy only);
* :mod:`~parallel_gut.contact.surface` -- contact points, P1 sub-facets, nodal normals;
* :mod:`~parallel_gut.contact.search` -- the parallel k-d search (gather, prune, search);
* :mod:`~parallel_gut.contact.penalty` -- nodal fields, UFL residual, multipliers, stats;
* :mod:`~parallel_gut.contact.tangent` -- the partner-side tangent (one CSR builder);
* :mod:`~parallel_gut.contact.tie` -- the adhesion's springs between material points;
* :mod:`~parallel_gut.contact.loop` -- when to search, when a pairing is stale, Uzawa;
* :mod:`~parallel_gut.contact.protocol` -- :class:`ContactModel`, what solvers need;
* :mod:`~parallel_gut.contact.self_contact` -- :class:`SelfContact`, the composition.
"""
from parallel_gut.contact.loop import (ContactLoop, LoopResult, snes_hooks,
                                       solve_with_contact)
from parallel_gut.contact.protocol import ContactModel
from parallel_gut.contact.self_contact import SelfContact

__all__ = ["SelfContact", "ContactModel", "ContactLoop", "LoopResult", "solve_with_contact",
           "snes_hooks"]
