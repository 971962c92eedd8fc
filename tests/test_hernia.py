"""The strangulating hernia (paper Sec. 4.4; pathology/hernia_ring.py): the ring closes the
lumen of the strangulation zone and the closed lumen is a contact; the severe case presses
it harder and its abdominal springs hold the pre-strangulation zone.

Mechanics alone (no EP: the ring closes, then a prescribed activation of the
pre-strangulation zone contracts the wall), on the scenes' coarse mesh.
"""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from parallel_gut import config, simulation
from parallel_gut.io.probes import PointProbes
from parallel_gut.pathology.hernia_ring import closure_profile, strangulation_ranges
from parallel_gut.recorder import PENETRATION_TOLERANCE_H, probe_points_at_s

pytestmark = pytest.mark.slow     # every test here solves a scene: not in the quick tier

# the muscle of the first pre-strangulation zone (s = 4.5 - 6 cm) and its surroundings
# contracts, as a slow wave does there
MECHANICS_ONLY = ["scene.physics=['mechanics','contact']", "mechanics.prescribed.s_start_cm=3.5",
                  "mechanics.prescribed.s_end_cm=6.0", "mechanics.prescribed.amplitude=0.8",
                  "mechanics.prescribed.ramp_time_s=1.0", "mechanics.constriction.closing_steps=3",
                  "output.fields=false", "mechanics.newton_rtol=1e-9"]  # runs compared to 1e-6


def _gather(values) -> np.ndarray:
    parts = MPI.COMM_WORLD.allgather(np.asarray(values))
    return np.concatenate(parts) if parts else np.zeros(0)


def _lumen_points(sim):
    """Reference arc length, pressure and gap of every owned point of the lumen halves."""
    line = sim.domain.centreline
    out = {"s": [], "pressure": [], "gap": [], "paired": []}
    for surface in (2, 3):
        d = sim.contact.surface_data(surface)
        out["s"].append(line.locate(d["X"])["s"] if len(d["X"]) else np.zeros(0))
        for key in ("pressure", "gap", "paired"):
            out[key].append(d[key])
    return {k: _gather(np.concatenate(v)) for k, v in out.items()}


def _close_ring(sim) -> None:
    """The hernia's preparation at the start of the coupled window: the ring closes."""
    hernia, = (p for p in sim.pathologies if p.name == "hernia_ring")
    hernia.prepare(sim.mechanics, 0.0, first=True)


def _closed(scene: str):
    """The scene's mechanics with the ring closed, the state at closure and paper_1's
    displacement then."""
    cfg = config.load(scene, MECHANICS_ONLY)
    sim = simulation.build(cfg)
    _close_ring(sim)
    return sim


def _probe_u(sim, s_cm: float) -> np.ndarray:
    points = probe_points_at_s(sim.domain, sim.cfg, np.array([s_cm]))
    probes = PointProbes(sim.domain.mesh, points, ["p"])
    sim.mechanics.update_outputs()
    return probes.evaluate(sim.mechanics.displacement_out)[0]


@pytest.fixture(scope="module")
def hernias():
    """{scene: (lumen points at closure, |u| of the prescribed contraction at paper_1)}."""
    out = {}
    for scene in ("hernia-moderate", "hernia-severe"):
        sim = _closed(scene)
        points = _lumen_points(sim)
        stats = sim.contact.stats()["pairs"]["lumen"]
        s_probe = next(p.s_cm for p in sim.cfg.output.probes if p.name == "paper_1")
        before = _probe_u(sim, s_probe)
        sim.mechanics.set_prescribed_activation(1.0)
        sim.mechanics.solve()
        motion = float(np.linalg.norm(_probe_u(sim, s_probe) - before))
        ranges = strangulation_ranges(sim.domain)
        closed = closure_profile(points["s"], ranges, sim.cfg.mechanics.constriction.taper_cm)
        out[scene] = {"points": points, "stats": stats, "motion": motion,
                      "fully_closed": closed > 1 - 1e-9, "d_tol": sim.cfg.contact.d_tol_cm}
    return out


@pytest.mark.timeout(900)
@pytest.mark.parametrize("scene", ["hernia-moderate", "hernia-severe"])
def test_ring_closes_the_lumen_by_contact(hernias, scene):
    """Where the jaws are fully closed, most of the lumen wall is pressed on the facing half
    (the rest: the two folds, excluded from pairing); nowhere does it cross the other half
    by more than the penetration tolerance."""
    h = hernias[scene]
    pts, stats = h["points"], h["stats"]
    inside = h["fully_closed"]
    assert inside.sum() > 10
    in_contact = pts["pressure"][inside] > 0
    # measured: 33 % for the moderate ring (the rest: the folds, where the halves meet, and
    # their neighbours, which do not reach d_tol); an open lumen has none
    assert in_contact.mean() >= 0.25, in_contact.mean()
    assert stats["max_penetration_cm"] <= PENETRATION_TOLERANCE_H * stats["h_cm"]


@pytest.mark.timeout(900)
def test_severe_presses_the_closed_lumen_harder(hernias):
    """The tighter ring of the severe case: higher mean contact pressure in the zone."""
    mean = {scene: float(np.mean(h["points"]["pressure"][h["points"]["pressure"] > 0]))
            for scene, h in hernias.items()}
    assert mean["hernia-severe"] > 1.2 * mean["hernia-moderate"], mean
    pressed = {scene: int(np.sum(h["points"]["pressure"] > 0)) for scene, h in hernias.items()}
    assert pressed["hernia-severe"] > pressed["hernia-moderate"], pressed


@pytest.mark.timeout(900)
def test_severe_pre_strangulation_motion_reduced(hernias):
    """The same prescribed contraction moves paper_1 (pre-strangulation zone) markedly less
    with the abdomen holding the herniated loop (measured: 0.13 against 0.235 cm, x 0.55;
    in the coupled scenes, where the severe case's slowed conduction also weakens the
    contraction there, x 0.31 of the healthy tube: docs/model.md)."""
    moderate, severe = (hernias[s]["motion"] for s in ("hernia-moderate", "hernia-severe"))
    assert moderate > 0.05
    assert severe <= 0.7 * moderate, (severe, moderate)


@pytest.mark.timeout(1500)
@pytest.mark.mpi(min_size=2)
def test_hernia_one_and_two_ranks_agree():
    """The severe hernia's mechanics (ring closure with both contact pairs and the abdominal
    springs, then the prescribed contraction) on one rank and on two: the closed lumen's
    contact pressures and the displacement at paper_1 agree to 1e-6 (the k-d pairing is
    gathered, so the partition may change only round-off)."""
    out = {}
    for name, comm in (("serial", MPI.COMM_SELF), ("parallel", MPI.COMM_WORLD)):
        cfg = config.load("hernia-severe", MECHANICS_ONLY)
        sim = simulation.build(cfg, comm)
        _close_ring(sim)
        sim.mechanics.set_prescribed_activation(1.0)
        sim.mechanics.solve()
        stats = sim.contact.stats()["pairs"]["lumen"]
        s_probe = next(p.s_cm for p in cfg.output.probes if p.name == "paper_1")
        points = probe_points_at_s(sim.domain, cfg, np.array([s_probe]))
        probes = PointProbes(sim.domain.mesh, points, ["p"])
        sim.mechanics.update_outputs()
        out[name] = (stats["max_pressure_kPa"], stats["active_points"],
                     probes.evaluate(sim.mechanics.displacement_out)[0])
    (p1, n1, u1), (p2, n2, u2) = out["serial"], out["parallel"]
    assert n1 == n2 and n1 > 10
    assert p2 == pytest.approx(p1, rel=1e-6)
    assert np.allclose(u1, u2, rtol=1e-6, atol=1e-8)
