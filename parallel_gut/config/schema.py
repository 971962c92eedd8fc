"""The configuration schema: one dataclass per TOML table, units in the key names.

Units: lengths in cm, time in s, stresses in kPa, spring stiffness in kPa/cm. A field's
metadata holds its documentation (``doc``), and where it applies its range (``min``/``max``,
inclusive unless ``min_open``) or its allowed ``choices``. No dolfinx here: the schema is
read by the command line before any model is built.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field


DEFAULT_SCENE = "mesentery"  # what `python -m parallel_gut` runs

# Upper bounds shared by many keys: they keep a run within a machine (and far beyond any
# scene's needs); the cross-key limits (steps, outputs, mesh size) are in config/loading.py.
MAX_TIME_S = 1e6     # simulated times and intervals [s] (11.6 days)
MAX_ARC_CM = 1e4     # arc lengths and coordinates [cm]


class ConfigError(ValueError):
    """A configuration problem, with the offending key or file in its message."""


def _f(default, doc, *, min=None, max=None, min_open=False, choices=None):
    meta = {"doc": doc, "min": min, "max": max, "min_open": min_open, "choices": choices}
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return field(default=default, metadata=meta)


PHYSICS = {"ep", "mechanics", "contact", "hertz"}
# PETSc TS types that can carry the stiff diffusion (PETSc 3.18 and later)
IMPLICIT_TS_TYPES = ("arkimex", "beuler", "cn", "theta", "bdf", "rosw", "alpha", "glle")
ZONE_KINDS = ("healthy", "pre_strangulation", "strangulation", "adhesion")


# --------------------------------------------------------------------------------------------
# Geometry
@dataclass
class Zone:
    """A tissue zone: an interval of arc length s (``limb = ""``), or a band given by heights
    along one straight limb of the U (``limb = "A"`` or ``"B"``, ``y_start_cm``/``y_end_cm``),
    optionally with the facing part of the other limb (``facing``): the band is then mapped
    through the geometry (mesh.domain.zone_intervals), so it stays facing for any limb
    spacing, bend or mesh."""
    kind: str = _f("strangulation", "tissue zone", choices=ZONE_KINDS[1:])
    s_start_cm: float = _f(0.0, "start of the zone, arc length along the centreline [cm] "
                           "(limb = '')", min=0.0, max=MAX_ARC_CM)
    s_end_cm: float = _f(1.0, "end of the zone, arc length along the centreline [cm] "
                         "(limb = '')", min=0.0, max=MAX_ARC_CM)
    limb: str = _f("", "'' : the zone is s_start_cm..s_end_cm; 'A' (first straight limb) or "
                   "'B' (last straight limb): the zone is y_start_cm..y_end_cm on that limb",
                   choices=("", "A", "B"))
    y_start_cm: float = _f(0.0, "start of a limb zone: distance along the limb from its open "
                           "end (the y coordinate on the U) [cm]", min=0.0, max=MAX_ARC_CM)
    y_end_cm: float = _f(1.0, "end of a limb zone: distance along the limb from its open end "
                         "[cm]", min=0.0, max=MAX_ARC_CM)
    facing: bool = _f(False, "a limb zone also covers the part of the other limb that faces "
                      "it (the closest points of the other limb's centreline)")


@dataclass
class TubeGeometry:
    outer_radius_cm: float = _f(1.0, "outer radius of the wall [cm]", min=0.0, min_open=True,
                                max=100.0)
    wall_thickness_cm: float = _f(0.3, "wall thickness [cm]", min=0.0, min_open=True, max=100.0)
    limb_length_cm: float = _f(8.0, "length of each straight limb [cm]", min=0.0, min_open=True,
                               max=1000.0)
    limb_spacing_cm: float = _f(2.1, "distance between the two limbs' centrelines [cm]",
                                min=0.0, min_open=True, max=1000.0)
    bend_radius_cm: float = _f(1.3, "centreline radius of the two quarter bends [cm], "
                               "<= limb_spacing/2 (a straight piece joins them); with "
                               "neck_angle_deg > 0 the radius of the two neck arcs", min=0.0,
                               min_open=True, max=1000.0)
    neck_angle_deg: float = _f(30.0, "0: a plain U. > 0: each limb first turns outwards by this "
                               "angle, then one loop (centred between the limbs) turns by "
                               "180 + 2 x this; lets the facing walls be closer than a plain "
                               "U's bend allows [deg]", min=0.0, max=60.0)
    mesh_size_cm: float = _f(0.35, "target element size [cm]", min=0.0, min_open=True, max=100.0)
    contact_mesh_size_cm: float = _f(0.25, "element size on the facing walls [cm]", min=0.0,
                                     min_open=True, max=100.0)
    contact_half_angle_deg: float = _f(60.0, "half-angle of the facing-wall strip that forms "
                                       "the contact surfaces [deg]", min=5.0, max=90.0)
    facing_edge: bool = _f(False, "mesh the line where the two straight limbs face each "
                           "other most closely (theta = pi/2) as an edge, so that every mesh "
                           "has contact points exactly where the rest gap is smallest; "
                           "otherwise that gap depends on where the vertices fall, by up to "
                           "~h_contact^2 / (4 R) (docs/accuracy.md)")


@dataclass
class SlabGeometry:
    length_cm: float = _f(10.0, "slab length along x (= arc length s) [cm]", min=0.0,
                          min_open=True, max=1000.0)
    width_cm: float = _f(0.4, "slab width in y and z [cm]", min=0.0, min_open=True, max=100.0)
    cells_along: int = _f(100, "cells along the length", min=1, max=10**7)
    cells_across: int = _f(2, "cells across the width (y and z)", min=1, max=10**4)


@dataclass
class GeometryConfig:
    kind: str = _f("u-tube", "geometry type: 'u-tube', 'slab', or 'straight-tube' (one "
                   "straight limb of the tube's cross-section, limb_length_cm long, no "
                   "contact surfaces; the inflation benchmark)",
                   choices=("u-tube", "slab", "straight-tube"))
    tube: TubeGeometry = _f(TubeGeometry(), "tube parameters (kind = 'u-tube'; "
                            "'straight-tube' uses the radius, thickness, mesh size and "
                            "limb length)")
    slab: SlabGeometry = _f(SlabGeometry(), "straight slab parameters (kind = 'slab')")
    zones: list[Zone] = _f([], "tissue zones along s; cells outside every zone are healthy")
    refinements: int = _f(0, "uniform refinements of the (cached) mesh, in parallel after "
                          "reading it: x8 cells each; new vertices are edge midpoints, so a "
                          "curved wall keeps the coarse mesh's facets (mesh/refine.py) [-]",
                          min=0, max=5)


# --------------------------------------------------------------------------------------------
# Electrophysiology (paper Sec. 2.2 and Table A.1)
@dataclass
class LayerParameters:
    k: float = _f(10.0, "reaction rate of the cubic f(u) = k u (u - a)(1 - u) [1/s]", min=0.0,
                  max=1e4)
    a: float = _f(0.06, "excitation threshold [-]", min=0.0, max=1.0)
    beta: float = _f(0.0, "recovery offset beta [-]", min=-10.0, max=10.0)
    lam: float = _f(8.0, "recovery coupling lambda [-]", min=0.0, max=1e3)
    diffusivity_cm2_s: float = _f(0.4, "diffusivity D [cm^2/s]", min=0.0, max=1e3)
    gap_junction_1_s: float = _f(0.3, "layer coupling D_si (SMC) or D_is (ICC) [1/s]", min=0.0,
                                 max=1e3)


@dataclass
class StimulusConfig:
    amplitude: float = _f(0.0, "I_stim^i added to du_i/dt [1/s]; 0 = ICC oscillates freely",
                          min=-1e3, max=1e3)
    start_s: float = _f(0.0, "stimulus start [s]", min=0.0, max=MAX_TIME_S)
    duration_s: float = _f(1.0, "stimulus duration [s]", min=0.0, max=MAX_TIME_S)
    s_extent_cm: float = _f(1.0, "stimulated proximal length, s < s_extent [cm]", min=0.0,
                            max=MAX_ARC_CM)
    discretisation: str = _f("integrated", "how the region s < s_extent enters the nodal "
                             "reaction: 'integrated' (default; each node gets the fraction of its "
                             "hat function's integral that lies in the region, integrated "
                             "exactly cell by cell: second order in activation time, "
                             "docs/ep.md) or 'nodal' (a hard switch at the nodes, s_node < "
                             "s_extent: the stimulated length is off by O(h), first order; the "
                             "discretisation before issue 9)", choices=("integrated", "nodal"))


@dataclass
class EPConfig:
    smc: LayerParameters = _f(LayerParameters(), "SMC layer (Table A.1)")
    icc: LayerParameters = _f(LayerParameters(k=7.0, a=0.5, beta=0.5, lam=8.0,
                                              diffusivity_cm2_s=0.04), "ICC layer (Table A.1)")
    eps_smc: float = _f(0.15, "SMC recovery rate epsilon_s [1/s]", min=0.0, max=1e3)
    eps_icc_proximal: float = _f(0.0833, "ICC epsilon_i at s = 0 [1/s]", min=0.0, max=1e3)
    eps_icc_distal: float = _f(0.03, "ICC epsilon_i at the distal end; linear in s between [1/s]",
                               min=0.0, max=1e3)
    coupling: str = _f("diffusive", "layer-coupling sign: 'diffusive' (each layer relaxes "
                       "towards the other; default) or 'paper' (alpha_s=+1, alpha_i=-1 as "
                       "printed, anti-diffusive)", choices=("diffusive", "paper"))
    zone_diffusivity: bool = _f(True, "scale D_s and D_i by the zone factors below")
    diffusivity_factor: dict = _f({"pre_strangulation": 0.5, "strangulation": 0.1,
                                   "adhesion": 0.125},
                                  "zone-wise factors on D_s and D_i (Appendix A)")
    stimulus: StimulusConfig = _f(StimulusConfig(), "optional proximal ICC kick")
    scheme: str = _f("strang", "time integration: 'strang' (Strang splitting: nodal RK4 "
                     "reaction, a PETSc TS Crank-Nicolson step for diffusion; the cheapest at "
                     "1 % activation error in bench ep-work-precision) or 'ts' (monolithic "
                     "PETSc TS of type ts_type); -ep_ts_type on the command line selects 'ts'",
                     choices=("ts", "strang"))
    ts_type: str = _f("arkimex", "default PETSc TS type (-ep_ts_type overrides); 'arkimex' "
                      "treats the reaction explicitly, any other implicit type fully implicitly",
                      choices=IMPLICIT_TS_TYPES)
    dt_s: float = _f(0.1, "time step (initial step when adaptive) [s]", min=0.0, min_open=True,
                     max=10.0)
    adaptive: bool = _f(True, "adaptive time step (scheme 'ts' only)")
    rtol: float = _f(1e-3, "relative local error tolerance of the adaptive step", min=0.0,
                     min_open=True, max=1.0)
    atol: float = _f(1e-3, "absolute local error tolerance of the adaptive step", min=0.0,
                     min_open=True, max=1.0)
    activation_threshold: float = _f(0.5, "u_s level that counts as activation [-]", min=0.0,
                                     max=1.0)


# --------------------------------------------------------------------------------------------
# Mechanics (paper Sec. 2.3, 4.1-4.5) -- owned by parallel_gut/mechanics.py and friends
@dataclass
class ZoneMaterial:
    """Neo-Hookean matrix + four fibre families (paper eq. consti), healthy values (Table 3)."""
    mu_kPa: float = _f(2.5, "isotropic stiffness mu of Psi_iso = mu (I1 - 3) [kPa]", min=0.0,
                       min_open=True, max=1e6)
    k1_l_kPa: float = _f(5.14, "longitudinal SMC fibres l: stiffness k1^l [kPa]", min=0.0, max=1e6)
    k2_l: float = _f(1.19, "longitudinal SMC fibres l: exponent k2^l [-]", min=0.0, min_open=True,
                     max=100.0)
    k1_c_kPa: float = _f(0.78, "circumferential SMC fibres c: stiffness k1^c [kPa]", min=0.0,
                         max=1e6)
    k2_c: float = _f(0.02, "circumferential SMC fibres c: exponent k2^c [-]", min=0.0,
                     min_open=True, max=100.0)
    k1_d_kPa: float = _f(3.65, "submucosal collagen d1, d2: stiffness k1^d [kPa]", min=0.0,
                         max=1e6)
    k2_d: float = _f(0.31, "submucosal collagen d1, d2: exponent k2^d (printed 'k2^c' in the "
                     "table's last row, a typo) [-]", min=0.0, min_open=True, max=100.0)
    contractility: float = _f(1.0, "share of the active strains gamma_l, gamma_c that this "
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
    healthy: ZoneMaterial = _f(_zone(2.5, 5.14, 1.19, 0.78, 0.02, 3.65, 0.31),
                               "healthy wall (Tables 3, 4)")
    pre_strangulation: ZoneMaterial = _f(_zone(2.7, 6.0, 2.0, 0.8, 0.03, 3.66, 0.33),
                                         "pre-strangulation zone (Table 3)")
    strangulation: ZoneMaterial = _f(_zone(3.0, 7.0, 2.1, 0.9, 0.04, 4.0, 0.35),
                                     "strangulation zone (Table 3)")
    adhesion: ZoneMaterial = _f(_zone(3.1, 7.0, 2.1, 0.8, 0.04, 4.0, 0.35),
                                "adhesion region (Table 4)")


@dataclass
class RobinConfig:
    """Mesentery springs P N + eta(r, s) F^-T u = 0 on Gamma (paper eqs. robequ, eta; Table 2)
    and adhesion springs eta_a F^-T (u - u_ref), u_ref = 0, on the adhesion zone."""
    enabled: bool = _f(True, "distributed mesentery springs eta(r, s) on the outer surface")
    eta_max_kPa_cm: float = _f(0.3, "eta_max [kPa/cm]", min=0.0, max=1e6)
    eta_min_kPa_cm: float = _f(0.1, "eta_min [kPa/cm]", min=0.0, max=1e6)
    sigma_rad: float = _f(math.pi / 3, "width sigma of the azimuthal Gaussian G(theta) [rad]",
                          min=0.0, min_open=True, max=10.0)
    beta: float = _f(0.5, "stiffness gradient along s: factor 1 + beta |s - s_min|/|s_max - "
                     "s_min| [-]", min=-1.0, max=100.0)
    gamma: float = _f(0.2, "radial decay exp(-gamma (r - R)/R) [-]", min=-10.0, max=100.0)
    theta0_rad: float = _f(0.0, "preferred azimuth theta0 [rad]; theta is measured around the "
                           "centreline tangent from +z (the normal of the U's plane)", min=-10.0,
                           max=10.0)
    R_cm: float = _f(0.0, "mean radius of influence R [cm]; <= 0: the tube's outer radius "
                     "(half the width for a slab); the paper gives no value", min=-100.0,
                     max=100.0)
    on_contact_surfaces: bool = _f(False, "also put the mesentery springs on the contact "
                                   "strips Gamma_c1, Gamma_c2 (the paper's Gamma excludes them)")
    eta_adhesion_kPa_cm: float = _f(0.9, "adhesion stiffness eta_a on the outer wall (incl. "
                                    "contact strips) of adhesion-zone cells [kPa/cm]", min=0.0,
                                    max=1e6)
    adhesion_reference: str = _f("rest", "u_ref of the adhesion springs: 'rest' (u_ref = 0, "
                                 "the paper's) or 'bound' (the band's walls translated towards "
                                 "the facing limb until their gap is adhesion_bound_gap_cm: "
                                 "the springs hold the facing walls together; docs/model.md)",
                                 choices=("rest", "bound"))
    adhesion_on_lumen: bool = _f(False, "also put the adhesion springs on the lumen of the "
                                 "adhesion zone (the paper's eq. robequA is written on the "
                                 "whole boundary; false: the outer wall only)")
    adhesion_bound_gap_cm: float = _f(0.0, "gap between the facing walls of the band in the "
                                      "bound configuration u_ref ('bound'); < 0: an overlap the "
                                      "contact does not allow, so the springs press the walls "
                                      "together with eta_a (d_tol - gap)/2 [cm]", min=-1.0,
                                      max=10.0)


@dataclass
class ActivationConfig:
    """Active strain F_a = I + gamma_l l(x)l + gamma_c c(x)c + gamma_n n(x)n (docs/model.md)."""
    beta_l: float = _f(0.48, "longitudinal coupling: gamma_l = -beta_l <u_s - u_th>_+ [-] "
                       "(a choice, calibrated on the mesentery scene: docs/model.md)",
                       min=0.0, max=100.0)
    beta_c: float = _f(0.48, "circumferential coupling: gamma_c = -beta_c <u_s - u_th>_+ [-] "
                       "(a choice, calibrated with beta_l)", min=0.0, max=100.0)
    threshold: float = _f(0.1, "SMC potential u_th below which the muscle is relaxed [-]",
                          min=-1.0, max=2.0)
    max_shortening: float = _f(0.5, "cap on -gamma_j, keeps F_a invertible [-]", min=0.0,
                               max=0.9)
    isochoric: bool = _f(False, "add the radial term gamma_n = 1/((1+gamma_l)(1+gamma_c)) - 1 "
                         "so that det F_a = 1 (the incompressible wall then shortens "
                         "stress-free); false: gamma_n = 0, F_a = I + gamma_l l(x)l + "
                         "gamma_c c(x)c as in docs/model.md, and the wall resists the "
                         "contraction's volume change")
    relaxation_time_s: float = _f(0.0, "first-order lag tau dgamma/dt = gamma* - gamma; 0 = "
                                  "gamma follows u_s instantly [s]", min=0.0, max=MAX_TIME_S)


@dataclass
class PrescribedActivation:
    """A prescribed SMC potential (scenes without EP): u_s = amplitude * ramp(t) * window(s)."""
    amplitude: float = _f(1.0, "peak SMC potential u_s [-]", min=-10.0, max=10.0)
    ramp_time_s: float = _f(1.0, "u_s rises linearly from 0 to the amplitude over this time [s]",
                            min=0.0, min_open=True, max=MAX_TIME_S)
    s_start_cm: float = _f(0.0, "start of the activated band along s [cm]", min=0.0, max=1e9)
    s_end_cm: float = _f(1e9, "end of the activated band along s [cm] (default: everywhere)",
                         min=0.0, max=1e9)
    edge_cm: float = _f(0.5, "width of the smooth (cosine) edges of the band [cm]", min=0.0,
                        max=MAX_ARC_CM)

    def __post_init__(self):
        if self.s_end_cm <= self.s_start_cm:
            raise ConfigError("mechanics.prescribed.s_end_cm: must exceed s_start_cm "
                              f"({self.s_end_cm} <= {self.s_start_cm})")


@dataclass
class IncrementConfig:
    """Load/activation increments between two equilibria, cut back on SNES divergence."""
    initial_fraction: float = _f(1.0, "first increment as a fraction of the whole step [-]",
                                 min=0.0, min_open=True, max=1.0)
    growth: float = _f(2.0, "factor the increment regrows by after a converged increment [-]",
                       min=1.0, max=100.0)
    max_cutbacks: int = _f(8, "halvings allowed within one step before giving up", min=0, max=50)


@dataclass
class ConstrictionConfig:
    """The hernia ring around the strangulation zone and the abdomen's load on the herniated
    loop (paper Sec. 4.4; mechanics/constriction.py, docs/model.md "Strangulating hernia")."""
    enabled: bool = _f(False, "close the lumen of the strangulation zone with a ring of two "
                       "jaws pinching the outer wall along the in-plane normal (theta = pi/2)")
    half_width_cm: float = _f(0.28, "half the opening between the jaws where they are fully "
                              "closed, from the centreline [cm]; below the wall thickness the "
                              "two halves of the lumen wall are pressed together", min=0.0,
                              min_open=True, max=100.0)
    taper_cm: float = _f(0.75, "length inside each end of the strangulation zone over which "
                         "the jaws close (cosine profile) [cm]", min=0.0, max=MAX_ARC_CM)
    penalty_kPa_per_cm: float = _f(100.0, "stiffness of the jaws' penalty obstacle (traction "
                                   "per unit overlap) [kPa/cm]", min=0.0, min_open=True,
                                   max=1e9)
    closing_steps: int = _f(5, "load steps over which the ring closes, at the start of the "
                            "coupled window (each cut back on divergence)", min=1, max=1000)
    lumen_contact: bool = _f(True, "a second self-contact pair: the two halves of the lumen "
                             "wall in the strangulation zone")
    lumen_penalty_scale: float = _f(20.0, "K0 of the lumen pair = this x E / h (a stiffer "
                                    "penalty than the walls': the ring presses the closed "
                                    "lumen harder) [-]", min=0.0, min_open=True, max=1e6)
    lumen_reference_exclusion_cm: float = _f(0.35, "the lumen pair rejects partners closer "
                                             "than this in the reference configuration (the "
                                             "folds where the two halves meet) [cm]",
                                             min=0.0, max=1000.0)
    pairing_rounds: int = _f(4, "most search + solve rounds per load step with the lumen "
                             "pair (replaces contact.max_pairing_iterations: the pairing at "
                             "the folds of the closed lumen can alternate between two "
                             "states)", min=1, max=1000)
    abdomen_eta_kPa_cm: float = _f(0.0, "springs eta_ab F^-T u of the abdomen on the outer "
                                   "wall of the pre-strangulation zones, the herniated loop "
                                   "(severe hernia) [kPa/cm]", min=0.0, max=1e6)


@dataclass
class MechanicsConfig:
    element: str = _f("P1-P1", "u-p element pair: 'P1-P1' (stabilised) or 'P2-P1' (Taylor-Hood)",
                      choices=("P1-P1", "P2-P1"))
    linear_solver: str = _f("fieldsplit", "default linear solver (PETSc options -mech_* "
                            "override it): 'fieldsplit' (Schur complement: GAMG on u, "
                            "pressure mass on S, preconditioner rebuilt every 3rd Jacobian, "
                            "Eisenstat-Walker tolerances), 'fieldsplit-boomeramg' (the same "
                            "with BoomerAMG for elasticity), 'fieldsplit-gamg' (GAMG, rebuilt "
                            "every iteration, FGMRES to 1e-8), 'fieldsplit-legacy' (the "
                            "default before issue 11: BoomerAMG, rebuilt every iteration, "
                            "FGMRES to 1e-8) or 'direct' (MUMPS LU)",
                            choices=("fieldsplit", "fieldsplit-boomeramg", "fieldsplit-gamg",
                                     "fieldsplit-legacy", "direct"))
    zeta_factor: float = _f(0.1, "P1-P1 pressure stabilisation zeta = zeta_factor h^2 / mu "
                            "(h: cell diameter) [-]", min=0.0, max=1e3)
    quadrature_degree: int = _f(0, "quadrature degree of the mechanics forms; 0 = 2 (P1-P1) or "
                                "4 (P2-P1)", min=0, max=10)
    omega_deg: float = _f(35.0, "angle of the collagen families d1, d2 from c, in the l-c "
                          "plane [deg] (choice: submucosal collagen at ~50-60 deg from l)",
                          min=0.0, max=90.0)
    material: MaterialTable = _f(MaterialTable(), "zone-wise material (Tables 3, 4)")
    robin: RobinConfig = _f(RobinConfig(), "mesentery and adhesion springs")
    activation: ActivationConfig = _f(ActivationConfig(), "active-strain law")
    prescribed: PrescribedActivation = _f(PrescribedActivation(), "prescribed u_s (no EP)")
    lumen_pressure_kPa: float = _f(0.0, "follower pressure on the lumen, positive inflates [kPa]",
                                   min=-1e3, max=1e3)
    fixed_ends: bool = _f(True, "clamp the end faces Gamma_D1, Gamma_D2 (u = 0)")
    increments: IncrementConfig = _f(IncrementConfig(), "increments and cut-backs")
    constriction: ConstrictionConfig = _f(ConstrictionConfig(), "hernia ring and abdominal "
                                          "load (strangulating hernia)")


# --------------------------------------------------------------------------------------------
# Self-contact (paper Sec. 2.4) -- owned by parallel_gut/contact.py
@dataclass
class ContactConfig:
    enabled: bool = _f(True, "penalty self-contact between the contact surfaces")
    penalty_scale: float = _f(1.0, "K0 = penalty_scale * E / h when penalty_kPa_per_cm = 0 "
                              "(E: the solid's stiffness, h: penalty_length_cm or the "
                              "contact facet size) [-]",
                              min=0.0, min_open=True, max=1e6)
    penalty_kPa_per_cm: float = _f(0.0, "penalty stiffness K0 (traction per unit gap) "
                                   "[kPa/cm]; 0 = automatic from penalty_scale", min=0.0, max=1e9)
    penalty_length_cm: float = _f(0.0, "the h of the automatic K0 = penalty_scale E / h: "
                                  "a fixed length makes K0, and so the penalised problem, "
                                  "the same on every mesh (a convergence ladder needs "
                                  "that); 0 = the mesh's mean contact facet size [cm]",
                                  min=0.0, max=100.0)
    d_tol_cm: float = _f(0.0, "gap below which the penalty acts: traction "
                         "K0 <d_tol - g>_+ [cm]", min=0.0, max=10.0)
    search_radius_cm: float = _f(0.0, "partners farther than this are not searched for "
                                 "(k-d tree distance_upper_bound, MPI pruning, skip test) "
                                 "[cm]; 0 = d_tol + 2 h", min=0.0, max=1000.0)
    reference_exclusion_cm: float = _f(0.0, "reject a pair whose two points are closer than "
                                       "this in the reference configuration (false "
                                       "self-pairs) [cm]; 0 = off", min=0.0, max=1000.0)
    normal_opposition_min: float = _f(0.2, "reject a pair unless -n_x . n_y >= this (own "
                                      "and partner outward normals must oppose) [-]",
                                      min=-1.0, max=1.0)
    augmented_lagrangian: bool = _f(False, "Uzawa outer loop on nodal multipliers "
                                    "(drives the gap violation below al_tolerance_cm)")
    al_tolerance_cm: float = _f(0.0, "largest accepted gap violation max(d_tol - g) of the "
                                "augmented Lagrangian [cm]; 0 = 1 % of h", min=0.0, max=10.0)
    al_max_iterations: int = _f(20, "most Uzawa multiplier updates per load step", min=1, max=1000)
    update: str = _f("step", "when the search runs: 'step' (before each Newton solve; the "
                     "solve is repeated until the new pairing no longer changes the gaps) or "
                     "'newton' (before every Newton iteration, pairing frozen within each "
                     "linearisation; needs the partner tangent to converge, see docs/contact.md)",
                     choices=("newton", "step"))
    partner_tangent: bool = _f(True, "add the partner-side tangent -dF/du_partner to the "
                               "Jacobian (solvers that support it; without it Newton only "
                               "sees each point's own penalty stiffness)")
    quadrature_degree: int = _f(0, "quadrature degree of the contact integrals; 0 = "
                                "2 x the displacement degree", min=0, max=10)
    traction_area: str = _f("current", "the penalty pressure is per unit 'current' area "
                            "(Cauchy: equal and opposite forces at a spatial point) or per "
                            "unit 'reference' area (the paper's P_N)",
                            choices=("current", "reference"))
    max_pairing_iterations: int = _f(20, "update = 'step': most search + solve rounds per "
                                     "load step", min=1, max=1000)
    tie_zone: str = _f("", "zone whose contact points (those paired at rest, at gap g_ref) are "
                       "tied to material points of the other wall, their reference partners: "
                       "vector springs K_tie (x - y - r) with rest offset r = X - Y - "
                       "g_min n_Y draw the walls into touch where they are closest and hold "
                       "them there, across and along the walls (an adhesion that binds the "
                       "walls to each other, not to the ground; contact/tie.py); '' = none",
                       choices=("",) + ZONE_KINDS[1:])
    tie_gap_cm: float = _f(0.0, "tie_zone's points are tied where their rest gap g_ref is at "
                           "most this: the strip of the walls the adhesion bridges, the same "
                           "on every mesh (the reference search reaches out to it); 0 = every "
                           "point the contact search pairs at rest, a strip that narrows with "
                           "the search radius d_tol + 2 h [cm]", min=0.0, max=100.0)
    tie_stiffness_kPa_per_cm: float = _f(0.0, "K_tie of tie_zone: traction -K_tie (x - y - r) "
                                         "per unit reference area [kPa/cm]; keep it below the "
                                         "penalty K0", min=0.0, max=1e9)
    pairing_tolerance_cm: float = _f(0.0, "not used: the pairing rounds are judged by the "
                                     "residual test alone (contact/loop.py); still accepted "
                                     "(and range-checked) so that existing files load, its "
                                     "value is ignored [cm]", min=0.0, max=10.0)


# --------------------------------------------------------------------------------------------
# Hertz-type contact benchmark (paper Sec. 3.1) -- owned by parallel_gut/hertz.py
@dataclass
class HertzConfig:
    # The paper's values are in MPa (Sec. 3.1: E_u = 7000 MPa, E_f = 70000 MPa); the solver
    # works in kPa, so the benchmark converts (verification/hertz.py).
    upper_E_MPa: float = _f(7000.0, "Young's modulus of the upper body [MPa]", min=0.0,
                            min_open=True, max=1e9)
    upper_nu: float = _f(0.3, "Poisson ratio of the upper body [-]", min=0.0, max=0.499)
    foundation_E_MPa: float = _f(70000.0, "Young's modulus of the foundation [MPa]", min=0.0,
                                 min_open=True, max=1e9)
    foundation_nu: float = _f(0.45, "Poisson ratio of the foundation [-]", min=0.0, max=0.499)
    mesh_size_contact_cm: float = _f(0.03, "element size near the contact zone [cm]",
                                     min=0.0, min_open=True, max=1.0)
    mesh_size_far_cm: float = _f(0.2, "element size away from the contact zone [cm]",
                                 min=0.0, min_open=True, max=1.0)
    refine_radius_cm: float = _f(0.5, "radius about (0, 1) meshed at mesh_size_contact_cm; "
                                 "the size grows linearly to mesh_size_far_cm over the same "
                                 "distance again [cm]", min=0.0, min_open=True, max=2.0)
    degree: int = _f(1, "displacement degree (1 or 2)", min=1, max=2)
    indentation_cm: float = _f(0.03, "top displacement beyond first touch (the initial gap "
                               "is 0.1 cm) [cm]", min=0.0, min_open=True, max=0.5)
    steps: int = _f(4, "load steps over the indentation (after two steps that close the gap)",
                    min=1, max=10**4)
    stiffness: str = _f("effective", "E used for the automatic penalty: 'effective' (the "
                        "Hertz E*), 'upper' or 'foundation'",
                        choices=("effective", "upper", "foundation"))


# --------------------------------------------------------------------------------------------
# Time, probes, output
@dataclass
class Probe:
    name: str = _f("p", "probe name, used in the probes.csv column names")
    point_cm: list[float] = _f([], "probe position (x, y, z) [cm]; if empty, s_cm is used",
                               min=-MAX_ARC_CM, max=MAX_ARC_CM)
    s_cm: float = _f(-1.0, "arc length of a probe on the wall's outer surface [cm] (when "
                     "point_cm is empty)", min=-MAX_ARC_CM, max=MAX_ARC_CM)


@dataclass
class CouplingConfig:
    mechanics_every: int = _f(5, "EP steps per mechanics update (multirate staggering)", min=1,
                              max=10**6)
    activation_tolerance: float = _f(1e-4, "skip the mechanics update while max |<u_s - u_th>_+| "
                                     "changed by less than this since the last solve [-]",
                                     min=0.0, max=1e3)


@dataclass
class WarmupConfig:
    duration_s: float = _f(0.0, "EP-only warm-up before the coupled run starts [s]; the coupled "
                           "run starts at t = duration_s", min=0.0, max=MAX_TIME_S)
    reuse: bool = _f(True, "reuse a stored warm-up of the same mesh, EP parameters and "
                     "duration (in checkpoints/, on any number of ranks) instead of "
                     "recomputing it")


@dataclass
class CheckpointConfig:
    interval_s: float = _f(0.0, "simulated time between checkpoints [s]; 0: only at the end",
                           min=0.0, max=MAX_TIME_S)


@dataclass
class TimeConfig:
    end_time_s: float = _f(60.0, "simulated end time [s]", min=0.0, min_open=True, max=MAX_TIME_S)
    output_interval_s: float = _f(1.0, "interval between outputs and progress lines [s]",
                                  min=0.0, min_open=True, max=MAX_TIME_S)


@dataclass
class OutputConfig:
    fields: bool = _f(True, "write the field file (docs/paraview.md: which field is which)")
    format: str = _f("auto", "field file format: 'xdmf' (fields.xdmf/.h5, every field at P1, "
                     "any dolfinx), 'vtx' (ADIOS2 fields.bp, the displacement at its own "
                     "degree; needs a dolfinx with VTXWriter, e.g. 0.9), 'auto' (vtx where "
                     "dolfinx has it, else xdmf)", choices=("auto", "xdmf", "vtx"))
    probes: list[Probe] = _f([], "point probes")
    lumen_probes: int = _f(0, "extra probes equally spaced along s on the wall (named "
                           "s<arc length>; they make the spatiotemporal maps)", min=0, max=1000)
    delay_s_cm: list[float] = _f([4.0, 10.5], "two arc lengths [cm]: summary.json reports the "
                                 "time the first slow wave of the run needs from one to the "
                                 "other (activation delay across the zones)", min=0.0,
                                 max=MAX_ARC_CM)
    traces: bool = _f(True, "also write traces.csv: the probes' SMC potential after every "
                      "EP step, and u and pressure at every coupling time (every "
                      "coupling.mechanics_every EP steps; empty between them), so that probe "
                      "curves and manometry maps resolve a slow wave's shape")


@dataclass
class SceneInfo:
    name: str = _f("ep-tube", "scene name")
    description: str = _f("", "one-line description")
    base: str = _f("", "built-in scene this file overrides (user files)")
    preset: str = _f("", "apply the scene's [presets.<name>] overrides, e.g. 'full' for the "
                     "full-resolution version (--set scene.preset=full)")
    physics: list[str] = _f(["ep"], "parts of the model the scene builds")


@dataclass
class Config:
    scene: SceneInfo = _f(SceneInfo(), "scene identity")
    geometry: GeometryConfig = _f(GeometryConfig(), "geometry and mesh")
    ep: EPConfig = _f(EPConfig(), "electrophysiology")
    mechanics: MechanicsConfig = _f(MechanicsConfig(), "active-strain mechanics")
    contact: ContactConfig = _f(ContactConfig(), "self-contact")
    hertz: HertzConfig = _f(HertzConfig(), "Hertz contact benchmark (scene hertz)")
    time: TimeConfig = _f(TimeConfig(), "time span and output interval")
    coupling: CouplingConfig = _f(CouplingConfig(), "staggered EP-mechanics coupling")
    warmup: WarmupConfig = _f(WarmupConfig(), "EP-only warm-up, checkpointed and reused")
    checkpoint: CheckpointConfig = _f(CheckpointConfig(), "checkpoints of the run state")
    output: OutputConfig = _f(OutputConfig(), "what is written")


