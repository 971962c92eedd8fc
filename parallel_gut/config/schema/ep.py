"""The electrophysiology tables (paper Sec. 2.2 and Table A.1): the two layers, the
stimulus, the time integration. Rates in 1/s, diffusivities in cm^2/s, times in s.
"""
from __future__ import annotations

from dataclasses import dataclass

from parallel_gut.config.schema.settings import MAX_ARC_CM, MAX_TIME_S, setting

# PETSc TS types that can carry the stiff diffusion (PETSc 3.18 and later)
IMPLICIT_TS_TYPES = ("arkimex", "beuler", "cn", "theta", "bdf", "rosw", "alpha", "glle")


@dataclass
class LayerParameters:
    k: float = setting(10.0, "reaction rate of the cubic f(u) = k u (u - a)(1 - u) [1/s]", min=0.0,
                       max=1e4)
    a: float = setting(0.06, "excitation threshold [-]", min=0.0, max=1.0)
    beta: float = setting(0.0, "recovery offset beta [-]", min=-10.0, max=10.0)
    lam: float = setting(8.0, "recovery coupling lambda [-]", min=0.0, max=1e3)
    diffusivity_cm2_s: float = setting(0.4, "diffusivity D [cm^2/s]", min=0.0, max=1e3)
    gap_junction_1_s: float = setting(0.3, "layer coupling D_si (SMC) or D_is (ICC) [1/s]",
                                      min=0.0, max=1e3)


@dataclass
class StimulusConfig:
    amplitude: float = setting(0.0, "I_stim^i added to du_i/dt [1/s]; 0 = ICC oscillates freely",
                               min=-1e3, max=1e3)
    start_s: float = setting(0.0, "stimulus start [s]", min=0.0, max=MAX_TIME_S)
    duration_s: float = setting(1.0, "stimulus duration [s]", min=0.0, max=MAX_TIME_S)
    s_extent_cm: float = setting(1.0, "stimulated proximal length, s < s_extent [cm]", min=0.0,
                                 max=MAX_ARC_CM)
    discretisation: str = setting("integrated", "how the region s < s_extent enters the nodal "
                                  "reaction: 'integrated' (default; each node gets the fraction "
                                  "of its hat function's integral that lies in the region, "
                                  "integrated exactly cell by cell: second order in activation "
                                  "time, docs/ep.md) or 'nodal' (a hard switch at the nodes, "
                                  "s_node < s_extent: the stimulated length is off by O(h), first "
                                  "order; the discretisation before issue 9)",
                                  choices=("integrated", "nodal"))


#: fibre families whose stretch opens the stretch-activated channels
SAC_FIBRES = ("l", "c", "both")


@dataclass
class MEFConfig:
    """Mechano-electric feedback (not in the paper; off by default): the wall's stretch acts
    back on the SMC layer (parallel_gut/ep/stretch_activated.py) and, optionally, the EP
    conducts on the deformed wall (parallel_gut/mechano_electric.py). docs/model.md "MEF"."""
    enabled: bool = setting(False, "mechano-electric feedback on: after each mechanics solve "
                            "the nodal fibre stretches and J go to the EP, and the SMC equation "
                            "gets -I_sac, I_sac = g_sac <lambda - 1>_+ (u_s - e_sac); off: no "
                            "transfer, no extra assembly")
    g_sac_1_s: float = setting(1.0, "conductance g_sac of the stretch-activated current, per "
                               "unit of fibre strain <lambda - 1>_+ [1/s]", min=0.0, max=1e3)
    e_sac: float = setting(0.6, "reversal potential E_sac of the stretch-activated current, "
                           "dimensionless like u_s (rest 0, plateau 1): above rest it "
                           "depolarises a stretched cell [-]", min=-2.0, max=2.0)
    fibre: str = setting("l", "fibre family whose stretch lambda opens the channels: 'l' "
                         "(longitudinal), 'c' (circumferential) or 'both' (the sum of the two "
                         "families' <lambda - 1>_+)", choices=SAC_FIBRES)
    deformed_conduction: bool = setting(False, "conduct on the deformed wall: D_eff = J F^-1 D "
                                        "F^-T (reference coordinates), the EP stiffness "
                                        "re-assembled at every mechanics solve")


@dataclass
class EPConfig:
    smc: LayerParameters = setting(LayerParameters(), "SMC layer (Table A.1)")
    icc: LayerParameters = setting(LayerParameters(k=7.0, a=0.5, beta=0.5, lam=8.0,
                                                   diffusivity_cm2_s=0.04),
                                   "ICC layer (Table A.1)")
    eps_smc: float = setting(0.15, "SMC recovery rate epsilon_s [1/s]", min=0.0, max=1e3)
    eps_icc_proximal: float = setting(0.0833, "ICC epsilon_i at s = 0 [1/s]", min=0.0, max=1e3)
    eps_icc_distal: float = setting(0.03, "ICC epsilon_i at the distal end; linear in s between "
                                    "[1/s]", min=0.0, max=1e3)
    coupling: str = setting("diffusive", "layer-coupling sign: 'diffusive' (each layer relaxes "
                            "towards the other; default) or 'paper' (alpha_s=+1, alpha_i=-1 as "
                            "printed, anti-diffusive)", choices=("diffusive", "paper"))
    zone_diffusivity: bool = setting(True, "scale D_s and D_i by the zone factors below")
    diffusivity_factor: dict = setting({"pre_strangulation": 0.5, "strangulation": 0.1,
                                        "adhesion": 0.125},
                                       "zone-wise factors on D_s and D_i (Appendix A)")
    stimulus: StimulusConfig = setting(StimulusConfig(), "optional proximal ICC kick")
    scheme: str = setting("strang", "time integration: 'strang' (Strang splitting: nodal RK4 "
                          "reaction, a PETSc TS Crank-Nicolson step for diffusion; the cheapest "
                          "at 1 % activation error in bench ep-work-precision) or 'ts' "
                          "(monolithic PETSc TS of type ts_type); -ep_ts_type on the command line "
                          "selects 'ts'", choices=("ts", "strang"))
    ts_type: str = setting("arkimex", "default PETSc TS type (-ep_ts_type overrides); 'arkimex' "
                           "treats the reaction explicitly, any other implicit type fully "
                           "implicitly", choices=IMPLICIT_TS_TYPES)
    dt_s: float = setting(0.1, "time step (initial step when adaptive) [s]", min=0.0,
                          min_open=True, max=10.0)
    adaptive: bool = setting(True, "adaptive time step (scheme 'ts' only)")
    rtol: float = setting(1e-3, "relative local error tolerance of the adaptive step", min=0.0,
                          min_open=True, max=1.0)
    atol: float = setting(1e-3, "absolute local error tolerance of the adaptive step", min=0.0,
                          min_open=True, max=1.0)
    activation_threshold: float = setting(0.5, "u_s level that counts as activation [-]", min=0.0,
                                          max=1.0)
    mef: MEFConfig = setting(MEFConfig(), "mechano-electric feedback (off by default)")
