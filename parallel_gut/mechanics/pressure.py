r"""The paper's hydrostatic pressure from the mechanics' pressure unknown (docs/model.md).

The strain energy of :mod:`parallel_gut.mechanics.material` carries -2 mu J_a ln J_e, which the
paper's eq. (consti) does not: both give the same displacement (on J = 1 the term is
-2 mu J_a ln(1 / J_a), a constant), but the first Piola stresses

    ours:   P = J_a 2 mu (F_e F_a^-T) - 2 mu J_a F^-T - p J F^-T
    paper:  P = J_a 2 mu (F_e F_a^-T) - p_paper J F^-T

agree only for p_paper = p + 2 mu J_a / J, i.e. p_paper = p + 2 mu J_a on the constraint
J = 1, with J_a = det F_a the local active volume ratio (1 for the isochoric law, (1 +
gamma_l)(1 + gamma_c) < 1 in contracting muscle for the default one). The unknown p is 0 in
an unloaded, relaxed wall in every zone; the paper's p there is 2 mu, 5.0 kPa in the
healthy tissue and 5.4 / 6.0 / 6.2 kPa in the pre-strangulation, strangulation and adhesion
zones (Tables 3, 4). Probes and manometry print p_paper = p + 2 mu J_a with the mu of the
cell that holds the probe (a DG0 field: p_paper jumps where mu does, as the paper's does)
and J_a from the nodal active strains there. In the fibre-wise reading of the active strain
(``mechanics.activation.active_strain = 'fibres'``, material.py) the term is -2 mu ln J,
without J_a: p_paper = p + 2 mu, i.e. J_a = 1 here (:func:`energy_active_volume_ratio`).
"""
from __future__ import annotations

import numpy as np

from parallel_gut.mechanics import kinematics as kin


def paper_pressure(p, mu, Ja=1.0):
    """p_paper = p + 2 mu J_a [kPa]: the paper's hydrostatic pressure from the mechanics' p,
    the local shear modulus mu and active volume ratio J_a (arrays, or UFL expressions)."""
    return p + 2.0 * mu * Ja


def energy_active_volume_ratio(gamma_l, gamma_c, activation_cfg):
    """The J_a of p_paper = p + 2 mu J_a for nodal strains (arrays) and the ActivationConfig
    ``activation_cfg``: det F_a when the whole energy is on F_e ('whole'), 1 in the
    fibre-wise reading ('fibres', whose -2 mu ln J carries no J_a)."""
    if activation_cfg.active_strain == "fibres":
        return np.ones_like(np.asarray(gamma_l, dtype=float))
    return kin.active_strains(gamma_l, gamma_c, activation_cfg.isochoric)[1]


def paper_pressure_at(probes, mechanics) -> np.ndarray:
    """p_paper at the points of ``probes`` (io.probes.PointProbes), (N, 1); collective."""
    p = probes.evaluate(mechanics.pressure_out)
    mu = probes.evaluate(mechanics.material.mu)
    Ja = energy_active_volume_ratio(probes.evaluate(mechanics.activation.gamma_l),
                                    probes.evaluate(mechanics.activation.gamma_c),
                                    mechanics.cfg.activation)
    return paper_pressure(p, mu, Ja)
