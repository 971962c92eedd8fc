"""The page of ``python -m parallel_gut results``: the paper's five scenes side by side, with
the paper's qualitative findings next to what this model gives.

This module only reads stored runs and formats them: :func:`write_page` writes the Markdown
page with the comparison table, the findings and the figures of
:mod:`parallel_gut.post.report` from the runs in ``RUNS/<scene>``; :func:`stored_run` says
what a stored run is. Running the scenes that are missing is the study's
(:mod:`parallel_gut.bench.paper_results`).
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from parallel_gut.post import findings, report

SCENES = ("unconfined", "mesentery", "hernia-moderate", "hernia-severe", "adhesion")


def _probe_series(run: dict, probe: str, quantity: str):
    cols = run["columns"]
    name = f"{probe}.{quantity}"
    if name not in cols:
        return None
    return report.sampled(run, [cols.index(name)])[1][:, 0]   # the rows it was sampled at


def _amplitude(run: dict, probe: str) -> float:
    """Peak |u| at a probe over the window [cm]."""
    comps = [_probe_series(run, probe, f"u_{c}") for c in "xyz"]
    if any(c is None for c in comps):
        return float("nan")
    return float(np.max(np.linalg.norm(np.stack(comps, axis=1), axis=1)))


def _facing_motion(run: dict) -> dict:
    """How the facing-wall probes of the band (facing_A, facing_B: material points of the two
    walls, at the same height) move against each other over the window [cm]: the range
    (max - min) of their distance, of its part across the walls (along the rest direction
    A -> B), and the largest sliding between two outputs along the walls. A range, not the
    largest change from the first output: that one depends on where in a wave the window
    starts."""
    probes = {p["name"]: np.array(p["point_cm"]) for p in run["summary"]["results"]["probes"]}
    if not {"facing_A", "facing_B"} <= set(probes):
        return {"distance": float("nan"), "across": float("nan"), "along": float("nan")}
    pos = {n: probes[n] + np.stack([_probe_series(run, n, f"u_{c}") for c in "xyz"], axis=1)
           for n in ("facing_A", "facing_B")}
    rel = pos["facing_B"] - pos["facing_A"]
    rest = probes["facing_B"] - probes["facing_A"]
    rest = rest / np.linalg.norm(rest)
    across = rel @ rest
    along = rel - np.outer(across, rest)     # the sliding offset, a vector in the walls
    slide = np.max(np.linalg.norm(along[:, None, :] - along[None, :, :], axis=2))
    return {"distance": float(np.ptp(np.linalg.norm(rel, axis=1))),
            "across": float(np.ptp(across)), "along": float(slide)}


def _facing_variation(run: dict) -> float:
    """Range of the distance between the facing-wall probes in the band [cm]."""
    return _facing_motion(run)["distance"]


def _contact_outputs(run: dict) -> int:
    history = run["summary"]["results"].get("mechanics", {}).get("history", [])
    return sum(1 for h in history if h.get("active_contact_points", 0) > 0)


def _outputs(run: dict) -> int:
    """The outputs of a run with a mechanics record (the window's start included)."""
    return len(run["summary"]["results"].get("mechanics", {}).get("history", []))


def _probe_result(run: dict, probe: str, key: str) -> float:
    """``results.probes[<probe>].<key>`` of a run, NaN if absent or None."""
    for p in run["summary"]["results"]["probes"]:
        if p["name"] == probe:
            return p[key] if p.get(key) is not None else float("nan")
    return float("nan")


def _first(run: dict, probe: str) -> float:
    return _probe_result(run, probe, "first_activation_s")


def _fmt(v, unit="", digits=3):
    return "–" if v is None or not np.isfinite(v) else f"{v:.{digits}g}{unit}"


def _fmt_delay(v):
    return "no wave reached s_b in the window" if v is None or not np.isfinite(v) else f"{v:.3g}"


def stored_run(summary_file: Path) -> tuple[str, bool]:
    """(the preset a stored run was made with, "" = coarse; whether it is complete: not
    interrupted by a signal, not stopped by a numerical failure)."""
    summary = json.loads(summary_file.read_text())
    preset = summary.get("config", {}).get("scene", {}).get("preset", "") or ""
    return preset, not (summary.get("interrupted") or summary.get("failed"))


def write_page(out_file: str | Path, runs_dir: str | Path, preset: str = "") -> Path:
    """Write the page ``out_file`` (and its figures page ``<stem>-figures.md``) from the
    complete runs of :data:`SCENES` in ``runs_dir``, made at ``preset`` ("" or "coarse":
    the default resolution). One process (rank 0)."""
    runs_dir, out_file = Path(runs_dir), Path(out_file)
    preset = "" if preset == "coarse" else preset
    page = report.write([runs_dir / n for n in SCENES],
                        out_file.with_name(out_file.stem + "-figures.md"))
    runs = {n: report.read_run(runs_dir / n) for n in SCENES}
    lines = _table(runs, runs_dir, page, preset or "coarse") + _findings(runs)
    out_file.write_text("\n".join(lines) + "\n")
    return out_file


#: The page's first line: the preset it was made at (the command line reads it back with
#: :func:`recorded_preset` and never replaces a page of another preset).
PRESET_MARK = "<!-- parallel_gut results: preset {preset} -->"
_MARK = re.compile(r"<!-- parallel_gut results: preset (\S+) -->")
_GENERATED = re.compile(r"^Generated by `python -m parallel_gut results[^`]*` \(runs every "
                        r"scene at the `([^`]+)` preset", re.MULTILINE)


def recorded_preset(page: Path) -> str | None:
    """The preset a results page was made at: its first line's mark, or on a page written
    before the mark its "Generated by ... at the `PRESET` preset" line; None if neither."""
    text = Path(page).read_text(errors="replace")
    found = _MARK.match(text) or _GENERATED.search(text)
    return found.group(1) if found else None


def _table(runs: dict, runs_dir: Path, page: Path, preset: str) -> list[str]:
    """The page's header and the table of the scenes' key figures."""
    res = {n: r["summary"]["results"] for n, r in runs.items()}
    cfg = runs["mesentery"]["summary"]["config"]
    command = "python -m parallel_gut results" + ("" if preset == "coarse"
                                                  else f" --preset {preset}")
    lines = [
        PRESET_MARK.format(preset=preset),
        "# The five scenes against the paper",
        "",
        f"Generated by `{command}` (runs every scene at the `{preset}` preset",
        f"into `{runs_dir}/`, then writes this page; figures in "
        f"[{page.name}]({page.name}); the presets' errors: [accuracy.md](accuracy.md)).",
        f"Mesh: {runs['mesentery']['summary']['mesh']}; coupled window "
        f"{runs['mesentery']['summary']['time_window_s']} s after an EP-only warm-up of "
        f"{cfg['warmup']['duration_s']} s; mechanics every {cfg['coupling']['mechanics_every']} EP "
        f"steps of {cfg['ep']['dt_s']} s; {runs['mesentery']['summary']['ranks']} rank(s).",
        "",
        "| scene | peak \\|u\\| [cm] | \\|u\\| at paper_1 / paper_2 [cm] | smallest gap [cm] | "
        "outputs with contact | peak contact pressure [kPa] | wave delay s=4 -> 10.5 cm [s] | "
        "facing-wall distance change in the band (range) [cm] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n in SCENES:
        r = res[n]
        lines.append(f"| {n} | {_fmt(r.get('peak_displacement_cm'))} | "
                     f"{_fmt(_amplitude(runs[n], 'paper_1'))} / "
                     f"{_fmt(_amplitude(runs[n], 'paper_2'))} | "
                     f"{_fmt(r.get('smallest_gap_cm'))} | {_contact_outputs(runs[n])} | "
                     f"{_fmt(r.get('peak_contact_pressure_kPa'))} | "
                     f"{_fmt_delay(r.get('activation_delay_s'))} | "
                     f"{_fmt(_facing_variation(runs[n]))} |")
    lines += ["", "Per zone (summary.json `results.zones`; contact: share of the coupled outputs "
              "with contact pressure in the zone):", "",
              "| scene | zone | " + " | ".join(h for _, h in report.ZONE_KEYS) + " |",
              "|---" * (2 + len(report.ZONE_KEYS)) + "|"]
    for n in SCENES:
        for row in report.zone_table(res[n].get("zones", {}))[2:-1]:
            lines.append(f"| {n} " + row)
    return lines


def _zone(run: dict, zone: str, key: str):
    """``results.zones.<zone>.<key>`` of a run, NaN if absent."""
    v = run["summary"]["results"].get("zones", {}).get(zone, {}).get(key)
    return float("nan") if v is None else v


def _swings(runs: dict, probes) -> str:
    """The manometry's swing (max - min over the coupled outputs) at ``probes``, adhesion
    against healthy."""
    def swing(run, p):
        return _fmt(_probe_result(run, p, "pressure_range_kPa"))
    return "; ".join(f"{p}: {swing(runs['adhesion'], p)} kPa with the adhesion, "
                     f"{swing(runs['mesentery'], p)} kPa healthy" for p in probes)


#: the paper's figures' times [s] (its Figs. of the pathologies, t = 668-671 s)
PAPER_FIGURE_TIMES_S = (668.0, 671.0)


def _window_phrase(runs: dict) -> str:
    """The coupled window of the runs, and whether it covers the paper's figure times."""
    t0, t1 = runs["mesentery"]["summary"]["time_window_s"]
    a, b = PAPER_FIGURE_TIMES_S
    covers = "which covers" if t0 <= a and b <= t1 else "which does not reach"
    return f"the {t0:g}-{t1:g} s window, {covers} the paper's t = {a:g}-{b:g} s"


def _arrival(run: dict) -> str:
    """Where the wave arrives in a run's window (post/findings.py)."""
    w = findings.wave_arrival(run["summary"])
    if w["silent_from_cm"] is None:
        return (f"the wave reaches the last lumen probe ({w['probes'] - w['silent_probes']} of "
                f"{w['probes']} probes activate in the window)")
    return (f"no lumen probe from s = {w['silent_from_cm']:g} cm on activates in the window "
            f"({w['silent_probes']} of {w['probes']} silent)")


def _manometry(run: dict) -> str:
    """The paper's pressure per zone: its mean, its change from the zone's rest 2 mu, and
    its largest swing at the lumen probes (post/findings.py)."""
    return "; ".join(f"{zone} {_fmt(z['mean_kPa'])} kPa ({z['change_from_rest_kPa']:+.2f} from "
                     f"rest, swing {_fmt(z['swing_kPa'])})"
                     for zone, z in findings.manometry_by_zone(run["summary"]).items())


def _bend(runs: dict) -> str:
    """The lumen pressure's swing on the loop against the limbs, healthy probes."""
    parts = []
    for n in ("unconfined", "mesentery"):
        b = findings.bend_against_limbs(runs[n]["summary"])
        parts.append(f"{n}: {_fmt(b['bend']['mean_swing_kPa'])} kPa on the loop against "
                     f"{_fmt(b['limbs']['mean_swing_kPa'])} kPa on the limbs (ratio "
                     f"{_fmt(b['ratio'])})")
    return "mean swing of the paper's pressure at the lumen probes, " + "; ".join(parts)


def _contact_rows(runs: dict, res: dict, cfg: dict) -> list[str]:
    """The findings rows on contact and the hernia's strangulation."""
    def zone(n, key, scale=1.0, digits=3):
        return _fmt(scale * _zone(runs[n], "strangulation", key), digits=digits)
    return [
        "| the facing walls come into contact and separate again; contact raises the pressure "
        f"| contact (gap below d_tol = {cfg['contact']['d_tol_cm']} cm) in "
        f"{_contact_outputs(runs['mesentery'])} of {_outputs(runs['mesentery'])} outputs of the "
        f"healthy tube, smallest gap {_fmt(res['mesentery'].get('smallest_gap_cm'))} cm, peak "
        f"contact pressure {_fmt(res['mesentery'].get('peak_contact_pressure_kPa'))} kPa |",
        "| hernia: in the strangulation zone the lumen is compressed; constant pressure from "
        "the contact surfaces, higher in the severe case (abdominal load) | lumen closed by "
        f"contact at {zone('hernia-moderate', 'contact_fraction', 100)} % (moderate) and "
        f"{zone('hernia-severe', 'contact_fraction', 100)} % (severe) of the coupled outputs; "
        f"mean contact pressure {zone('hernia-moderate', 'mean_contact_pressure_kPa')} and "
        f"{zone('hernia-severe', 'mean_contact_pressure_kPa')} kPa, varying over the window by "
        f"{zone('hernia-moderate', 'contact_pressure_variation', 100, 2)} % and "
        f"{zone('hernia-severe', 'contact_pressure_variation', 100, 2)} % (std / mean); "
        f"manometry: moderate {_manometry(runs['hernia-moderate'])}; severe "
        f"{_manometry(runs['hernia-severe'])} |",
    ]


def _findings(runs: dict) -> list[str]:
    """The paper's findings next to this model's."""
    res = {n: r["summary"]["results"] for n, r in runs.items()}
    peak = {n: res[n].get("peak_displacement_cm") for n in SCENES}
    delay = {n: res[n].get("activation_delay_s") for n in SCENES}
    cfg = runs["mesentery"]["summary"]["config"]
    ratio = peak["mesentery"] / peak["unconfined"] if peak["unconfined"] else float("nan")
    band, healthy = _facing_motion(runs["adhesion"]), _facing_motion(runs["mesentery"])
    return [
        "", "## Findings", "", "| the paper | this model |", "|---|---|",
        f"| Robin springs (mesentery) reduce the displacement: 1.517 cm unconfined, about "
        f"0.85 cm with the springs (ratio 0.56) | peak {_fmt(peak['unconfined'])} cm unconfined, "
        f"{_fmt(peak['mesentery'])} cm with the springs (ratio {_fmt(ratio)}) |",
        "| the membrane potential is the same with and without springs (no mechano-electric "
        f"feedback) | the same by construction: wave delay {_fmt(delay['unconfined'])} s and "
        f"{_fmt(delay['mesentery'])} s |",
        "| the displacement is larger and fluctuates more without the springs | see the probe "
        "curves of the figures page |",
        "| 'geometric pressure' at the corners of the tube | " + _bend(runs) + " |",
        *_contact_rows(runs, res, cfg),
        "| moderate hernia: the wave propagates almost physiologically | wave delay "
        f"{_fmt(delay['hernia-moderate'])} s vs {_fmt(delay['mesentery'])} s healthy; "
        f"{_arrival(runs['hernia-moderate'])} |",
        "| severe hernia: marked slowing of the wave in the strangulation and pre-strangulation "
        f"zones; peristaltic contractions persist in the healthy region | wave delay: "
        f"{_fmt_delay(delay['hernia-severe'])} (healthy {_fmt(delay['mesentery'])} s); "
        f"{_arrival(runs['hernia-severe'])} (healthy tube: {_arrival(runs['mesentery'])}) |",
        "| severe hernia: much smaller displacement in the pre-strangulation zone (probe "
        f"(0, -17, 19.4)) | \\|u\\| at paper_1: {_fmt(_amplitude(runs['mesentery'], 'paper_1'))} "
        f"healthy, {_fmt(_amplitude(runs['hernia-moderate'], 'paper_1'))} moderate, "
        f"{_fmt(_amplitude(runs['hernia-severe'], 'paper_1'))} severe (cm); at paper_2: "
        f"{_fmt(_amplitude(runs['mesentery'], 'paper_2'))}, "
        f"{_fmt(_amplitude(runs['hernia-moderate'], 'paper_2'))}, "
        f"{_fmt(_amplitude(runs['hernia-severe'], 'paper_2'))} |",
        "| adhesion: the manometry in the band shows a slight constant pressure instead of "
        "contraction waves | " + _manometry(runs["adhesion"]) + "; swing (max - min) at the "
        "band's probes " + _swings(runs, ("facing_A", "s3.61")) + " |",
        "| adhesion: the walls in the band stay together, no peristalsis there; activation after "
        "the band is delayed | facing walls of the band in contact at "
        f"{_fmt(100 * _zone(runs['adhesion'], 'adhesion', 'contact_fraction'))} % of the coupled "
        "outputs (mean contact pressure "
        f"{_fmt(_zone(runs['adhesion'], 'adhesion', 'mean_contact_pressure_kPa'))} kPa); "
        "facing-wall distance change (range over the window) "
        f"{_fmt(band['distance'])} cm vs {_fmt(healthy['distance'])} cm healthy, of which "
        f"across the walls {_fmt(band['across'])} cm vs {_fmt(healthy['across'])} cm and "
        f"sliding along them {_fmt(band['along'])} cm vs {_fmt(healthy['along'])} cm; "
        "first activation at paper_2 "
        f"{_fmt(_first(runs['adhesion'], 'paper_2'))} s vs "
        f"{_fmt(_first(runs['mesentery'], 'paper_2'))} s healthy |",
        "", _differences(runs),
    ]


def _differences(runs: dict) -> str:
    """The closing paragraph: where and why this model differs from the paper."""
    return (
        "Where this differs from the paper: the springs reduce the displacement more than in the "
        "paper (ratio above; docs/model.md, 'Calibration', shows by a sweep that no choice of "
        "the free parameters meets both of the paper's peaks); the hernia ring, the abdominal "
        "springs, the adhesion's tie between the facing walls and the non-contractile scar "
        "band and strangulated zone are our modelling of mechanisms the paper names but does not "
        "specify (docs/model.md); the rest of the differences come from the inputs: "
        "the geometry (an Ω-shaped tube of our own "
        "dimensions, docs/model.md), the activation law and its calibration (the paper's is "
        "in an earlier article we could not read), the diffusive layer coupling, and the "
        f"mesh (its errors: docs/accuracy.md) and {_window_phrase(runs)}; the paper's "
        "manometry figures are compared with the spatiotemporal maps of the figures page only "
        "by eye. The manometry is the paper's pressure p + 2 mu J_a; its change from rest "
        "subtracts each zone's 2 mu, the level of the resting wall.")
