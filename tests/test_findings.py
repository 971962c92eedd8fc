"""The measured findings of the results pages (post/findings.py) on a summary made here: each
figure against the numbers it is built from, so that a wrong zone, rest level or split of the
tube fails."""
from __future__ import annotations

import pytest

from parallel_gut import config
from parallel_gut.config.loading import to_dict
from parallel_gut.mesh import tube_centreline
from parallel_gut.post import findings


def _summary(scene: str, probes: dict) -> dict:
    """A summary of ``scene``'s configuration with lumen probes {s: (first activation,
    pressure mean, pressure range)}."""
    cfg = config.load(scene, [])
    return {"config": to_dict(cfg),
            "results": {"probes": [{"name": f"s{s:.2f}", "s_cm": s, "first_activation_s": t,
                                    "pressure_mean_kPa": m, "pressure_range_kPa": r}
                                   for s, (t, m, r) in probes.items()]}}


def test_wave_arrival_names_the_silent_tail():
    summary = _summary("hernia-severe", {1.0: (171.0, 5.0, 1.0), 5.0: (None, 5.0, 1.0),
                                         9.0: (175.0, 5.0, 1.0), 15.0: (None, 5.0, 1.0),
                                         20.0: (None, 5.0, 1.0)})
    w = findings.wave_arrival(summary)
    assert w["silent_from_cm"] == 15.0          # 5 cm is silent, but the wave passes it
    assert w["silent_between_cm"] == [[5.0, 5.0]]
    assert (w["silent_probes"], w["probes"]) == (3, 5)


def test_wave_arrival_names_each_silent_stretch_between_active_probes():
    """The healthy tube's pattern: proximal probes active, a silent stretch, distal active."""
    probes = {s: (None if 12.0 < s < 19.0 else 640.0 + s, 5.0, 1.0)
              for s in (1.0, 6.0, 11.0, 12.5, 15.0, 18.5, 19.5, 22.0)}
    w = findings.wave_arrival(_summary("mesentery", probes))
    assert w["silent_from_cm"] is None
    assert w["silent_between_cm"] == [[12.5, 18.5]]
    assert (w["silent_probes"], w["probes"]) == (3, 8)


def test_manometry_is_measured_against_each_zones_rest_level():
    """hernia-severe: pre-strangulation 4.5-6 cm, strangulation 6-8.5 cm; the paper's
    pressure at rest is 2 mu of the zone (2.7 and 3.0 kPa here)."""
    cfg = config.load("hernia-severe", [])
    mu = {z: getattr(cfg.mechanics.material, z).mu_kPa for z in
          ("healthy", "pre_strangulation", "strangulation")}
    summary = _summary("hernia-severe", {2.0: (None, 2 * mu["healthy"] + 0.1, 1.0),
                                         5.0: (None, 2 * mu["pre_strangulation"], 0.5),
                                         7.0: (None, 2 * mu["strangulation"] + 1.0, 0.2),
                                         8.0: (None, 2 * mu["strangulation"] + 3.0, 0.4)})
    m = findings.manometry_by_zone(summary)
    assert m["healthy"]["change_from_rest_kPa"] == pytest.approx(0.1)
    assert m["pre_strangulation"]["change_from_rest_kPa"] == pytest.approx(0.0, abs=1e-12)
    assert m["strangulation"]["change_from_rest_kPa"] == pytest.approx(2.0)
    assert m["strangulation"]["swing_kPa"] == 0.4 and m["strangulation"]["probes"] == 2


def test_a_zone_along_a_limb_is_placed_as_the_mesh_places_it():
    """adhesion's band is given by heights on the limbs: the probe inside it is in the zone."""
    cfg = config.load("adhesion", [])
    line = tube_centreline(cfg.geometry)
    band = next(z for z in cfg.geometry.zones if z.kind == "adhesion")
    s0, s1 = line.limb_interval(band.limb, band.y_start_cm, band.y_end_cm)
    summary = _summary("adhesion", {})
    assert findings.zone_at(summary, 0.5 * (s0 + s1)) == "adhesion"
    assert findings.zone_at(summary, s1 + 1.0) == "healthy"


def test_the_bend_is_the_loop_between_the_limbs():
    cfg = config.load("mesentery", [])
    limb, total = cfg.geometry.tube.limb_length_cm, tube_centreline(cfg.geometry).length
    summary = _summary("mesentery", {limb - 1.0: (None, 5.0, 1.0), limb + 1.0: (None, 5.0, 3.0),
                                     total - limb - 1.0: (None, 5.0, 2.0),
                                     total - 1.0: (None, 5.0, 0.5)})
    b = findings.bend_against_limbs(summary)
    assert (b["bend"]["probes"], b["limbs"]["probes"]) == (2, 2)
    assert b["bend"]["mean_swing_kPa"] == pytest.approx(2.5)
    assert b["ratio"] == pytest.approx(2.5 / 0.75)


def test_each_ablation_variant_switches_off_one_mechanism_of_its_scene():
    """bench ablation's variants, loaded as the bench loads them: the first is the scene as it
    is, and every other differs from it in the mechanism its label names, in the direction
    named (a misspelt or dropped key would leave the scene unchanged)."""
    from dataclasses import asdict

    from parallel_gut.bench import ablation
    from parallel_gut.config import load

    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
        return out

    expected = {  # label -> {key: value in the variant}
        "ring off": {"mechanics.constriction.enabled": False},
        "ring and abdominal springs off": {"mechanics.constriction.enabled": False},
        "abdominal springs off": {"mechanics.constriction.abdomen_eta_kPa_cm": 0.0},
        "strangulation contracts": {"mechanics.material.strangulation.contractility": 1.0},
        "tie off": {"contact.tie_zone": ""},
        "band contracts": {"mechanics.material.adhesion.contractility": 1.0}}
    for scene, variants in ablation.VARIANTS.items():
        (first, none), *others = variants
        assert first == "as the scene" and none == []
        base = flat(asdict(load(scene, ablation.SETTINGS)))
        for label, sets in others:
            changed = flat(asdict(load(scene, [*ablation.SETTINGS, *sets])))
            diff = {k: v for k, v in changed.items() if base[k] != v}
            assert diff == expected[label], (scene, label, diff)
