"""The figure of ``bench cost-model``: the model against the runs made here, and its
projection of the ``full`` preset's wall time and memory per rank to 1-256 ranks.
"""
from __future__ import annotations

import numpy as np

from parallel_gut.bench.common import pyplot


def figure(validation: list[dict], projection: dict, ranks_axis) -> object:
    """The three panels (validation bars, projected hours, projected MiB per rank) against
    the rank counts ``ranks_axis``."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    names = [f"{r['run']}" for r in validation]
    x = np.arange(len(names))
    axes[0].bar(x - 0.2, [r["measured_s"]["total"] for r in validation], 0.4, label="measured")
    bars = axes[0].bar(x + 0.2, [r["predicted_s"]["total"] for r in validation], 0.4,
                       label="model (hatched: out of sample)")
    for bar, r in zip(bars, validation):
        if r["role"] == "validation":
            bar.set_hatch("//")
    for i, r in enumerate(validation):
        axes[0].text(i, 1.02 * max(r["measured_s"]["total"], r["predicted_s"]["total"]),
                     f"{100 * r['error']['total']:+.0f}%", ha="center", fontsize=7)
    axes[0].set_xticks(x, names, rotation=30, ha="right", fontsize=7)
    axes[0].set_ylabel("run time on dedicated cores [s]")
    axes[0].set_title("model vs runs here (wall / load)", fontsize=9)
    axes[0].legend(fontsize=7)
    for label, marker in (("full", "o"), ("full x10 cells", "s")):
        rows = [c for c in projection["cases"] if c["case"] == label]
        ranks = [c["ranks"] for c in rows]
        axes[1].loglog(ranks, [c["total_s"] / 3600 for c in rows], marker + "-",
                       label=f"{label}: total")
        axes[1].loglog(ranks, [c["coupled_s"] / 3600 for c in rows], marker + "--",
                       label=f"{label}: coupled 40 s")
        axes[1].loglog(ranks, [c["total_s_with_measured_w"] / 3600 for c in rows], marker + ":",
                       color="0.5", label=f"{label}: total, w as measured here")
        axes[2].loglog(ranks, [c["memory_per_rank_MiB"] for c in rows], marker + "-", label=label)
    for ax in axes[1:]:
        ax.set_xticks(list(ranks_axis), [str(r) for r in ranks_axis])
    axes[1].set_xlabel("ranks")
    axes[1].set_ylabel("projected wall time [h]")
    axes[1].set_title("full preset: 640 s warm-up + 40 s coupled", fontsize=9)
    axes[1].legend(fontsize=7)
    axes[2].set_xlabel("ranks")
    axes[2].set_ylabel("projected peak memory per rank [MiB]")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    return fig
