"""Validity tables (the paper's Tables I/II) as text, and silhouette plots (Fig. 5) as PNG."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from analysis.validity import INDICES, Sweep

PAPER_TABLES = {"kmeans": "Table I", "fcm": "Table II"}  # the paper's table of each method's sweep


def format_sweep(sweep: Sweep, title: str = "") -> str:
    keys = list(sweep.values)
    head = title or f"{sweep.method} on {sweep.features or 'features'} ({sweep.scale} scaling)"
    width = max(10, *(len(k) + 2 for k in keys))
    lines = [head, "k".rjust(4) + "".join(k.rjust(width) for k in keys)]
    for i, k in enumerate(sweep.ks):
        lines.append(str(k).rjust(4) + "".join(_num(sweep.values[key][i]).rjust(width) for key in keys))
    lines.append("best".rjust(4) + "".join(INDICES[key].best.rjust(width) for key in keys))
    lines.append("k*".rjust(4) + "".join(str(sweep.best_k(key) or "-").rjust(width) for key in keys))
    return "\n".join(lines)


def _num(v: float) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "NaN"
    return f"{v:.5g}"


def silhouette_plot(values: np.ndarray, labels: np.ndarray, path: str | Path, title: str,
                    force: bool = False) -> Path:
    """One horizontal bar per point, grouped by cluster and sorted, as in the paper's Fig. 5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.2, 5.0), dpi=110)
    y = 0
    ticks = []
    for c in np.unique(labels):
        vals = np.sort(values[labels == c])
        ax.barh(np.arange(y, y + len(vals)), vals, height=1.0, color=plt.cm.tab10(int(c) % 10))
        ticks.append(y + len(vals) / 2)
        y += len(vals) + 2
    ax.set_yticks(ticks, [str(int(c) + 1) for c in np.unique(labels)])
    ax.set_xlim(-1, 1)
    ax.axvline(float(np.mean(values)), color="k", ls="--", lw=0.8)
    ax.set_xlabel("silhouette value")
    ax.set_ylabel("cluster")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    from contract.output import save_figure

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path, force=force)
