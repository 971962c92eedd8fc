"""``bench hertz``: the Hertz-type benchmark at several mesh sizes, penalty vs augmented
Lagrangian, plus how often the contact search must run.

hertz.json (with the provenance of :func:`parallel_gut.bench.common.save`) holds ``runs``
(one per method and h: method, h, p0_rel_error, a_rel_error, a_error_over_h,
max_penetration_over_h, force_imbalance, newton_its, wall_s) and
``update_study`` (h = 0.03, augmented Lagrangian: search per Newton iteration or per solve,
with and without the partner tangent; and the paper's per-reference-area traction).
hertz.png: p(x) against Hertz at the finest mesh, the errors against h, the foundation vs
upper-body displacement curve. Targets at the finest mesh: p0 within 5 %, a within one facet
size, penetration <= 1 % of h with the augmented Lagrangian.
"""
from __future__ import annotations

import numpy as np

from parallel_gut import config
from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.verification import hertz

SIZES = (0.06, 0.03, 0.015, 0.0075)
QUICK_SIZES = (0.1, 0.06)
METHODS = {"penalty": ["contact.augmented_lagrangian=false"],
           "augmented_lagrangian": ["contact.augmented_lagrangian=true"]}


def _summary(method, h, r):
    return {"method": method, "h": h, "p0_rel_error": r["p0_rel_error"],
            "a_rel_error": r["a_rel_error"], "a_error_over_h": r["a_error_over_h"],
            "max_penetration_over_h": r["max_penetration_over_h"],
            "force_imbalance": r["force_imbalance"],
            "load": r["load"], "p0_MPa": r["p0_MPa"], "p0_hertz_MPa": r["hertz"]["p0_MPa"],
            "a_cm": r["a_cm"], "a_hertz_cm": r["hertz"]["a_cm"],
            "newton_its": sum(s["newton_its"] for s in r["steps"]),
            "converged": all(s["converged"] for s in r["steps"]),
            "cells": r["cells"], "wall_s": r["wall_s"]}


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    sizes = QUICK_SIZES if quick else SIZES
    runs, finest = [], {}
    for h in sizes:
        for method, sets in METHODS.items():
            cfg = config.load("hertz", [f"hertz.mesh_size_contact_cm={h}", *sets])
            r = hertz.simulate(cfg, comm)
            runs.append(_summary(method, h, r))
            finest[method] = r
            if comm.rank == 0:
                e = runs[-1]
                print(f"bench hertz: {method:20s} h = {h:<7g} p0 error {100 * e['p0_rel_error']:5.2f} %"
                      f"  a error {e['a_error_over_h']:.2f} h  penetration "
                      f"{100 * e['max_penetration_over_h']:.2f} % h  imbalance "
                      f"{100 * e['force_imbalance']:.2f} %  Newton {e['newton_its']}  "
                      f"{e['wall_s']:.1f} s", flush=True)

    # How often must the pairing be updated, and does the partner tangent matter?
    h_study = sizes[1]
    study = []
    for label, sets in (
            ("per solve (step), partner tangent", ["contact.update=step"]),
            ("per Newton iteration, partner tangent", ["contact.update=newton"]),
            ("per solve (step), no partner tangent", ["contact.update=step",
                                                      "contact.partner_tangent=false",
                                                      "contact.max_pairing_iterations=40"]),
            ("per Newton iteration, no partner tangent", ["contact.update=newton",
                                                          "contact.partner_tangent=false",
                                                          "contact.max_pairing_iterations=2"]),
            ("traction per reference area (paper's P_N)", ["contact.traction_area=reference"])):
        cfg = config.load("hertz", [f"hertz.mesh_size_contact_cm={h_study}",
                                    "contact.augmented_lagrangian=true", *sets])
        r = hertz.simulate(cfg, comm)
        entry = {"variant": label, **_summary("augmented_lagrangian", h_study, r)}
        study.append(entry)
        if comm.rank == 0:
            print(f"bench hertz: {label:45s} Newton {entry['newton_its']:4d} converged "
                  f"{entry['converged']}  p0 error {100 * entry['p0_rel_error']:.2f} %  "
                  f"{entry['wall_s']:.1f} s", flush=True)

    best = [e for e in runs if e["h"] == sizes[-1] and e["method"] == "augmented_lagrangian"][0]
    result = {"runs": runs, "update_study": study, "finest_augmented_lagrangian": best,
              "targets": {"p0_rel_error": 0.05, "a_error_over_h": 1.0,
                          "max_penetration_over_h_augmented_lagrangian": 0.01}}
    figure = _figure(runs, finest) if comm.rank == 0 else None  # profiles: rank 0 only
    result = save(out, "hertz", result, comm, figure)
    if comm.rank == 0:
        print(f"bench hertz: finest mesh (h = {best['h']}) with the augmented Lagrangian: "
              f"p0 error {100 * best['p0_rel_error']:.2f} % (target 5 %), a error "
              f"{best['a_error_over_h']:.2f} h (target 1), penetration "
              f"{100 * best['max_penetration_over_h']:.2f} % of h (target 1 %)", flush=True)
    return result


def _figure(runs, finest):
    """p(x) at the finest mesh, errors against h, the foundation displacement curve."""
    fig, axes = pyplot().subplots(1, 3, figsize=(15, 4.2))
    r = finest["augmented_lagrangian"]
    a, p0 = r["hertz"]["a_cm"], r["hertz"]["p0_MPa"]
    xs = np.linspace(-1.3 * a, 1.3 * a, 400)
    ax = axes[0]
    ax.plot(xs, hertz.hertz_pressure(xs, a, p0), "k-", label="Hertz at the measured load")
    for method, style in (("augmented_lagrangian", "o"), ("penalty", "x")):
        t = finest[method]["profile_foundation"]
        near = np.abs(t[:, 0]) < 1.3 * a
        ax.plot(t[near, 0], t[near, 4], style, ms=3, label=f"{method} (foundation nodes)")
    ax.set_xlabel("x [cm]")
    ax.set_ylabel("contact pressure [MPa]")
    ax.set_title(f"h = {r['h_cm']:g} cm")
    ax.legend(fontsize=7)
    ax = axes[1]
    for method, colour in (("augmented_lagrangian", "C0"), ("penalty", "C1")):
        sel = [e for e in runs if e["method"] == method]
        h = [e["h"] for e in sel]
        ax.loglog(h, [e["p0_rel_error"] for e in sel], "o-", color=colour,
                  label=f"p0 error, {method}")
        ax.loglog(h, [max(e["max_penetration_over_h"], 1e-6) for e in sel], "s--",
                  color=colour, label=f"penetration / h, {method}")
    ax.axhline(0.05, color="grey", lw=0.8, ls=":")
    ax.axhline(0.01, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("h [cm]")
    ax.legend(fontsize=7)
    ax = axes[2]
    for method, style in (("augmented_lagrangian", "o-"), ("penalty", "x--")):
        steps = finest[method]["steps"]
        ax.plot([s["top_displacement_cm"] for s in steps],
                [-s["foundation_uy_cm"] for s in steps], style, label=method)
    ax.set_xlabel("top displacement of the upper body [cm]")
    ax.set_ylabel("foundation top displacement [cm]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
