"""PNG plots (matplotlib, Agg backend) of time series and convergence studies."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def time_series(path: Path, t: np.ndarray, series: dict[str, np.ndarray], ylabel: str,
                title: str) -> None:
    """Plot each series against time t [s] on one axis and save a PNG at path."""
    t = np.asarray(t)
    if not series:
        raise ValueError("series: nothing to plot")
    fig, ax = plt.subplots(figsize=(9, 4.5), dpi=110)
    try:
        for label, y in series.items():
            y = np.asarray(y)
            if y.shape != t.shape:
                raise ValueError(f"series[{label!r}]: shape {y.shape} differs from t {t.shape}")
            ax.plot(t, y, lw=0.9, label=label)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
        fig.tight_layout()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    finally:
        plt.close(fig)


def convergence(path: Path, rows: Sequence[Mapping[str, float | str]]) -> None:
    """Log-log error versus macro step, one panel per friction level, one line per
    (scheme, extrapolation order); rows as written by benchmarks/cosim_convergence.py."""
    frictions = sorted({float(r["friction_N"]) for r in rows}, reverse=True)
    fig, axes = plt.subplots(1, len(frictions), figsize=(6 * len(frictions), 4.8), dpi=110,
                             squeeze=False)
    styles = {"jacobi": "-", "gauss_seidel": "--", "iterative": ":"}
    try:
        for ax, d in zip(axes[0], frictions, strict=True):
            keys = sorted({(str(r["scheme"]), int(r["extrapolation"])) for r in rows
                           if float(r["friction_N"]) == d})
            for scheme, p in keys:
                sel = [r for r in rows if float(r["friction_N"]) == d and r["scheme"] == scheme
                       and int(r["extrapolation"]) == p]
                h = np.array([float(r["h_s"]) for r in sel])
                e = np.array([float(r["max_abs_error_m"]) for r in sel])
                ax.loglog(h, e, styles.get(scheme, "-"), marker="o", ms=3,
                          label=f"{scheme}, p={p}")
            hh = np.array([min(float(r["h_s"]) for r in rows),
                           max(float(r["h_s"]) for r in rows)])
            top = [float(r["max_abs_error_m"]) for r in rows
                   if float(r["friction_N"]) == d and float(r["h_s"]) == hh[1]]
            e_top = float(np.exp(np.mean(np.log(top)))) / 3
            for order in (1, 2, 3):  # reference slopes through the coarsest step
                ax.loglog(hh, e_top * (hh / hh[1]) ** order, color="0.7", lw=0.7)
                ax.text(hh[0], e_top * (hh[0] / hh[1]) ** order, f"h^{order} ",
                        color="0.5", fontsize=8, ha="right")
            ax.set_xlabel("macro step h [s]")
            ax.set_ylabel("max |x_cosim - x_CoupledRig| [m]")
            ax.set_title(f"dry friction d = {d:g} N")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    finally:
        plt.close(fig)
