r"""The paper's hydrostatic pressure from the mechanics' pressure unknown (docs/model.md).

The strain energy of :mod:`parallel_gut.mechanics.material` carries -2 mu ln J_e, which the
paper's eq. (consti) does not: both give the same displacement (the term vanishes on
J = 1), but the first Piola stresses

    ours:   P = 2 mu (F - F^-T) - p J F^-T,      paper:   P = 2 mu F - p_paper J F^-T

agree only for p_paper = p + 2 mu / J, i.e. p_paper = p + 2 mu on the constraint J = 1. The
unknown p is 0 in an unloaded wall in every zone; the paper's p there is 2 mu, 5.0 kPa in the
healthy tissue and 5.4 / 6.0 / 6.2 kPa in the pre-strangulation, strangulation and adhesion
zones (Tables 3, 4). Probes and manometry print p_paper = p + 2 mu with the mu of the cell
that holds the probe (a DG0 field: p_paper jumps where mu does, as the paper's does).
"""
from __future__ import annotations

import numpy as np


def paper_pressure(p, mu):
    """p_paper = p + 2 mu [kPa]: the paper's hydrostatic pressure from the mechanics' p and
    the local shear modulus mu (arrays, or UFL expressions)."""
    return p + 2.0 * mu


def paper_pressure_at(probes, mechanics) -> np.ndarray:
    """p_paper at the points of ``probes`` (io.probes.PointProbes), (N, 1); collective."""
    p = probes.evaluate(mechanics.pressure_out)
    mu = probes.evaluate(mechanics.material.mu)
    return paper_pressure(p, mu)
