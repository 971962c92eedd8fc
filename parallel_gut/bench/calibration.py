"""``bench calibration``: can one activation law give both of the paper's peak displacements?

The paper reports a peak |u| of 1.517 cm for the unconfined tube (Appendix C) and about
0.85 cm with the mesentery (Sec. 4.3): a ratio of 0.56. The activation law of this model
(beta_l, beta_c, threshold u_th) and the mesentery's radius of influence R are free choices
(the paper gives no values: docs/model.md). This sweep runs both scenes (coarse default, the
first proximal slow wave of the window) over those free parameters and reports each point's
pair (unconfined, mesentery) of peak |u| against the paper's pair, and their ratio: beta and
u_th scale both peaks together, R moves the springs' stiffness only within the factor
exp(+-gamma) that the paper's eta(r, s) allows, so the ratio tells which modelling
difference is responsible if no point meets both numbers. Issue 24's candidate causes
follow, one at a time over the default law: the fibre-wise active strain
(``mechanics.activation.active_strain``), the mesentery's angle from +x
(``mechanics.robin.theta_from``), a larger tube, and the Taylor-Hood element.

Each case is run in-process on the bench's communicator into ``results/calibration-runs/``
(a case with a complete summary.json there is reused, so an interrupted sweep resumes).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from parallel_gut import config, simulation
from parallel_gut.bench.common import ISOCHORIC_LAW_03, prepare, pyplot, save

PAPER = {"unconfined": 1.517, "mesentery": 0.85}   # peak |u| [cm], paper Appendix C, Sec. 4.3
WORK = Path("results") / "calibration-runs"
#: the window: the first proximal slow wave (and contraction) after a 100 s EP warm-up, the
#: window the activation law was first calibrated on (docs/model.md)
WARMUP_S = 100.0
WINDOW_S = 11.0

#: the law before issue 10's recalibration: isochoric active strain, beta_l = beta_c = 0.3
ISOCHORIC_03 = dict(s.split("=") for s in ISOCHORIC_LAW_03)


def _beta(value: float) -> dict:
    return {"mechanics.activation.beta_l": value, "mechanics.activation.beta_c": value}


def _isochoric(changes: dict | None = None) -> dict:
    """The isochoric law at beta 0.3 with ``changes`` (--set keys) over it."""
    return {**ISOCHORIC_03, **(changes or {})}


def _scaled_tube(scale: float) -> dict:
    """The mesentery scene's tube with every length times ``scale`` but the facing walls'
    rest gap (limb spacing - 2 outer radii, which the contact's absolute d_tol is set
    against) and the element sizes (the EP's front needs them): a larger tube, as the
    paper's probe coordinates suggest (docs/model.md)."""
    tube = config.load("mesentery", []).geometry.tube
    r = tube.outer_radius_cm * scale
    gap = tube.limb_spacing_cm - 2.0 * tube.outer_radius_cm
    return {"geometry.tube.outer_radius_cm": round(r, 6),
            "geometry.tube.wall_thickness_cm": round(tube.wall_thickness_cm * scale, 6),
            "geometry.tube.limb_length_cm": round(tube.limb_length_cm * scale, 6),
            "geometry.tube.limb_spacing_cm": round(2.0 * r + gap, 6),
            "geometry.tube.bend_radius_cm": round(tube.bend_radius_cm * scale, 6)}


_NON = {"mechanics.activation.isochoric": "false"}
_FIBRES = {"mechanics.activation.active_strain": "fibres"}
# not free (Table 2 gives eta_max, eta_min): what the springs would have to be instead
_ETA_HALF = {"mechanics.robin.eta_max_kPa_cm": 0.15, "mechanics.robin.eta_min_kPa_cm": 0.05}
_ETA_QUARTER = {"mechanics.robin.eta_max_kPa_cm": 0.075, "mechanics.robin.eta_min_kPa_cm": 0.025}
#: (label, --set dict); the unconfined scene ignores the mesentery keys (no springs)
CASES = [
    ("non-isochoric, beta 0.48 (default)", {}),
    ("isochoric, beta 0.3", _isochoric()),
    ("isochoric, beta 0.1", _isochoric(_beta(0.1))),
    ("isochoric, beta 0.15", _isochoric(_beta(0.15))),
    ("isochoric, beta 0.2", _isochoric(_beta(0.2))),
    ("isochoric, beta_l 0.3, beta_c 0.1", _isochoric({"mechanics.activation.beta_c": 0.1})),
    ("isochoric, beta_l 0.1, beta_c 0.3", _isochoric({"mechanics.activation.beta_l": 0.1})),
    ("isochoric, u_th 0.2", _isochoric({"mechanics.activation.threshold": 0.2})),
    ("isochoric, u_th 0.25", _isochoric({"mechanics.activation.threshold": 0.25})),
    ("isochoric, u_th 0.3", _isochoric({"mechanics.activation.threshold": 0.3})),
    ("isochoric, R = 0.5 r_outer", _isochoric({"mechanics.robin.R_cm": "half"})),
    ("isochoric, R = 4 r_outer", _isochoric({"mechanics.robin.R_cm": "four"})),
    ("isochoric, eta x 0.5 (not free)", _isochoric(_ETA_HALF)),
    ("isochoric, eta x 0.25 (not free)", _isochoric(_ETA_QUARTER)),
    ("isochoric, beta 0.2, eta x 0.25", _isochoric({**_beta(0.2), **_ETA_QUARTER})),
    # the active strain without the radial term (gamma_n = 0, det F_a < 1; the default since
    # issue 10): the incompressible wall resists the contraction's volume change
    ("non-isochoric, beta 0.3", {**_NON, **_beta(0.3)}),
    ("non-isochoric, beta 0.45", {**_NON, **_beta(0.45)}),
    ("non-isochoric, beta 0.5", {**_NON, **_beta(0.5)}),
    ("non-isochoric, beta 0.6", {**_NON, **_beta(0.6)}),
    # issue 24: candidate readings of the paper, one at a time over the default law
    # (non-isochoric, beta 0.48). The fibre-wise active strain (Psi on the total C, only
    # the l and c fibres on their elastic stretch): its wall contracts less for one gamma
    # (tests/test_readings.py's free cube), hence beta above the default too
    ("fibre-wise active strain, beta 0.48", _FIBRES),
    ("fibre-wise active strain, beta 0.3", {**_FIBRES, **_beta(0.3)}),
    ("fibre-wise active strain, beta 0.7", {**_FIBRES, **_beta(0.7)}),
    # the mesentery's theta from +x (the paper's arctan2(y - y_c, x - x_c)); the
    # unconfined scene has no springs, so its run is the default's
    ("mesentery theta from +x", {"mechanics.robin.theta_from": "x"}),
    # a larger tube: x1.5, and x2 (outer radius 2 cm, the colon-sized tube the probes fit,
    # a U about 21 cm tall against the probes' 14-19 cm coordinates); cells ~ scale^3
    ("tube x1.5 (R 1.5, wall 0.45, limbs 12 cm)", _scaled_tube(1.5)),
    ("tube x2 (R 2, wall 0.6, limbs 16 cm)", _scaled_tube(2.0)),
    # Taylor-Hood instead of the stabilised P1-P1 (no h^2 pressure stabilisation)
    ("element P2-P1", {"mechanics.element": "P2-P1"}),
]
QUICK = CASES[:2]
#: the default law's beta and its neighbours: ``bench calibration-beta`` runs them anew (the
#: rest kept) and interpolates the beta that gives the paper's mesentery peak
BETA_CASES = {"non-isochoric, beta 0.45": 0.45, "non-isochoric, beta 0.48 (default)": None,
              "non-isochoric, beta 0.5": 0.5}


def beta_for_paper(points: list[dict]) -> dict | None:
    """The beta (beta_l = beta_c) of the default law whose mesentery peak |u| is the paper's,
    interpolated linearly between the two BETA_CASES points that bracket it, from the points
    run in this sweep (not kept from an earlier one); None where none bracket it."""
    default = config.load("mesentery", []).mechanics.activation.beta_l
    run = sorted((BETA_CASES[p["case"]] or default, p["mesentery"]["peak_displacement_cm"])
                 for p in points if p["case"] in BETA_CASES and "kept_from" not in p)
    for (b0, u0), (b1, u1) in zip(run, run[1:]):
        if (u0 - PAPER["mesentery"]) * (u1 - PAPER["mesentery"]) <= 0 and u1 != u0:
            beta = b0 + (PAPER["mesentery"] - u0) * (b1 - b0) / (u1 - u0)
            return {"beta": float(beta), "default_beta": default, "bracket": [b0, b1],
                    "peaks_cm": [u0, u1], "change_from_default": float(beta / default - 1)}
    return None


def _sets(cfg_base, changes: dict, scene: str) -> list[str]:
    out = []
    r_outer = cfg_base.geometry.tube.outer_radius_cm
    for key, value in changes.items():
        if key.startswith("mechanics.robin") and scene == "unconfined":
            continue
        if value == "half":
            value = 0.5 * r_outer
        elif value == "four":
            value = 4.0 * r_outer
        out.append(f"{key}={value}")
    return out


def _one(scene: str, label: str, changes: dict, comm) -> dict:
    base = config.load(scene, [])
    sets = _sets(base, changes, scene)
    sets += [f"warmup.duration_s={WARMUP_S:g}", f"time.end_time_s={WARMUP_S + WINDOW_S:g}",
             "output.fields=false"]
    slug = "-".join(s.replace("mechanics.", "").replace("=", "_") for s in sets[:-3]) or "default"
    folder = WORK / scene / slug
    summary_file = folder / "summary.json"
    if summary_file.exists():
        summary = json.loads(summary_file.read_text())
    else:
        summary = simulation.run_scene(config.load(scene, sets), folder, comm)
    res = summary["results"]
    entry = {"scene": scene, "case": label, "set": sets[:-3],
             "peak_displacement_cm": res["peak_displacement_cm"],
             "peak_volume_defect": res.get("peak_volume_defect"),
             "violations": [v["kind"] for v in res.get("violations", [])],
             "wall_s": summary["phases"]["total"]["wall_s"]}
    if comm.rank == 0:
        print(f"bench calibration: {scene:10s} {label:28s} peak |u| "
              f"{entry['peak_displacement_cm']:.3f} cm", flush=True)
    return entry


def _kept(keep) -> dict:
    """{case label: its point} of an earlier calibration.json (``keep``; None: none)."""
    if keep is None:
        return {}
    return {p["case"]: p for p in json.loads(Path(keep).read_text())["points"]}


#: the committed sweep, which ``recalibrate`` keeps all but BETA_CASES of
COMMITTED = Path(__file__).resolve().parents[2] / "docs" / "bench" / "calibration.json"


def run(out_dir, comm, quick: bool = False, keep=None, recalibrate: bool = False) -> dict:
    """The sweep; with ``keep`` (an earlier calibration.json) a case whose label and --set
    lists are the same there is taken from it instead of run again (its points say so:
    ``kept_from``). ``recalibrate``: keep the committed sweep but BETA_CASES, which run
    anew."""
    rerun = tuple(BETA_CASES) if recalibrate else ()
    keep = COMMITTED if recalibrate else keep
    out = prepare(out_dir, comm)
    cases = QUICK if quick else CASES
    earlier = _kept(keep)
    points = []
    for label, changes in cases:
        old = None if label in rerun else earlier.get(label)
        if old is not None and all(
                old[scene]["set"] == _sets(config.load(scene, []), changes, scene)
                for scene in PAPER):
            points.append({**old, "kept_from": str(keep)})
            continue
        pair = {scene: _one(scene, label, changes, comm) for scene in PAPER}
        u, m = pair["unconfined"]["peak_displacement_cm"], pair["mesentery"]["peak_displacement_cm"]
        points.append({"case": label, "unconfined": pair["unconfined"],
                       "mesentery": pair["mesentery"], "ratio": m / u,
                       "error_unconfined": u / PAPER["unconfined"] - 1.0,
                       "error_mesentery": m / PAPER["mesentery"] - 1.0})
    ratios = np.array([p["ratio"] for p in points])
    best = min(points, key=lambda p: abs(p["error_unconfined"]) + abs(p["error_mesentery"]))
    data = {"paper_cm": PAPER, "paper_ratio": PAPER["mesentery"] / PAPER["unconfined"],
            "window_s": WINDOW_S, "points": points,
            "ratio_range": [float(ratios.min()), float(ratios.max())],
            "best": best["case"], "beta_for_paper_mesentery": beta_for_paper(points)}
    if comm.rank == 0:
        print(f"bench calibration: mesentery / unconfined ratio {ratios.min():.2f}-"
              f"{ratios.max():.2f} over the sweep (paper {data['paper_ratio']:.2f}); closest to "
              f"both numbers: {best['case']} ({100 * best['error_unconfined']:+.0f} %, "
              f"{100 * best['error_mesentery']:+.0f} %)", flush=True)
    return save(out, "calibration", data, comm, _figure(points) if comm.rank == 0 else None)


def _figure(points):
    plt = pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(16, 6.5), layout="constrained",
                                 gridspec_kw={"width_ratios": [1.0, 1.0]})
    for p in points:
        ax.plot(p["unconfined"]["peak_displacement_cm"], p["mesentery"]["peak_displacement_cm"],
                "o", label=p["case"])
    ax.plot(PAPER["unconfined"], PAPER["mesentery"], "k*", ms=14, label="paper")
    lim = max(max(p["unconfined"]["peak_displacement_cm"] for p in points), 1.6) * 1.1
    xs = np.linspace(0, lim, 10)
    ax.plot(xs, PAPER["mesentery"] / PAPER["unconfined"] * xs, "k:", lw=0.8,
            label="paper's ratio 0.56")
    ax.set(xlabel="peak |u| unconfined [cm]", ylabel="peak |u| with mesentery [cm]",
           xlim=(0, lim), ylim=(0, lim * 0.7), title="each point: one parameter set")
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    labels = [p["case"] for p in points]
    bx.barh(range(len(points)), [p["ratio"] for p in points], color="C0")
    bx.axvline(PAPER["mesentery"] / PAPER["unconfined"], color="k", ls=":", label="paper")
    bx.set_yticks(range(len(points)))
    bx.set_yticklabels(labels, fontsize=8)
    bx.set(xlabel="peak |u| mesentery / unconfined", title="the ratio barely moves")
    bx.legend(fontsize=8)
    return fig


def main(argv=None) -> int:
    import argparse

    from mpi4py import MPI
    parser = argparse.ArgumentParser(prog="python -m parallel_gut.bench.calibration",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="results/bench", help="output folder")
    parser.add_argument("--keep", default=None, help="an earlier calibration.json: its cases "
                        "with the same label and --set lists are taken from it, not rerun")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    run(args.out, MPI.COMM_WORLD, quick=args.quick, keep=args.keep)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
