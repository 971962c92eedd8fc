"""``python -m parallel_gut report DIR... [--out FILE.md]``: run directories -> Markdown.

For each run: the key results of its summary.json and, from probes.csv, a spatiotemporal map
per field sampled along the tract (probes named ``s<arc length>``): for ``pressure`` (the
paper's p + 2 mu J_a, mechanics/pressure.py) this is the simulated manometry of the paper's
figures, for ``smc_potential`` the slow-wave map; and the probe curves. Runs side by side get
one comparison table. The figures are named by scene (``<scene>-pressure.png``,
``-smc_potential.png``, ``-probes.png``; numbered where a scene comes twice).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from parallel_gut.config import ConfigError
from parallel_gut.post.plotting import pyplot

TABLE_KEYS = [("peak_displacement_cm", "peak |u| [cm]"), ("smallest_gap_cm", "smallest gap [cm]"),
              ("peak_contact_pressure_kPa", "peak contact pressure [kPa]"),
              ("activation_delay_s", "activation delay across zones [s]")]


def read_table(path: Path):
    """(columns, data) of a probe table (probes.csv, traces.csv); ([], empty) if absent."""
    if not path.exists():
        return [], np.zeros((0, 0))
    with open(path) as fh:
        reader = csv.reader(fh)
        columns = next(reader, [])
        rows = [[float(v) for v in row] for row in reader if row]
    return columns, (np.array(rows) if rows else np.zeros((0, len(columns))))


def read_run(folder: Path) -> dict:
    """summary.json and the probe tables of a run directory. ``columns``/``data`` are the
    finest table there is: traces.csv (every EP step; the mechanics columns only at coupling
    times, NaN between) if the run wrote it, else probes.csv (every output)."""
    summary_file = folder / "summary.json"
    if not summary_file.exists():
        raise ConfigError(f"{folder}: not a run directory (no summary.json)")
    summary = json.loads(summary_file.read_text())
    columns, data = read_table(folder / "traces.csv")
    if len(data) < 2:
        columns, data = read_table(folder / "probes.csv")
    return {"folder": folder, "summary": summary, "columns": columns, "data": data}


def sampled(run: dict, columns: list[int]):
    """(t, values) at the rows where the ``columns`` were sampled (not NaN throughout)."""
    values = run["data"][:, columns]
    rows = ~np.all(np.isnan(values), axis=1)
    return run["data"][rows, 0], values[rows]


def along_tract(run: dict, field: str):
    """(t, s, values[t, s]) of the probes named s<arc length> for ``field``; None if absent."""
    picks = []
    for j, name in enumerate(run["columns"]):
        probe, _, fld = name.rpartition(".")
        if fld == field and probe.startswith("s"):
            try:
                picks.append((float(probe[1:]), j))
            except ValueError:
                continue
    if len(picks) < 2 or len(run["data"]) < 2:
        return None
    picks.sort()
    t, values = sampled(run, [j for _, j in picks])
    if len(t) < 2:
        return None
    return t, np.array([s for s, _ in picks]), values


def _map_png(run: dict, field: str, label: str, out: Path):
    series = along_tract(run, field)
    if series is None:
        return None
    plt = pyplot()
    t, s, values = series
    fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
    mesh = ax.pcolormesh(t, s, values.T, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=label)
    ax.set(xlabel="t [s]", ylabel="s along the tract [cm]",
           title=f"{run['summary'].get('scene', '?')}: {label}")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


#: the probe-curve panels: (column suffix, axis label)
CURVES = (("u_x", "u_x [cm]"), ("u_z", "u_z [cm]"), ("smc_potential", "smc_potential u_s [-]"))


def _curves_png(run: dict, out: Path, probes=None):
    """u_x, u_z and u_s against t at the named (non-``s``) probes: the paper's probe curves.
    One legend for the three panels, beside them (never over the data)."""
    cols = run["columns"]
    names = sorted({c.rpartition(".")[0] for c in cols[1:] if c.endswith(".u_x")
                    and not c.startswith("s")})
    names = [n for n in names if probes is None or n in probes]
    if not names or len(run["data"]) < 2:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(CURVES), figsize=(13, 3.6), layout="constrained")
    colours = dict(zip(names, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 4))
    for ax, (comp, label) in zip(axes, CURVES):
        for n in names:
            if f"{n}.{comp}" in cols:
                t, values = sampled(run, [cols.index(f"{n}.{comp}")])
                ax.plot(t, values[:, 0], label=n, color=colours[n])
        ax.set(xlabel="t [s]", ylabel=label)
    axes[-1].legend(title="probe", loc="upper left", bbox_to_anchor=(1.02, 1.0),
                    frameon=False)
    fig.suptitle(f"{run['summary'].get('scene', '?')}: probe curves")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def figure_stems(runs: list[dict]) -> list[str]:
    """The file name stem of each run's figures: its scene, numbered in the order given
    where a scene comes more than once (``mesentery-1``, ``mesentery-2``)."""
    scenes = [run["summary"].get("scene", "run") for run in runs]
    seen = {}
    stems = []
    for scene in scenes:
        seen[scene] = seen.get(scene, 0) + 1
        stems.append(f"{scene}-{seen[scene]}" if scenes.count(scene) > 1 else scene)
    return stems


ZONE_KEYS = [("peak_displacement_cm", "peak \\|u\\| [cm]"),
             ("contact_fraction", "outputs with contact"),
             ("mean_contact_pressure_kPa", "mean contact pressure [kPa]"),
             ("max_contact_pressure_kPa", "max contact pressure [kPa]"),
             ("contact_pressure_variation", "contact pressure std/mean"),
             ("first_activation_s", "first activation [s]")]


def zone_table(zones: dict) -> list[str]:
    """The Markdown table of summary.json ``results.zones`` (post/zones.py); [] if none."""
    if not zones:
        return []
    lines = ["| zone | " + " | ".join(h for _, h in ZONE_KEYS) + " |",
             "|---" * (1 + len(ZONE_KEYS)) + "|"]
    for name, z in zones.items():
        cells = ["–" if z.get(k) is None else
                 (f"{100 * z[k]:.0f} %" if k == "contact_fraction" else
                  f"{100 * z[k]:.2g} %" if k == "contact_pressure_variation" else f"{z[k]:.4g}")
                 for k, _ in ZONE_KEYS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines + [""]


def write(folders, out_file: str | Path) -> Path:
    runs = [read_run(Path(f)) for f in folders]
    out_file = Path(out_file)
    out_file.parent.mkdir(parents=True, exist_ok=True)
    img_dir = out_file.with_suffix("")
    img_dir.mkdir(exist_ok=True)
    lines = ["# parallel_gut report", ""]
    lines += ["| run | scene | ranks | wall [s] | " + " | ".join(h for _, h in TABLE_KEYS) + " |",
              "|---" * (4 + len(TABLE_KEYS)) + "|"]
    for run in runs:
        s = run["summary"]
        res = s.get("results", {})
        cells = [str(run["folder"]), s.get("scene", "?"), str(s.get("ranks", "?")),
                 f"{s.get('phases', {}).get('total', {}).get('wall_s', float('nan')):.1f}"]
        for key, _ in TABLE_KEYS:
            v = res.get(key)
            cells.append("–" if v is None else f"{v:.4g}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for stem, run in zip(figure_stems(runs), runs):
        s = run["summary"]
        lines += [f"## {run['folder']} ({s.get('scene', '?')})", "", s.get("description", ""), ""]
        for field, label in (("pressure", "manometry: p_paper = p + 2 mu J_a [kPa]"),
                             ("smc_potential", "u_s [-]")):
            png = _map_png(run, field, label, img_dir / f"{stem}-{field}.png")
            if png is not None:
                lines += [f"![{label}]({img_dir.name}/{png.name})", ""]
        png = _curves_png(run, img_dir / f"{stem}-probes.png")
        if png is not None:
            lines += [f"![probe curves]({img_dir.name}/{png.name})", ""]
        lines += zone_table(s.get("results", {}).get("zones", {}))
        probes = s.get("results", {}).get("probes", [])
        if probes:
            lines += ["| probe | s [cm] | first activation [s] | period [s] |", "|---|---|---|---|"]
            for p in probes:
                fa, per = p.get("first_activation_s"), p.get("period_s")
                lines.append(f"| {p['name']} | {p['s_cm']:.2f} | "
                             f"{'–' if fa is None else f'{fa:.2f}'} | "
                             f"{'–' if per is None else f'{per:.2f}'} |")
            lines.append("")
    out_file.write_text("\n".join(lines) + "\n")
    return out_file
