r"""The residual of the wall's mechanics, one function per term, and the preconditioner's
pressure mass form.

For the state w = (u, p) and all (v, q):

    R = d/dw [int Psi dX - int p (J - 1) dX][v, q]          elastic energy, incompressibility
        - int zeta grad p . grad q dX                        Brezzi-Pitkaranta (P1-P1)
        + int_Gamma eta F^-T u . v dA                         mesentery (Robin) springs
        + int_adh eta_a F^-T (u - u_ref) . v dA               adhesion springs
        [+ int_lumen p_0 J F^-T N . v dA]                     lumen follower pressure
        [+ sum of extra_terms(domain, F, u, v, ds)]           imposed pathologies
        [+ contact.residual(u, v)]                            self-contact

Psi is the material's (:mod:`parallel_gut.mechanics.material`) in the configured reading
of the active strain (``mechanics.activation.active_strain``): J_a Psi(C_e) on the elastic
part of F = F_e F_a ('whole', the default), or Psi on the total C with only the l and c
fibre terms on their elastic stretch ('fibres').

The q-equation is the paper's times -1, which makes the Jacobian symmetric,
[[A, -B^T], [-B, -zeta L]]. The terms are added in this order (the order fixes the
generated code, and so the round-off). The lumen pressure term is built only where
``mechanics.lumen_pressure_kPa`` is not 0: a term of zero pressure cost 11 % of every
Jacobian on the coarse U-tube (tests/regression/jacobian_cost.py). The springs and the
lumen pressure are the paper's model of the wall; an imposed pathology
(:mod:`parallel_gut.pathology`: what a scene does to the wall from outside) brings its own
terms through ``extra_terms``, so that this module names none.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ufl
from mpi4py import MPI

from parallel_gut.config import MechanicsConfig
from parallel_gut.mechanics import boundary_conditions as bc
from parallel_gut.mechanics import kinematics as kin
from parallel_gut.mesh.tags import CONTACT_1, CONTACT_2, LUMEN_TAGS, OUTER, ZONE_ID


@dataclass
class MechanicsForms:
    """The UFL forms of :func:`build` and the fields they were built from."""
    residual: ufl.Form
    jacobian: ufl.Form
    pressure_mass: ufl.Form     # preconditioning matrix only: -M_p / (2 mu) on (p, p)
    u: object                   # UFL displacement (a split part of the state) and test
    v: object
    F: object                   # deformation gradient and J = det F
    J: object
    zeta: object                # Brezzi-Pitkaranta coefficient (0.0 for P2-P1)
    eta: object                 # mesentery stiffness (P1 Function) or None
    adhesion: object            # DG0 indicator of the adhesion zone
    dx: ufl.Measure
    ds: ufl.Measure
    lumen_pressure: bool        # whether the lumen pressure term is in the residual


#: the energy's quadrature degree where ``mechanics.quadrature_degree`` is 0. P1-P1: one
#: point per tetrahedron, where F is constant, so the pressure terms and the stabilisation
#: are exact and only the P1 active strains and fibres are read at the centroid; against 4
#: points the coupled answers move by 9e-4 (peak |u|) for a Jacobian 1.4x cheaper (bench
#: mechanics-levers, tests/regression/jacobian_cost.py). P2-P1: degree 4, the accurate
#: choice (2 is its cheaper one).
DEFAULT_QUADRATURE_DEGREE = {"P1-P1": 1, "P2-P1": 4}


def measures(mesh, facet_tags, cfg: MechanicsConfig) -> tuple[ufl.Measure, ufl.Measure]:
    """dx at the configured quadrature degree, and ds (with the facet tags) at that degree
    but at least 2: the surface terms are products of P1 fields (the springs' eta u . v is
    cubic on a P1 facet), while the cell energy of a P1 wall has a constant F per cell."""
    qdeg = cfg.quadrature_degree or DEFAULT_QUADRATURE_DEGREE[cfg.element]
    return (ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": qdeg}),
            ufl.Measure("ds", domain=mesh, subdomain_data=facet_tags,
                        metadata={"quadrature_degree": max(2, qdeg)}))


def active_strain(gamma_l, gamma_c, frame, isochoric: bool):
    """(F_a^-1, J_a) for the nodal strains (:func:`kinematics.active_strains`)."""
    gammas, Ja = kin.active_strains(gamma_l, gamma_c, isochoric)
    return kin.inverse_active_deformation_gradient(frame, gammas), Ja


def strain_energy(material, cfg: MechanicsConfig, F, activation, fibres):
    """Psi [kPa] (without the pressure term) in the configured reading of the active strain
    (module docstring) for the strains of ``activation``."""
    if cfg.activation.active_strain == "fibres":
        return material.fibrewise_strain_energy(F, activation.gamma_l, activation.gamma_c,
                                                fibres)
    Fa_inv, Ja = active_strain(activation.gamma_l, activation.gamma_c, fibres.frame,
                               cfg.activation.isochoric)
    return material.strain_energy(F, Fa_inv, Ja, fibres)


def elastic_residual(psi, p, J, state, test, dx):
    """The derivative of int Psi - p (J - 1) dX in the direction ``test``."""
    energy = psi * dx - p * (J - 1.0) * dx
    return ufl.derivative(energy, state, test)


def stabilisation_coefficient(cfg: MechanicsConfig, mesh, mu):
    """zeta = zeta_factor h^2 / mu for P1-P1 (perturbs J - 1 by O(h^2)), 0 for P2-P1."""
    if cfg.element == "P1-P1":
        return cfg.zeta_factor * ufl.CellDiameter(mesh)**2 / mu
    return 0.0


def stabilisation_residual(zeta, p, q, dx):
    """- int zeta grad p . grad q dX (Brezzi-Pitkaranta)."""
    return -(zeta * ufl.inner(ufl.grad(p), ufl.grad(q)) * dx)


def robin_residual(eta, F, u, v, ds, on_contact_surfaces: bool):
    """Mesentery springs on the outer surface (and the contact strips if asked)."""
    tags = (OUTER, CONTACT_1, CONTACT_2) if on_contact_surfaces else (OUTER,)
    return bc.spring_residual(eta, F, u, v, ds(tags))


def adhesion_residual(eta_adhesion: float, indicator, F, u, v, ds, on_lumen: bool = False):
    """Adhesion springs on the outer wall (contact strips included) of the adhesion zone, and
    on its lumen if asked."""
    tags = (OUTER, CONTACT_1, CONTACT_2) + (LUMEN_TAGS if on_lumen else ())
    return bc.spring_residual(eta_adhesion * indicator, F, u, v, ds(tags))


def lumen_pressure_residual(pressure, F, v, ds, mesh):
    """Follower pressure p_0 on the deformed lumen (p_0 > 0 inflates), on every lumen tag
    (mesh/tags.py LUMEN_TAGS: lumen facets retagged after meshing included)."""
    return bc.follower_pressure_residual(pressure, F, v, ds(LUMEN_TAGS), mesh)


def contact_residual(contact, u, v):
    """The contact model's term (its own measure and nodal fields)."""
    return contact.residual(u, v)


def pressure_mass(mu, dp, q, dx):
    """-M_p / (2 mu): with -zeta L, the (p, p) block of the preconditioning matrix, spectrally
    equivalent to the Schur complement independently of h. Integrated at degree 2 or more
    whatever the energy's quadrature: the P1 mass needs it, and at one point per cell it is
    rank-deficient per cell (mechanics.quadrature_degree = 1 took 5540 -> 7674 Krylov
    iterations, docs/mechanics.md)."""
    degree = max(2, dx.metadata().get("quadrature_degree", 2))
    return -1.0 / (2.0 * mu) * dp * q * dx(metadata={"quadrature_degree": degree})


def _has_cells(indicator, mesh) -> bool:
    n_owned = mesh.topology.index_map(mesh.topology.dim).size_local
    return mesh.comm.allreduce(int(np.count_nonzero(indicator.x.array[:n_owned])),
                               op=MPI.SUM) > 0


def build(domain, cfg: MechanicsConfig, state, activation, fibres, material,
          contact=None, extra_terms=()) -> MechanicsForms:
    """The residual and Jacobian on the mixed ``state`` for the strains and lumen pressure of
    ``activation`` (:class:`~parallel_gut.mechanics.activation.ActivationState`).
    ``extra_terms``: callables ``(domain, F, u, v, ds) -> [forms]``, each form added in turn
    after the lumen pressure (e.g. :meth:`parallel_gut.pathology.Pathology.residual_terms`)."""
    mesh = domain.mesh
    dx, ds = measures(mesh, domain.facet_tags, cfg)
    W = state.function_space
    dw, test = ufl.TrialFunction(W), ufl.TestFunction(W)
    u, p = ufl.split(state)
    v, q = ufl.split(test)
    F = kin.deformation_gradient(u)
    J = kin.volume_ratio(F)
    psi = strain_energy(material, cfg, F, activation, fibres)

    R = elastic_residual(psi, p, J, state, test, dx)
    zeta = stabilisation_coefficient(cfg, mesh, material.mu)
    if cfg.element == "P1-P1":
        R = R + stabilisation_residual(zeta, p, q, dx)
    rb = cfg.robin
    eta = bc.mesentery_stiffness(domain, rb) if rb.enabled else None
    if eta is not None:
        R = R + robin_residual(eta, F, u, v, ds, rb.on_contact_surfaces)
    adhesion = bc.zone_indicator(mesh, domain.cell_tags, ZONE_ID["adhesion"])
    if _has_cells(adhesion, mesh) and rb.eta_adhesion_kPa_cm > 0:
        u_ref = bc.adhesion_reference(domain, W.sub(0).collapse()[0], rb)  # None: u_ref = 0
        R = R + adhesion_residual(rb.eta_adhesion_kPa_cm, adhesion, F,
                                  u if u_ref is None else u - u_ref, v, ds,
                                  rb.adhesion_on_lumen)
    with_lumen_pressure = cfg.lumen_pressure_kPa != 0.0
    if with_lumen_pressure:
        R = R + lumen_pressure_residual(activation.lumen_pressure, F, v, ds, mesh)
    for terms in extra_terms:
        for term in terms(domain, F, u, v, ds):
            R = R + term
    if contact is not None:
        R = R + contact_residual(contact, u, v)
    return MechanicsForms(
        residual=R, jacobian=ufl.derivative(R, state, dw),
        pressure_mass=pressure_mass(material.mu, ufl.split(dw)[1], q, dx),
        u=u, v=v, F=F, J=J, zeta=zeta, eta=eta, adhesion=adhesion, dx=dx, ds=ds,
        lumen_pressure=with_lumen_pressure)
