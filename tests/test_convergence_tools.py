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
