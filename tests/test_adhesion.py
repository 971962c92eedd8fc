"""The adhesion syndrome (paper Sec. 4.5): zones placed from the geometry, an adhesion that
holds the facing walls together, and the pressure in the paper's convention."""
from __future__ import annotations

import csv

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from parallel_gut import config, simulation
from parallel_gut.io.probes import PointProbes
from parallel_gut.mechanics import Mechanics
from parallel_gut.mechanics import pressure as paper_p
from parallel_gut.mesh import ZONE_ID, build as build_domain


def _zone_centroids(domain, zone: int):
    """(volume, centroid) of the cells tagged ``zone`` on the x < 0 (limb A) and x > 0
    (limb B) sides, from the built mesh."""
    mesh = domain.mesh
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=domain.cell_tags)
    x = ufl.SpatialCoordinate(mesh)
    out = []
    for side in (ufl.lt(x[0], 0.0), ufl.gt(x[0], 0.0)):
        chi = ufl.conditional(side, 1.0, 0.0)
        vol = mesh.comm.allreduce(fem.assemble_scalar(fem.form(chi * dx(zone))), op=MPI.SUM)
        c = [mesh.comm.allreduce(fem.assemble_scalar(fem.form(chi * x[i] * dx(zone))),
                                 op=MPI.SUM) / vol for i in range(3)]
        out.append((vol, np.array(c)))
    return out


@pytest.mark.mpi
@pytest.mark.parametrize("spacing_cm", [2.03, 2.5])
def test_adhesion_bands_face_each_other(spacing_cm):
    """The scene's band (heights 3-5 cm on limb A and the facing part of limb B), meshed for
    two limb spacings: the two bands' centroids (from the tagged cells) lie at the same y
    within h/10 and at the middle of the band, and they hold equal volumes. (The arc
    lengths the scene used to hard-code put limb B's band 0.17 cm lower at spacing 2.03.)"""
    cfg = config.load("adhesion", [f"geometry.tube.limb_spacing_cm={spacing_cm}"])
    domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
    (vol_a, c_a), (vol_b, c_b) = _zone_centroids(domain, ZONE_ID["adhesion"])
    h = cfg.geometry.tube.contact_mesh_size_cm
    assert abs(c_a[1] - c_b[1]) < 0.1 * h
    assert abs(c_a[1] - 4.0) < 0.1 * h
    assert vol_a == pytest.approx(vol_b, rel=0.02)
    assert c_a[0] < 0 < c_b[0]


def _tied_rest_gaps(sets):
    """Rest gaps [cm] of the adhesion scene's tied contact points (gathered), and the
    contact facet size, for the scene with ``sets`` (mechanics and contact only)."""
    cfg = config.load("adhesion", ['scene.physics=["mechanics","contact"]', *sets])
    sim = simulation.build(cfg, MPI.COMM_WORLD)
    penalty = sim.contact.penalty       # its gaps: the reference search's, before any solve
    owned = penalty.Q.dofmap.index_map.size_local
    tied = sim.contact.bond.tied.x.array[:owned] > 0.5
    gaps = np.concatenate(MPI.COMM_WORLD.allgather(penalty.gap.x.array[:owned][tied]))
    return gaps, penalty.h


@pytest.mark.slow
@pytest.mark.mpi
def test_the_tied_strip_is_the_same_on_two_meshes():
    """The tie bridges the band's walls where they are within tie_gap_cm at rest, on any
    mesh: the widest tied rest gap, and the median, agree on the coarse mesh and on a finer
    one, and none exceeds tie_gap_cm. (Left to the search radius d_tol + 2 h, the strip
    narrowed with the mesh: rest gaps up to 0.42 cm at coarse, 0.30 cm at medium.)"""
    coarse, h_coarse = _tied_rest_gaps([])
    fine, h_fine = _tied_rest_gaps(["geometry.tube.mesh_size_cm=0.25",
                                    "geometry.tube.contact_mesh_size_cm=0.15"])
    tie_gap = config.load("adhesion", []).contact.tie_gap_cm
    assert h_fine < 0.7 * h_coarse
    assert 0.02 + 2 * h_fine < 0.9 * fine.max()     # beyond the mesh's own search radius
    assert max(coarse.max(), fine.max()) <= tie_gap
    # (the strip's edge is where the walls' normals stop opposing; 0.42 and 0.40 cm here,
    # 0.32 cm on the finer mesh before the tie had its own width)
    assert fine.max() == pytest.approx(coarse.max(), abs=0.04)
    assert np.median(fine) == pytest.approx(np.median(coarse), abs=0.04)


def _facing_motion(summary, rows_u):
    """The facing_A -> facing_B distance at the last output and at rest, and how far the two
    points slid along the walls (the change of B - A normal to its rest direction) [cm]."""
    probes = {p["name"]: np.array(p["point_cm"]) for p in summary["results"]["probes"]}
    rest = probes["facing_B"] - probes["facing_A"]
    now = rest + rows_u["facing_B"] - rows_u["facing_A"]
    across = rest / np.linalg.norm(rest)
    change = now - rest
    sliding = change - np.dot(change, across) * across
    return float(np.linalg.norm(now)), float(np.linalg.norm(rest)), float(np.linalg.norm(sliding))


def _run_contracting_limb(shared_tmp, name, adhesion: bool):
    """The adhesion scene's tube, mechanics and contact only, limb A contracting in y = 2-6
    (a prescribed activation): with or without the adhesion band."""
    cfg = config.load("adhesion", ["warmup.duration_s=0", "time.end_time_s=1.0",
                                   "time.output_interval_s=1.0", "output.lumen_probes=0"])
    cfg.scene.physics = ["mechanics", "contact"]
    pres = cfg.mechanics.prescribed
    pres.amplitude, pres.ramp_time_s = 1.0, 1.0
    pres.s_start_cm, pres.s_end_cm, pres.edge_cm = 2.0, 6.0, 1.0
    if not adhesion:
        cfg.geometry.zones = []
        cfg.contact.tie_zone = ""
    out = str(shared_tmp / name)
    summary = simulation.run_scene(cfg, out, MPI.COMM_WORLD)
    rows = None
    if MPI.COMM_WORLD.rank == 0:
        with open(f"{out}/probes.csv") as fh:
            rows = list(csv.DictReader(fh))
    rows = MPI.COMM_WORLD.bcast(rows, root=0)
    last = {n: np.array([float(rows[-1][f"{n}.u_{c}"]) for c in "xyz"])
            for n in ("facing_A", "facing_B")}
    return summary, _facing_motion(summary, last)


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.mpi(min_size=2)
def test_adhesion_tie_one_and_two_ranks_agree():
    """The adhesion scene's mechanics, limb A contracting in y = 2-6 cm against the tied
    band, solved once on one rank and on two: the tied and pressed point counts, the band's
    largest contact pressure and the facing mid-wall displacement agree (the reference
    pairing that sets the tie is gathered, so the partition may change only round-off)."""
    sets = ["scene.physics=['mechanics','contact']", "mechanics.prescribed.s_start_cm=2.0",
            "mechanics.prescribed.s_end_cm=6.0", "mechanics.prescribed.amplitude=1.0",
            "mechanics.prescribed.ramp_time_s=1.0", "output.fields=false",
            "mechanics.newton_rtol=1e-9"]   # compared to 1e-6: Newton well below it
    out = {}
    for name, comm in (("serial", MPI.COMM_SELF), ("parallel", MPI.COMM_WORLD)):
        cfg = config.load("adhesion", sets)
        sim = simulation.build(cfg, comm)
        sim.mechanics.set_prescribed_activation(1.0)
        sim.mechanics.solve()
        stats = sim.contact.stats()
        facing = np.array([next(p.point_cm for p in cfg.output.probes if p.name == "facing_A")])
        probes = PointProbes(sim.domain.mesh, facing, ["facing_A"])
        sim.mechanics.update_outputs()
        out[name] = (stats["tied_points"], stats["active_points"], stats["max_pressure_kPa"],
                     probes.evaluate(sim.mechanics.displacement_out)[0])
    (t1, a1, p1, u1), (t2, a2, p2, u2) = out["serial"], out["parallel"]
    assert t1 == t2 and t1 > 20 and a1 == a2
    assert p2 == pytest.approx(p1, rel=1e-6)
    assert np.linalg.norm(u1) > 1e-3
    assert np.allclose(u1, u2, rtol=1e-6, atol=1e-8)


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.mpi
def test_adhesion_band_stays_in_contact_while_healthy_walls_separate(mpi_tmp_path):
    """Limb A contracts in y = 2-6 cm. Without adhesion its facing wall pulls away from limb
    B (the rest gap 0.03 cm opens and never closes below d_tol) and slides along it; with the
    adhesion band in y = 3-5 the facing walls are pressed together at every coupled output,
    and the distance between the facing mid-wall points changes, and they slide, by at most
    20 % of the healthy amounts (a tie along the closest point's normal alone let them slide
    by about half)."""
    healthy, (d_h, d0, slide_h) = _run_contracting_limb(mpi_tmp_path, "healthy", adhesion=False)
    adhered, (d_a, _, slide_a) = _run_contracting_limb(mpi_tmp_path, "adhesion", adhesion=True)
    zh, za = healthy["results"]["zones"], adhered["results"]["zones"]
    assert set(zh) == {"healthy"} and set(za) == {"healthy", "adhesion"}
    assert zh["healthy"]["contact_fraction"] == 0.0
    assert d_h - d0 > 0.02                       # the healthy walls separate
    assert slide_h > 0.02                        # ... and slide
    assert za["adhesion"]["contact_fraction"] == 1.0
    assert za["adhesion"]["mean_contact_pressure_kPa"] > 0.0
    assert abs(d_a - d0) <= 0.2 * abs(d_h - d0)
    assert slide_a <= 0.2 * slide_h
    assert adhered["results"]["max_penetration_over_h"] <= 0.01


@pytest.mark.mpi
def test_stress_free_wall_has_the_papers_pressure_2mu_in_every_zone():
    """An unloaded, unactivated slab with all four zones: the state u = 0, p = 0 solves the
    mechanics (zero residual: our p vanishes in a stress-free wall), and the printed pressure
    is the paper's, p + 2 mu, which for the paper's energy mu (I1 - 3) - p (J - 1) is the
    multiplier that makes P = 2 mu F - p J F^-T vanish at F = I: 2 mu of each zone."""
    zones = [config.Zone("pre_strangulation", 1.0, 2.0), config.Zone("strangulation", 2.0, 3.0),
             config.Zone("adhesion", 3.0, 4.0)]
    gcfg = config.GeometryConfig(kind="slab", slab=config.SlabGeometry(
        length_cm=5.0, width_cm=0.5, cells_along=10, cells_across=1), zones=zones)
    domain = build_domain(gcfg, MPI.COMM_WORLD)
    mcfg = config.MechanicsConfig()
    mcfg.linear_solver = "direct"
    mech = Mechanics(domain, mcfg)
    b = fem.petsc.assemble_vector(fem.form(mech.forms.residual))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    assert b.norm() < 1e-12
    mech.update_outputs()
    s_mid = np.array([0.5, 1.5, 2.5, 3.5])
    points = np.column_stack([s_mid, np.full(4, 0.1), np.full(4, 0.1)])
    probes = PointProbes(domain.mesh, points, [f"z{i}" for i in range(4)])
    printed = paper_p.paper_pressure_at(probes, mech)[:, 0]
    table = mcfg.material
    expected = [2 * getattr(table, k).mu_kPa for k in
                ("healthy", "pre_strangulation", "strangulation", "adhesion")]
    assert np.allclose(printed, expected, rtol=0, atol=1e-12)
    assert len(set(expected)) == 4      # the four zones really differ


@pytest.mark.mpi
def test_non_contractile_zone_develops_no_active_strain():
    """ZoneMaterial.contractility scales the law's strains node by node: with the adhesion
    zone's set to 0 and a uniform prescribed activation, gamma_l and gamma_c vanish on every
    node whose cells are all tagged adhesion (the cell tags are built independently of the
    nodal zone lookup) and equal the law on every node that touches no adhesion cell."""
    from parallel_gut.mechanics.activation import ActivationState, activation_strains
    cfg = config.load("adhesion", ["mechanics.material.adhesion.contractility=0.0"])
    domain = build_domain(cfg.geometry, MPI.COMM_WORLD)
    state = ActivationState(domain, cfg.mechanics)
    pres = cfg.mechanics.prescribed
    pres.amplitude, pres.ramp_time_s, pres.s_start_cm, pres.s_end_cm = 1.0, 1.0, 0.0, 1e9
    state.set_prescribed(1.0)
    state.apply(1.0)
    law_l, law_c = activation_strains(np.array([1.0]), cfg.mechanics.activation)
    assert law_l[0] < 0 and law_c[0] < 0
    dofmap = state.P1.dofmap
    tags = domain.cell_tags
    band = tags.indices[tags.values == ZONE_ID["adhesion"]]
    other = tags.indices[tags.values != ZONE_ID["adhesion"]]
    band_nodes = np.unique(np.concatenate([dofmap.cell_dofs(c) for c in band])) \
        if len(band) else np.zeros(0, int)
    other_nodes = np.unique(np.concatenate([dofmap.cell_dofs(c) for c in other]))
    free = np.setdiff1d(other_nodes, band_nodes)
    inner = np.setdiff1d(band_nodes, other_nodes)
    assert MPI.COMM_WORLD.allreduce(len(inner), op=MPI.SUM) > 0
    assert np.all(state.gamma_l.x.array[inner] == 0.0)
    assert np.all(state.gamma_c.x.array[inner] == 0.0)
    assert np.allclose(state.gamma_l.x.array[free], law_l[0], rtol=1e-14)
    assert np.allclose(state.gamma_c.x.array[free], law_c[0], rtol=1e-14)


def test_facing_motion_is_a_range_split_across_and_along_the_walls():
    """The findings' facing-wall figures from a known motion: wall B oscillates across the gap by
    +-a and slides along the tube by +-b while wall A stands, the window starting mid-swing;
    the ranges are 2a across, 2b along (the largest sliding), and the distance's range is that of |B - A| (not
    the largest change from the first output, which would be a + b-ish here)."""
    from parallel_gut.post import findings
    a, b, gap = 0.02, 0.3, 0.33
    t = np.linspace(0.0, 10.0, 401)
    phase = 2 * np.pi * t / 5.0 + 0.7
    uB = np.stack([a * np.sin(phase), b * np.sin(phase + 1.0), 0 * t], axis=1)
    columns = ["t_s"] + [f"{n}.u_{c}" for n in ("facing_A", "facing_B") for c in "xyz"]
    data = np.column_stack([t, np.zeros((len(t), 3)), uB])
    probes = [{"name": "facing_A", "point_cm": [-gap / 2, 4.0, 0.0]},
              {"name": "facing_B", "point_cm": [gap / 2, 4.0, 0.0]}]
    run = {"summary": {"results": {"probes": probes}}, "columns": columns, "data": data}
    motion = findings.facing_motion(run)
    rel = np.array([gap, 0.0, 0.0]) + uB
    assert motion["across"] == pytest.approx(np.ptp(rel[:, 0]), rel=1e-12)
    assert motion["across"] == pytest.approx(2 * a, rel=1e-3)
    assert motion["along"] == pytest.approx(2 * b, rel=1e-3)
    assert motion["distance"] == pytest.approx(np.ptp(np.linalg.norm(rel, axis=1)), rel=1e-12)
