"""THE contact loop: when to search, when a pairing is stale, and the Uzawa outer loop.

One policy for every solver with contact: the mechanics
(:class:`parallel_gut.mechanics.problem.Mechanics`), the small-strain elastic problem of the
Hertz benchmark (:mod:`parallel_gut.mechanics.linear_elasticity`) and the tests. The solver
supplies three callables and its tolerances; the contact is a
:class:`~parallel_gut.contact.protocol.ContactModel` (or None: then a round is one solve).

    loop = ContactLoop(contact, newton, residual_norm, displacement, rtol, atol)

- ``newton(stop_below) -> SolveResult``: one SNES solve from the current state
  (SNESProblem.solve), which may stop once ||F|| <= ``stop_below`` (None: its own
  tolerances only);
- ``residual_norm() -> float``: ||F|| at the current state with the current pairing;
- ``displacement() -> fem.Function``: the displacement on the contact's space, synchronised
  with the current state (a mixed solver copies its u part first);
- ``rtol``, ``atol``: the SNES tolerances (Mechanics: ``snes.getTolerances()[:2]``; the
  Hertz problem: 1e-9, 1e-9).

Pairing rounds, :meth:`ContactLoop.pairing_rounds` (per load increment)::

    for round k = 0 .. cfg.max_pairing_iterations - 1:
        search at the current displacement
        k > 0 and ||F|| <= max(rtol ||F_0||, atol)  ->  consistent, stop
                              (||F_0||: round 0's residual, after its search)
        Newton solve          (failed -> stop, not consistent; from round 1 on it stops
                               at max(rtol ||F_0||, atol) too: the test's own target)
    all rounds solved: search once more and apply the same test (``consistent`` says)

This residual test is the one staleness test: it asks whether the solution is still
converged under the pairing found at it. (Until issue 8 a second test compared the gaps of
a repeated search against the solved ones; on the scene paths it never fired after the
residual test had passed: the repeated search gave bit-identical gaps.) With
``cfg.update == "newton"`` the SNES also searches before every Newton iteration
(:func:`snes_hooks`); the rounds are the same.

Outer loop, :meth:`ContactLoop.outer_loop` (once per load step, after its increments; only
with ``cfg.augmented_lagrangian``, and only from a consistent pairing: Uzawa steps from a
stale pairing make the loop oscillate)::

    repeat:
        size = max |lambda_new - lambda| / K0 of the Uzawa step from the last search's gaps
        size <= contact.al_tolerance  ->  al_converged, stop
        after cfg.al_max_iterations updates  ->  not al_converged, stop
        lambda <- lambda_new, pairing rounds (they start with a search)

No search is repeated at a displacement that was just searched. :meth:`ContactLoop.solve`
runs both (the Hertz problem, the tests). The mechanics runs :meth:`pairing_rounds` per load
increment inside its cut-back loop, with one :class:`LoopResult` for the whole step, and
:meth:`outer_loop` once after all increments converged.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class LoopResult:
    """What the loop did (accumulated over the calls that were given the same result)."""
    last: object = None             # the SolveResult of the last Newton solve
    newton_its: int = 0
    krylov_its: int = 0
    pairing_rounds: int = 0         # Newton solves after a fresh search (0 without contact)
    outer_iterations: int = 0       # multiplier updates, each followed by pairing rounds
    consistent: bool = True         # the last solve's pairing is the pairing at its solution
    al_converged: bool = True
    al_history: list = field(default_factory=list)  # Uzawa step sizes [cm]

    @property
    def solved(self) -> bool:
        """The last Newton solve converged."""
        return self.last is not None and self.last.converged

    @property
    def converged(self) -> bool:
        """Solved, with a consistent pairing and (augmented Lagrangian) converged multipliers."""
        return self.solved and self.consistent and self.al_converged


class ContactLoop:
    """The pairing rounds and the Uzawa loop around a solver's Newton solve (module doc)."""

    def __init__(self, contact, newton, residual_norm, displacement, rtol: float,
                 atol: float):
        self.contact, self.newton, self.residual_norm = contact, newton, residual_norm
        self.displacement, self.rtol, self.atol = displacement, rtol, atol

    def _solve(self, res: LoopResult, stop_below: float | None = None) -> None:
        result = self.newton(stop_below)
        res.last = result
        res.newton_its += result.newton_its
        res.krylov_its += result.krylov_its
        res.pairing_rounds += self.contact is not None

    def _search(self) -> None:
        self.contact.update(self.displacement())

    def pairing_rounds(self, result: LoopResult | None = None) -> LoopResult:
        """Search + solve rounds until the pairing is consistent (see the module doc)."""
        res = result if result is not None else LoopResult()
        if self.contact is None:
            self._solve(res)
            return res
        reference = None
        for k in range(self.contact.cfg.max_pairing_iterations):
            self._search()
            if k > 0 and self.residual_norm() <= max(self.rtol * reference, self.atol):
                res.consistent = True
                return res
            if reference is None:
                reference = self.residual_norm()
                self._solve(res)
            else:       # the step's target, not rtol times this round's small residual
                self._solve(res, max(self.rtol * reference, self.atol))
            if not res.last.converged:
                res.consistent = False
                return res
        self._search()
        res.consistent = self.residual_norm() <= max(self.rtol * reference, self.atol)
        return res

    def outer_loop(self, result: LoopResult) -> LoopResult:
        """The Uzawa loop after a consistent solve (augmented Lagrangian only)."""
        res, contact = result, self.contact
        if contact is None or not contact.cfg.augmented_lagrangian or not (
                res.solved and res.consistent):
            return res
        for k in range(contact.cfg.al_max_iterations + 1):
            size = contact.multiplier_change()
            res.al_history.append(size)
            if size <= contact.al_tolerance:
                res.al_converged = True
                return res
            if k == contact.cfg.al_max_iterations:
                break
            contact.update_multipliers()
            res.outer_iterations += 1
            self.pairing_rounds(res)
            if not (res.solved and res.consistent):
                return res
        res.al_converged = False
        return res

    def solve(self) -> LoopResult:
        """Pairing rounds, then the outer loop: one load step."""
        return self.outer_loop(self.pairing_rounds())


def solve_with_contact(contact, newton, residual_norm, displacement, rtol: float,
                       atol: float) -> LoopResult:
    """One load step with contact: :meth:`ContactLoop.solve`."""
    return ContactLoop(contact, newton, residual_norm, displacement, rtol, atol).solve()


def snes_hooks(contact, displacement, u, test=None, trial=None, bc_global=None) -> dict:
    """The SNESProblem hooks the contact settings ask for: a search before every Newton
    iteration (``cfg.update == "newton"``), and with ``cfg.partner_tangent`` the partner
    refresh before every evaluation and the partner tangent after every Jacobian assembly.
    ``u``, ``test``, ``trial``: as in the residual (``ufl.split`` parts for a mixed space,
    else None for V's own test/trial functions); ``bc_global``: the owned Dirichlet rows in
    the matrix numbering."""
    if contact is None:
        return {}
    hooks = {}
    if contact.cfg.update == "newton":
        hooks["before_iteration"] = lambda state: contact.update(displacement())
    if contact.cfg.partner_tangent:
        hooks["before_evaluation"] = lambda state: contact.refresh_partners(displacement())
        hooks["after_jacobian_assembly"] = lambda A: contact.add_partner_tangent(
            A, u, test=test, trial=trial, bc_global=bc_global)
    return hooks
