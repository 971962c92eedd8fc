"""``python -m parallel_gut report DIR... [--out FILE.md]``: run directories -> Markdown.

For each run: the key results of its summary.json and, from probes.csv, a spatiotemporal map
per field sampled along the tract (probes named ``s<arc length>``): for ``pressure`` this is
the simulated manometry of the paper's figures, for ``smc_potential`` the slow-wave map.
Runs side by side get one comparison table.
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
    fig, ax = plt.subplots(figsize=(7, 3.6))
    mesh = ax.pcolormesh(t, s, values.T, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=label)
    ax.set(xlabel="t [s]", ylabel="s along the tract [cm]",
           title=f"{run['summary'].get('scene', '?')}: {label}")
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def _curves_png(run: dict, out: Path, probes=None):
    """u_x and u_z against t at the named (non-``s``) probes: the paper's probe curves."""
    cols = run["columns"]
    names = sorted({c.rpartition(".")[0] for c in cols[1:] if c.endswith(".u_x")
                    and not c.startswith("s")})
    names = [n for n in names if probes is None or n in probes]
    if not names or len(run["data"]) < 2:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, comp in zip(axes, ("u_x", "u_z", "smc_potential")):
        for n in names:
            if f"{n}.{comp}" in cols:
                t, values = sampled(run, [cols.index(f"{n}.{comp}")])
                ax.plot(t, values[:, 0], label=n)
        ax.set(xlabel="t [s]", ylabel=comp + (" [cm]" if comp.startswith("u") else " [-]"))
    axes[0].legend()
    fig.suptitle(f"{run['summary'].get('scene', '?')}: probe curves")
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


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
    for i, run in enumerate(runs):
        s = run["summary"]
        lines += [f"## {run['folder']} ({s.get('scene', '?')})", "", s.get("description", ""), ""]
        for field, label in (("pressure", "manometry: p_paper = p + 2 mu [kPa]"),
                             ("smc_potential", "u_s [-]")):
            png = _map_png(run, field, label, img_dir / f"run{i}-{field}.png")
            if png is not None:
                lines += [f"![{label}]({img_dir.name}/{png.name})", ""]
        png = _curves_png(run, img_dir / f"run{i}-probes.png")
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
