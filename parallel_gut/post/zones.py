"""Per-zone results of a run: ``summary.json`` ``results.zones.<zone>`` (paper Sec. 4.4, 4.5).

For every tissue zone present in the mesh (healthy, pre_strangulation, strangulation,
adhesion) the recorder hands each output to :class:`ZoneResults`, which keeps

* ``peak_displacement_cm``: max |u| over the zone's mesh nodes and the outputs;
* ``contact_fraction``: the share of the coupled outputs (outputs after the first mechanics
  solve) at which some contact point of the zone carries contact pressure (p > 0);
* ``mean_contact_pressure_kPa`` / ``max_contact_pressure_kPa``: the mean and the largest
  pressure over the zone's pressed contact points (p > 0) of those outputs;
* ``contact_pressure_variation``: how constant the zone's contact pressure is: the standard
  deviation over the outputs with contact of the zone's mean contact pressure, divided by
  its mean (0: constant; the hernia's closed lumen and the adhesion band, paper Sec. 4.4, 4.5);
* ``first_activation_s``: the earliest upward threshold crossing of u_s in the zone (the
  coupled window's, as the probes' ``first_activation_s``).

A point belongs to the zone of its reference position's arc length s (the cell tags'
zones, :meth:`parallel_gut.mesh.domain.Domain.zone_of_s`). The contact data are the points
each contact model lists by ``surface_data(i)``, i < ``n_surfaces`` (reference position
``X``, ``pressure``): SelfContact's two walls, or every pair of a ContactPairs (the hernia's
lumen pair included), so a second pair needs nothing here.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from parallel_gut.mesh.tags import ZONE_ID

ZONE_NAMES = {v: k for k, v in ZONE_ID.items()}


def zones_present(domain) -> list[int]:
    """The zone ids with cells anywhere (collective)."""
    tags = domain.cell_tags
    local = np.zeros(max(ZONE_ID.values()) + 1, dtype=np.int64)
    if tags is not None:
        n_owned = domain.mesh.topology.index_map(domain.mesh.topology.dim).size_local
        owned = tags.values[tags.indices < n_owned]
        local += np.bincount(owned, minlength=len(local))[:len(local)]
    else:  # untagged domains are one healthy zone
        local[ZONE_ID["healthy"]] = 1
    total = np.empty_like(local)
    domain.comm.Allreduce(local, total, op=MPI.SUM)
    return [z for z in sorted(ZONE_ID.values()) if total[z] > 0]


class ZoneResults:
    """The per-zone series of one run (see the module docstring); every call collective."""

    def __init__(self, domain, mechanics=None, contacts=()):
        self.domain, self.comm = domain, domain.comm
        self.mechanics = mechanics
        self.contacts = [c for c in contacts if c is not None]
        self.ids = zones_present(domain)
        n = max(ZONE_ID.values()) + 1
        self.peak_u = np.zeros(n)
        self.coupled_outputs = 0
        self.contact_outputs = np.zeros(n, dtype=np.int64)
        self.pressure_sum = np.zeros(n)
        self.pressure_count = np.zeros(n, dtype=np.int64)
        self.pressure_max = np.zeros(n)
        self.pressure_series = []    # per coupled output: each zone's mean contact pressure
        self._node_zone = None
        self._point_zone = {}
        if mechanics is not None:
            V = mechanics.displacement.function_space
            n_owned = V.dofmap.index_map.size_local
            self._node_zone = domain.zone_of_points(V.tabulate_dof_coordinates()[:n_owned])

    def record(self, coupled: bool) -> None:
        """Sample the current state (an output time); ``coupled``: a mechanics solve has
        happened (the state before the first one is not a coupled output)."""
        if self.mechanics is None:
            return
        n = len(self.peak_u)
        u = self.mechanics.displacement.x.array.reshape(-1, 3)[: len(self._node_zone)]
        mag = np.linalg.norm(u, axis=1)
        local = np.zeros(n)
        np.maximum.at(local, self._node_zone, mag)
        glob = np.empty_like(local)
        self.comm.Allreduce(local, glob, op=MPI.MAX)
        self.peak_u = np.maximum(self.peak_u, glob)
        if not coupled:
            return
        self.coupled_outputs += 1
        sums, counts, peaks = np.zeros(n), np.zeros(n, dtype=np.int64), np.zeros(n)
        for key, data in self._contact_points():
            zone = self._point_zone.get(key)
            if zone is None:
                zone = self._point_zone[key] = self.domain.zone_of_points(data["X"])
            pressed = data["pressure"] > 0.0
            np.add.at(sums, zone[pressed], data["pressure"][pressed])
            np.add.at(counts, zone[pressed], 1)
            np.maximum.at(peaks, zone[pressed], data["pressure"][pressed])
        g_sums, g_counts, g_peaks = np.empty_like(sums), np.empty_like(counts), np.empty_like(peaks)
        self.comm.Allreduce(sums, g_sums, op=MPI.SUM)
        self.comm.Allreduce(counts, g_counts, op=MPI.SUM)
        self.comm.Allreduce(peaks, g_peaks, op=MPI.MAX)
        self.contact_outputs += g_counts > 0
        self.pressure_series.append(np.where(g_counts > 0, g_sums / np.maximum(g_counts, 1),
                                             np.nan))
        self.pressure_sum += g_sums
        self.pressure_count += g_counts
        self.pressure_max = np.maximum(self.pressure_max, g_peaks)

    def _contact_points(self):
        for i, contact in enumerate(self.contacts):
            for s in range(contact.n_surfaces):
                yield (i, s), contact.surface_data(s)

    def _variation(self, zone: int):
        """std / mean over the outputs with contact of the zone's mean contact pressure
        (None: fewer than two such outputs)."""
        series = np.array([p[zone] for p in self.pressure_series])
        series = series[np.isfinite(series)]
        if len(series) < 2 or series.mean() <= 0.0:
            return None
        return float(series.std() / series.mean())

    def results(self, activation_times=None, ep_space=None) -> dict:
        """``{zone name: {...}}`` for the zones present; ``activation_times`` the EP's owned
        nodal first crossings (NaN: none) on ``ep_space``'s owned nodes."""
        first = np.full(len(self.peak_u), np.inf)
        if activation_times is not None:
            n_owned = len(activation_times)
            zone = self.domain.zone_of_points(ep_space.tabulate_dof_coordinates()[:n_owned])
            ok = np.isfinite(activation_times)
            np.minimum.at(first, zone[ok], activation_times[ok])
            glob = np.empty_like(first)
            self.comm.Allreduce(first, glob, op=MPI.MIN)
            first = glob
        out = {}
        for z in self.ids:
            entry = {"peak_displacement_cm": float(self.peak_u[z]) if self.mechanics else None}
            if self.contacts:
                entry.update(
                    contact_fraction=float(self.contact_outputs[z] / self.coupled_outputs)
                    if self.coupled_outputs else None,
                    mean_contact_pressure_kPa=float(self.pressure_sum[z] / self.pressure_count[z])
                    if self.pressure_count[z] else 0.0,
                    max_contact_pressure_kPa=float(self.pressure_max[z]),
                    contact_pressure_variation=self._variation(z))
            else:
                entry.update(contact_fraction=None, mean_contact_pressure_kPa=None,
                             max_contact_pressure_kPa=None, contact_pressure_variation=None)
            entry["first_activation_s"] = float(first[z]) if np.isfinite(first[z]) else None
            out[ZONE_NAMES[z]] = entry
        return out
