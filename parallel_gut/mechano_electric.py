r"""Mechano-electric feedback: the coupling's mechanics -> EP direction (``ep.mef``, off by
default): the wall's fibre stretches and J at the nodes, handed to the EP after every
mechanics solve, and, optionally, the EP's conduction on the deformed wall.

Not in the paper, whose EP lives on the reference configuration (docs/model.md "MEF").

**What is handed over.** After each mechanics solve the nodal (P1, on the EP's own node
numbering) values of

    lambda_l = sqrt(l . C l),   lambda_c = sqrt(c . C c),   J = det F,   C = F^T F,

with F = I + grad u the *total* deformation gradient of the mechanics' displacement and l,
c its unit reference fibre directions (:mod:`parallel_gut.mechanics.fibres`). Total, not
the elastic F_e = F F_a^-1: stretch-activated channels sense the cell's length against its
rest length. A fibre shortened by its own contraction (F = F_a, lambda < 1) opens none; one
pulled longer by its neighbours or the lumen does (F_e would call the free contraction "no
stretch" and a held contraction "stretch"). The nodal value is the lumped L2 projection
q_i = int q phi_i dx / int phi_i dx (quadrature degree 2: exact for a P1 displacement and
uniform fibres): a positive average over the node's cells, partition independent, with no
point evaluation of grad u at a node (where it jumps between cells). The EP and the
mechanics share the mesh, so the forms take the mechanics' displacement Function (P1 or P2)
as it is: no interpolation between meshes or spaces.

**Conduction on the deformed wall** (``ep.mef.deformed_conduction``). In reference
coordinates the spatial diffusion div_x(D grad_x u) is Div(D_eff Grad u) / J with
D_eff = J F^-1 D F^-T, so for the isotropic D = d I of each layer D_eff = d J C^-1. The
scalar P1 stiffness with this tensor (and the zone factor) is re-assembled at every
mechanics solve from the same displacement Function (F taken at the quadrature points of
the stiffness form, degree 2) and copied into the EP's K in place
(:meth:`parallel_gut.ep.model.Electrophysiology.set_stiffness`); the 1/J is not applied to
the time derivative (the incompressible wall has J = 1 up to its volume defect).

**Off costs nothing.** :func:`configured` returns None unless ``ep.mef.enabled``; then
nothing here is built: no form compiled, no assembly, no transfer, no checkpoint entry.

The state is the last nodal stretch array and whether a transfer has happened; the coupling
checkpoints it (``coupling_mef_stretch``) so that a restart continues exactly; the deformed
stiffness is re-assembled on restore from the restored displacement.
"""
from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from petsc4py import PETSc

from parallel_gut import compat
from parallel_gut.config.schema.ep import MEFConfig
from parallel_gut.ep.stretch_activated import STRETCH_COLUMNS
from parallel_gut.io import checkpoint
from parallel_gut.mechanics.kinematics import deformation_gradient, volume_ratio
from parallel_gut.timing import Timer

#: the timer phase of the transfer (summary.json's ``phases``)
PHASE = "coupling.mef"
#: quadrature degree of the transfer's forms (F of a P2 displacement is linear per cell)
QUADRATURE_DEGREE = 2


def configured(cfg, ep, integrator, mechanics, timer: Timer | None = None):
    """The feedback of a scene: a :class:`StretchFeedback` from the mechanics' displacement
    and fibres to ``ep`` when ``ep.mef.enabled`` and the scene has both models, else None."""
    if ep is None or mechanics is None or not cfg.ep.mef.enabled:
        return None
    return StretchFeedback(ep, integrator, mechanics.displacement, mechanics.fibres,
                           cfg.ep.mef, timer=timer)


def nodal_stretch_form(displacement, fibres, test):
    """int (lambda_l w_0 + lambda_c w_1 + J w_2) dx, ``test`` on a P1 space of shape (3,)."""
    F = deformation_gradient(displacement)
    C = F.T * F
    lam_l = ufl.sqrt(ufl.dot(fibres.l, C * fibres.l))
    lam_c = ufl.sqrt(ufl.dot(fibres.c, C * fibres.c))
    dx = ufl.dx(metadata={"quadrature_degree": QUADRATURE_DEGREE})
    return (lam_l * test[0] + lam_c * test[1] + volume_ratio(F) * test[2]) * dx


def deformed_stiffness_form(displacement, factor, trial, test):
    """int factor (J C^-1 grad p) . grad q dx: the scalar stiffness of D_eff = J F^-1 F^-T."""
    F = deformation_gradient(displacement)
    D_eff = volume_ratio(F) * ufl.inv(F.T * F)
    dx = ufl.dx(metadata={"quadrature_degree": QUADRATURE_DEGREE})
    return factor * ufl.inner(D_eff * ufl.grad(trial), ufl.grad(test)) * dx


class StretchFeedback:
    """Nodal (lambda_l, lambda_c, J) from a displacement Function to the EP's stretch-activated
    current, and the deformed conduction, at every :meth:`transfer`."""

    def __init__(self, ep, integrator, displacement, fibres, cfg: MEFConfig,
                 timer: Timer | None = None):
        self.ep, self.integrator, self.cfg = ep, integrator, cfg
        self.timer = timer if timer is not None else Timer(ep.domain.comm)
        mesh = ep.domain.mesh
        self.space = compat.function_space(mesh, "Lagrange", 1, (len(STRETCH_COLUMNS),))
        if not np.allclose(self.space.tabulate_dof_coordinates(),
                           ep.V.tabulate_dof_coordinates()):
            raise RuntimeError("the stretch space and the EP space number their nodes differently")
        self.n_owned = self.space.dofmap.index_map.size_local
        w = ufl.TestFunction(self.space)
        self._form = compat.form(nodal_stretch_form(displacement, fibres, w))
        self._assembled = fem.Function(self.space)
        lumped = fem.Function(self.space)
        self._assemble(compat.form(sum(w[i] for i in range(len(STRETCH_COLUMNS))) * ufl.dx),
                       lumped)
        self._node_measure = lumped.x.array[: 3 * self.n_owned].reshape(-1, 3).copy()
        self._stiffness_form = None
        if cfg.deformed_conduction:
            scalar = compat.function_space(mesh, "Lagrange", 1)
            self._stiffness_form = compat.form(deformed_stiffness_form(
                displacement, ep.diffusivity_factor, ufl.TrialFunction(scalar),
                ufl.TestFunction(scalar)))
        self.stretch = np.ones((self.n_owned, len(STRETCH_COLUMNS)))
        self.transfers = 0

    @staticmethod
    def _assemble(form, target: fem.Function) -> None:
        """Assemble the vector ``form`` into ``target``'s owned values (ghosts added in)."""
        vec = compat.petsc_vec(target)
        with vec.localForm() as local:
            local.set(0.0)
        fem.petsc.assemble_vector(vec, form)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    def nodal_stretch(self) -> np.ndarray:
        """(lambda_l, lambda_c, J) at the owned nodes for the displacement as it is now."""
        self._assemble(self._form, self._assembled)
        values = self._assembled.x.array[: 3 * self.n_owned].reshape(-1, 3)
        return values / self._node_measure

    def transfer(self) -> None:
        """After a mechanics solve: the new stretches (and stiffness) to the EP (collective)."""
        with self.timer.phase(PHASE):
            self.stretch = self.nodal_stretch()
            self.transfers += 1
            self._hand_over()

    def _hand_over(self) -> None:
        self.ep.sac.set_stretch(self.stretch)
        if self._stiffness_form is not None:
            self.ep.set_stiffness(self._stiffness_form)
            if self.integrator is not None:
                self.integrator.stiffness_changed()

    # Checkpoint: the stretches the EP integrates with, and whether one was handed over.
    def checkpoint(self) -> tuple[dict, dict]:
        return ({"coupling_mef_stretch": checkpoint.on_dofs(self.stretch.ravel().copy(),
                                                            self.space)},
                {"transfers": self.transfers})

    def restore(self, arrays, meta: dict) -> None:
        """From :meth:`checkpoint`'s arrays or a checkpoint read back; the deformed stiffness
        from the mechanics' displacement, restored before (collective)."""
        self.transfers = int(meta["transfers"])
        self.stretch = checkpoint.restored(arrays, "coupling_mef_stretch", self.space
                                           ).reshape(-1, 3)
        if self.transfers:
            self._hand_over()
