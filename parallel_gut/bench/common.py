"""Shared by the benchmarks: output folder, JSON with provenance, figures (``pyplot``: the
package's one plotting set-up, parallel_gut/post/plotting.py)."""
from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np

from parallel_gut import compat
from parallel_gut.io.output import write_json
from parallel_gut.post.plotting import pyplot

__all__ = ["ISOCHORIC_LAW_03", "prepare", "save", "pyplot"]

#: --set list of the activation law before issue 10 (isochoric, beta 0.3): the law the
#: committed stability, multirate and mechanics-solver benchmarks were measured on, pinned
#: by them so that their figures stay reproducible under today's default
ISOCHORIC_LAW_03 = ["mechanics.activation.isochoric=true", "mechanics.activation.beta_l=0.3",
                    "mechanics.activation.beta_c=0.3"]


def prepare(out_dir, comm) -> Path:
    out = Path(out_dir)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    return out


def save(out: Path, name: str, data: dict, comm, figure=None) -> dict:
    """Write NAME.json (with versions, ranks, host) and NAME.png (if ``figure``) on rank 0."""
    data = {"benchmark": name, "ranks": comm.size, "versions": compat.versions(),
            "host": platform.node(), "date": time.strftime("%Y-%m-%d %H:%M:%S"), **data}
    if comm.rank == 0:
        write_json(out / f"{name}.json", data)
        if figure is not None:
            figure.savefig(out / f"{name}.png", dpi=120, bbox_inches="tight")
        print(f"wrote {out / (name + '.json')}" + (f" and {name}.png" if figure else ""), flush=True)
    return data


def probe_displacements(folder) -> np.ndarray:
    """The displacement columns (u_x, u_y, u_z of every probe) of a run's probes.csv, one row
    per output time."""
    header = open(f"{folder}/probes.csv").readline().strip().split(",")
    rows = np.loadtxt(f"{folder}/probes.csv", delimiter=",", skiprows=1, ndmin=2)
    cols = [i for i, h in enumerate(header) if h.rsplit(".", 1)[-1] in ("u_x", "u_y", "u_z")]
    return rows[:, cols]
