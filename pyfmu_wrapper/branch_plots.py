"""Plots of continued branches: stable orbits solid, unstable ones dashed (as AUTO-07p's
bifurcation diagrams), folds and period doublings marked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import plots
from .analysis.continuation import ContinuationResult


def _runs(stable: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of equal stability; neighbouring runs share their end
    point so the drawn branch is connected."""
    out, i0 = [], 0
    for i in range(1, stable.size + 1):
        if i == stable.size or stable[i] != stable[i0]:
            out.append((i0, min(i + 1, stable.size)))
            i0 = i
    return out


def branch_plot(path: Path, result: ContinuationResult, *, xlabel: str = "servo speed [rpm]",
                title: str | None = None) -> Path:
    """Amplitude [mm] along the branch against the parameter: stable runs solid, unstable
    dashed, the requested points as dots, folds (o) and period doublings (s) marked.
    Writes a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [b for b in result.branch if np.isfinite(b.amplitude_m)]
    p = np.array([b.parameter for b in pts])
    a = np.array([b.amplitude_m for b in pts]) * 1e3
    st = np.array([b.stable for b in pts], dtype=bool)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    labelled: set[bool] = set()
    for i0, i1 in _runs(st):
        s = bool(st[i0])
        ax.plot(p[i0:i1], a[i0:i1], "-" if s else "--", color="C0" if s else "C3", lw=1.4,
                label=None if s in labelled else ("stable" if s else "unstable"))
        labelled.add(s)
    req = result.points
    ax.plot([b.parameter for b in req], [b.amplitude_m * 1e3 for b in req], ".", color="k",
            ms=3, label="requested points")
    for kind, marker in (("fold", "o"), ("period-doubling", "s")):
        bs = [b for b in result.bifurcations if b.kind == kind]
        if bs:
            ax.plot([b.parameter for b in bs], [b.point.amplitude_m * 1e3 for b in bs],
                    marker, mfc="none", color="C2" if kind == "fold" else "C1", ms=8,
                    label=kind)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("main-mass amplitude [mm]")
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = plots.save(fig, path, dpi=120)
    plt.close(fig)
    return path
