"""The error estimates of ``bench coupled-convergence`` on sequences with known answers."""
from __future__ import annotations

import numpy as np

from parallel_gut.bench.coupled_convergence import _series_l2, conditioning, richardson


def test_richardson_recovers_order_and_limit():
    """q(h) = 2 + 3 h^p on h, h/r, h/r^2: the observed order is p, the extrapolation q(0)."""
    for p, r in ((2.0, 2.0), (1.0, 1.5), (1.7, 4 / 3)):
        h = np.array([0.4, 0.4 / r, 0.4 / r**2])
        est = richardson(list(2.0 + 3.0 * h**p), r)
        assert est["asymptotic"]
        assert abs(est["order"] - p) < 1e-10
        assert abs(est["extrapolated"] - 2.0) < 1e-10
        assert abs(est["finest_rel_error"] - 3.0 * h[-1]**p / 2.0) < 1e-10


def test_richardson_refuses_non_monotone_ladders():
    assert not richardson([1.0, 1.2, 1.1], 2.0)["asymptotic"]      # oscillating
    assert not richardson([1.0, 1.1, 1.3], 2.0)["asymptotic"]      # differences grow
    # differences that barely shrink (order 0.03, as the P1-P1 volume defect's on the
    # committed ladder): no extrapolation
    assert not richardson([0.0623, 0.0540, 0.0457 + 1e-4], 4 / 3)["asymptotic"]


def test_series_error_on_the_common_output_times():
    """A run sampled every 2 s against a reference every 1 s is compared at t = 0, 2, 4, ...,
    and NaN entries (no mechanics yet) are left out."""
    t_ref = np.arange(0.0, 11.0)
    ref = np.sin(t_ref) + 2.0
    t = np.arange(0.0, 11.0, 2.0)
    run = np.sin(t) + 2.0 + 0.01 * (1 + t)
    run[0], ref[0] = np.nan, np.nan
    common = t[1:]
    expected = (np.linalg.norm(0.01 * (1 + common))
                / np.linalg.norm(np.sin(common) + 2.0))
    assert abs(_series_l2(t, run, t_ref, ref) - expected) < 1e-14
    assert _series_l2(t, np.zeros_like(t), t_ref, np.zeros_like(t_ref)) is None


def test_conditioning_table_of_a_penalty_contact():
    """With p_max = K0 (d_tol - g_min), the overlap's relative change is the peak pressure's
    relative change, and two facing cylinders of radius R press over |y| < sqrt(R overlap):
    a strip 2 sqrt(R overlap) wide, so many facets of the given contact size."""
    K0, d_tol, R = 100.0, 0.02, 1.0
    pressures, sizes = (1.4, 1.7, 1.8), (0.143, 0.1, 0.07)
    levels = [{"smallest_gap": d_tol - p / K0, "peak_displacement": 0.85 + 0.01 * k,
               "peak_contact_pressure": p} for k, p in enumerate(pressures)]
    rows = conditioning(levels, [0.2] * 3, d_tol, R, contact_sizes=sizes)["levels"]
    for row, p, hc in zip(rows, pressures, sizes):
        assert abs(row["overlap_cm"] - p / K0) < 1e-15
        assert abs(row["overlap_change_rel"] - abs(p - 1.8) / 1.8) < 1e-12
        half = np.sqrt(R * p / K0)
        assert abs(row["pressed_half_width_cm"] - half) < 1e-15
        assert abs(row["contact_facets_across"] - 2 * half / hc) < 1e-12
    assert abs(rows[0]["peak_displacement_change_cm"] - 0.02) < 1e-12
    # without contact sizes: the ladder's own, CONTACT_RATIO x h
    ladder = conditioning(levels, [0.35, 0.25, 0.2], d_tol, R)["levels"]
    assert [r["contact_mesh_size_cm"] for r in ladder] == [0.25, 0.179, 0.143]


def test_presets_are_points_of_the_frontier():
    """``bench work-precision-coupled`` places the presets by their discretisation: coarse
    (and paper, the coarse mesh over another window) and medium are ladder points (the
    medium's contact facets are the ladder's 0.714 h), the full preset a point of its own,
    finer than every P1-P1 ladder level."""
    from parallel_gut.bench import work_precision_coupled as wp
    ladder = (*wp.POINTS, *wp.LAYERED, *wp.VARIED)
    presets = wp.preset_points(ladder)
    assert presets["coarse"] == presets["paper"] == ("P1-P1", 0.35)   # paper: its window only
    assert presets["medium"] == ("P1-P1", 0.2)
    assert presets["medium-contact"] == ("P1-P1", 0.2, 0, 0.1, 0.1, None)
    element, h, layers, _, contact, every = presets["full"]
    assert presets["full"] not in ladder and element == "P1-P1" and layers == 0
    assert h < min(p[1] for p in wp.POINTS if p[0] == "P1-P1")
    assert (contact, every) == (0.08, 2)


def _quantities(scale: float) -> dict:
    t = np.arange(170.0, 182.0)
    return {"t": t, "probe_displacement": {p: scale * np.sin(t) for p in ("paper_1", "paper_2")},
            "t_history": t, "contact_force": scale * (t - 169.0),
            "first_activation": np.array([171.0, 172.5, np.nan]), "window_s": [170.0, 181.0],
            "peak_displacement": 0.85 * scale, "smallest_gap": 0.01, "peak_contact_pressure":
            2.0 * scale, "peak_contact_force": 3.0, "wave_delay": 8.5, "volume_defect": 0.01}


def test_stored_reference_gives_the_same_errors(tmp_path, monkeypatch):
    """The reference's series stored in the JSON stand for its run (absent here): a run's
    errors against them are those against the run's own figures."""
    import json
    from parallel_gut.bench import work_precision_coupled as wp
    from parallel_gut.bench.coupled_convergence import errors
    from parallel_gut.io.output import clean_json
    monkeypatch.chdir(tmp_path)          # WORK holds no reference run
    ref, run = _quantities(1.0), _quantities(1.03)
    run["first_activation"] = np.array([171.2, 172.0, 173.0])
    # as the bench writes it: NaN (a probe never activated) becomes null
    previous = json.loads(json.dumps(clean_json({"reference_series": wp._series(ref)})))
    stored = wp._stored_reference(previous, wp.REFERENCE)
    assert errors(run, stored) == errors(run, ref)
    assert abs(errors(run, stored)["peak_displacement"] - 0.03) < 1e-12
    assert wp._stored_reference(None, wp.REFERENCE) is None
    # a JSON from before the series were stored: the scalars' errors from its reference's
    # values, the series' errors absent
    older = {"window_s": [170.0, 181.0], "runs": [
        {"reference": True, "values": {k: ref[k] for k in wp.SCALARS}}]}
    scalars = wp._stored_reference(older, wp.REFERENCE)
    assert "t" not in scalars
    assert {k: scalars[k] for k in wp.SCALARS} == {k: ref[k] for k in wp.SCALARS}


def test_merge_adds_the_presets_as_a_series_of_their_own():
    """Presets measured on another day are their own series (their wall times compare with
    each other's); an earlier presets series is replaced, the earlier runs are kept."""
    from parallel_gut.bench import work_precision_coupled as wp

    def run(h, every=10, reference=False, wall=1.0, kind="gmsh", presets=(), **extra):
        return {"element": "P1-P1", "mesh_size_cm": h, "wall_layers": 0, "zeta_factor": 0.1,
                "contact_mesh_size_cm": round(h * 0.714, 3), "mechanics_every": every,
                "reference": reference, "wall_s": wall, "kind": kind, "presets": list(presets),
                "values": {"peak_displacement": 0.85 * (1 + h) if not reference else 0.85,
                           **{k: 1.0 for k in wp.SCALARS if k != "peak_displacement"}},
                **extra}
    previous = {"date": "2026-12-20 10:00:00",
                "runs": [run(0.35, wall=8.0), run(0.25), run(0.2, reference=True),
                         run(0.35, wall=7.0, kind="preset", presets=("coarse",),
                             measured="2026-12-19")]}
    ref = {**previous["runs"][2]["values"], "peak_displacement": 0.85 * 1.001}
    new = [run(0.35, wall=20.0, presets=("coarse",), measured="2026-12-24"),
           run(0.12, every=2, kind="varied", presets=("full",), measured="2026-12-24")]
    merged = wp._merged(previous, new, ref)
    rows = [(r["mesh_size_cm"], r["wall_s"], r["kind"], r["measured"]) for r in merged["runs"]]
    earlier = "2026-12-20 10:00"
    assert rows == [(0.35, 8.0, "gmsh", earlier), (0.25, 1.0, "gmsh", earlier),
                    (0.2, 1.0, "gmsh", earlier), (0.35, 20.0, "preset", "2026-12-24"),
                    (0.12, 1.0, "preset", "2026-12-24")]
    assert [r["presets"] for r in merged["runs"]] == [[], [], [], ["coarse"], ["full"]]
    assert merged["reference_rerun_rel_diff"] is None
    # a rerun reference replaces the earlier one and is compared with it
    rerun = wp._merged(previous, [*new, run(0.2, reference=True, wall=2500.0)], ref)
    assert [r["wall_s"] for r in rerun["runs"] if r["reference"]] == [2500.0]
    assert abs(rerun["reference_rerun_rel_diff"]["peak_displacement"] - 1e-3) < 1e-12


def test_beta_for_the_paper_peak_is_interpolated_from_fresh_points():
    """bench calibration-beta: the beta whose mesentery peak is the paper's 0.85 cm, linear
    between the bracketing points run now; points kept from an earlier sweep are not used."""
    from parallel_gut.bench.calibration import beta_for_paper
    from parallel_gut.config import load
    default = load("mesentery", []).mechanics.activation.beta_l

    def point(case, peak, **extra):
        return {"case": case, "mesentery": {"peak_displacement_cm": peak}, **extra}
    # peak linear in beta: 0.80 cm at 0.45, slope 2 cm per unit beta
    peak = {b: 0.80 + 2.0 * (b - 0.45) for b in (0.45, default, 0.5)}
    points = [point("non-isochoric, beta 0.45", peak[0.45]),
              point("non-isochoric, beta 0.48 (default)", peak[default]),
              point("non-isochoric, beta 0.5", peak[0.5]),
              point("isochoric, beta 0.3", 0.85)]          # another law: not used
    est = beta_for_paper(points)
    assert abs(est["beta"] - 0.475) < 1e-12 and est["default_beta"] == default
    # with 0.45 and the default kept from an earlier sweep, one point is left: no bracket
    kept = [dict(p, kept_from="old.json") if "0.5" not in p["case"] else p for p in points]
    assert beta_for_paper(kept) is None
