"""What a solver and :mod:`parallel_gut.contact.loop` need of a contact model.

:class:`~parallel_gut.contact.SelfContact` implements it; a stand-in (e.g. springs in a
test) implements the same methods. Solvers code against this Protocol only: no hasattr or
getattr probing.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

from parallel_gut.config import ContactConfig


@runtime_checkable
class ContactModel(Protocol):
    #: the contact settings; the loop reads ``update``, ``max_pairing_iterations``,
    #: ``augmented_lagrangian``, ``al_max_iterations``, solvers ``partner_tangent``
    cfg: ContactConfig
    #: the largest accepted Uzawa step max |lambda_new - lambda| / K0 [cm]
    al_tolerance: float

    def residual(self, u, v):
        """The contact term (UFL) to ADD to the residual; ``u`` the displacement as the
        residual uses it (a Function, or a ``ufl.split`` part of a mixed state), ``v`` the
        matching test function."""

    def update(self, displacement) -> None:
        """The contact search at ``displacement`` (a Function on the model's displacement
        space); the pairing is then frozen until the next update. Collective."""

    def refresh_partners(self, displacement) -> None:
        """Move the partner points with ``displacement``, keeping the pairing (so that the
        residual matches :meth:`add_partner_tangent` within a linearisation). Collective."""

    def add_partner_tangent(self, A, u, test=None, trial=None, bc_global=None) -> None:
        """Add the partner side of the linearisation to the assembled Jacobian ``A`` (in the
        numbering given to the model at construction); rows/columns ``bc_global`` (global
        indices of Dirichlet dofs owned by this rank) untouched; calls ``A.assemble()``."""

    def multiplier_change(self) -> float:
        """Size of the Uzawa step from the gaps of the last update (0 without multipliers)."""

    def update_multipliers(self) -> None:
        """Apply that Uzawa step."""

    def stats(self) -> dict:
        """Diagnostics of the last update (collective)."""

    def checkpoint_arrays(self) -> dict:
        """The model's own state a restart needs (owned values; keys unique in a checkpoint):
        ``io.checkpoint.on_dofs(values, space)`` Fields restart on any rank count, plain
        arrays only on the partition that wrote them."""

    def restore_arrays(self, arrays) -> None:
        """Restore what :meth:`checkpoint_arrays` gave (``arrays`` may hold other keys; read
        them with ``io.checkpoint.restored(arrays, name, space)``)."""
