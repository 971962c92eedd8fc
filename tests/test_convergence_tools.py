"""The error estimates of ``bench coupled-convergence`` on sequences with known answers."""
from __future__ import annotations

import numpy as np

from parallel_gut.bench.coupled_convergence import _series_l2, richardson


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
