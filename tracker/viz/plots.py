"""Plots of a comparison: MPJPE against the particle count, per scenario (matplotlib,
drawn off screen)."""
from __future__ import annotations

from pathlib import Path

__all__ = ["plot_summary"]


def plot_summary(summary: dict, path: Path) -> Path:
    """``mpjpe_vs_particles.png``: one panel per scenario, one line per prior."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scen = list(summary)
    fig, axes = plt.subplots(1, len(scen), figsize=(4.5 * len(scen), 5.0), squeeze=False)
    kinds = sorted({k for s in scen for k in summary[s]})
    colour = {k: plt.get_cmap("tab20")(i % 20) for i, k in enumerate(kinds)}     # one per series, all panels
    for ax, s in zip(axes[0], scen):
        for kind, cells in sorted(summary[s].items()):
            ns = sorted(n for n in cells if n > 0)
            if 0 in cells:         # a baseline: no particles, a horizontal line across the panel
                ax.axhline(cells[0]["mean"], linestyle="--", linewidth=1.2, label=kind, color=colour[kind])
            if ns:
                ax.errorbar(ns, [cells[n]["mean"] for n in ns], yerr=[cells[n]["std"] for n in ns],
                            marker="o", capsize=3, label=kind, color=colour[kind])
        ax.set_xscale("log")
        ticks = sorted({n for cells in summary[s].values() for n in cells if n > 0})
        ax.set_xticks(ticks, [str(n) for n in ticks])
        ax.minorticks_off()
        ax.set_xlabel("particles")
        ax.set_ylabel("MPJPE (mm)")
        ax.set_title(s)
        ax.grid(alpha=0.3)
    # one legend for all panels, below them: inside a panel it hides the points
    seen: dict = {}
    for ax in axes[0]:
        for h, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, h)
    ncol = min(len(seen), 4)
    rows = -(-len(seen) // max(ncol, 1))
    fig.tight_layout(rect=(0, 0.07 * rows, 1, 1))
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=ncol, frameon=False)
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path
