"""``bench ep-convergence``: spatial L2 rate of P1 and temporal rates of each scheme.

Spatial: the manufactured solution of :mod:`parallel_gut.verification.ep` on n^3 slabs (error
is purely spatial, see there). Temporal: real EP dynamics on a small slab against a fine
Crank-Nicolson reference on the same mesh.
"""
from __future__ import annotations

import numpy as np

from parallel_gut.verification import ep as verification
from parallel_gut.bench.common import prepare, pyplot, save

SCHEMES = {"beuler": 1, "cn": 2, "arkimex": 2, "bdf": 2, "strang": 2}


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
    if comm.rank == 0:
        print("spatial: h =", h, "L2(u_s) =", ["%.3e" % e for e in e_us],
              "rates =", np.round(spatial_rates, 3))
        for k, e in temporal.items():
            print(f"temporal {k:8s} (order {SCHEMES[k]}): errors {['%.2e' % x for x in e]} "
                  f"rates {np.round(verification.rates(dts, e), 3)}")
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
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
    return save(out, "ep-convergence", {
        "spatial": {"h": h, "dofs": [r["dofs"] for r in spatial], "errors": [r["errors"] for r in spatial]},
        "spatial_rate": float(spatial_rates[-1]), "spatial_rates": spatial_rates.tolist(),
        "temporal": {"dt": dts, "errors": temporal, "orders": SCHEMES},
        "temporal_rates": temporal_rates}, comm, fig)
