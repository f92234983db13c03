"""PNG plots (matplotlib, Agg backend) of time series and convergence studies."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def titles(fig: plt.Figure) -> str:
    """The figure's suptitle and axes titles joined by " | " (stored in the PNG)."""
    parts = [fig.get_suptitle()] if fig.get_suptitle() else []
    parts += [ax.get_title() for ax in fig.axes if ax.get_title()]
    return " | ".join(parts)


def save(fig: plt.Figure, path: Path | str, dpi: int | None = None) -> Path:
    """Save ``fig`` as a PNG at ``path`` (parent folders created) with its titles in the
    PNG's Title text chunk, so a reader can check what a plot states without looking."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, metadata={"Title": titles(fig)})
    return path


def png_title(path: Path | str) -> str:
    """The Title text chunk of a PNG written by :func:`save` (ValueError if not a PNG)."""
    from PIL import Image

    with Image.open(path) as im:
        if im.format != "PNG":
            raise ValueError(f"{path}: not a PNG ({im.format})")
        im.load()
        return str(im.info.get("Title", ""))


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
        save(fig, path)
    finally:
        plt.close(fig)


def convergence(path: Path, rows: Sequence[Mapping[str, float | str]],
                convention_label: str | None = None) -> None:
    """Log-log error versus macro step, one panel per friction level, one line per
    (scheme, extrapolation order); rows as written by benchmarks/cosim_convergence.py.
    ``convention_label``: the amplitude convention of the runs (default: the FMU's, A as
    printed)."""
    if convention_label is None:
        from .conventions import get

        convention_label = get("as_printed").label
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
        fig.suptitle(f"co-simulation error against CoupledRig; {convention_label}", fontsize=10)
        fig.tight_layout()
        save(fig, path)
    finally:
        plt.close(fig)


def peak_speeds(speeds_rpm: np.ndarray, amplitude_m: np.ndarray, points: int = 41,
                max_peaks: int = 3) -> np.ndarray:
    """Extra speeds [rpm] that draw the interior local maxima of a sampled curve smoothly:
    ``points`` equally spaced speeds between the two grid neighbours of each of the
    ``max_peaks`` highest local maxima (the grid points themselves excluded). The caller
    computes the amplitudes there and joins them with :func:`merge_curve`."""
    s = np.asarray(speeds_rpm, dtype=float)
    a = np.asarray(amplitude_m, dtype=float)
    if s.shape != a.shape or s.ndim != 1:
        raise ValueError(f"amplitude_m: shape {a.shape} differs from speeds_rpm {s.shape}")
    if s.size < 3:
        return np.empty(0)
    inner = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] > a[2:])) + 1
    inner = inner[np.argsort(a[inner])[::-1][:max_peaks]]
    fine = [np.linspace(s[k - 1], s[k + 1], points)[1:-1] for k in sorted(inner)]
    if not fine:
        return np.empty(0)
    out = np.unique(np.concatenate(fine))
    return out[~np.isin(out, s)]


def merge_curve(speeds_rpm: np.ndarray, amplitude_m: np.ndarray, extra_speeds: np.ndarray,
                extra_amplitude_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The union of two samplings of one curve, sorted by speed."""
    s = np.concatenate([np.asarray(speeds_rpm, float), np.asarray(extra_speeds, float)])
    a = np.concatenate([np.asarray(amplitude_m, float), np.asarray(extra_amplitude_m, float)])
    k = np.argsort(s, kind="stable")
    return s[k], a[k]


def frc(path: Path, curves: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str,
        logy: bool = False) -> None:
    """Amplitude of x [m] versus servo speed s [rpm], one line per labelled (speeds,
    amplitudes) pair, saved as a PNG at path."""
    if not curves:
        raise ValueError("curves: nothing to plot")
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    try:
        styles = ["k-", "r-", "b--", "g-.", "m:"]
        for i, (label, (s, a)) in enumerate(curves.items()):
            s, a = np.asarray(s), np.asarray(a)
            if s.shape != a.shape:
                raise ValueError(f"curves[{label!r}]: {a.shape} amplitudes for {s.shape} "
                                 "speeds")
            (ax.semilogy if logy else ax.plot)(s, a, styles[i % len(styles)], lw=1.2,
                                               label=label)
        ax.set_xlabel("s [rpm]")
        ax.set_ylabel("amplitude of x [m]")
        ax.set_title(title, fontsize=10)
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        save(fig, path)
    finally:
        plt.close(fig)


def comparison(path: Path, t: np.ndarray, x: np.ndarray, reference: np.ndarray,
               labels: tuple[str, str], ylabel: str, title: str,
               difference_label: str = "difference") -> None:
    """Two time series that nearly coincide: (top) both on one axis, the first drawn over
    the second; (bottom) their difference x - reference on its own scale, y-axis labelled
    ``difference_label``. PNG at path."""
    t, x, reference = np.asarray(t), np.asarray(x), np.asarray(reference)
    if not (t.shape == x.shape == reference.shape):
        raise ValueError(f"x, reference: shapes {x.shape}, {reference.shape} differ from t "
                         f"{t.shape}")
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), dpi=110, sharex=True,
                                      gridspec_kw={"height_ratios": (2, 1)})
    try:
        top.plot(t, reference, color="0.6", lw=2.4, label=labels[1])
        top.plot(t, x, color="C0", lw=0.9, label=labels[0])
        top.set_ylabel(ylabel)
        top.set_title(title, fontsize=10)
        top.grid(True, alpha=0.3)
        top.legend(loc="best", fontsize=8)
        d = x - reference
        bottom.plot(t, d, color="C3", lw=0.9)
        bottom.set_ylabel(difference_label)
        bottom.set_xlabel("time t [s]")
        bottom.set_title(f"{labels[0]} - {labels[1]} (max |difference| = "
                         f"{float(np.max(np.abs(d))):.3g})", fontsize=9)
        bottom.grid(True, alpha=0.3)
        bottom.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        fig.tight_layout()
        save(fig, path)
    finally:
        plt.close(fig)
