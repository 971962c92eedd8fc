"""The size of a scene's mesh and its memory, estimated from the configuration before meshing.

:func:`estimate_cells` counts the cells from the geometry keys alone: exactly for the slab
(6 tetrahedra per box), and for the U-tube and the Hertz bodies by integrating the element
size the mesher is given -- for the tube, :func:`parallel_gut.mesh.u_tube.contact_size_field`,
the same statement of the size field that sets gmsh's background field, on the tube's own
centreline -- with a factor calibrated on gmsh meshes. :func:`check_memory` turns the count
into memory (measured bytes per cell of the scene's models) and refuses, before meshing, a
mesh that would not fit in the memory of the hosts the run is on, naming the keys to change
(:func:`mesh_keys`). ``mesh/refine.py`` sizes a weak-scaling mesh ladder with the same count.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from parallel_gut.config.schema import Config, ConfigError
from parallel_gut.mesh.layered_u_tube import grid
from parallel_gut.mesh.u_tube import (contact_size_field, section_breaks, strip_half_angle_rad,
                                     tube_centreline)

#: Cells per unit of the size integral of :func:`estimate_cells` (U-tube). Calibrated on 22
#: gmsh meshes (the 10 cached ones in meshes/ and 12 more; mesh sizes 0.1-1 cm, contact
#: sizes 0.08-0.8 cm, radii 0.5-2 cm, walls 0.1-1.2 cm, limbs 2-16 cm, U and neck): actual
#: counts are 1.0-1.4 times the estimate (4.5 is the smallest ratio, so the estimate is low).
TUBE_CELLS_PER_UNIT = 4.5
#: Triangles per unit of the Hertz size integral (equilateral: 2.31; gmsh measured 2.4).
HERTZ_CELLS_PER_UNIT = 2.3
#: Peak resident memory per cell, from the peak RSS in summary.json of 1-rank runs of two
#: mesh sizes each (dolfinx 0.5.2, PETSc 3.18; tube meshes 0.25 and 0.15 cm, 15662 and 64913
#: cells): EP (ep-tube, 180 -> 283 MiB) 2.1 KiB per cell; mechanics P1-P1 with the
#: fieldsplit solver (mechanics-activation, 274 -> 571 MiB) 6.2 KiB; with the direct solver
#: 8.3 KiB at 64913 cells (MUMPS fill-in grows faster than the mesh: x1.3 there, more on
#: finer meshes); P2-P1 with fieldsplit 54 KiB at 15662 cells (1012 MiB: x8.8); the 2-D Hertz
#: scene (2705 -> 38991 triangles: 217 -> 327 MiB, /usr/bin/time) 3.1 KiB. A run's
#: baseline (ep-cable, 2400 cells: 118 MiB) is ~110 MiB per rank. All rounded down: a mesh
#: is refused only when even this low estimate cannot fit.
BYTES_PER_CELL = {"ep": 2048, "mechanics": 6144, "hertz": 3072}
MECHANICS_FACTOR = {"P2-P1": 8.0, "direct": 1.3}
BASE_BYTES_PER_RANK = 110 * 2**20


def _tube_size_integral(geometry, n_s: int = 1200, n_r: int = 8, n_theta: int = 96) -> float:
    """int dV / (h^2 min(h, 0.6 w)) over the wall, h(x) the size field of mesh/u_tube.py
    (:func:`~parallel_gut.mesh.u_tube.contact_size_field`) at the distance of x from the
    contact strips (the facing strips of the straight limbs). min(h, 0.6 w): a wall thinner
    than the cells is still a layer of cells (tets ~ area / h^2)."""
    tube = geometry.tube
    r_out, w = tube.outer_radius_cm, tube.wall_thickness_cm
    sizes = contact_size_field(tube)
    alpha = strip_half_angle_rad(tube)
    total, limb = tube_centreline(geometry).length, tube.limb_length_cm
    s = (np.arange(n_s) + 0.5) / n_s * total
    r = r_out - w + (np.arange(n_r) + 0.5) / n_r * w
    theta = (np.arange(n_theta) + 0.5) / n_theta * 2 * math.pi
    # distance along s from the straight limb (limb A: s < L, limb B: s > total - L) ...
    ds = np.where(s < 0.5 * total, np.maximum(0.0, s - limb), np.maximum(0.0, total - limb - s))
    # ... and within the cross-section from the strip r = r_out, |theta - pi/2| <= alpha
    R, dth = np.meshgrid(r, np.abs(np.angle(np.exp(1j * (theta - 0.5 * math.pi)))),
                         indexing="ij")
    chord = np.sqrt(np.maximum(R**2 + r_out**2 - 2 * R * r_out * np.cos(dth - alpha), 0.0))
    d_perp = np.where(dth <= alpha, r_out - R, chord)
    d = np.sqrt(ds[:, None, None] ** 2 + d_perp[None] ** 2)
    size = sizes.size_at(d)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        dV = (w / n_r) * (2 * math.pi / n_theta) * (total / n_s) * R[None]
        return float(np.sum(dV / (size**2 * np.minimum(size, 0.6 * w))))


def _hertz_size_integral(hertz, n_d: int = 1500, n_phi: int = 720) -> float:
    """int dA / h^2 over the two bodies of mesh/hertz.py, in polar coordinates about the
    refinement centre (0, 1.05), h(d) = min(far, max(contact, contact + (far - contact)
    (d - r) / r)) (its MathEval background field)."""
    hc, hf, r = hertz.mesh_size_contact_cm, hertz.mesh_size_far_cm, hertz.refine_radius_cm
    d_end = 3.0                                      # beyond the farthest corner (2.25)
    edges = np.unique(np.concatenate([np.linspace(0, d_end, n_d),
                                      np.linspace(0, min(2 * r, d_end), 200)]))
    d = 0.5 * (edges[1:] + edges[:-1])
    dd = np.diff(edges)
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * math.pi
    x = d[:, None] * np.cos(phi)[None]
    y = 1.05 + d[:, None] * np.sin(phi)[None]
    inside = (((np.abs(x) <= 2) & (y >= 0) & (y <= 1))
              | ((np.abs(x) <= 1) & (y >= 1.1 + 0.3 * x**2) & (y <= 2)))
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        size = np.minimum(hf, np.maximum(hc, hc + (hf - hc) * (d - r) / r))
        weight = d * dd * (2 * math.pi / n_phi) / size**2
        return float(np.sum(inside * weight[:, None]))


def estimate_cells(cfg: Config) -> float:
    """Cells of the scene's mesh, from the geometry keys alone (before meshing; a float,
    possibly inf). Slab: exact (6 tetrahedra per box). U-tube, Hertz: the calibrated size
    integrals above (low estimates)."""
    if "hertz" in cfg.scene.physics:
        return HERTZ_CELLS_PER_UNIT * _hertz_size_integral(cfg.hertz)
    refined = 8.0 ** cfg.geometry.refinements      # mesh/refine.py: x8 cells each
    if cfg.geometry.kind == "slab":
        slab = cfg.geometry.slab
        return refined * 6.0 * slab.cells_along * slab.cells_across**2
    if cfg.geometry.tube.wall_layers:               # structured: the exact count
        line = tube_centreline(cfg.geometry)
        return refined * grid(cfg.geometry, line, section_breaks(cfg.geometry, line)).cells
    return refined * TUBE_CELLS_PER_UNIT * _tube_size_integral(cfg.geometry)


def mesh_keys(cfg: Config) -> list[str]:
    """The keys that set the size of the scene's mesh."""
    if "hertz" in cfg.scene.physics:
        return ["hertz.mesh_size_contact_cm", "hertz.mesh_size_far_cm",
                "hertz.refine_radius_cm"]
    if cfg.geometry.kind == "slab":
        return ["geometry.slab.cells_along", "geometry.slab.cells_across",
                "geometry.refinements"]
    return ["geometry.tube.mesh_size_cm", "geometry.tube.contact_mesh_size_cm",
            "geometry.tube.limb_length_cm", "geometry.refinements"] + \
        (["geometry.tube.wall_layers"] if cfg.geometry.tube.wall_layers else [])


def bytes_per_cell(cfg: Config) -> tuple[float, str]:
    """Assumed peak memory per cell of the scene's models, and what it covers."""
    physics = set(cfg.scene.physics)
    if "hertz" in physics:
        return BYTES_PER_CELL["hertz"], "hertz"
    total, parts = 0.0, []
    if "ep" in physics:
        total += BYTES_PER_CELL["ep"]
        parts.append("ep")
    if "mechanics" in physics:
        mech = cfg.mechanics
        factor = MECHANICS_FACTOR["P2-P1"] if mech.element == "P2-P1" else 1.0
        factor *= MECHANICS_FACTOR["direct"] if mech.linear_solver == "direct" else 1.0
        total += BYTES_PER_CELL["mechanics"] * factor
        parts.append(f"mechanics {mech.element} {mech.linear_solver}")
    return total, " + ".join(parts)


def _host_memory_bytes() -> float:
    """Physical memory of this host, or the cgroup's limit (a batch job's) if lower."""
    try:
        total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):      # pragma: no cover (not Linux)
        return math.inf
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, float(text))
    return total


def check_memory(cfg: Config, comm=None) -> dict:
    """Refuse a mesh whose estimated memory exceeds the memory of the hosts the run is on
    (collective over ``comm``: every rank gets the same answer). Returns the estimate.
    Raises :class:`~parallel_gut.config.ConfigError` (one error line, exit 2) naming the
    keys that set the mesh's size."""
    import socket
    cells = estimate_cells(cfg)
    per_cell, covers = bytes_per_cell(cfg)
    ranks = comm.size if comm is not None else 1
    me = (socket.gethostname(), _host_memory_bytes())
    hosts = comm.allgather(me) if comm is not None else [me]
    per_rank = BASE_BYTES_PER_RANK + cells * per_cell / ranks
    need, memory = {}, {}
    for host, mem in hosts:
        need[host] = need.get(host, 0.0) + per_rank
        memory[host] = min(memory.get(host, math.inf), mem)
    worst = max(need, key=lambda h: need[h] / memory[h])
    estimate = {"cells": cells, "bytes_per_cell": per_cell, "bytes_per_rank": per_rank,
                "host_bytes": memory[worst]}
    if not need[worst] <= memory[worst]:             # inf and NaN fail too
        gib = 2.0**30
        raise ConfigError(
            f"{', '.join(mesh_keys(cfg))}: the mesh would have about {cells:.2g} cells "
            f"(estimated before meshing), about {need[worst] / gib:.3g} GiB on host "
            f"{worst} ({per_cell / 1024:.1f} KiB per cell for {covers}, "
            f"{BASE_BYTES_PER_RANK / 2**20:.0f} MiB per rank, {ranks} rank(s)), which has "
            f"{memory[worst] / gib:.3g} GiB: coarsen the mesh (or make it smaller) or spread "
            "the run over more hosts")
    return estimate
