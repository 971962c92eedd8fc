"""The mechanics-activation scene: circumferential contraction pulls the wall inwards in the
activated band, the response grows with the ramp, P1 fields are written."""
from __future__ import annotations

import csv

import numpy as np
import pytest
from mpi4py import MPI

from parallel_gut import config
from parallel_gut import simulation


@pytest.mark.slow
@pytest.mark.mpi
def test_mechanics_activation_scene(mpi_tmp_path):
    cfg = config.load("mechanics-activation", ["time.end_time_s=2.0", "time.output_interval_s=1.0",
                                               "output.format=xdmf"])   # also on dolfinx 0.9
    out = str(mpi_tmp_path / "run")
    summary = simulation.run_scene(cfg, out, MPI.COMM_WORLD)
    history = summary["results"]["mechanics"]["history"]
    assert [h["t_s"] for h in history] == [0.0, 1.0, 2.0]
    assert history[0]["max_displacement_cm"] == 0.0
    umax = [h["max_displacement_cm"] for h in history]
    assert 0 < umax[1] < umax[2]                       # more activation, more deformation
    assert summary["results"]["mechanics"]["cutbacks"] == 0
    if MPI.COMM_WORLD.rank == 0:
        with open(f"{out}/probes.csv") as fh:
            rows = list(csv.DictReader(fh))
        # Probes sit at mid-wall on the +z side (theta = 0): radially inward is -z.
        band = cfg.mechanics.prescribed
        inside = [p for p in summary["results"]["probes"]
                  if band.s_start_cm < p["s_cm"] < band.s_end_cm]
        assert inside
        for p in inside:
            assert float(rows[-1][f"{p['name']}.u_z"]) < -1e-3
        xdmf = open(f"{out}/fields.xdmf").read()
        assert xdmf.count('Attribute Name="displacement"') == 3
        assert xdmf.count('Attribute Name="pressure"') == 3
    assert np.isfinite(summary["results"]["mechanics"]["krylov_its_per_newton"])
