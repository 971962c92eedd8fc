"""``bench inflation``: the element ladder of the wall's mechanics against Rivlin's closed form
(:mod:`parallel_gut.verification.inflation`), so that the element is chosen by cost at equal
error.

A 1 cm straight tube of the U-tube's cross-section (R_o = 1, wall 0.3 cm) in plane strain,
lumen pressure 0.5 kPa (the issue's U-tube measurement), fibres, springs and activation off.
Series, all run side by side in one process:

* ``P1-P1`` and ``P2-P1`` on gmsh meshes meshed like the U-tube, h = 0.35 (the default) down
  to 0.0875 (P1-P1) / 0.125 cm (P2-P1);
* ``P1-P1 zeta=...``: the Brezzi-Pitkaranta constant (default 0.1) at 0.01, 1 and 1000 (near
  the limit of a uniform pressure, where J = 1 holds only on average);
* ``P2-P1 direct``: P2-P1 with the direct solver instead of the default fieldsplit;
* ``... layers=n``: structured meshes with n elements through the wall and the along-wall
  spacing h (what the layers buy independently of h).

inflation.json holds ``runs`` (series, element, mesh_size_cm, wall_layers, zeta_factor,
elements_through_wall, dofs, cells, solve_wall_s, newton_its, krylov_its, the signed
relative errors of u_r at the lumen and at mid-wall (< 0: too stiff), the relative L2 error,
the volume defect ||J - 1||_L2/|Omega|^(1/2)), the observed rates per series, and ``cheapest``:
per series the cheapest run with volume defect <= 1 % and the cheapest with |u_r error| <=
2 % at the lumen. inflation.png: |u_r error| and volume defect against the solve's wall time,
and the L2 error against h.
"""
from __future__ import annotations

import numpy as np

from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.verification.inflation import InflationCase, observed_rates, simulate

PRESSURE_KPA = 0.5
GMSH_SIZES = {"P1-P1": (0.35, 0.25, 0.175, 0.125, 0.0875), "P2-P1": (0.35, 0.25, 0.175, 0.125)}
ZETA_SIZES, ZETAS = (0.35, 0.175), (0.01, 1.0, 1000.0)
DIRECT_SIZES = (0.35, 0.25, 0.175)     # P2-P1 with the direct solver (MUMPS)
LAYERED = {("P1-P1", 1): (0.35, 0.25, 0.175, 0.125, 0.0875),
           ("P1-P1", 2): (0.35, 0.25, 0.175, 0.125), ("P1-P1", 4): (0.35, 0.25, 0.175, 0.125),
           ("P2-P1", 1): (0.35, 0.25), ("P2-P1", 2): (0.35, 0.25)}
QUICK_GMSH = {"P1-P1": (0.35, 0.25), "P2-P1": (0.35,)}
TARGET_VOLUME_DEFECT, TARGET_UR_ERROR = 0.01, 0.02


def _cases(quick: bool):
    """(series, InflationCase) in the order they run."""
    for element, sizes in (QUICK_GMSH if quick else GMSH_SIZES).items():
        for h in sizes:
            yield element, InflationCase(mesh_size_cm=h, element=element,
                                         pressure_kPa=PRESSURE_KPA)
    if quick:
        return
    for zeta in ZETAS:
        for h in ZETA_SIZES:
            yield f"P1-P1 zeta={zeta:g}", InflationCase(mesh_size_cm=h, zeta_factor=zeta,
                                                        pressure_kPa=PRESSURE_KPA)
    for h in DIRECT_SIZES:
        yield "P2-P1 direct", InflationCase(mesh_size_cm=h, element="P2-P1",
                                            linear_solver="direct", pressure_kPa=PRESSURE_KPA)
    for (element, layers), sizes in LAYERED.items():
        for h in sizes:
            yield f"{element} layers={layers}", InflationCase(
                mesh_size_cm=h, element=element, wall_layers=layers, pressure_kPa=PRESSURE_KPA)


def _summary(series: str, r: dict) -> dict:
    c = r["case"]
    return {"series": series, "element": c["element"], "mesh_size_cm": c["mesh_size_cm"],
            "wall_layers": c["wall_layers"], "zeta_factor": c["zeta_factor"],
            "elements_through_wall": r["elements_through_wall"], "dofs": r["dofs"],
            "cells": r["cells"], "solve_wall_s": r["solve_wall_s"],
            "newton_its": r["newton_its"], "krylov_its": r["krylov_its"],
            "inner_ur_rel_error": r["inner_ur_rel_error"],
            "mid_wall_ur_rel_error": r["mid_wall_ur_rel_error"],
            "l2_rel_error": r["l2_rel_error"], "volume_defect": r["volume_defect"]}


def _cheapest(runs, key, target) -> dict:
    out = {}
    for series in dict.fromkeys(e["series"] for e in runs):
        ok = [e for e in runs if e["series"] == series and abs(e[key]) <= target]
        out[series] = min(ok, key=lambda e: e["solve_wall_s"]) if ok else None
    return out


def run(out_dir, comm, quick: bool = False) -> dict:
    out = prepare(out_dir, comm)
    runs = []
    for series, case in _cases(quick):
        e = _summary(series, simulate(case, comm))
        runs.append(e)
        if comm.rank == 0:
            print(f"bench inflation: {series:18s} h = {e['mesh_size_cm']:<6g} through wall "
                  f"{e['elements_through_wall']:4.2f}  dofs {e['dofs']:6d}  u_r error lumen "
                  f"{100 * e['inner_ur_rel_error']:+6.2f} %  mid-wall "
                  f"{100 * e['mid_wall_ur_rel_error']:+6.2f} %  L2 {100 * e['l2_rel_error']:5.2f} %"
                  f"  volume defect {100 * e['volume_defect']:5.2f} %  solve "
                  f"{e['solve_wall_s']:6.2f} s", flush=True)
    rates = {}
    for series in dict.fromkeys(e["series"] for e in runs):
        sel = [e for e in runs if e["series"] == series]
        if len(sel) > 1:
            h = [e["mesh_size_cm"] for e in sel]
            rates[series] = {q: observed_rates(h, [e[q] for e in sel])
                             for q in ("inner_ur_rel_error", "l2_rel_error", "volume_defect")}
    result = {"pressure_kPa": PRESSURE_KPA, "runs": runs, "rates": rates,
              "targets": {"volume_defect": TARGET_VOLUME_DEFECT,
                          "inner_ur_rel_error": TARGET_UR_ERROR},
              "cheapest": {"volume_defect": _cheapest(runs, "volume_defect",
                                                      TARGET_VOLUME_DEFECT),
                           "inner_ur_rel_error": _cheapest(runs, "inner_ur_rel_error",
                                                           TARGET_UR_ERROR)}}
    figure = _figure(runs) if comm.rank == 0 else None
    result = save(out, "inflation", result, comm, figure)
    if comm.rank == 0:
        for key, target in (("volume_defect", TARGET_VOLUME_DEFECT),
                            ("inner_ur_rel_error", TARGET_UR_ERROR)):
            for series, e in result["cheapest"][key].items():
                text = ("none in the ladder" if e is None else
                        f"h = {e['mesh_size_cm']:g} ({e['elements_through_wall']:.2f} through the "
                        f"wall), {e['dofs']} dofs, {e['solve_wall_s']:.2f} s, u_r error "
                        f"{100 * e['inner_ur_rel_error']:+.2f} %, volume defect "
                        f"{100 * e['volume_defect']:.2f} %")
                print(f"bench inflation: cheapest {series} with |{key}| <= {100 * target:g} %: "
                      f"{text}", flush=True)
    return result


def _figure(runs):
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    colours = plt.get_cmap("tab20").colors[::2] + plt.get_cmap("tab20").colors[1::2]
    for i, series in enumerate(dict.fromkeys(e["series"] for e in runs)):
        sel = [e for e in runs if e["series"] == series]
        style = dict(marker="o" if sel[0]["element"] == "P1-P1" else "s",
                     ls="-" if sel[0]["wall_layers"] == 0 else "--",
                     color=colours[i % len(colours)], label=series)
        t = [e["solve_wall_s"] for e in sel]
        axes[0].loglog(t, [abs(e["inner_ur_rel_error"]) for e in sel], **style)
        axes[1].loglog(t, [e["volume_defect"] for e in sel], **style)
        axes[2].loglog([e["mesh_size_cm"] for e in sel], [e["l2_rel_error"] for e in sel],
                       **style)
        if series in ("P1-P1", "P2-P1"):
            for e in sel:
                axes[0].annotate(f"{e['mesh_size_cm']:g}", (e["solve_wall_s"],
                                                            abs(e["inner_ur_rel_error"])),
                                 fontsize=6, xytext=(3, 3), textcoords="offset points")
    h = np.array([0.0875, 0.35])
    axes[2].loglog(h, 0.01 * (h / h[0]) ** 2, "k:", label="h^2")
    axes[0].axhline(TARGET_UR_ERROR, color="grey", lw=0.8, ls=":")
    axes[1].axhline(TARGET_VOLUME_DEFECT, color="grey", lw=0.8, ls=":")
    axes[0].set(xlabel="solve wall time [s]", ylabel="|relative error of u_r at the lumen|",
                title="u_r at the lumen vs Rivlin (labels: h [cm])")
    axes[1].set(xlabel="solve wall time [s]", ylabel="||J - 1||_L2 / |Omega|^(1/2)",
                title="volume defect")
    axes[2].set(xlabel="h (along the wall) [cm]", ylabel="relative L2 error of u",
                title="convergence")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    return fig
