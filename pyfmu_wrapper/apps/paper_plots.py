"""Figures of the paper reproduction (shaped like the paper's Figs 4-7), matplotlib Agg.

Every function writes one PNG; the numbers behind it are written as CSV by
pyfmu_wrapper.apps.paper."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .. import conventions, plots
from ..analysis.sweep import SweepResult

COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    plots.save(fig, path, dpi=120)
    plt.close(fig)
    return path


def _frc_axes(*axes: plt.Axes) -> None:
    """Labels, grid and legend of FRC panels (speed s on x, main-mass amplitude on y)."""
    for ax in axes:
        ax.set_xlabel("s [rpm]")
        ax.set_ylabel("amplitude of x [m]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)


def _reductions(ax: plt.Axes, numbers: Mapping[str, Mapping[str, float]],
                resonance_rpm: float) -> None:
    """The no-TMD and envelope values at 220 rpm, the resonance and 230 rpm joined by dotted
    lines, each reduction factor in its own spot with an arrow to its envelope point
    (220 rpm to the lower left, resonance straight below, 230 rpm to the lower right)."""
    offsets = {"220": (-46, -28), "resonance": (0, -38), "230": (46, -28)}
    for key, s in (("220", 220.0), ("resonance", resonance_rpm), ("230", 230.0)):
        lo, hi = numbers["envelope_m"][key], numbers["no_tmd_m"][key]
        ax.plot([s, s], [lo, hi], "o:", color="0.4", ms=3)
        name = "res." if key == "resonance" else f"{key} rpm"
        ax.annotate(f"x{numbers['reduction'][key]:.0f}\n({name})", (s, lo),
                    textcoords="offset points", xytext=offsets[key], fontsize=8,
                    ha="center", va="top",
                    arrowprops={"arrowstyle": "-", "color": "0.4", "lw": 0.7,
                                "shrinkA": 0, "shrinkB": 2})


def fig4(path: Path, speeds: np.ndarray, no_tmd: Mapping[str, np.ndarray],
         convention: str, zoom_max_m: float = 0.06,
         no_tmd_speeds: Mapping[str, np.ndarray] | None = None) -> Path:
    """Fig 4: no-TMD FRC (eq 14), (a) full, (b) zoom on amplitudes reachable on the rig;
    one line per convention (``convention`` solid black). ``no_tmd_speeds``: per-convention
    speeds when they differ from ``speeds`` (a grid refined near the peak)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, zoom in zip(axes, (False, True), strict=True):
        for i, (conv, amp) in enumerate(no_tmd.items()):
            s = (no_tmd_speeds or {}).get(conv, speeds)
            ax.plot(s, amp, color="k" if conv == convention else COLORS[i],
                    ls="-" if conv == convention else "--", lw=1.2,
                    label=f"{conv}: {conventions.get(conv).label}")
        ax.set_xlabel("s [rpm]")
        ax.set_ylabel("amplitude of x [m]")
        ax.grid(alpha=0.3)
        if zoom:
            ax.set_ylim(0, zoom_max_m)
            ax.set_title("(b) zoom: amplitudes reachable on the rig")
        else:
            ax.set_title("(a) full FRC without TMD")
            ax.legend(fontsize=8)
    fig.suptitle(f"Fig 4: structure without TMD; solid: {conventions.get(convention).label}",
                 fontsize=10)
    return _save(fig, path)


def fig5(path: Path, six: SweepResult, label: str) -> Path:
    """Fig 5: FRCs with the TMD for the six CVT settings (one subplot each, one y-scale);
    ``label`` names the amplitude convention."""
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True, sharey=True)
    for ax, I, amp in zip(axes.flat, six.inertances_kg, six.amplitude_m, strict=True):
        ax.plot(six.speeds_rpm, amp, "k-", lw=1.2)
        ax.set_title(f"I = {I:g} kg")
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("s [rpm]")
    for ax in axes[:, 0]:
        ax.set_ylabel("amplitude of x [m]")
    fig.suptitle(f"Fig 5: FRCs for the six CVT settings; {label}", fontsize=10)
    return _save(fig, path)


def fig6(path: Path, six: SweepResult, frc_speeds: np.ndarray, no_tmd: np.ndarray,
         speeds: np.ndarray, env: np.ndarray, numbers: Mapping[str, Mapping[str, float]],
         resonance_rpm: float, label: str) -> Path:
    """Fig 6: (a) the six FRCs and the envelope; (b) no TMD vs envelope (log scale) with the
    reduction factors; ``label`` names the amplitude convention."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    for i, (I, amp) in enumerate(zip(six.inertances_kg, six.amplitude_m, strict=True)):
        a.plot(six.speeds_rpm, amp, color=COLORS[i % len(COLORS)], lw=1.0, label=f"I={I:g} kg")
    a.plot(speeds, env, "r--", lw=2, label="envelope (200 I in [2.4, 12] kg)")
    a.set_title("(a) six FRCs and the envelope")
    b.semilogy(frc_speeds, no_tmd, "k-", lw=1.2, label="without TMD")
    b.semilogy(speeds, env, "r--", lw=2, label="with TMD, envelope")
    _reductions(b, numbers, resonance_rpm)
    b.set_ylim(bottom=0.25 * float(np.min(env)))
    b.set_title("(b) without TMD vs envelope")
    _frc_axes(a, b)
    fig.suptitle(f"Fig 6: envelope over the CVT range; {label}", fontsize=10)
    return _save(fig, path)


WIDE_STYLES = ("-", "--", "-.")


def fig7(path: Path, six: SweepResult, wide: Mapping[float, tuple[np.ndarray, np.ndarray]],
         frc_speeds: np.ndarray, no_tmd: np.ndarray, speeds: np.ndarray, env: np.ndarray,
         wenv: np.ndarray, numbers: Mapping[str, Mapping[str, float]], resonance_rpm: float,
         label: str) -> Path:
    """Fig 7: widened CVT range (r_max = 2.48, I up to 19.5 kg): (a) the six FRCs (grey),
    the widened FRCs (``wide``: inertance [kg] -> (speeds, amplitudes), one style each), the
    envelope (dashed) and the widened envelope (dotted), gain hatched; (b) no TMD vs the
    widened envelope with the reduction factors ``numbers``. ``env`` and ``wenv`` share
    ``speeds``; ``label`` names the amplitude convention."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    for i, amp in enumerate(six.amplitude_m):
        a.plot(six.speeds_rpm, amp, color="0.75", lw=1.0,
               label="I = 2.4 ... 12 kg (Fig 5)" if i == 0 else None)
    for i, (I, (s, amp)) in enumerate(wide.items()):
        a.plot(s, amp, color="k", ls=WIDE_STYLES[i % len(WIDE_STYLES)], lw=1.1,
               label=f"I = {I:g} kg")
    a.plot(speeds, env, "r--", lw=1.8, label="envelope, I in [2.4, 12] kg")
    a.plot(speeds, wenv, "r:", lw=2.2, label="envelope, I up to 19.5 kg")
    a.fill_between(speeds, wenv, env, where=env > wenv, facecolor="none", hatch="///",
                   edgecolor="r", lw=0, label="gain")
    a.set_ylim(0, 1.2 * float(np.max(env)))
    a.set_title("(a) widened CVT range")
    b.semilogy(frc_speeds, no_tmd, "k-", lw=1.2, label="without TMD")
    b.semilogy(speeds, wenv, "r:", lw=2.2, label="with widened TMD")
    _reductions(b, numbers, resonance_rpm)
    b.set_ylim(bottom=0.25 * float(np.min(wenv)))
    b.set_title("(b) without TMD vs widened envelope")
    _frc_axes(a, b)
    fig.suptitle(f"Fig 7: CVT range widened to 19.5 kg; {label}", fontsize=10)
    return _save(fig, path)
