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

from ..analysis.sweep import SweepResult

COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _frc_axes(*axes: plt.Axes) -> None:
    """Labels, grid and legend of FRC panels (speed s on x, main-mass amplitude on y)."""
    for ax in axes:
        ax.set_xlabel("s [rpm]")
        ax.set_ylabel("amplitude of x [m]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)


def fig4(path: Path, speeds: np.ndarray, no_tmd: Mapping[str, np.ndarray],
         convention: str, zoom_max_m: float = 0.06) -> Path:
    """Fig 4: no-TMD FRC (eq 14), (a) full, (b) zoom on amplitudes reachable on the rig."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, zoom in zip(axes, (False, True), strict=True):
        for i, (conv, amp) in enumerate(no_tmd.items()):
            ax.plot(speeds, amp, color="k" if conv == convention else COLORS[i],
                    ls="-" if conv == convention else "--", lw=1.2,
                    label=f"{conv} (A_eff = {'A/2' if conv == 'paper_scale' else 'A'})")
        ax.set_xlabel("s [rpm]")
        ax.set_ylabel("amplitude of x [m]")
        ax.grid(alpha=0.3)
        if zoom:
            ax.set_ylim(0, zoom_max_m)
            ax.set_title("(b) zoom: amplitudes reachable on the rig")
        else:
            ax.set_title("(a) full FRC without TMD")
            ax.legend(fontsize=8)
    return _save(fig, path)


def fig5(path: Path, six: SweepResult) -> Path:
    """Fig 5: FRCs with the TMD for the six CVT settings (one subplot each)."""
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True)
    for ax, I, amp in zip(axes.flat, six.inertances_kg, six.amplitude_m, strict=True):
        ax.plot(six.speeds_rpm, amp, "k-", lw=1.2)
        ax.set_title(f"I = {I:g} kg")
        ax.grid(alpha=0.3)
        ax.set_xlabel("s [rpm]")
        ax.set_ylabel("amplitude of x [m]")
    return _save(fig, path)


def fig6(path: Path, six: SweepResult, frc_speeds: np.ndarray, no_tmd: np.ndarray,
         speeds: np.ndarray, env: np.ndarray, numbers: Mapping[str, Mapping[str, float]],
         resonance_rpm: float) -> Path:
    """Fig 6: (a) the six FRCs and the envelope; (b) no TMD vs envelope (log scale)."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for i, (I, amp) in enumerate(zip(six.inertances_kg, six.amplitude_m, strict=True)):
        a.plot(six.speeds_rpm, amp, color=COLORS[i % len(COLORS)], lw=1.0, label=f"I={I:g} kg")
    a.plot(speeds, env, "r--", lw=2, label="envelope (200 I in [2.4, 12] kg)")
    a.set_title("(a) six FRCs and the envelope")
    b.semilogy(frc_speeds, no_tmd, "k-", lw=1.2, label="without TMD")
    b.semilogy(speeds, env, "r--", lw=2, label="with TMD, envelope")
    for key, s in (("220", 220.0), ("resonance", resonance_rpm), ("230", 230.0)):
        b.plot([s, s], [numbers["envelope_m"][key], numbers["no_tmd_m"][key]], "o:",
               color="0.4", ms=3)
        b.annotate(f"x{numbers['reduction'][key]:.0f}", (s, numbers["envelope_m"][key]),
                   textcoords="offset points", xytext=(3, -12), fontsize=8)
    b.set_title("(b) without TMD vs envelope")
    _frc_axes(a, b)
    return _save(fig, path)


def fig7(path: Path, six: SweepResult, wide: SweepResult, frc_speeds: np.ndarray,
         no_tmd: np.ndarray, speeds: np.ndarray, env: np.ndarray, wenv: np.ndarray) -> Path:
    """Fig 7: widened CVT range (r_max = 2.48, I up to 19.5 kg): (a) FRCs, the envelope
    (dashed) and the widened envelope (dotted), gain hatched; (b) no TMD vs widened."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for amp in six.amplitude_m:
        a.plot(six.speeds_rpm, amp, color="0.7", lw=1.0)
    label = "I = " + ", ".join(f"{I:g}" for I in wide.inertances_kg) + " kg"
    for i, amp in enumerate(wide.amplitude_m):
        a.plot(wide.speeds_rpm, amp, "k-", lw=1.0, label=label if i == 0 else None)
    a.plot(speeds, env, "r--", lw=1.8, label="envelope, I in [2.4, 12] kg")
    a.plot(speeds, wenv, "r:", lw=2.2, label="envelope, I up to 19.5 kg")
    a.fill_between(speeds, wenv, env, where=env > wenv, facecolor="none", hatch="///",
                   edgecolor="r", lw=0, label="gain")
    a.set_ylim(0, 1.2 * float(np.max(env)))
    a.set_title("(a) widened CVT range")
    b.semilogy(frc_speeds, no_tmd, "k-", lw=1.2, label="without TMD")
    b.semilogy(speeds, wenv, "r:", lw=2.2, label="with widened TMD")
    b.set_title("(b) without TMD vs widened envelope")
    _frc_axes(a, b)
    return _save(fig, path)
