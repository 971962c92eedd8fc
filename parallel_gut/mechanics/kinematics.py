r"""Finite kinematics of the active-strain wall (paper Sec. 2.1), as small UFL building blocks.

Reference configuration Omega_0 with coordinates X [cm], displacement u(X) [cm]:

    F  = I + grad u                      deformation gradient
    J  = det F                           volume ratio (1 for the incompressible wall)
    C  = F^T F                           *right* Cauchy-Green tensor (the paper says "left")
    F  = F_e F_a                         active-strain split (elastic after active)
    F_a = I + gamma_l l(x)l + gamma_c c(x)c + gamma_n n(x)n
    F_e = F F_a^-1,   C_e = F_a^-T C F_a^-1
    I1 = tr C_e,      I4(a) = a . C_e a  (a a unit reference fibre direction)

Fibre-wise reading (``mechanics.activation.active_strain = 'fibres'``, material.py): the
energy sees the total C, and only a fibre a_j of the frame (l or c) its elastic stretch
I4_e(a_j) = a_j . C_e a_j = I4(a_j) / (1 + gamma_j)^2 (a_j is an eigenvector of F_a).

``l, c, n`` are an orthonormal frame (longitudinal, circumferential, radial), so F_a is
diagonal in it and its inverse is explicit: F_a^-1 = I + sum_j (1/(1+gamma_j) - 1) a_j(x)a_j.
Using that formula instead of ``ufl.inv`` keeps the forms small.
"""
from __future__ import annotations

import ufl


def deformation_gradient(u):
    """F = I + grad u."""
    return ufl.Identity(len(u)) + ufl.grad(u)


def volume_ratio(F):
    """J = det F."""
    return ufl.det(F)


def inverse_active_deformation_gradient(frame, gammas):
    """F_a^-1 = I + sum_j (1/(1 + gamma_j) - 1) a_j (x) a_j (``frame`` orthonormal)."""
    Fa_inv = ufl.Identity(len(frame[0]))
    for a, g in zip(frame, gammas):
        Fa_inv = Fa_inv + (1.0 / (1.0 + g) - 1.0) * ufl.outer(a, a)
    return Fa_inv


def active_volume_ratio(gammas):
    """J_a = det F_a = prod_j (1 + gamma_j) over the frame directions."""
    Ja = 1.0
    for g in gammas:
        Ja = Ja * (1.0 + g)
    return Ja


def active_strains(gamma_l, gamma_c, isochoric: bool):
    """(gammas, J_a) of the active strain along (l, c, n) from the two active ones (UFL
    expressions or arrays): gamma_n = 1 / ((1 + gamma_l)(1 + gamma_c)) - 1, so J_a = 1, when
    ``isochoric``, else gamma_n = 0 and J_a = (1 + gamma_l)(1 + gamma_c)."""
    if isochoric:
        return (gamma_l, gamma_c, 1.0 / ((1.0 + gamma_l) * (1.0 + gamma_c)) - 1.0), 1.0
    gammas = (gamma_l, gamma_c, 0.0)
    return gammas, active_volume_ratio(gammas)


def elastic_deformation_gradient(F, Fa_inv):
    """F_e = F F_a^-1."""
    return F * Fa_inv


def elastic_right_cauchy_green(F, Fa_inv):
    """C_e = F_a^-T C F_a^-1 = F_e^T F_e."""
    Fe = elastic_deformation_gradient(F, Fa_inv)
    return Fe.T * Fe


def right_cauchy_green(F):
    """C = F^T F."""
    return F.T * F


def elastic_fibre_invariant(C, a, gamma):
    """I4_e(a) = I4(a) / (1 + gamma)^2: the squared elastic stretch of a fibre a of the
    frame with active strain ``gamma`` along it (= a . C_e a, without forming C_e)."""
    return fourth_invariant(C, a) / (1.0 + gamma)**2


def first_invariant(C):
    """I1 = tr C."""
    return ufl.tr(C)


def fourth_invariant(C, a):
    """I4(a) = C : (a (x) a) = a . C a, the squared stretch of the unit direction a."""
    return ufl.dot(a, C * a)


def positive_part(x):
    """<x>_+ = max(x, 0), the tension-compression switch."""
    return ufl.conditional(ufl.gt(x, 0.0), x, 0.0)
