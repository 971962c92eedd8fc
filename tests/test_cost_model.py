"""The cost model's calibration inverts its model: runs synthesised from known costs (per dof
and Newton iteration, per Krylov iteration, Krylov growth per doubling of dofs, 2-rank
overhead, set-up) give those costs back, and a load factor on the wall times changes
nothing."""
import math

import pytest

from parallel_gut.bench import cost_model as cm

TRUE = {"a": 2e-5, "b": 7e-7, "growth": 1.15, "k0": 18.0, "w": 0.8, "s0": 0.5, "s1": 4e-5}


def _synthetic_run(ranks, dofs, cells, solves, load, newton_per_solve=3.5):
    """The record a run would leave had it cost exactly TRUE, with every phase ``load``
    times longer."""
    newton = solves * newton_per_solve
    k = TRUE["k0"] * TRUE["growth"] ** math.log2(dofs / 15000)
    eff = 1.0 if ranks == 1 else 1 / (1 + TRUE["w"] * math.sqrt(ranks - 1)
                                      * (dofs / ranks) ** (-1 / 3))
    t_krylov = newton * k * dofs * TRUE["b"] / ranks / eff
    t_mech = t_krylov + newton * dofs * TRUE["a"] / ranks / eff
    eff_cells = 1.0 if ranks == 1 else 1 / (1 + TRUE["w"] * (cells / ranks) ** (-1 / 3))
    t_setup = TRUE["s0"] + TRUE["s1"] * cells / ranks / eff_cells
    summary = {"cells": cells, "vertices": dofs // 4, "ep_dofs": 0, "mechanics_dofs": dofs,
               "ep_steps": 0, "outputs": solves, "newton": newton, "krylov": newton * k,
               "mech_solves": solves, "contact_points": None, "contact_updates": 0,
               "peak_displacement_cm": 0.3, "peak_rss_MiB": 250.0}
    times = {"t_total": t_setup + t_mech, "t_setup": t_setup, "t_warmup": 0.0, "t_ep": 0.0,
             "t_mechanics": t_mech, "t_krylov": t_krylov, "t_output": 0.0, "t_contact": 0.0}
    # what a shared machine shows: every phase `load` times longer
    summary.update({key: load * value for key, value in times.items()})
    return {"ranks": ranks, "load": load, "summary": summary}


def test_calibration_recovers_the_costs_it_was_made_from():
    runs = {"mechanics-1": _synthetic_run(1, 15000, 11000, 4, load=3.0),
            "mechanics-2": _synthetic_run(2, 15000, 11000, 4, load=6.5),
            "mechanics-h025-1": _synthetic_run(1, 40000, 30000, 4, load=2.0)}
    p = cm.calibrate(runs)
    assert p["a"] == pytest.approx(TRUE["a"], rel=1e-9)
    assert p["b"] == pytest.approx(TRUE["b"], rel=1e-9)
    assert p["krylov_growth"] == pytest.approx(TRUE["growth"], rel=1e-9)
    assert p["w_mech"] == pytest.approx(TRUE["w"], rel=1e-9)
    assert p["setup_fixed_s"] == pytest.approx(TRUE["s0"], rel=1e-9)
    assert p["setup_per_cell"] == pytest.approx(TRUE["s1"], rel=1e-9)
    # ... and predicts a run it was not calibrated on: 8x the dofs on 2 ranks
    big = _synthetic_run(2, 120000, 88000, 4, load=1.0)["summary"]
    t = cm.predict(p, ranks=2, cells=88000, mechanics_dofs=120000, mech_solves=4)
    assert t["mechanics"] == pytest.approx(big["t_mechanics"], rel=1e-9)
    assert t["newton"] == pytest.approx(big["newton"]) and t["krylov"] == pytest.approx(
        big["krylov"])
