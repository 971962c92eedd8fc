r"""Activation of the wall: the law from the SMC potential to the active strains, the
prescribed potential of scenes without EP, and the activation state of a mechanics step.

The law (docs/model.md, a documented choice): the SMC potential u_s (a scalar P1 Function,
from the EP or prescribed) gives the active strains at the nodes,

    gamma_j = max(-beta_j <u_s - u_th>_+, -max_shortening),   j = l, c,

and :mod:`parallel_gut.mechanics.forms` completes them with gamma_n: 0 by default (F_a = I +
gamma_l l(x)l + gamma_c c(x)c, det F_a < 1, so the incompressible wall resists the
contraction), or the isochoric radial term (det F_a = 1) with ``isochoric = true``. Each
node develops the share ``contractility`` of its zone's material (1 in healthy tissue; the
adhesion scene's scar band less). Optionally they are lagged, tau dgamma/dt = gamma* -
gamma (backward Euler over the step).

The state: a step of the mechanics moves from the *accepted* strains and lumen pressure (the
last converged step) to the step's *target*; the solver reaches it in load fractions
(:meth:`ActivationState.apply`), and on convergence the target becomes the accepted state.
"""
from __future__ import annotations

import numpy as np
from dolfinx import fem

from parallel_gut import compat
from parallel_gut.config import MechanicsConfig, PrescribedActivation
from parallel_gut.io import checkpoint
from parallel_gut.mesh.tags import ZONE_ID


def activation_strains(smc_potential: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Nodal (gamma_l, gamma_c) from nodal u_s, the law of docs/model.md (``cfg``:
    ActivationConfig)."""
    drive = np.maximum(np.asarray(smc_potential) - cfg.threshold, 0.0)
    cap = -cfg.max_shortening
    return np.maximum(-cfg.beta_l * drive, cap), np.maximum(-cfg.beta_c * drive, cap)


def prescribed_smc_potential(target: fem.Function, s_nodes: np.ndarray,
                             p: PrescribedActivation, t: float) -> None:
    """u_s(s, t) = amplitude min(t / ramp, 1) w(s) into the P1 Function ``target``; w = 1 on
    [s_start, s_end] with cosine edges of width ``edge_cm`` outside."""
    outside = np.maximum(p.s_start_cm - s_nodes, 0.0) + np.maximum(s_nodes - p.s_end_cm, 0.0)
    if p.edge_cm > 0:
        window = np.where(outside < p.edge_cm,
                          0.5 * (1.0 + np.cos(np.pi * np.minimum(outside / p.edge_cm, 1.0))), 0.0)
    else:
        window = (outside <= 0).astype(float)
    target.x.array[:] = p.amplitude * min(t / p.ramp_time_s, 1.0) * window


def zone_contractility(domain, table, s_nodes: np.ndarray) -> np.ndarray:
    """Each node's share of the active strains: the ``contractility`` of its zone (by the arc
    length ``s_nodes``, :meth:`parallel_gut.mesh.domain.Domain.zone_of_s`) in the
    MaterialTable ``table``; ones where no zone departs from 1 (no zone lookup then)."""
    by_zone = {ZONE_ID[name]: getattr(table, name).contractility for name in ZONE_ID}
    if all(c == 1.0 for c in by_zone.values()):
        return np.ones(len(s_nodes))
    lookup = np.ones(max(by_zone) + 1)
    for zone, c in by_zone.items():
        lookup[zone] = c
    return lookup[domain.zone_of_s(s_nodes)]


class ActivationState:
    """Nodal active strains (P1 Functions ``gamma_l``, ``gamma_c``) and the lumen pressure
    (Constant ``lumen_pressure`` [kPa]) that the forms see, with the accepted values and the
    step's target between which :meth:`apply` places them."""

    def __init__(self, domain, cfg: MechanicsConfig):
        self.cfg = cfg
        mesh = domain.mesh
        self.P1 = compat.function_space(mesh, "Lagrange", 1)
        self.smc_potential = fem.Function(self.P1, name="smc_potential")
        self.gamma_l = fem.Function(self.P1, name="gamma_l")
        self.gamma_c = fem.Function(self.P1, name="gamma_c")
        self._gamma_accepted = (self.gamma_l.x.array.copy(), self.gamma_c.x.array.copy())
        self._gamma_target = tuple(a.copy() for a in self._gamma_accepted)
        self.lumen_pressure = fem.Constant(mesh, compat.scalar_type(0.0))
        self._p0_accepted = 0.0
        self._p0_target = cfg.lumen_pressure_kPa
        #: arc length of every P1 node (the prescribed activation's coordinate)
        self.s_nodes = domain.centreline.locate(self.P1.tabulate_dof_coordinates())["s"]
        #: share of the law's strains each P1 node's zone develops (ZoneMaterial.contractility)
        self.contractility = zone_contractility(domain, cfg.material, self.s_nodes)

    # Targets of the next step
    def set_from_potential(self, smc_potential: fem.Function, dt: float | None = None) -> None:
        """Target strains from the SMC potential (a scalar P1 Function on the same mesh;
        interpolated). ``dt`` [s]: step for the optional lag."""
        self.smc_potential.interpolate(smc_potential)
        self.set_strains(*self._law(), dt=dt)

    def _law(self) -> tuple[np.ndarray, np.ndarray]:
        """The law's nodal strains from ``self.smc_potential``, scaled by the zones'
        contractility."""
        gamma_l, gamma_c = activation_strains(self.smc_potential.x.array, self.cfg.activation)
        return self.contractility * gamma_l, self.contractility * gamma_c

    def set_strains(self, gamma_l: np.ndarray, gamma_c: np.ndarray,
                    dt: float | None = None) -> None:
        """Target nodal strains (arrays over the local P1 dofs, ghosts included)."""
        tau = self.cfg.activation.relaxation_time_s
        target = [np.asarray(gamma_l, float), np.asarray(gamma_c, float)]
        if tau > 0 and dt is not None:
            a = dt / tau
            target = [(old + a * new) / (1.0 + a) for old, new in zip(self._gamma_accepted,
                                                                        target)]
        self._gamma_target = tuple(target)

    def set_prescribed(self, t: float) -> None:
        """Target strains from the configured prescribed u_s(s, t)."""
        prescribed_smc_potential(self.smc_potential, self.s_nodes, self.cfg.prescribed, t)
        self.set_strains(*self._law())

    def set_lumen_pressure(self, pressure_kPa: float) -> None:
        self._p0_target = float(pressure_kPa)

    # Load continuation
    def apply(self, fraction: float) -> None:
        """Strains and lumen pressure at ``fraction`` of the way from accepted to target."""
        for fn, old, new in zip((self.gamma_l, self.gamma_c), self._gamma_accepted,
                                self._gamma_target):
            fn.x.array[:] = old + fraction * (new - old)
        self.lumen_pressure.value = self._p0_accepted + fraction * (self._p0_target
                                                                    - self._p0_accepted)

    def accept(self) -> None:
        """The target was reached: it is the new accepted state."""
        self._gamma_accepted = tuple(a.copy() for a in self._gamma_target)
        self._p0_accepted = self._p0_target

    def accept_current(self) -> None:
        """Accept what :meth:`apply` last set (a step that stopped part of the way)."""
        self._gamma_accepted = (self.gamma_l.x.array.copy(), self.gamma_c.x.array.copy())
        self._p0_accepted = float(self.lumen_pressure.value)

    # Checkpoint
    def checkpoint(self) -> tuple[dict, float]:
        """(owned accepted strains {"gamma_l", "gamma_c"} as checkpoint Fields on P1,
        accepted lumen pressure [kPa])."""
        n_p1 = self.P1.dofmap.index_map.size_local
        return ({"gamma_l": checkpoint.on_dofs(self._gamma_accepted[0][:n_p1].copy(), self.P1),
                 "gamma_c": checkpoint.on_dofs(self._gamma_accepted[1][:n_p1].copy(), self.P1)},
                float(self._p0_accepted))

    def restore(self, arrays, lumen_pressure_kPa: float) -> None:
        """From :meth:`checkpoint`'s arrays or a checkpoint read back (io.checkpoint)."""
        accepted = [checkpoint.restored(arrays, name, self.P1, ghosts=True)
                    for name in ("gamma_l", "gamma_c")]
        self._gamma_accepted = tuple(accepted)
        self._gamma_target = tuple(a.copy() for a in accepted)
        self.gamma_l.x.array[:], self.gamma_c.x.array[:] = accepted
        self._p0_accepted = self._p0_target = lumen_pressure_kPa
        self.lumen_pressure.value = self._p0_accepted
