"""``bench ablation``: what each mechanism this model adds to the paper's pathologies does to
the paper's findings (issue 24, item 3).

The paper specifies the hernia by its zones' stiffness and diffusivity and the adhesion by
its material and springs; to reproduce its findings this model adds mechanisms the paper
does not specify (docs/model.md): the hernia ring that closes the strangulated lumen, the
abdomen's springs on the herniated loop (severe), zero contractility in the strangulated
zone and in the adhesion band, and the tie that holds the band's facing walls together.
Each is switched off, one at a time, in the scene that has it, over the same window and
warm-up; every run is measured as the findings page measures it (:mod:`parallel_gut.post.
findings`): peak |u| and at the paper's probes, per zone the manometry against rest, its
swing and the contact pressure's steadiness, where the wave stops arriving, the band's
facing-wall motion and the contact's largest penetration. A variant whose mechanics fails
is kept as it ended (``failed``, ``time_reached_s``; its figures up to there).

Default: the paper's window (``scene.preset=paper``: 640-680 s after a 640 s warm-up, made
by a scene's first variant and reused by the others), fields off.
``--quick``: the coarse default window cut to 4 s after a 20 s warm-up. The runs are kept in
``OUT/ablation-runs`` (a complete run there is reused: the bench resumes).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from parallel_gut import config, simulation
from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.failures import NumericalFailure
from parallel_gut.post import findings, report

_RING_OFF = ["mechanics.constriction.enabled=false"]
#: scene -> (label, --set) of each run: the scene as it is first, then one mechanism off
VARIANTS = {
    "hernia-moderate": [("as the scene", []), ("ring off", _RING_OFF),
                        ("strangulation contracts",
                         ["mechanics.material.strangulation.contractility=1.0"])],
    "hernia-severe": [("as the scene", []),
                      # the abdomen's springs belong to the ring: both go
                      ("ring and abdominal springs off", _RING_OFF),
                      ("abdominal springs off", ["mechanics.constriction.abdomen_eta_kPa_cm=0"])],
    # (the severe case's contracting strangulation is not run: the moderate one answers the
    # paper's text, and under the tighter ring its first 2 s took 76 s: an ETA of 24 min)
    "adhesion": [("as the scene", []), ("tie off", ["contact.tie_zone="]),
                 ("band contracts", ["mechanics.material.adhesion.contractility=1.0"])],
}
SETTINGS = ["scene.preset=paper", "output.fields=false"]
QUICK = ["warmup.duration_s=20", "time.end_time_s=24", "output.fields=false"]


def run(out_dir, comm, quick: bool = False, scenes=tuple(VARIANTS)) -> dict:
    """Run every variant of ``scenes`` and write ``ablation.json`` and ``ablation.png``."""
    settings = QUICK if quick else SETTINGS
    out = prepare(out_dir, comm)
    rows = []
    for scene in scenes:
        for label, sets in VARIANTS[scene]:
            name = f"{scene}-{label.replace(' ', '-')}"
            folder = out / "ablation-runs" / name
            if not (folder / "summary.json").exists():
                try:
                    simulation.run_scene(config.load(scene, [*settings, *sets]), folder, comm)
                except NumericalFailure:  # its summary says so ("failed"): that is its answer
                    pass
            row = comm.bcast(measure(folder) if comm.rank == 0 else None)
            rows.append({"scene": scene, "variant": label, "set": sets, **row})
            if comm.rank == 0:
                print(f"{name}: peak |u| {row['peak_displacement_cm']:.3f} cm, silent from "
                      f"{row['silent_from_cm']}, zones {row['zones']}", flush=True)
    data = {"settings": settings, "quick": quick, "rows": rows}
    return save(out, "ablation", data, comm, _figure(rows))


def measure(folder: Path) -> dict:
    """The findings of one stored run (rank 0: reads its files)."""
    run = report.read_run(folder)
    summary = run["summary"]
    res = summary["results"]
    zones = {}
    for zone, m in findings.manometry_by_zone(summary).items():
        z = res.get("zones", {}).get(zone, {})
        zones[zone] = {"pressure_change_from_rest_kPa": m["change_from_rest_kPa"],
                       "pressure_swing_kPa": m["swing_kPa"],
                       "contact_fraction": z.get("contact_fraction"),
                       "contact_pressure_variation": z.get("contact_pressure_variation"),
                       "max_contact_pressure_kPa": z.get("max_contact_pressure_kPa"),
                       "peak_displacement_cm": z.get("peak_displacement_cm"),
                       "first_activation_s": z.get("first_activation_s")}
    facing = findings.facing_motion(run)
    return {"peak_displacement_cm": res.get("peak_displacement_cm"),
            "paper_1_cm": findings.probe_amplitude(run, "paper_1"),
            "paper_2_cm": findings.probe_amplitude(run, "paper_2"),
            "silent_from_cm": findings.wave_arrival(summary)["silent_from_cm"],
            "activation_delay_s": res.get("activation_delay_s"),
            "facing_distance_range_cm": facing["distance"],
            "max_penetration_over_h": res.get("max_penetration_over_h"),
            "violations": [v.get("kind") for v in res.get("violations", [])],
            "newton_its": res.get("mechanics", {}).get("newton_its"),
            "wall_s": summary.get("phases", {}).get("total", {}).get("wall_s"),
            # a numerical failure ends the run at its last good state: its figures so far
            "failed": summary.get("failed"), "time_reached_s": summary.get("time_reached_s"),
            "zones": zones}


def _figure(rows: list[dict]):
    """Per scene: the manometry's change from rest and its swing in the scene's own zone
    (strangulation, band), and peak |u|, for each variant."""
    plt = pyplot()
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(3, len(scenes), figsize=(5.2 * len(scenes), 9.5), squeeze=False,
                             layout="constrained")
    for col, scene in enumerate(scenes):
        mine = [r for r in rows if r["scene"] == scene]
        zone = "adhesion" if scene == "adhesion" else "strangulation"
        labels = [r["variant"] for r in mine]
        y = range(len(mine))
        z = [r["zones"].get(zone, {}) for r in mine]
        panels = [([v.get("pressure_change_from_rest_kPa") for v in z],
                   f"{zone}: manometry - rest 2 mu [kPa]"),
                  ([v.get("pressure_swing_kPa") for v in z], f"{zone}: manometry swing [kPa]"),
                  ([r["peak_displacement_cm"] for r in mine], "peak |u| [cm]")]
        for row, (values, label) in enumerate(panels):
            ax = axes[row][col]
            ax.barh(list(y), [float("nan") if v is None else v for v in values])
            ax.set_yticks(list(y), labels)
            ax.invert_yaxis()
            ax.set_xlabel(label)
        axes[0][col].set_title(scene)
    fig.suptitle("each added mechanism off, one at a time (bench ablation)")
    return fig


def main(argv=None) -> int:
    from mpi4py import MPI
    parser = argparse.ArgumentParser(prog="bench ablation", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="results/bench", help="output folder")
    parser.add_argument("--quick", action="store_true", help="4 s windows after 20 s")
    parser.add_argument("--scenes", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    args = parser.parse_args(argv)
    run(args.out, MPI.COMM_WORLD, quick=args.quick, scenes=tuple(args.scenes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
