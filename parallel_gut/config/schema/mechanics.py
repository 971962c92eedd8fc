"""The mechanics tables (paper Sec. 2.3, 4.1-4.5) -- read by parallel_gut/mechanics/: the
zones' material, the mesentery and adhesion springs, the active-strain law, prescribed
activation, increments, the hernia ring. Stresses in kPa, spring stiffness in kPa/cm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from parallel_gut.config.schema.settings import MAX_ARC_CM, MAX_TIME_S, ConfigError, setting


@dataclass
class ZoneMaterial:
    """Neo-Hookean matrix + four fibre families (paper eq. consti), healthy values (Table 3)."""
    mu_kPa: float = setting(2.5, "isotropic stiffness mu of Psi_iso = mu (I1 - 3) [kPa]", min=0.0,
                            min_open=True, max=1e6)
    k1_l_kPa: float = setting(5.14, "longitudinal SMC fibres l: stiffness k1^l [kPa]", min=0.0,
                              max=1e6)
    k2_l: float = setting(1.19, "longitudinal SMC fibres l: exponent k2^l [-]", min=0.0,
                          min_open=True, max=100.0)
    k1_c_kPa: float = setting(0.78, "circumferential SMC fibres c: stiffness k1^c [kPa]", min=0.0,
                              max=1e6)
    k2_c: float = setting(0.02, "circumferential SMC fibres c: exponent k2^c [-]", min=0.0,
                          min_open=True, max=100.0)
    k1_d_kPa: float = setting(3.65, "submucosal collagen d1, d2: stiffness k1^d [kPa]", min=0.0,
                              max=1e6)
    k2_d: float = setting(0.31, "submucosal collagen d1, d2: exponent k2^d (printed 'k2^c' in the "
                          "table's last row, a typo) [-]", min=0.0, min_open=True, max=100.0)
    contractility: float = setting(1.0, "share of the active strains gamma_l, gamma_c that this "
                                   "zone's muscle develops [-]; 1: as the healthy wall (the "
                                   "paper's tables give none). The adhesion scene sets the scar "
                                   "band's (docs/model.md, 'Zones and the adhesion')", min=0.0,
                                   max=1.0)


def _zone(mu, k1_l, k2_l, k1_c, k2_c, k1_d, k2_d) -> ZoneMaterial:
    """One column of the paper's material tables (mu, k1/k2 of the l, c and d fibres)."""
    return ZoneMaterial(mu_kPa=mu, k1_l_kPa=k1_l, k2_l=k2_l, k1_c_kPa=k1_c, k2_c=k2_c,
                        k1_d_kPa=k1_d, k2_d=k2_d)


@dataclass
class MaterialTable:
    """Material per tissue zone. A TOML file that sets one value of a zone keeps that zone's
    other values: tables are merged over these defaults, not over ZoneMaterial's."""
    healthy: ZoneMaterial = setting(_zone(2.5, 5.14, 1.19, 0.78, 0.02, 3.65, 0.31),
                                    "healthy wall (Tables 3, 4)")
    pre_strangulation: ZoneMaterial = setting(_zone(2.7, 6.0, 2.0, 0.8, 0.03, 3.66, 0.33),
                                              "pre-strangulation zone (Table 3)")
    strangulation: ZoneMaterial = setting(_zone(3.0, 7.0, 2.1, 0.9, 0.04, 4.0, 0.35),
                                          "strangulation zone (Table 3)")
    adhesion: ZoneMaterial = setting(_zone(3.1, 7.0, 2.1, 0.8, 0.04, 4.0, 0.35),
                                     "adhesion region (Table 4)")


@dataclass
class RobinConfig:
    """Mesentery springs P N + eta(r, s) F^-T u = 0 on Gamma (paper eqs. robequ, eta; Table 2)
    and adhesion springs eta_a F^-T (u - u_ref), u_ref = 0, on the adhesion zone."""
    enabled: bool = setting(True, "distributed mesentery springs eta(r, s) on the outer surface")
    eta_max_kPa_cm: float = setting(0.3, "eta_max [kPa/cm]", min=0.0, max=1e6)
    eta_min_kPa_cm: float = setting(0.1, "eta_min [kPa/cm]", min=0.0, max=1e6)
    sigma_rad: float = setting(math.pi / 3, "width sigma of the azimuthal Gaussian G(theta) [rad]",
                               min=0.0, min_open=True, max=10.0)
    beta: float = setting(0.5, "stiffness gradient along s: factor 1 + beta |s - s_min|/|s_max - "
                          "s_min| [-]", min=-1.0, max=100.0)
    gamma: float = setting(0.2, "radial decay exp(-gamma (r - R)/R) [-]", min=-10.0, max=100.0)
    theta0_rad: float = setting(0.0, "preferred azimuth theta0 [rad]; theta is measured around "
                                "the centreline tangent from the direction theta_from names",
                                min=-10.0, max=10.0)
    theta_from: str = setting("z", "where theta = 0 points: 'z' (+z, the normal of the U's "
                              "plane: the same side of both limbs) or 'x' (+x projected across the "
                              "tube, the paper's theta = arctan2(y - y_c, x - x_c) with theta0 "
                              "= 0 along +x: limb A's facing side, limb B's outer side; +z "
                              "where the tangent is along x; docs/model.md)",
                              choices=("z", "x"))
    R_cm: float = setting(0.0, "mean radius of influence R [cm]; <= 0: the tube's outer radius "
                          "(half the width for a slab); the paper gives no value", min=-100.0,
                          max=100.0)
    on_contact_surfaces: bool = setting(False, "also put the mesentery springs on the contact "
                                        "strips Gamma_c1, Gamma_c2 (the paper's Gamma excludes "
                                        "them)")
    eta_adhesion_kPa_cm: float = setting(0.9, "adhesion stiffness eta_a on the outer wall (incl. "
                                         "contact strips) of adhesion-zone cells [kPa/cm]",
                                         min=0.0, max=1e6)
    adhesion_reference: str = setting("rest", "u_ref of the adhesion springs: 'rest' (u_ref = 0, "
                                      "the paper's) or 'bound' (the band's walls translated "
                                      "towards the facing limb until their gap is "
                                      "adhesion_bound_gap_cm: the springs hold the facing walls "
                                      "together; docs/model.md)", choices=("rest", "bound"))
    adhesion_on_lumen: bool = setting(False, "also put the adhesion springs on the lumen of the "
                                      "adhesion zone (the paper's eq. robequA is written on the "
                                      "whole boundary; false: the outer wall only)")
    adhesion_bound_gap_cm: float = setting(0.0, "gap between the facing walls of the band in the "
                                           "bound configuration u_ref ('bound'); < 0: an overlap "
                                           "the contact does not allow, so the springs press the "
                                           "walls together with eta_a (d_tol - gap)/2 [cm]",
                                           min=-1.0, max=10.0)


@dataclass
class ActivationConfig:
    """Active strain F_a = I + gamma_l l(x)l + gamma_c c(x)c + gamma_n n(x)n (docs/model.md)."""
    beta_l: float = setting(0.48, "longitudinal coupling: gamma_l = -beta_l <u_s - u_th>_+ [-] "
                            "(a choice, calibrated on the mesentery scene: docs/model.md)",
                            min=0.0, max=100.0)
    beta_c: float = setting(0.48, "circumferential coupling: gamma_c = -beta_c <u_s - u_th>_+ [-] "
                            "(a choice, calibrated with beta_l)", min=0.0, max=100.0)
    threshold: float = setting(0.1, "SMC potential u_th below which the muscle is relaxed [-]",
                               min=-1.0, max=2.0)
    max_shortening: float = setting(0.5, "cap on -gamma_j, keeps F_a invertible [-]", min=0.0,
                                    max=0.9)
    isochoric: bool = setting(False, "add the radial term gamma_n = 1/((1+gamma_l)(1+gamma_c)) - "
                              "1 so that det F_a = 1 (the incompressible wall then shortens "
                              "stress-free); false: gamma_n = 0, F_a = I + gamma_l l(x)l + "
                              "gamma_c c(x)c as in docs/model.md, and the wall resists the "
                              "contraction's volume change")
    active_strain: str = setting("whole", "what F_a acts on: 'whole' (the whole energy on F_e "
                                 "= F F_a^-1: J_a Psi(C_e)) or 'fibres' (Psi on the total C, "
                                 "only the l and c fibre terms on their elastic stretch I4 / (1 "
                                 "+ gamma)^2; isochoric then has no effect; docs/model.md)",
                                 choices=("whole", "fibres"))
    relaxation_time_s: float = setting(0.0, "first-order lag tau dgamma/dt = gamma* - gamma; 0 = "
                                       "gamma follows u_s instantly [s]", min=0.0, max=MAX_TIME_S)


@dataclass
class PrescribedActivation:
    """A prescribed SMC potential (scenes without EP): u_s = amplitude * ramp(t) * window(s)."""
    amplitude: float = setting(1.0, "peak SMC potential u_s [-]", min=-10.0, max=10.0)
    ramp_time_s: float = setting(1.0, "u_s rises linearly from 0 to the amplitude over this time "
                                 "[s]", min=0.0, min_open=True, max=MAX_TIME_S)
    s_start_cm: float = setting(0.0, "start of the activated band along s [cm]", min=0.0, max=1e9)
    s_end_cm: float = setting(1e9, "end of the activated band along s [cm] (default: everywhere)",
                              min=0.0, max=1e9)
    edge_cm: float = setting(0.5, "width of the smooth (cosine) edges of the band [cm]", min=0.0,
                             max=MAX_ARC_CM)

    def __post_init__(self):
        if self.s_end_cm <= self.s_start_cm:
            raise ConfigError("mechanics.prescribed.s_end_cm: must exceed s_start_cm "
                              f"({self.s_end_cm} <= {self.s_start_cm})")


@dataclass
class IncrementConfig:
    """Load/activation increments between two equilibria, cut back on SNES divergence."""
    initial_fraction: float = setting(1.0, "first increment as a fraction of the whole step [-]",
                                      min=0.0, min_open=True, max=1.0)
    growth: float = setting(2.0, "factor the increment regrows by after a converged increment [-]",
                            min=1.0, max=100.0)
    max_cutbacks: int = setting(8, "halvings allowed within one step before giving up", min=0,
                                max=50)


@dataclass
class ConstrictionConfig:
    """The hernia ring around the strangulation zone and the abdomen's load on the herniated
    loop (paper Sec. 4.4; pathology/hernia_ring.py, docs/model.md "Strangulating hernia")."""
    enabled: bool = setting(False, "close the lumen of the strangulation zone with a ring of two "
                            "jaws pinching the outer wall along the in-plane normal (theta = "
                            "pi/2)")
    half_width_cm: float = setting(0.28, "half the opening between the jaws where they are fully "
                                   "closed, from the centreline [cm]; below the wall thickness "
                                   "the two halves of the lumen wall are pressed together",
                                   min=0.0, min_open=True, max=100.0)
    taper_cm: float = setting(0.75, "length inside each end of the strangulation zone over which "
                              "the jaws close (cosine profile) [cm]", min=0.0, max=MAX_ARC_CM)
    penalty_kPa_per_cm: float = setting(100.0, "stiffness of the jaws' penalty obstacle (traction "
                                        "per unit overlap) [kPa/cm]", min=0.0, min_open=True,
                                        max=1e9)
    closing_steps: int = setting(5, "load steps over which the ring closes, at the start of the "
                                 "coupled window (each cut back on divergence)", min=1, max=1000)
    lumen_contact: bool = setting(True, "a second self-contact pair: the two halves of the lumen "
                                  "wall in the strangulation zone")
    lumen_penalty_scale: float = setting(20.0, "K0 of the lumen pair = this x E / h (a stiffer "
                                         "penalty than the walls': the ring presses the closed "
                                         "lumen harder) [-]", min=0.0, min_open=True, max=1e6)
    lumen_reference_exclusion_cm: float = setting(0.35, "the lumen pair rejects partners closer "
                                                  "than this in the reference configuration (the "
                                                  "folds where the two halves meet) [cm]",
                                                  min=0.0, max=1000.0)
    pairing_rounds: int = setting(4, "most search + solve rounds per load step with the lumen "
                                  "pair (replaces contact.max_pairing_iterations: the pairing at "
                                  "the folds of the closed lumen can alternate between two "
                                  "states)", min=1, max=1000)
    abdomen_eta_kPa_cm: float = setting(0.0, "springs eta_ab F^-T u of the abdomen on the outer "
                                        "wall of the pre-strangulation zones, the herniated loop "
                                        "(severe hernia) [kPa/cm]", min=0.0, max=1e6)


@dataclass
class MechanicsConfig:
    element: str = setting("P1-P1", "u-p element pair: 'P1-P1' (stabilised) or 'P2-P1' "
                           "(Taylor-Hood)", choices=("P1-P1", "P2-P1"))
    linear_solver: str = setting("fieldsplit", "default linear solver (PETSc options -mech_* "
                                 "override it): 'fieldsplit' (Schur complement: GAMG on u with "
                                 "plain aggregation and two Chebyshev sweeps, pressure mass on "
                                 "S, preconditioner rebuilt at each solve and every 3rd Jacobian, "
                                 "Eisenstat-Walker tolerances), 'fieldsplit-boomeramg' (the same "
                                 "with BoomerAMG for elasticity), 'fieldsplit-gamg' (GAMG, "
                                 "rebuilt every iteration, FGMRES to 1e-8), 'fieldsplit-legacy' "
                                 "(the default before issue 11: BoomerAMG, rebuilt every "
                                 "iteration, FGMRES to 1e-8) or 'direct' (MUMPS LU)",
                                 choices=("fieldsplit", "fieldsplit-boomeramg", "fieldsplit-gamg",
                                          "fieldsplit-legacy", "direct"))
    newton_rtol: float = setting(1e-9, "Newton's relative residual tolerance (the default of "
                                 "-mech_snes_rtol; the coupled scenes take 1e-6, four orders "
                                 "below their discretisation error: bench mechanics-levers) [-]",
                                 min=1e-14, max=1e-2)
    zeta_factor: float = setting(0.1, "P1-P1 pressure stabilisation zeta = zeta_factor h^2 / mu "
                                 "(h: cell diameter) [-]", min=0.0, max=1e3)
    quadrature_degree: int = setting(0, "quadrature degree of the cell energy (the surface terms "
                                     "take at least 2); 0 = 1 (P1-P1: F is constant per cell) "
                                     "or 4 (P2-P1)", min=0, max=10)
    omega_deg: float = setting(35.0, "angle of the collagen families d1, d2 from c, in the l-c "
                               "plane [deg] (choice: submucosal collagen at ~50-60 deg from l)",
                               min=0.0, max=90.0)
    material: MaterialTable = setting(MaterialTable(), "zone-wise material (Tables 3, 4)")
    robin: RobinConfig = setting(RobinConfig(), "mesentery and adhesion springs")
    activation: ActivationConfig = setting(ActivationConfig(), "active-strain law")
    prescribed: PrescribedActivation = setting(PrescribedActivation(), "prescribed u_s (no EP)")
    lumen_pressure_kPa: float = setting(0.0, "follower pressure on the lumen, positive inflates "
                                        "[kPa]; 0 leaves the term out of the forms",
                                        min=-1e3, max=1e3)
    fixed_ends: bool = setting(True, "clamp the end faces Gamma_D1, Gamma_D2 (u = 0)")
    increments: IncrementConfig = setting(IncrementConfig(), "increments and cut-backs")
    predictor: str = setting("none", "first Newton guess of a solve: 'none' (the last "
                             "equilibrium) or 'linear' (extrapolated from the last two; "
                             "mechanics/predictor.py)", choices=("none", "linear"))
    constriction: ConstrictionConfig = setting(ConstrictionConfig(), "hernia ring and abdominal "
                                               "load (strangulating hernia)")
