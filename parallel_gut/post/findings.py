"""The paper's findings as measured figures of a stored run: where the wave arrives, the
manometry per zone against its rest level, the pressure at the bend against the limbs, |u|
at a probe and how the band's facing walls move.

All but the last two read ``summary.json`` alone (``results.probes``: each lumen probe's
arc length s, first activation, mean and range of the paper's pressure p + 2 mu J_a over
the coupled outputs); the last two read probes.csv too.
The paper's pressure at rest is 2 mu of the probe's zone (p = 0 and J_a = 1 in the unloaded,
unactivated wall, docs/model.md), so a zone's mean minus 2 mu is what the wall's motion adds
to it: the level a manometry catheter would read against the resting tube.
"""
from __future__ import annotations

import numpy as np

from parallel_gut.config import GeometryConfig
from parallel_gut.config.loading import from_dict
from parallel_gut.mesh.domain import zone_of_s
from parallel_gut.mesh.tags import ZONE_ID
from parallel_gut.mesh.u_tube import tube_centreline
from parallel_gut.post import report


def _lumen(summary: dict) -> list[dict]:
    """The lumen probes (named ``s<arc length>``) in order of s."""
    probes = [p for p in summary["results"]["probes"] if p["name"].startswith("s")]
    return sorted(probes, key=lambda p: p["s_cm"])


def _geometry(summary: dict):
    """(the run's GeometryConfig, its centreline), rebuilt from the stored configuration."""
    geometry = from_dict(GeometryConfig, summary["config"]["geometry"])
    return geometry, tube_centreline(geometry)


def zone_at(summary: dict, s: float) -> str:
    """The tissue zone at arc length ``s`` [cm], placed as the mesh places it (zones along a
    limb by the centreline; later zones win: :func:`parallel_gut.mesh.domain.zone_of_s`)."""
    return _zones_at(summary, [s])[0]


def _zones_at(summary: dict, s) -> list[str]:
    """The tissue zones at the arc lengths ``s`` [cm] (one geometry rebuilt for all)."""
    geometry, line = _geometry(summary)
    kinds = {i: kind for kind, i in ZONE_ID.items()}
    return [kinds[int(z)] for z in zone_of_s(geometry.zones, line, np.asarray(s, float))]


def wave_arrival(summary: dict) -> dict:
    """The first activation [s] of every lumen probe by its s [cm]; the arc length from
    which on no probe activates in the window (None: the last one does); and the stretches
    of silent probes between activated ones, [first s, last s] each (where proximal waves
    die out before the distal tract's own rhythm takes over: docs/model.md)."""
    lumen = _lumen(summary)
    first = {round(p["s_cm"], 2): p.get("first_activation_s") for p in lumen}
    silent = [s for s, t in first.items() if t is None]
    reached = [s for s, t in first.items() if t is not None]
    beyond = [s for s in silent if not reached or s > max(reached)]
    gaps, run = [], []
    for s, t in first.items():            # in order of s
        if t is None and reached and s < max(reached):
            run.append(s)
        elif run:
            gaps.append([run[0], run[-1]])
            run = []
    return {"first_activation_s": first,
            "silent_from_cm": min(beyond) if beyond else None,
            "silent_between_cm": gaps,
            "silent_probes": len(silent), "probes": len(first)}


def manometry_by_zone(summary: dict) -> dict:
    """Per zone: the mean of the lumen probes' mean paper pressure [kPa], its change from
    the zone's rest level 2 mu [kPa], and the largest swing (max - min) [kPa]."""
    material = summary["config"]["mechanics"]["material"]
    out: dict[str, list] = {}
    lumen = [p for p in _lumen(summary) if p.get("pressure_mean_kPa") is not None]
    for p, zone in zip(lumen, _zones_at(summary, [p["s_cm"] for p in lumen])):
        out.setdefault(zone, []).append(p)
    return {zone: {"mean_kPa": float(np.mean([p["pressure_mean_kPa"] for p in ps])),
                   "change_from_rest_kPa": float(np.mean([p["pressure_mean_kPa"] for p in ps])
                                                 - 2.0 * material[zone]["mu_kPa"]),
                   "swing_kPa": float(max(p["pressure_range_kPa"] for p in ps)),
                   "probes": len(ps)}
            for zone, ps in out.items()}


def bend_against_limbs(summary: dict) -> dict:
    """The lumen probes' pressure swing [kPa] on the loop joining the limbs against those
    on the straight limbs (healthy probes only, so that a zone's stiffness does not count as
    the bend's): the mean and largest swing of each, and their ratio."""
    _, line = _geometry(summary)
    limb = summary["config"]["geometry"]["tube"]["limb_length_cm"]
    parts: dict[str, list] = {"bend": [], "limbs": []}
    lumen = [p for p in _lumen(summary) if p.get("pressure_range_kPa") is not None]
    for p, zone in zip(lumen, _zones_at(summary, [p["s_cm"] for p in lumen])):
        if zone != "healthy":
            continue
        on_loop = limb < p["s_cm"] < line.length - limb
        parts["bend" if on_loop else "limbs"].append(p["pressure_range_kPa"])
    out = {k: {"mean_swing_kPa": float(np.mean(v)) if v else None,
               "max_swing_kPa": float(max(v)) if v else None, "probes": len(v)}
           for k, v in parts.items()}
    b, lb = out["bend"]["mean_swing_kPa"], out["limbs"]["mean_swing_kPa"]
    out["ratio"] = b / lb if b is not None and lb else None
    return out


def _probe_series(run: dict, probe: str, quantity: str):
    """A probe's column of probes.csv over the rows it was sampled at (None if absent);
    ``run`` as :func:`parallel_gut.post.report.read_run` reads it."""
    cols = run["columns"]
    name = f"{probe}.{quantity}"
    if name not in cols:
        return None
    return report.sampled(run, [cols.index(name)])[1][:, 0]


def probe_amplitude(run: dict, probe: str) -> float:
    """Peak |u| at a probe over the window [cm] (NaN if the run has no such probe)."""
    comps = [_probe_series(run, probe, f"u_{c}") for c in "xyz"]
    if any(c is None for c in comps):
        return float("nan")
    return float(np.max(np.linalg.norm(np.stack(comps, axis=1), axis=1)))


def facing_motion(run: dict) -> dict:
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
