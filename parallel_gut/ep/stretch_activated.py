r"""The stretch-activated current of the SMC layer: mechano-electric feedback on the membrane.

Not in the paper (its limitation: the membrane potential is the same with and without the
springs). Stretch-activated, non-selective cation channels open in proportion to the fibre
strain beyond rest and pass a current that pulls the potential towards their reversal
potential, as in cardiac MEF models (Land, Niederer; simcardems):

    I_sac = g_sac <lambda - 1>_+ (u_s - E_sac),        du_s/dt = ... - I_sac

Sign: I_sac is an outward-positive membrane current, so du_s/dt gets -I_sac. A stretched
cell (lambda > 1) below E_sac has I_sac < 0 and is depolarised towards E_sac; above E_sac it
is pulled back down; a cell at or below its rest length (lambda <= 1, e.g. while it
contracts) carries none. With E_sac between rest (0) and the plateau (1), the default 0.6,
stretch shifts the resting potential up and brings activation earlier.

lambda is the stretch of the fibre family chosen by ``ep.mef.fibre``: lambda_l = sqrt(l.C l),
lambda_c = sqrt(c.C c) (C = F^T F of the total deformation, handed over at every mechanics
solve by :mod:`parallel_gut.mechano_electric`), or for ``"both"`` the sum of the two families'
<lambda - 1>_+. Units: g_sac in 1/s per unit strain, E_sac dimensionless like u_s.

The current is nodal, like the rest of the reaction (:mod:`parallel_gut.ep.model`), and its
derivative d(-I_sac)/du_s = -g_sac <lambda - 1>_+ goes into dR/dU, so the implicit TS types
keep their Newton convergence and order, and into the stiffness bound of the explicit
reaction step (:mod:`parallel_gut.ep.stiffness`).
"""
from __future__ import annotations

import numpy as np

from parallel_gut.config.schema.ep import MEFConfig

#: columns of the nodal stretch array handed over by the mechanics
STRETCH_COLUMNS = ("lambda_l", "lambda_c", "J")


class StretchActivatedCurrent:
    """I_sac at the owned nodes of the EP: its conductance per node, set from the stretches."""

    def __init__(self, cfg: MEFConfig, n_owned: int):
        self.cfg = cfg
        self.g_sac, self.reversal = cfg.g_sac_1_s, cfg.e_sac
        #: (lambda_l, lambda_c, J) per owned node; the reference configuration until the
        #: first mechanics solve (and for good in a scene without mechanics)
        self.stretch = np.ones((n_owned, len(STRETCH_COLUMNS)))
        #: g_sac <lambda - 1>_+ per owned node [1/s]
        self.conductance = np.zeros(n_owned)

    def set_stretch(self, stretch: np.ndarray) -> None:
        """The nodal (lambda_l, lambda_c, J) of the last mechanics solve, shape (n_owned, 3)."""
        self.stretch = np.array(stretch, dtype=float, copy=True).reshape(-1, 3)
        strain_l = np.maximum(self.stretch[:, 0] - 1.0, 0.0)
        strain_c = np.maximum(self.stretch[:, 1] - 1.0, 0.0)
        drive = {"l": strain_l, "c": strain_c, "both": strain_l + strain_c}[self.cfg.fibre]
        self.conductance = self.g_sac * drive

    def current(self, smc_potential: np.ndarray) -> np.ndarray:
        """I_sac at the nodes (du_s/dt gets minus this) [1/s]."""
        return self.conductance * (smc_potential - self.reversal)

    def add_to_reaction(self, R: np.ndarray, U: np.ndarray) -> None:
        """R[:, 0] -= I_sac, in place (R and U of shape (n, 4))."""
        R[:, 0] -= self.current(U[:, 0])

    def add_to_jacobian(self, J: np.ndarray) -> None:
        """dR_0/du_s -= g_sac <lambda - 1>_+, in place (J of shape (n, 4, 4))."""
        J[:, 0, 0] -= self.conductance

    def max_conductance(self) -> float:
        """The largest g_sac <lambda - 1>_+ on this rank: its part of the stiffness bound."""
        return float(np.max(self.conductance, initial=0.0))
