r"""Constitutive law of the gut wall (paper Sec. 2.3, eq. consti; Tables 3 and 4).

Strain energy per unit reference volume. The default reading (``mechanics.activation.
active_strain = 'whole'``) evaluates all of it on the elastic part of the active-strain
split (kinematics: F = F_e F_a, C_e = F_e^T F_e, J_e = det F_e, J_a = det F_a):

    Psi = J_a [ mu (I1_e - 3 - 2 ln J_e)
                + sum_{j in l, c, d1, d2} k1^j / (4 k2^j) (exp(k2^j <I4_e^j - 1>_+^2) - 1) ]
          - p (J - 1)

* mu (I1 - 3), with mu and not mu/2, is the paper's isotropic part. The extra -2 mu ln J_e
  vanishes on the constraint J = 1 (J_e = J when det F_a = 1), so the displacement problem
  is the paper's; it only shifts the Lagrange multiplier by 2 mu so that the unloaded,
  unactivated wall has p = 0 (the paper's p is ours + 2 mu). Without it the reference state
  needs p = 2 mu, which a continuous pressure cannot follow across zones with different mu.
* <x>_+ = max(x, 0): fibres carry load only when stretched (tension-compression switch);
  k1/(4 k2) (not /(2 k2)) as printed. d1 and d2 share the collagen parameters k1^d, k2^d.
* J_a = det F_a < 1 for the default (non-isochoric) activation: the factor turns the energy
  per intermediate volume into one per reference volume. J_a = 1 for the isochoric law.

The fibre-wise reading (``mechanics.activation.active_strain = 'fibres'``; the paper prints
Psi on the total C and says only l and c define F_a, docs/model.md) writes the energy on the
total C = F^T F, J = det F, and lets only the two muscle families see their active strain:

    Psi = mu (I1 - 3 - 2 ln J)
          + sum_{j in l, c} k1^j / (4 k2^j) (exp(k2^j <I4^j / (1 + gamma_j)^2 - 1>_+^2) - 1)
          + sum_{j in d1, d2} k1^d / (4 k2^d) (exp(k2^d <I4^j - 1>_+^2) - 1)
          - p (J - 1)

* The matrix (mu) and the collagen (d1, d2) are passive: they see the total stretch, so a
  contracting fibre works against them; the incompressibility is on the total J.
* I4^j / (1 + gamma_j)^2 = I4_e^j is the fibre's squared *elastic* stretch (kinematics), and
  the tension-only switch acts on it: a muscle fibre shorter than its active rest length
  (1 + gamma_j) carries no load, one at its reference length under gamma_j < 0 pulls.
* No J_a factor (the energy is per reference volume already) and gamma_n plays no part
  (no fibre family along n), so ``isochoric`` has no effect. The -2 mu ln J term shifts
  the multiplier by 2 mu, as above with J_a = 1 (pressure.py).
* At gamma_l = gamma_c = 0 both readings are the same energy.

Parameters are DG0 fields built from the cell tags (healthy, pre-strangulation,
strangulation, adhesion), so one form serves every zone.
"""
from __future__ import annotations

import ufl
from dolfinx import fem

from parallel_gut import compat
from parallel_gut.mechanics import kinematics as kin
from parallel_gut.config import MaterialTable, ZONE_KINDS, ZoneMaterial

# (name in ZoneMaterial, name of the DG0 field)
PARAMETERS = (("mu_kPa", "mu"), ("k1_l_kPa", "k1_l"), ("k2_l", "k2_l"), ("k1_c_kPa", "k1_c"),
              ("k2_c", "k2_c"), ("k1_d_kPa", "k1_d"), ("k2_d", "k2_d"))


class Material:
    """Zone-wise material parameters as DG0 Functions and the strain energy built on them."""

    def __init__(self, mesh, cell_tags, table: MaterialTable | ZoneMaterial):
        """``table``: a MaterialTable (zones from ``cell_tags``, ZONE_ID numbering) or one
        ZoneMaterial for the whole mesh (``cell_tags`` ignored)."""
        from parallel_gut.mesh.tags import ZONE_ID
        Q0 = compat.function_space(mesh, "DG", 0)
        self.fields = {}
        for key, name in PARAMETERS:
            f = fem.Function(Q0, name=name)
            if isinstance(table, ZoneMaterial):
                f.x.array[:] = getattr(table, key)
            else:
                f.x.array[:] = getattr(table.healthy, key)
                if cell_tags is not None:
                    for kind in ZONE_KINDS[1:]:
                        f.x.array[cell_tags.find(ZONE_ID[kind])] = getattr(getattr(table, kind),
                                                                           key)
            self.fields[name] = f
        self.mu = self.fields["mu"]

    def fibre_parameters(self, family: str):
        """(k1 [kPa], k2 [-]) of fibre family ``family`` in l, c, d1, d2."""
        key = "d" if family.startswith("d") else family
        return self.fields[f"k1_{key}"], self.fields[f"k2_{key}"]

    def strain_energy(self, F, Fa_inv, Ja, fibres):
        """Psi(F) [kPa] (without the pressure term) for F_a^-1 = ``Fa_inv``, J_a = ``Ja``."""
        Ce = kin.elastic_right_cauchy_green(F, Fa_inv)
        Je = kin.volume_ratio(F) / Ja
        psi = self.mu * (kin.first_invariant(Ce) - 3.0 - 2.0 * ufl.ln(Je))
        for family, a in fibres.families():
            k1, k2 = self.fibre_parameters(family)
            stretch = kin.positive_part(kin.fourth_invariant(Ce, a) - 1.0)
            psi = psi + k1 / (4.0 * k2) * (ufl.exp(k2 * stretch**2) - 1.0)
        return Ja * psi

    def fibrewise_strain_energy(self, F, gamma_l, gamma_c, fibres):
        """Psi(F) [kPa] of the fibre-wise reading (module docstring; without the pressure
        term) for the active strains ``gamma_l``, ``gamma_c`` of the l and c fibres."""
        C = kin.right_cauchy_green(F)
        psi = self.mu * (kin.first_invariant(C) - 3.0 - 2.0 * ufl.ln(kin.volume_ratio(F)))
        active = {"l": gamma_l, "c": gamma_c}
        for family, a in fibres.families():
            k1, k2 = self.fibre_parameters(family)
            I4 = (kin.elastic_fibre_invariant(C, a, active[family]) if family in active
                  else kin.fourth_invariant(C, a))
            stretch = kin.positive_part(I4 - 1.0)
            psi = psi + k1 / (4.0 * k2) * (ufl.exp(k2 * stretch**2) - 1.0)
        return psi
