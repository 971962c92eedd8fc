"""Hertz-type benchmark: a coarse run against the analytic line contact."""
import json

import numpy as np
import pytest
from mpi4py import MPI

from parallel_gut import config
from parallel_gut.verification import hertz
from parallel_gut import simulation


def test_hertz_formulas_are_consistent():
    """p0 = 2P/(pi a) means the elliptic pressure integrates to the load; a^2 = 4PR/(pi E*)
    is Johnson's (4.43) rewritten with the curvature 1/R."""
    a, p0 = hertz.hertz_line_contact(150.0, 5.0 / 3.0, 7000.0)
    x = np.linspace(-a, a, 200001)
    trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy 2 renamed it
    assert trapezoid(hertz.hertz_pressure(x, a, p0), x) == pytest.approx(150.0, rel=1e-6)
    assert a ** 2 == pytest.approx(4 * 150.0 * (5.0 / 3.0) / (np.pi * 7000.0))
    E_star = hertz.effective_modulus(7000.0, 0.3, 70000.0, 0.45)
    assert 1 / E_star == pytest.approx(0.91 / 7000.0 + 0.7975 / 70000.0)


@pytest.mark.slow
@pytest.mark.mpi
def test_coarse_hertz_run_lands_near_the_analytic_pressure(mpi_tmp_path):
    """h = 0.06 cm (about 4 contact facets across the half-width), augmented Lagrangian.
    Stated bounds: p0 within 6 % of Hertz at the measured load, the half-width within one
    facet, the largest penetration below 1 % of h; the contact forces balance the load.
    (The peak nodal pressure of so coarse a mesh depends on where the nodes fall: 2.0-3.5 %
    over four gmsh size-field variants at h = 0.06, 1-8 % at h = 0.1.)"""
    comm = MPI.COMM_WORLD
    out = str(mpi_tmp_path / "hertz")
    h = 0.06
    cfg = config.load("hertz", [f"hertz.mesh_size_contact_cm={h}", "contact.update=step"])
    summary = simulation.run_scene(cfg, out, comm)
    if comm.rank == 0:
        r = summary["results"]
        assert r["p0_rel_error"] <= 0.06
        assert abs(r["a_cm"] - r["hertz"]["a_cm"]) <= h
        assert r["max_penetration_over_h"] <= 0.01
        upper, lower = r["contact"]["contact_force"]
        assert upper[1] == pytest.approx(r["load"], rel=1e-6)  # upper body in equilibrium
        # each surface's force comes from its own gaps (two half-passes): action = reaction
        # only up to discretisation error (0.2-1.8 % measured for h = 0.0075-0.06)
        assert lower[1] == pytest.approx(-r["load"], rel=0.02)
        # the foundation only moves once the gap has closed
        steps = r["steps"]
        assert steps[0]["foundation_uy_cm"] == 0.0 and steps[-1]["foundation_uy_cm"] < 0.0
        saved = json.loads((mpi_tmp_path / "hertz" / "hertz.json").read_text())
        assert saved["p0_rel_error"] == pytest.approx(r["p0_rel_error"])
        assert (mpi_tmp_path / "hertz" / "hertz.png").stat().st_size > 0
