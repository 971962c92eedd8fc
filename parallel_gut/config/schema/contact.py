"""The contact tables: the self-contact of the tube's walls (paper Sec. 2.4) -- read by
parallel_gut/contact/ -- and the Hertz-type contact benchmark (paper Sec. 3.1) -- read by
parallel_gut/verification/hertz.py and mesh/hertz.py.
"""
from __future__ import annotations

from dataclasses import dataclass

from parallel_gut.config.schema.settings import ZONE_KINDS, setting


@dataclass
class ContactConfig:
    enabled: bool = setting(True, "penalty self-contact between the contact surfaces")
    penalty_scale: float = setting(1.0, "K0 = penalty_scale * E / h when penalty_kPa_per_cm = 0 "
                                   "(E: the solid's stiffness, h: penalty_length_cm or the "
                                   "contact facet size) [-]",
                                   min=0.0, min_open=True, max=1e6)
    penalty_kPa_per_cm: float = setting(0.0, "penalty stiffness K0 (traction per unit gap) "
                                        "[kPa/cm]; 0 = automatic from penalty_scale", min=0.0,
                                        max=1e9)
    penalty_length_cm: float = setting(0.0, "the h of the automatic K0 = penalty_scale E / h: "
                                       "a fixed length makes K0, and so the penalised problem, "
                                       "the same on every mesh (a convergence ladder needs "
                                       "that); 0 = the mesh's mean contact facet size [cm]",
                                       min=0.0, max=100.0)
    d_tol_cm: float = setting(0.0, "gap below which the penalty acts: traction "
                              "K0 <d_tol - g>_+ [cm]", min=0.0, max=10.0)
    search_radius_cm: float = setting(0.0, "partners farther than this are not searched for "
                                      "(k-d tree distance_upper_bound, MPI pruning, skip test) "
                                      "[cm]; 0 = d_tol + 2 h", min=0.0, max=1000.0)
    reference_exclusion_cm: float = setting(0.0, "reject a pair whose two points are closer than "
                                            "this in the reference configuration (false "
                                            "self-pairs) [cm]; 0 = off", min=0.0, max=1000.0)
    normal_opposition_min: float = setting(0.2, "reject a pair unless -n_x . n_y >= this (own "
                                           "and partner outward normals must oppose) [-]",
                                           min=-1.0, max=1.0)
    augmented_lagrangian: bool = setting(False, "Uzawa outer loop on nodal multipliers "
                                         "(drives the gap violation below al_tolerance_cm)")
    al_tolerance_cm: float = setting(0.0, "largest accepted gap violation max(d_tol - g) of the "
                                     "augmented Lagrangian [cm]; 0 = 1 % of h", min=0.0, max=10.0)
    al_max_iterations: int = setting(20, "most Uzawa multiplier updates per load step", min=1,
                                     max=1000)
    update: str = setting("step", "when the search runs: 'step' (before each Newton solve; the "
                          "solve is repeated until the new pairing no longer changes the gaps) or "
                          "'newton' (before every Newton iteration, pairing frozen within each "
                          "linearisation; needs the partner tangent to converge, see "
                          "docs/contact.md)", choices=("newton", "step"))
    partner_tangent: bool = setting(True, "add the partner-side tangent -dF/du_partner to the "
                                    "Jacobian (solvers that support it; without it Newton only "
                                    "sees each point's own penalty stiffness)")
    pattern_envelope_nodes: int = setting(24, "with the partner tangent: each contact point's "
                                          "Jacobian rows are given, before the first contact, "
                                          "the couplings to its this many nearest nodes of the "
                                          "other surface (reference configuration), so that "
                                          "later pairings need no pattern merge, each of which "
                                          "costs resident memory (docs/stability.md: 24 keeps "
                                          "the paper window's growth to 3.9 %, 12 to 9.4 %); "
                                          "0 = none [-]", min=0, max=10000)
    quadrature_degree: int = setting(0, "quadrature degree of the contact integrals; 0 = "
                                     "2 x the displacement degree", min=0, max=10)
    traction_area: str = setting("current", "the penalty pressure is per unit 'current' area "
                                 "(Cauchy: equal and opposite forces at a spatial point) or per "
                                 "unit 'reference' area (the paper's P_N)",
                                 choices=("current", "reference"))
    max_pairing_iterations: int = setting(20, "update = 'step': most search + solve rounds per "
                                          "load step", min=1, max=1000)
    tie_zone: str = setting("", "zone whose contact points (those paired at rest, at gap g_ref) "
                            "are tied to material points of the other wall, their reference "
                            "partners: vector springs K_tie (x - y - r) with rest offset r = X - "
                            "Y - g_min n_Y draw the walls into touch where they are closest and "
                            "hold them there, across and along the walls (an adhesion that binds "
                            "the walls to each other, not to the ground; contact/tie.py); '' = "
                            "none", choices=("",) + ZONE_KINDS[1:])
    tie_gap_cm: float = setting(0.0, "tie_zone's points are tied where their rest gap g_ref is at "
                                "most this: the strip of the walls the adhesion bridges, the same "
                                "on every mesh (the reference search reaches out to it); 0 = "
                                "every point the contact search pairs at rest, a strip that "
                                "narrows with the search radius d_tol + 2 h [cm]", min=0.0,
                                max=100.0)
    tie_stiffness_kPa_per_cm: float = setting(0.0, "K_tie of tie_zone: traction -K_tie (x - y - "
                                              "r) per unit reference area [kPa/cm]; keep it below "
                                              "the penalty K0", min=0.0, max=1e9)


@dataclass
class HertzConfig:
    # The paper's values are in MPa (Sec. 3.1: E_u = 7000 MPa, E_f = 70000 MPa); the solver
    # works in kPa, so the benchmark converts (verification/hertz.py).
    upper_E_MPa: float = setting(7000.0, "Young's modulus of the upper body [MPa]", min=0.0,
                                 min_open=True, max=1e9)
    upper_nu: float = setting(0.3, "Poisson ratio of the upper body [-]", min=0.0, max=0.499)
    foundation_E_MPa: float = setting(70000.0, "Young's modulus of the foundation [MPa]", min=0.0,
                                      min_open=True, max=1e9)
    foundation_nu: float = setting(0.45, "Poisson ratio of the foundation [-]", min=0.0, max=0.499)
    mesh_size_contact_cm: float = setting(0.03, "element size near the contact zone [cm]",
                                          min=0.0, min_open=True, max=1.0)
    mesh_size_far_cm: float = setting(0.2, "element size away from the contact zone [cm]",
                                      min=0.0, min_open=True, max=1.0)
    refine_radius_cm: float = setting(0.5, "radius about (0, 1) meshed at mesh_size_contact_cm; "
                                      "the size grows linearly to mesh_size_far_cm over the same "
                                      "distance again [cm]", min=0.0, min_open=True, max=2.0)
    degree: int = setting(1, "displacement degree (1 or 2)", min=1, max=2)
    indentation_cm: float = setting(0.03, "top displacement beyond first touch (the initial gap "
                                    "is 0.1 cm) [cm]", min=0.0, min_open=True, max=0.5)
    steps: int = setting(4, "load steps over the indentation (after two steps that close the gap)",
                         min=1, max=10**4)
    stiffness: str = setting("effective", "E used for the automatic penalty: 'effective' (the "
                             "Hertz E*), 'upper' or 'foundation'",
                             choices=("effective", "upper", "foundation"))
