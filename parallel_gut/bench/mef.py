"""``bench mef``: what mechano-electric feedback changes in the paper's findings, and what it
costs (issue 28, item 5).

The healthy tube (``mesentery``) and the severe hernia (``hernia-severe``), each with the
feedback off and on over a few conductances g_sac (``ep.mef``: the stretch-activated current
I_sac = g_sac <lambda_l - 1>_+ (u_s - E_sac), parallel_gut/ep/stretch_activated.py), same
mesh, warm-up (shared: the feedback is inert in the EP-alone warm-up) and window. Per run:

* the slow waves' period: the mean over the probes whose period both the run and the
  scene's run without feedback measure (``results.probes[].period_s``);
* the wave delay between the delay points (``results.activation_delay_s``, across the
  zones in the hernia);
* the first activation past the strangulation: at the first lumen probe beyond the
  strangulation zone's end (the same probe in the healthy tube);
* the largest change of the SMC potential at the probes over the window's outputs
  (probes.csv; visible in a window too short for a period or a delay);
* the cost: wall time of the run, of the EP, of the mechanics and of the transfer itself
  (``phases["coupling.mef"]``), and the mechanics' Newton iterations.

Each number is also given as the change against the scene's run without feedback.
Default: the coarse default window (170-205 s after the 170 s warm-up), g_sac = 1, 3, 10
1/s. ``--quick`` (``bench mef --quick``): a smoke run, 2 s of window after a 20 s warm-up,
one g_sac. Any window: ``python -m parallel_gut.bench.mef --window-s
10 --g-sac 1 3 --out DIR`` (and ``--warmup-s``, ``--deformed-conduction``).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from parallel_gut import config, simulation
from parallel_gut.bench.common import prepare, pyplot, save
from parallel_gut.post import analysis

SCENES = ("mesentery", "hernia-severe")
G_SAC_1_S = (1.0, 3.0, 10.0)
#: the study's fixed settings (the scenes' coarse default otherwise)
SETTINGS = ["output.fields=false", "output.traces=false"]
#: ``--quick``: a smoke run that finishes in minutes
#: (the coarse default mesh: the hernia ring does not close on the 0.5 cm one)
QUICK = {"window_s": 2.0, "warmup_s": 20.0, "g_sac": (3.0,),
         "settings": ["time.output_interval_s=0.5"]}


def run(out_dir, comm, quick: bool = False, window_s: float | None = None,
        warmup_s: float | None = None, g_sac=None, deformed_conduction: bool = False,
        scenes=SCENES) -> dict:
    """Run the study (``window_s``/``warmup_s``: None = the scenes' default, 35 s after 170 s)
    and write ``mef.json`` and ``mef.png`` into ``out_dir``."""
    extra = list(SETTINGS)
    if quick:
        window_s = QUICK["window_s"] if window_s is None else window_s
        warmup_s = QUICK["warmup_s"] if warmup_s is None else warmup_s
        g_sac = QUICK["g_sac"] if g_sac is None else g_sac
        extra += QUICK["settings"]
    g_sac = tuple(G_SAC_1_S if g_sac is None else g_sac)
    if warmup_s is not None:
        extra.append(f"warmup.duration_s={warmup_s}")
    out = prepare(out_dir, comm)
    work = out / "mef-runs"          # a complete run there is reused: a bench resumes
    rows = []
    for scene in scenes:
        base = config.load(scene, extra)
        start = base.warmup.duration_s
        end = start + window_s if window_s is not None else base.time.end_time_s
        sets = extra + [f"time.end_time_s={end}"]
        rows += _scene_rows(scene, sets, g_sac, deformed_conduction, work, comm)
    data = {"settings": extra, "window_s": window_s, "g_sac_1_s": list(g_sac),
            "deformed_conduction": deformed_conduction, "quick": quick, "rows": rows}
    return save(out, "mef", data, comm, _figure(rows))


def _mef_sets(g: float | None, deformed: bool) -> list[str]:
    if g is None:
        return ["ep.mef.enabled=false"]
    return ["ep.mef.enabled=true", f"ep.mef.g_sac_1_s={g}",
            f"ep.mef.deformed_conduction={'true' if deformed else 'false'}"]


def _scene_rows(scene: str, sets, g_sac, deformed: bool, work: Path, comm) -> list[dict]:
    """The scene without feedback, then with it at each g_sac: one row each."""
    rows, reference, potential_off = [], None, None
    for g in (None, *g_sac):
        name = f"{scene}-{'off' if g is None else f'g{g:g}'}"
        cfg = config.load(scene, [*sets, *_mef_sets(g, deformed)])
        folder = work / name
        if (folder / "summary.json").exists():
            summary = json.loads((folder / "summary.json").read_text())
        else:
            summary = simulation.run_scene(cfg, folder, comm)
        row = _measures(scene, g, summary)
        row["periods"] = comm.bcast(_periods(folder, cfg.ep.activation_threshold)
                                    if comm.rank == 0 else None)
        if reference is None:
            reference = row
        row["change"] = _changes(row, reference)
        potential = _probe_potentials(folder)[1] if comm.rank == 0 else None
        potential_off = potential if potential_off is None else potential_off
        row["change"]["smc_potential_max"] = comm.bcast(
            float(np.max(np.abs(potential - potential_off))) if comm.rank == 0 else None)
        rows.append(row)
        if comm.rank == 0:
            c = row["change"]
            print(f"{name}: u_s change {c['smc_potential_max']:.3g}, delay "
                  f"{row['activation_delay_s']} ({c['activation_delay_s']}), past the "
                  f"strangulation {row['past_strangulation_s']} ({c['past_strangulation_s']}), "
                  f"wall {row['wall_s']:.1f} s (MEF transfer {row['mef_wall_s']:.2f} s)",
                  flush=True)
    # the period over the probes whose period every run of the scene measures
    common = [n for n in rows[0]["periods"] if all(r["periods"].get(n) is not None
                                                    for r in rows)]
    for row in rows:
        periods = row.pop("periods")
        row["period_probes"] = common
        row["period_s"] = float(np.mean([periods[n] for n in common])) if common else None
        row["change"]["period_s"] = _difference(row["period_s"], rows[0]["period_s"])
    return rows


def _probe_potentials(folder: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(probe names, SMC potential columns, output times [s]) of a run's probes.csv."""
    header = (folder / "probes.csv").open().readline().strip().split(",")
    rows = np.loadtxt(folder / "probes.csv", delimiter=",", skiprows=1, ndmin=2)
    cols = [i for i, h in enumerate(header) if h.endswith(".smc_potential")]
    return [header[i].rsplit(".", 1)[0] for i in cols], rows[:, cols], rows[:, 0]


def _periods(folder: Path, threshold: float) -> dict:
    """Each probe's mean interval between upward crossings of the activation threshold
    over the window [s], None where fewer than two crossings fall in it. Every crossing
    counts (summary.json's ``period_s`` drops the first as a transient; after the EP-alone
    warm-up the window starts on settled waves, and a 35 s window of 10 s waves has too few
    crossings left)."""
    names, potential, t = _probe_potentials(folder)
    out = {}
    for name, u in zip(names, potential.T):
        period = analysis.mean_period(t, u, threshold, skip=0)
        out[name] = period if np.isfinite(period) else None
    return out


def _past_strangulation_s() -> float:
    """Arc length [cm] past which 'past the strangulation' is read: the end of the
    hernia-severe scene's strangulation zone (the same place in the healthy tube)."""
    zones = config.load("hernia-severe", []).geometry.zones
    return max(z.s_end_cm for z in zones if z.kind == "strangulation")


def _measures(scene: str, g, summary: dict) -> dict:
    results, phases = summary["results"], summary["phases"]
    s_past = _past_strangulation_s()
    lumen = [p for p in results["probes"] if p["name"].startswith("s") and p["s_cm"] > s_past]
    past = min(lumen, key=lambda p: p["s_cm"]) if lumen else None
    wall = lambda phase: phases.get(phase, {}).get("wall_s", 0.0)  # noqa: E731
    return {"scene": scene, "g_sac_1_s": 0.0 if g is None else g, "mef": g is not None,
            "activation_delay_s": results.get("activation_delay_s"),
            "past_strangulation_probe": past["name"] if past else None,
            "past_strangulation_s": past["first_activation_s"] if past else None,
            "peak_displacement_cm": results.get("peak_displacement_cm"),
            "newton_its": results.get("mechanics", {}).get("newton_its"),
            "wall_s": wall("total"), "ep_wall_s": wall("ep"),
            "mechanics_wall_s": wall("mechanics"), "mef_wall_s": wall("coupling.mef")}


def _difference(value, reference):
    return None if value is None or reference is None else float(value - reference)


def _changes(row: dict, reference: dict) -> dict:
    keys = ("activation_delay_s", "past_strangulation_s", "peak_displacement_cm", "wall_s")
    return {"period_s": None, **{k: _difference(row[k], reference[k]) for k in keys}}


def _figure(rows: list[dict]):
    plt = pyplot()
    fig, axes = plt.subplots(1, 5, figsize=(19, 3.6))
    keys = ("period_s", "activation_delay_s", "past_strangulation_s", "smc_potential_max")
    for scene in dict.fromkeys(r["scene"] for r in rows):
        mine = [r for r in rows if r["scene"] == scene]
        g = [r["g_sac_1_s"] for r in mine]
        for ax, key in zip(axes, keys):
            ax.plot(g, [np.nan if r["change"][key] is None else r["change"][key] for r in mine],
                    "o-", label=scene)
        axes[4].plot(g, [r["wall_s"] for r in mine], "s-", label=scene)
    axes[0].set(xlabel="g_sac [1/s] (0: off)", ylabel="change of the period [s]")
    axes[1].set(xlabel="g_sac [1/s]", ylabel="change of the wave delay [s]")
    axes[2].set(xlabel="g_sac [1/s]", ylabel="change of the activation past\nthe strangulation [s]")
    axes[3].set(xlabel="g_sac [1/s]", ylabel="max change of u_s at the probes [-]")
    axes[4].set(xlabel="g_sac [1/s]", ylabel="wall time [s]")
    axes[0].legend()
    fig.suptitle("mechano-electric feedback (stretch-activated current, fibre l)")
    fig.tight_layout()
    return fig


def main(argv=None) -> int:
    from mpi4py import MPI
    parser = argparse.ArgumentParser(prog="python -m parallel_gut.bench.mef",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/bench")
    parser.add_argument("--window-s", type=float, default=None, help="coupled window [s]")
    parser.add_argument("--warmup-s", type=float, default=None, help="EP warm-up [s]")
    parser.add_argument("--g-sac", type=float, nargs="+", default=None, help="g_sac [1/s]")
    parser.add_argument("--deformed-conduction", action="store_true")
    parser.add_argument("--quick", action="store_true", help="the smoke run's mesh and sizes")
    args = parser.parse_args(argv)
    run(args.out, MPI.COMM_WORLD, quick=args.quick, window_s=args.window_s,
        warmup_s=args.warmup_s, g_sac=args.g_sac, deformed_conduction=args.deformed_conduction)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
