r"""Active-strain, incompressible, anisotropic mechanics of the gut wall (paper Sec. 2.3, 4):
the composition of the parts.

Find the displacement u [cm] and the hydrostatic pressure p [kPa] with R(u, p; v, q) = 0 for
all (v, q), the residual of :mod:`~parallel_gut.mechanics.forms` (strain energy of
:mod:`~parallel_gut.mechanics.material` on the active-strain split of
:mod:`~parallel_gut.mechanics.kinematics` with the fibres of
:mod:`~parallel_gut.mechanics.fibres`; springs and lumen pressure of
:mod:`~parallel_gut.mechanics.boundary_conditions`; optionally a contact term), on the mixed
space of :mod:`~parallel_gut.mechanics.spaces`, for the active strains and lumen pressure of
:mod:`~parallel_gut.mechanics.activation`, by the Newton-Krylov solver of
:mod:`~parallel_gut.mechanics.solver` (PETSc SNES, prefix ``mech_``).

Elements: P1-P1 with the Brezzi-Pitkaranta term zeta = zeta_factor h^2 / mu (default; it
perturbs J - 1 by O(h^2)), or Taylor-Hood P2-P1 (zeta = 0).

A step (new activation and lumen pressure) is reached in increments: an increment whose
Newton solve diverges is halved and retried, a converged one lets the next grow again; after
``max_cutbacks`` halvings the step fails with
:class:`~parallel_gut.failures.MechanicsDivergence`, whose message lists the SNES reasons.
``solve(increments=...)`` takes other continuation settings for one solve (a caller that
ramps a load of its own and cuts that back itself allows none).

Extra residual terms (``extra_terms``): callables ``(domain, F, u, v, ds) -> [forms]`` added
after the lumen pressure and before the contact (:func:`parallel_gut.mechanics.forms.build`);
the imposed pathologies' terms (:mod:`parallel_gut.pathology`) come in this way, so that
nothing here names one.

Contact (optional): a contact model (:class:`parallel_gut.contact.protocol.ContactModel`)
built on ``spaces.displacement_space`` by whoever builds both, with
``spaces.displacement_jacobian_numbering()`` for its partner tangent. Its ``residual(u, v)``
is added to R before the Jacobian is derived; :func:`parallel_gut.contact.loop.snes_hooks`
wire its search per Newton iteration (``cfg.update == "newton"``) and its partner tangent
(``cfg.partner_tangent``) into the SNES; every load increment is one call of the contact
loop's pairing rounds, and its outer (Uzawa) loop runs once after the last increment
(:class:`parallel_gut.contact.loop.ContactLoop`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import compat
from parallel_gut.config import IncrementConfig, MechanicsConfig
from parallel_gut.contact.loop import ContactLoop, LoopResult, snes_hooks
from parallel_gut.failures import MechanicsDivergence
from parallel_gut.io import checkpoint
from parallel_gut.mechanics import boundary_conditions as bc
from parallel_gut.mechanics import fibres as fibre_fields
from parallel_gut.mechanics import forms as mechanics_forms
from parallel_gut.mechanics.activation import ActivationState
from parallel_gut.mechanics.material import Material
from parallel_gut.mechanics.predictor import Predictor
from parallel_gut.mechanics.solver import PREFIX, reason_name, snes_problem
from parallel_gut.mechanics.spaces import MixedSpaces
from parallel_gut.mechanics.volume import VolumeMeasures
from parallel_gut.mesh.tags import END_DISTAL, END_PROXIMAL
from parallel_gut.timing import Timer

SOLVE_PHASE = "mechanics.solve"
#: what :attr:`Mechanics.totals` counts over all steps (and checkpoints); fresh_pc_retries:
#: solves repeated with the lagged preconditioner rebuilt fresh (solvers/snes.py), before
#: any cut-back
COUNTERS = ("steps", "increments", "cutbacks", "newton_its", "krylov_its", "fresh_pc_retries")


@dataclass
class StepReport:
    """What one call of :meth:`Mechanics.solve` did."""
    increments: int = 0             # converged increments
    cutbacks: int = 0
    newton_its: int = 0             # over all solves of the step (failed ones included)
    krylov_its: int = 0
    fresh_pc_retries: int = 0       # solves repeated with a fresh preconditioner
    outer_iterations: int = 0       # Uzawa iterations (contact)
    pairing_rounds: int = 0         # Newton solves with a fresh contact pairing
    wall_s: float = 0.0
    failures: list = field(default_factory=list)    # "fraction 0.5 -> 1: DIVERGED_..." lines
    residual_norms: list = field(default_factory=list)  # of the last converged solve

    @property
    def krylov_its_per_newton(self) -> float:
        return self.krylov_its / max(self.newton_its, 1)


class Mechanics:
    """The wall's quasi-static mechanics on a :class:`parallel_gut.mesh.Domain`."""

    def __init__(self, domain, cfg: MechanicsConfig, spaces: MixedSpaces | None = None,
                 contact=None, fibres=None, material=None, dirichlet=None,
                 prefix: str = PREFIX, timer: Timer | None = None, extra_terms=()):
        """``spaces``: the mixed space (made here if not given; the contact model must live
        on its displacement space). ``contact``: a contact model or None. ``fibres``
        (:class:`fibres.Fibres`), ``material`` (:class:`material.Material`): defaults from
        the centreline and the zone table. ``dirichlet``: callable W -> list of DirichletBCs
        replacing the clamped ends (e.g. symmetry planes in tests). ``extra_terms``:
        residual terms of :func:`forms.build` (module doc), e.g. an imposed pathology's."""
        self.domain, self.cfg, self.contact = domain, cfg, contact
        mesh = self.mesh = domain.mesh
        self.comm = mesh.comm
        self.timer = timer if timer is not None else Timer(self.comm)
        self.spaces = spaces if spaces is not None else MixedSpaces(mesh, cfg.element)
        if self.spaces.mesh is not mesh or self.spaces.element != cfg.element:
            raise ValueError(f"spaces are for {self.spaces.element} on another mesh or "
                             f"element than the mechanics' ({cfg.element})")
        self.W = self.spaces.W
        self.state = fem.Function(self.W, name="mechanics_state")
        #: the current displacement [cm] (collapsed, P1 or P2), synchronised after each solve
        self.displacement = fem.Function(self.spaces.V, name="displacement")
        self.pressure = fem.Function(self.spaces.Q, name="pressure")
        #: P1 copies for XDMF output (see :meth:`update_outputs`)
        self.displacement_out = fem.Function(compat.function_space(mesh, "Lagrange", 1, (3,)),
                                             name="displacement")
        self.pressure_out = fem.Function(compat.function_space(mesh, "Lagrange", 1),
                                         name="pressure")
        self.activation = ActivationState(domain, cfg)
        self.fibres = fibres if fibres is not None else fibre_fields.from_centreline(
            domain, cfg.omega_deg)
        self.material = material if material is not None else Material(
            mesh, domain.cell_tags, cfg.material)
        self.forms = mechanics_forms.build(domain, cfg, self.state, self.activation,
                                           self.fibres, self.material, contact,
                                           extra_terms)
        self.volume = VolumeMeasures(domain, self.forms.J, self.forms.dx)
        self.bcs = self._dirichlet_bcs(dirichlet)
        self.problem, self._fieldsplit = snes_problem(
            self.forms, self.state, self.bcs, self.spaces, cfg.linear_solver, prefix,
            cfg.newton_rtol, **self._contact_hooks())
        #: the contact loop (pairing rounds, outer loop); without contact a round is one solve
        self.loop = ContactLoop(contact,
                                lambda stop_below=None: self.problem.solve(stop_below),
                                lambda: self.problem.residual_norm(),
                                self._current_displacement,
                                *self.problem.snes.getTolerances()[:2])
        self.predictor = Predictor(cfg.predictor, self.state, self.spaces.n_owned)
        self.counters = dict.fromkeys(COUNTERS, 0)
        self._wall_offset = -self.timer.total(SOLVE_PHASE)  # solves before this object

    def _dirichlet_bcs(self, dirichlet) -> list:
        if dirichlet is not None:
            return list(dirichlet(self.W))
        if self.cfg.fixed_ends:
            return bc.clamped(self.W, self.domain.facet_tags, (END_PROXIMAL, END_DISTAL))
        return []

    def _contact_hooks(self) -> dict:
        """The contact's SNESProblem hooks (:func:`parallel_gut.contact.loop.snes_hooks`) on
        the u parts of W's test and trial functions, Dirichlet rows in W's numbering."""
        if self.contact is None:
            return {}
        bc_local = (np.concatenate([b.dof_indices()[0] for b in self.bcs]) if self.bcs
                    else np.zeros(0, dtype=np.int32))
        bc_global = self.spaces.global_indices(bc_local[bc_local < self.spaces.n_owned])
        return snes_hooks(self.contact, self._current_displacement, self.forms.u,
                          test=ufl.split(ufl.TestFunction(self.W))[0],
                          trial=ufl.split(ufl.TrialFunction(self.W))[0], bc_global=bc_global)

    # ----------------------------------------------------------------------------------------
    # Inputs
    def set_activation(self, smc_potential: fem.Function, dt: float | None = None) -> None:
        """Target active strains of the next :meth:`solve` from the SMC potential (a scalar
        P1 Function on the same mesh; interpolated). ``dt`` [s]: step for the optional lag."""
        self.activation.set_from_potential(smc_potential, dt=dt)

    def set_activation_strains(self, gamma_l: np.ndarray, gamma_c: np.ndarray,
                               dt: float | None = None) -> None:
        """Target nodal active strains (arrays over the local P1 dofs, ghosts included)."""
        self.activation.set_strains(gamma_l, gamma_c, dt=dt)

    def set_prescribed_activation(self, t: float) -> None:
        """Target activation from the configured prescribed u_s(s, t) (scenes without EP)."""
        self.activation.set_prescribed(t)

    def set_lumen_pressure(self, pressure_kPa: float) -> None:
        """Target follower pressure on the lumen for the next :meth:`solve` [kPa]; the
        forms have its term only if ``mechanics.lumen_pressure_kPa`` was not 0."""
        if pressure_kPa != 0.0 and not self.forms.lumen_pressure:
            raise ValueError("a lumen pressure needs mechanics.lumen_pressure_kPa != 0 when "
                             "the mechanics is built: its term is left out otherwise")
        self.activation.set_lumen_pressure(pressure_kPa)

    def predict(self, t: float) -> None:
        """Start the next :meth:`solve`, the one for time ``t`` [s], from the configured
        guess (``mechanics.predictor``, :mod:`parallel_gut.mechanics.predictor`)."""
        self.predictor.predict(t)

    # ----------------------------------------------------------------------------------------
    # Solve
    def _sync(self) -> None:
        """Copy the state's displacement and pressure into the collapsed Functions."""
        self.spaces.split(self.state, self.displacement, self.pressure)

    def _current_displacement(self) -> fem.Function:
        self._sync()
        return self.displacement

    def solve(self, increments: IncrementConfig | None = None) -> StepReport:
        """Reach the target activation/pressure in increments (see the module doc), then the
        contact's outer loop. ``increments``: the continuation settings of this solve
        (default ``cfg.increments``)."""
        retries = self.problem.fresh_pc_retries
        with self.timer.phase(SOLVE_PHASE):
            report, result = StepReport(), LoopResult()
            self._increments(report, result, increments if increments is not None
                               else self.cfg.increments)
            self.activation.accept()
            self.loop.outer_loop(result)
            if not result.solved:
                raise MechanicsDivergence(
                    f"mechanics: Newton failed in contact outer iteration "
                    f"{result.outer_iterations}: {reason_name(result.last.reason)}",
                    reason=reason_name(result.last.reason))
            self._sync()
            self.predictor.accept()
        report.newton_its, report.krylov_its = result.newton_its, result.krylov_its
        report.pairing_rounds = result.pairing_rounds
        report.outer_iterations = result.outer_iterations
        report.fresh_pc_retries = self.problem.fresh_pc_retries - retries
        report.wall_s = self.timer.last[SOLVE_PHASE]
        self._count(report)
        return report

    def _increments(self, report: StepReport, result: LoopResult,
                    inc: IncrementConfig) -> None:
        """Load continuation from the accepted to the target activation with cut-backs; each
        increment is one round of the contact loop's pairing rounds (one Newton solve
        without contact)."""
        done, step = 0.0, inc.initial_fraction
        while done < 1.0:
            trial = min(1.0, done + step)
            self.activation.apply(trial)
            last = self.loop.pairing_rounds(result).last
            if last.converged:
                done = trial
                report.increments += 1
                report.residual_norms = last.residual_norms
                step = min(step * inc.growth, 1.0)
                continue
            report.failures.append(f"increment {done:.4g} -> {trial:.4g}: "
                                   f"{reason_name(last.reason)} after "
                                   f"{last.newton_its} Newton its")
            report.cutbacks += 1
            if report.cutbacks > inc.max_cutbacks:
                self.activation.apply(done)
                self.activation.accept_current()
                self._sync()
                raise MechanicsDivergence(
                    f"mechanics: no convergence after {inc.max_cutbacks} cut-backs; reached "
                    f"{done:.4g} of the step. SNES: " + "; ".join(report.failures),
                    reason=reason_name(last.reason))
            step *= 0.5

    def _count(self, report: StepReport) -> None:
        c = self.counters
        c["steps"] += 1
        for key in COUNTERS[1:]:
            c[key] += getattr(report, key)

    # ----------------------------------------------------------------------------------------
    # Outputs
    def update_outputs(self) -> None:
        """Fill the P1 output Functions (displacement_out, pressure_out) from the state."""
        self._sync()
        # interpolation, not an array copy: collapsed sub-spaces number their dofs differently
        self.displacement_out.interpolate(self.displacement)
        self.pressure_out.interpolate(self.pressure)

    def max_displacement(self) -> float:
        """max |u| over the nodes [cm] (all ranks)."""
        u = self.displacement.x.array.reshape(-1, 3)
        local = float(np.max(np.linalg.norm(u, axis=1))) if len(u) else 0.0
        return self.comm.allreduce(local, op=MPI.MAX)

    def volume_change(self) -> float:
        """|| J - 1 ||_L2 / |Omega|^(1/2) (incompressibility defect; :mod:`.volume`)."""
        return self.volume.defect()

    def slice_volume_change(self) -> float:
        """The largest volume change of a slice of the wall (:mod:`.volume`)."""
        return self.volume.slice_change()

    def dofs(self) -> int:
        return self.spaces.dofs()

    # ----------------------------------------------------------------------------------------
    # State
    @property
    def totals(self) -> dict:
        """The counters over all steps and the wall time of the solves [s]."""
        return {**self.counters, "wall_s": self._wall_offset + self.timer.total(SOLVE_PHASE)}

    def checkpoint(self) -> tuple[dict, dict]:
        """(owned arrays, scalars) that :meth:`restore` needs to continue exactly: the
        state, the accepted activation and lumen pressure, the contact's own state."""
        arrays = {"state": checkpoint.on_dofs(self.state.x.array[:self.spaces.n_owned].copy(),
                                              self.spaces.W)}
        gammas, lumen_pressure = self.activation.checkpoint()
        arrays.update(gammas)
        if self.contact is not None:
            arrays.update(self.contact.checkpoint_arrays())
        predicted, predictor_meta = self.predictor.checkpoint()
        arrays.update(predicted)
        meta = {"lumen_pressure_kPa": lumen_pressure, "totals": self.totals}
        return arrays, {**meta, "predictor": predictor_meta} if predictor_meta else meta

    def restore(self, arrays, meta: dict) -> None:
        """From :meth:`checkpoint`'s arrays or a checkpoint read back (io.checkpoint)."""
        self.state.x.array[:] = checkpoint.restored(arrays, "state", self.spaces.W, ghosts=True)
        self.activation.restore(arrays, meta["lumen_pressure_kPa"])
        if self.contact is not None:
            self.contact.restore_arrays(arrays)
        self.predictor.restore(arrays, meta.get("predictor", {}))
        totals = meta["totals"]     # a counter added later (fresh_pc_retries) is 0 before
        self.counters.update({k: totals.get(k, 0) for k in COUNTERS})
        self._wall_offset = totals["wall_s"] - self.timer.total(SOLVE_PHASE)
        self._sync()

    def stats(self) -> dict:
        t = self.totals
        t["krylov_its_per_newton"] = t["krylov_its"] / max(t["newton_its"], 1)
        t["dofs"] = self.dofs()
        t["element"] = self.cfg.element
        t["linear_solver"] = "fieldsplit" if self._fieldsplit is not None else "other"
        t["jacobian_assembly"] = self.problem.jacobian_assembly
        return t
