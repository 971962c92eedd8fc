"""``bench ep-convergence``: spatial L2 rate of P1, temporal rates of each scheme, and the
order of the activation times on ``ep-cable`` against an independent reference.

Spatial: the manufactured solution of :mod:`parallel_gut.verification.ep` on n^3 slabs (error
is purely spatial, see there). Temporal: real EP dynamics on a small slab against a fine
Crank-Nicolson reference on the same mesh. Activation times: the ``ep-cable`` scene
(10 cm, proximal ICC kick, probes at s = 1, 3, 5, 7, 9 cm) to T = 12 s with h and dt halved
together (dt = h s/cm), default scheme, both stimulus discretisations (``integrated``, the
default, and the hard ``nodal`` switch), against the 1D finite-volume reference of
:mod:`parallel_gut.verification.ep_reference`; plus the coarse-mesh level h = 1/3 cm,
dt = 0.1 s (about the coupled default mesh), where the fitted wave speed is reported too;
and a diagnosis: the nodal switch with a fine step (its error is spatial) and the integrated
stimulus on the finest mesh at coarser steps (what time stepping adds).
"""
from __future__ import annotations

import numpy as np

from parallel_gut.verification import ep as verification
from parallel_gut.bench.common import prepare, pyplot, save

SCHEMES = {"beuler": 1, "cn": 2, "arkimex": 2, "bdf": 2, "strang": 2}
CABLE_PROBES = [1.0, 3.0, 5.0, 7.0, 9.0]
CABLE_T_END = 12.0
STIMULUS = ("integrated", "nodal")
#: cells of the 1D reference (h = 0.0025 cm): its error, ~5e-6 s, is < 5 % of the finest level's
REFERENCE_CELLS = 4000


def _speed(probes, times) -> float:
    """Wave speed [cm/s]: the inverse slope of a least-squares line through t(s)."""
    return float(1.0 / np.polyfit(probes, times, 1)[0])


def activation_ladder(comm, hs) -> dict:
    """Activation-time errors per level and stimulus discretisation, their orders, and the
    wave speed at every level and at the coarse level h = 1/3 cm, dt = 0.1 s."""
    out = {}
    for disc in STIMULUS:
        over = [f"ep.stimulus.discretisation={disc}"]
        res = verification.cable_activation_errors(comm, hs, CABLE_T_END, CABLE_PROBES, over,
                                                   reference_cells=REFERENCE_CELLS)
        ref_speed = _speed(CABLE_PROBES, res["reference_s"])
        for level in res["levels"]:
            level["speed_rel_error"] = _speed(CABLE_PROBES, level["activation_s"]) / ref_speed - 1
        coarse = verification.cable_activation_run(comm, 1.0 / 3.0, 0.1, CABLE_T_END,
                                                   CABLE_PROBES, over)
        ref = np.array(res["reference_s"])
        res["coarse"] = {"h_cm": 1.0 / 3.0, "dt_s": 0.1, "activation_s": coarse.tolist(),
                         "max_rel_error": float(np.max(np.abs(coarse - ref) / ref)),
                         "speed_rel_error": _speed(CABLE_PROBES, coarse) / ref_speed - 1}
        res["reference_speed_cm_s"] = ref_speed
        out[disc] = res
    return out


def diagnosis(comm, hs, reference) -> dict:
    """Which part of the error is first order: the nodal switch with an 8 times finer step
    than h s/cm (time error removed: the error is spatial), and the integrated stimulus on
    the finest of ``hs`` at dt = 0.1 ... h s/cm (the error that time stepping adds)."""
    ref = np.array(reference)
    fine_dt = hs[-1] / 2.0

    def rel(t):
        return float(np.max(np.abs(t - ref) / ref))

    space = [rel(verification.cable_activation_run(
        comm, h, fine_dt, CABLE_T_END, CABLE_PROBES, ["ep.stimulus.discretisation=nodal"]))
        for h in hs[:-1]]
    dts = hs[:-1]
    time = [rel(verification.cable_activation_run(comm, hs[-1], dt, CABLE_T_END, CABLE_PROBES))
            for dt in dts]
    return {"nodal_fine_dt": {"dt_s": fine_dt, "h_cm": hs[:-1], "max_rel_error": space,
                              "orders": verification.rates(hs[:-1], space).tolist()},
            "integrated_fine_h": {"h_cm": hs[-1], "dt_s": dts, "max_rel_error": time}}


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    ns = (4, 8, 16) if quick else (4, 8, 16, 32)
    spatial = [verification.ep_manufactured_error(n, comm) for n in ns]
    h = [r["h"] for r in spatial]
    e_us = [r["errors"][0] for r in spatial]
    spatial_rates = verification.rates(h, e_us)
    dts = [0.04, 0.02, 0.01] if quick else [0.04, 0.02, 0.01, 0.005]
    temporal = verification.ep_temporal_errors(list(SCHEMES), dts, comm)
    temporal_rates = {k: float(verification.rates(dts, e)[-1]) for k, e in temporal.items()}
    hs = [0.1, 0.05, 0.025] if quick else [0.1, 0.05, 0.025, 0.0125]
    activation = activation_ladder(comm, hs)
    causes = diagnosis(comm, hs, activation["integrated"]["reference_s"])
    if comm.rank == 0:
        print("spatial: h =", h, "L2(u_s) =", ["%.3e" % e for e in e_us],
              "rates =", np.round(spatial_rates, 3))
        for k, e in temporal.items():
            print(f"temporal {k:8s} (order {SCHEMES[k]}): errors {['%.2e' % x for x in e]} "
                  f"rates {np.round(verification.rates(dts, e), 3)}")
        for disc, res in activation.items():
            errs = [lv["max_rel_error"] for lv in res["levels"]]
            speeds = ['%+.2f%%' % (100 * lv['speed_rel_error']) for lv in res['levels']]
            print(f"activation ({disc:10s}): h = {hs}, dt = h s/cm, max rel error "
                  f"{['%.3f%%' % (100 * e) for e in errs]}, orders {np.round(res['orders'], 2)}, "
                  f"speed error {speeds}; "
                  f"h = 1/3, dt = 0.1: {100 * res['coarse']['max_rel_error']:.2f}%, speed "
                  f"{100 * res['coarse']['speed_rel_error']:+.2f}% "
                  f"(reference error ~{res['reference_error_estimate_s']:.1e} s)")
        sp, tm = causes["nodal_fine_dt"], causes["integrated_fine_h"]
        print(f"diagnosis: nodal switch at dt = {sp['dt_s']:g} s, h = {sp['h_cm']}: "
              f"{['%.3f%%' % (100 * e) for e in sp['max_rel_error']]} (orders "
              f"{np.round(sp['orders'], 2)}); integrated at h = {tm['h_cm']:g}, dt = "
              f"{tm['dt_s']}: {['%.3f%%' % (100 * e) for e in tm['max_rel_error']]}")
    plt = pyplot()
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(15, 4))
    a1.loglog(h, e_us, "o-", label="u_s")
    for i, name in enumerate(("v_s", "u_i", "v_i"), start=1):
        a1.loglog(h, [r["errors"][i] for r in spatial], "s--", label=name, alpha=0.7)
    a1.loglog(h, e_us[-1] * (np.array(h) / h[-1]) ** 2, "k:", label="h^2")
    a1.set(xlabel="h [cm]", ylabel="L2 error", title="P1, manufactured solution")
    a1.legend()
    for k, e in temporal.items():
        a2.loglog(dts, e, "o-", label=f"{k} ({temporal_rates[k]:.2f})")
    a2.set(xlabel="dt [s]", ylabel="relative L2 error of u_s", title="time integration")
    a2.legend()
    for disc, style in zip(STIMULUS, ("o-", "s--")):
        res = activation[disc]
        errs = [lv["max_rel_error"] for lv in res["levels"]]
        orders = ", ".join(f"{o:.2f}" for o in res["orders"])
        a3.loglog(hs, errs, style, label=f"stimulus {disc} (orders {orders})")
    a3.loglog(hs, errs[0] * (np.array(hs) / hs[0]), "k:", lw=0.8, label="h")
    first = activation["integrated"]["levels"][0]["max_rel_error"]
    a3.loglog(hs, first * (np.array(hs) / hs[0]) ** 2, "k--", lw=0.8, label="h^2")
    a3.axhline(0.01, color="grey", lw=0.5)
    a3.set(xlabel="h [cm] (dt = h s/cm)", ylabel="max |t_act - t_ref| / t_ref",
           title="ep-cable activation times vs 1D reference")
    a3.legend(fontsize=8)
    from matplotlib.ticker import NullFormatter
    for ax in (a1, a2, a3):
        ax.xaxis.set_minor_formatter(NullFormatter())
    return save(out, "ep-convergence", {
        "spatial": {"h": h, "dofs": [r["dofs"] for r in spatial], "errors": [r["errors"] for r in spatial]},
        "spatial_rate": float(spatial_rates[-1]), "spatial_rates": spatial_rates.tolist(),
        "temporal": {"dt": dts, "errors": temporal, "orders": SCHEMES},
        "temporal_rates": temporal_rates,
        "activation": {"problem": f"ep-cable to T = {CABLE_T_END} s, dt = h s/cm, default "
                                  "scheme; reference: 1D finite volumes + scipy BDF "
                                  "(verification.ep_reference)",
                       "h_cm": hs, "by_stimulus_discretisation": activation,
                       "diagnosis": causes}}, comm, fig)
