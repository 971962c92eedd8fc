"""What a scene records at each output time, and the results it reports at the end.

The :class:`Recorder` owns the probes (point values of u_s, u and the paper's pressure
p + 2 mu J_a), the field file (:class:`parallel_gut.fields.FieldSet`, only when
``output.fields``), the mechanics/contact diagnostics history (at outputs) and the peaks of
|u|, of the contact pressure and force and the smallest gap (over every mechanics solve:
:meth:`Recorder.sample_peaks`). It reads the models through their public outputs and hands
the numbers to :class:`parallel_gut.io.output.RunOutput`, the only writer; :meth:`results`
turns the series into the ``results`` table of ``summary.json``.

Model violations are flagged, never silent (docs/stability.md): at every output the
diagnostics compare

* the interpenetration of the facing walls, max(-g) over the paired contact points (g < 0:
  a point has crossed the opposite surface, past the whole d_tol band), with
  :data:`PENETRATION_TOLERANCE_H` times the contact facet size h -- the accuracy the contact
  is held to elsewhere (docs/contact.md: penetration <= 1 % of h, the augmented Lagrangian's
  default tolerance);
* the incompressibility defect ``volume_defect`` = ||J - 1||_L2 / |Omega|^(1/2) with
  :data:`VOLUME_DEFECT_BOUND`. Beside it, not flagged, ``slice_volume_change``: the largest
  volume change of a 1 cm slice of the wall (:meth:`Mechanics.slice_volume_change`), the
  volume the wall moves rather than J's mesh-scale oscillation.

The first output beyond either prints one ``warning:`` line on rank 0; ``results
["violations"]`` lists each kind once (first time, worst value, tolerance), empty when none.
"""
from __future__ import annotations

import os

import numpy as np
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import fields as field_file
from parallel_gut.config import Config
from parallel_gut.io.probes import PointProbes
from parallel_gut.mechanics import pressure
from parallel_gut.post import analysis, zones

#: interpenetration max(-g) beyond this fraction of the contact facet size h is a violation
PENETRATION_TOLERANCE_H = 0.01
#: the fine probe table: EP quantities after every EP step, mechanics at coupling times
TRACES = "traces.csv"
#: incompressibility defect ||J - 1||_L2 / |Omega|^(1/2) beyond this is a violation (the
#: coarse default scene peaks at 0.069: docs/stability.md)
VOLUME_DEFECT_BOUND = 0.1


def probe_points_at_s(domain, cfg: Config, s) -> np.ndarray:
    """Mid-wall points on the theta = 0 side (+z) of the tube at arc lengths ``s`` (on the
    centreline for a slab)."""
    p = domain.centreline.point(s)
    if domain.kind == "slab":
        return p
    tube = cfg.geometry.tube
    return p + (tube.outer_radius_cm - 0.5 * tube.wall_thickness_cm) * np.array([0.0, 0.0, 1.0])


def probe_points(domain, cfg: Config):
    """Names, points (N, 3) and arc lengths of the configured probes.

    A probe given by arc length sits at mid-wall on the theta = 0 side (+z) of the tube, or
    on the centreline of a slab; ``output.lumen_probes`` adds equally spaced ones."""
    line = domain.centreline
    names, points = [], []
    for probe in cfg.output.probes:
        names.append(probe.name)
        points.append(np.array(probe.point_cm, float) if probe.point_cm
                      else probe_points_at_s(domain, cfg, probe.s_cm)[0])
    n = cfg.output.lumen_probes
    for s in (np.arange(n) + 0.5) * line.length / max(n, 1):
        names.append(f"s{s:.2f}")
        points.append(probe_points_at_s(domain, cfg, s)[0])
    points = np.array(points).reshape(-1, 3)
    s_values = line.locate(points)["s"] if len(points) else np.zeros(0)
    return names, points, s_values


def nodal_at_probes(ep, probes: PointProbes, nodal: np.ndarray) -> np.ndarray:
    """An owned nodal EP field with NaN holes, at the probes (NaN where any node is NaN)."""
    value, known = fem.Function(ep.V0), fem.Function(ep.V0)
    n = ep.n_owned
    value.x.array[:n] = np.nan_to_num(nodal, nan=0.0)
    known.x.array[:n] = np.isfinite(nodal)
    value.x.scatter_forward()
    known.x.scatter_forward()
    v = probes.evaluate(value)[:, 0]
    k = probes.evaluate(known)[:, 0]
    return np.where(k > 1 - 1e-9, v, np.nan)


class Recorder:
    """Probes, fields and diagnostics of one run (see the module docstring)."""

    def __init__(self, cfg: Config, domain, ep=None, mechanics=None, contact=None):
        self.cfg, self.domain = cfg, domain
        self.ep, self.mechanics, self.contact = ep, mechanics, contact
        self.names, self.points, self.s_probes = probe_points(domain, cfg)
        self.probes = PointProbes(domain.mesh, self.points, self.names)
        field_file.resolve_format(cfg.output.format)  # an unwritable format fails at build
        #: the field file's Functions (None: the run writes no fields and computes none)
        self.fields = field_file.FieldSet(cfg, domain, ep, mechanics, contact) \
            if cfg.output.fields else None
        self._quantities = []
        if ep is not None:
            self._quantities.append(("smc_potential",
                                     lambda: self.probes.evaluate(ep.smc_potential)))
        if mechanics is not None:
            self._quantities.append(("u", lambda: self.probes.evaluate(
                mechanics.displacement_out)))
            # the paper's hydrostatic pressure p + 2 mu J_a (mechanics/pressure.py)
            self._quantities.append(("pressure", lambda: pressure.paper_pressure_at(
                self.probes, mechanics)))
        self.columns = [f"{name}.{q}" for name in self.names for q in self._column_names()]
        self.history, self.series, self.times = [], [], []
        self.coupled = []       # per output: after the first mechanics solve
        self.peaks = {"peak_displacement_cm": 0.0, "smallest_gap_cm": float("inf"),
                      "peak_contact_pressure_kPa": 0.0, "peak_contact_force_kPa_cm2": 0.0}
        self.violations = {}    # kind -> {first_time_s, worst, tolerance, outputs, message}
        self.zones = zones.ZoneResults(domain, mechanics, [contact])  # results.zones
        self._rank = domain.mesh.comm.rank
        self._output = None     # the RunOutput of open(), which trace() writes to

    def _column_names(self):
        for name, _ in self._quantities:
            yield from (("u_x", "u_y", "u_z") if name == "u" else (name,))

    def open(self, output) -> None:
        """Start the run's field and probe files (and traces.csv: :meth:`trace`)."""
        if self.fields is not None:
            output.open_fields(self.domain.mesh, self.fields.files(), self.fields.format)
        output.open_probes(self.columns)
        self._output = output
        if self.cfg.output.traces and self._quantities:
            output.open_probes(self.columns, TRACES)

    def trace(self, t: float, mechanics: bool) -> None:
        """A row of traces.csv at ``t``: the SMC potential at the probes (the EP's output
        must be current), and u and pressure when ``mechanics`` (a coupling time; NaN in
        between, where the mechanics is not solved). Collective; no-op without traces."""
        if self._output is None or not self.cfg.output.traces or not self._quantities:
            return
        if mechanics and self.mechanics is not None:
            self.mechanics.update_outputs()
        blocks = []
        for name, evaluate in self._quantities:
            if name == "smc_potential" or mechanics:
                blocks.append(evaluate())
            else:
                blocks.append(np.full((len(self.names), 3 if name == "u" else 1), np.nan))
        self._output.write_probes(t, np.hstack(blocks).ravel(), TRACES)

    def record(self, output, t: float, report=None) -> None:
        """Probe values, fields and diagnostics at time ``t``; collective."""
        if self.ep is not None:
            self.ep.update_outputs()
        if self.mechanics is not None:
            self.mechanics.update_outputs()
        values = np.hstack([f() for _, f in self._quantities]) if self._quantities \
            else np.zeros((len(self.names), 0))
        self.series.append(values)
        self.times.append(float(t))
        output.write_probes(t, values.ravel())
        if self.fields is not None:
            self.fields.update()
            output.write_fields(t)
        if self.mechanics is not None:
            self.history.append(self._diagnostics(t, report))
        # a coupled output: one after the first mechanics solve
        coupled = self.mechanics is not None and self.mechanics.stats()["steps"] > 0
        self.zones.record(coupled)
        self.coupled.append(coupled)

    def _diagnostics(self, t: float, report) -> dict:
        mech, contact = self.mechanics, self.contact
        entry = {"t_s": float(t), "max_displacement_cm": mech.max_displacement(),
                 "volume_defect": mech.volume_change(),
                 "slice_volume_change": mech.slice_volume_change(),
                 "rss_MiB": mech.comm.allreduce(resident_mib(), op=MPI.MAX)}
        if report is not None:
            entry.update(newton_its=report.newton_its, cutbacks=report.cutbacks,
                         krylov_its_per_newton=report.krylov_its_per_newton)
        st = None
        if contact is not None:
            st = contact.stats()
            entry.update(smallest_gap_cm=st["smallest_gap_cm"],
                         max_penetration_cm=st["max_penetration_cm"],
                         max_contact_pressure_kPa=st["max_pressure_kPa"],
                         active_contact_points=st["active_points"],
                         contact_force_kPa_cm2=_contact_force(st))
        self._fold_peaks(entry["max_displacement_cm"], st)
        self._flag_violations(t, entry, st["h_cm"] if contact is not None else None)
        return entry

    def sample_peaks(self) -> None:
        """Fold the state after a mechanics solve between outputs into the peaks (peak |u|,
        smallest gap, peak contact pressure and force); collective. The extremes are then
        those of every solve, not of the output grid: a contact event lasts a few seconds,
        and at 1 s outputs its sampled peak would depend on where the grid falls."""
        if self.mechanics is not None and self.mechanics.stats()["steps"] > 0:
            self._fold_peaks(self.mechanics.max_displacement(),
                             self.contact.stats() if self.contact is not None else None)

    def _fold_peaks(self, max_displacement: float, contact_stats: dict | None) -> None:
        peaks, st = self.peaks, contact_stats
        if st is not None:
            if st["smallest_gap_cm"] is not None:
                peaks["smallest_gap_cm"] = min(peaks["smallest_gap_cm"], st["smallest_gap_cm"])
            peaks["peak_contact_pressure_kPa"] = max(peaks["peak_contact_pressure_kPa"],
                                                     st["max_pressure_kPa"])
            peaks["peak_contact_force_kPa_cm2"] = max(peaks["peak_contact_force_kPa_cm2"],
                                                      _contact_force(st))
        peaks["peak_displacement_cm"] = max(peaks["peak_displacement_cm"], max_displacement)

    def _flag_violations(self, t: float, entry: dict, h_cm) -> None:
        """Compare the diagnostics ``entry`` with the stated tolerances (module docstring);
        the same numbers on every rank (they are reduced), so no communication."""
        checks = []
        if h_cm:
            penetration = entry.get("max_penetration_cm") or 0.0
            entry["max_penetration_over_h"] = penetration / h_cm
            checks.append(("interpenetration", penetration / h_cm, PENETRATION_TOLERANCE_H,
                           f"the facing walls interpenetrate by {penetration:.3g} cm = "
                           f"{100 * penetration / h_cm:.2g} % of the contact facet size "
                           f"h = {h_cm:.3g} cm (tolerance {100 * PENETRATION_TOLERANCE_H:g} "
                           "% of h)"))
        defect = entry["volume_defect"]
        checks.append(("volume_loss", defect, VOLUME_DEFECT_BOUND,
                       f"the incompressibility defect ||J - 1|| / |Omega|^(1/2) is "
                       f"{defect:.3g} (bound {VOLUME_DEFECT_BOUND:g})"))
        for kind, value, tolerance, message in checks:
            if not value > tolerance:
                continue
            flag = self.violations.get(kind)
            if flag is None:
                self.violations[kind] = {"kind": kind, "first_time_s": float(t),
                                         "worst": float(value), "worst_time_s": float(t),
                                         "tolerance": tolerance, "outputs": 1,
                                         "message": message}
                if self._rank == 0:
                    print(f"warning: model violation at t = {t:g} s: {message}; flagged in "
                          "summary.json results.violations", flush=True)
            else:
                flag["outputs"] += 1
                if value > flag["worst"]:
                    flag.update(worst=float(value), worst_time_s=float(t), message=message)

    def progress_note(self) -> str:
        """max |u| and the smallest gap of the last output, for the progress line."""
        if not self.history:
            return ""
        last = self.history[-1]
        note = f"max|u| {last['max_displacement_cm']:.3f} cm"
        if self.contact is not None and last.get("smallest_gap_cm") is not None:
            note += f", gap {last['smallest_gap_cm']:.3f} cm"
        return note

    # ----------------------------------------------------------------------------------------
    def results(self, integrator=None, coupling=None) -> dict:
        """The ``results`` table of summary.json; collective."""
        cfg, ep = self.cfg, self.ep
        results = {"probes": [{"name": n, "point_cm": self.points[i].tolist(),
                               "s_cm": float(self.s_probes[i])} for i, n in enumerate(self.names)],
                   "violations": list(self.violations.values())}
        if ep is not None:
            us = np.array([v[:, 0] for v in self.series])
            first = nodal_at_probes(ep, self.probes, integrator.activation.times)
            times = np.array(self.times)
            for i, p in enumerate(results["probes"]):
                p["first_activation_s"] = float(first[i])
                p["period_s"] = analysis.mean_period(times, us[:, i], cfg.ep.activation_threshold)
            results["ep"] = integrator.stats()
            results["activation_delay_s"] = self._activation_delay(integrator.activation)
        if self.mechanics is not None:
            skipped = coupling.skipped if coupling is not None else 0
            results["mechanics"] = {"history": self.history, **self.mechanics.stats(),
                                    "skipped_unchanged_activation": skipped}
            results["peak_displacement_cm"] = self.peaks["peak_displacement_cm"]
            results["peak_volume_defect"] = max(
                (h["volume_defect"] for h in self.history), default=0.0)
            results["peak_slice_volume_change"] = max(
                (h["slice_volume_change"] for h in self.history), default=0.0)
            self._manometry(results["probes"])
        results["zones"] = self.zones.results(
            integrator.activation.times if ep is not None else None,
            ep.V if ep is not None else None)
        if self.contact is not None:
            gap = self.peaks["smallest_gap_cm"]
            results["smallest_gap_cm"] = gap if np.isfinite(gap) else None
            results["peak_contact_pressure_kPa"] = self.peaks["peak_contact_pressure_kPa"]
            results["peak_contact_force_kPa_cm2"] = self.peaks["peak_contact_force_kPa_cm2"]
            results["contact"] = self.contact.stats()
            results["max_penetration_over_h"] = max(
                (h.get("max_penetration_over_h", 0.0) for h in self.history), default=0.0)
        return results

    def _manometry(self, probes: list) -> None:
        """Each probe's ``pressure_mean_kPa`` and ``pressure_range_kPa`` (max - min) of the
        paper's pressure over the coupled outputs: the manometry's level and swing."""
        column = list(self._column_names()).index("pressure")
        rows = [v[:, column] for v, c in zip(self.series, self.coupled) if c]
        if not rows:
            return
        p = np.array(rows)
        for i, probe in enumerate(probes):
            probe["pressure_mean_kPa"] = float(p[:, i].mean())
            probe["pressure_range_kPa"] = float(p[:, i].max() - p[:, i].min())

    def _activation_delay(self, activation) -> float:
        """Time the first slow wave of the run needs from one delay point to the other."""
        points = probe_points_at_s(self.domain, self.cfg, np.array(self.cfg.output.delay_s_cm))
        probes = PointProbes(self.domain.mesh, points, ["a", "b"])
        crossings = np.array([nodal_at_probes(self.ep, probes, activation.crossings[:, k])
                              for k in range(activation.crossings.shape[1])])  # (K, 2)
        return analysis.wave_delay(crossings[:, 0], crossings[:, 1])


def _contact_force(stats: dict) -> float:
    """The contact force [kPa cm^2 = 0.1 N] of a contact's ``stats()``: per pair the mean of
    |int t dA_0| over its two surfaces (equal and opposite where the pair is balanced),
    summed over the pairs. An integral of the pressure, not a pointwise extreme like the
    smallest gap and the peak pressure (on the U-tube it is no better converged than they
    are: docs/accuracy.md)."""
    pairs = stats.get("pairs", {"": stats})
    return float(sum(0.5 * sum(p["contact_force_norm"]) for p in pairs.values()))


def resident_mib() -> float:
    """This process's resident set size now [MiB] (Linux /proc; NaN elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return float("nan")
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def memory_after_first_contact(history: list) -> dict:
    """The largest rank's resident memory at the first output with contact and its growth
    to the largest after it (issue 26: contact onsets must not grow memory beyond the
    largest pattern's); empty without contact."""
    rss = [h.get("rss_MiB") for h in history]
    first = next((i for i, h in enumerate(history) if h.get("active_contact_points")), None)
    if first is None or rss[first] is None:
        return {}
    later = max(r for r in rss[first:] if r is not None)
    return {"rss_at_first_contact_MiB": rss[first], "rss_max_after_first_contact_MiB": later,
            "rss_growth_after_first_contact": later / rss[first] - 1.0,
            "first_contact_s": history[first]["t_s"]}

