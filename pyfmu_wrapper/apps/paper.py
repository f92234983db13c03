"""Reproduction of the paper's numerical results (Figs 4-7 and the numbers of Sec 5.4).

Two amplitude conventions are computed, each by real simulation (dry friction makes the
response nonlinear in the excitation amplitude, so nothing is rescaled):

- ``as_printed``: excitation force K A cos(w t) with A = 0.02955 m, as eqs 8, 12 and 14 read;
- ``paper_scale``: an effective excitation amplitude A / 2 (crank_amplitude = 0.014775 m),
  the convention whose no-TMD amplitudes match the paper's 0.044 / 0.256 / 0.051 m
  (MODEL_NOTES: the printed equations give about twice those).

For each: the no-TMD amplitude at 220 rpm, at the no-TMD resonance (the FRC's peak, found by
a bounded search) and at 230 rpm; the envelope (minimum over 200 inertances in [2.4, 12] kg)
there, the inertance achieving it (the FMU's ``inertance`` output at that setting), and the
reduction factor no-TMD / envelope. The figures use the convention that matches the paper.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import conventions, fmus, plots, relations
from ..analysis import frc as frc_mod
from ..analysis.sweep import Execution, SweepGrid, SweepResult, run_sweep
from ..outputs import json_text

CRANK_AMPLITUDE_M = conventions.CRANK_AMPLITUDE_M
CONVENTIONS: dict[str, float] = {c.name: c.crank_amplitude_m / CRANK_AMPLITUDE_M
                                 for c in conventions.CONVENTIONS.values()}   # x A
KEYS = ("220", "resonance", "230")
PAPER: dict[str, dict[str, float]] = {
    "no_tmd_m": {"220": 0.044, "resonance": 0.256, "230": 0.051},
    "envelope_m": {"220": 0.0043, "resonance": 0.0036, "230": 0.0036},
    "reduction": {"220": 10.0, "resonance": 71.0, "230": 14.0},
}
TOLERANCE = {"no_tmd_m": 0.03, "envelope_m": 0.20}   # agreement required with the paper
WIDENED_INERTANCES_KG = (14.5, 17.0, 19.5)


def widened_cvt_ratio_max(params: Mapping[str, float] | None = None) -> float:
    """Fig 7: the maximum ratio raised by 31 % (1.893 -> 2.48) "to 19.5 kg"; I(2.48) is
    19.46 kg with the paper's I_1, I_2, d_p, so the widened range uses the ratio reaching
    19.5 kg exactly (r = 2.4828, +31.2 %)."""
    return relations.ratio_for_inertance(WIDENED_INERTANCES_KG[-1],
                                         {**(params or {}), "cvt_ratio_max": math.inf})


@dataclass
class Settings:
    """What the reproduction computes. Speeds in rpm, inertances in kg."""

    speeds_rpm: np.ndarray
    frc_speeds_rpm: np.ndarray
    n_inertances: int = frc_mod.PAPER_ENVELOPE_POINTS
    n_workers: int = 2
    scheduler: str | None = None
    path: str = "coupled"
    progress: bool | None = None
    cosim_check: bool = True
    method: str = "continuation"  # sweeps: "continuation" or "pointwise" (analysis.sweep)

    def execution(self, client: Any, **kw: Any) -> Execution:
        """How the sweeps run: on ``client``, with these settings' workers and progress."""
        return Execution(client=client, n_workers=self.n_workers, progress=self.progress,
                         **kw)

    @classmethod
    def default(cls, **kw: Any) -> Settings:
        return cls(speeds_rpm=np.arange(150.0, 250.0 + 1e-9, 1.0),
                   frc_speeds_rpm=np.arange(150.0, 250.0 + 1e-9, 0.5), **kw)


def _params(convention: str, extra: Mapping[str, float] | None = None) -> dict[str, float]:
    p = {"crank_amplitude": CRANK_AMPLITUDE_M * CONVENTIONS[convention]}
    p.update(extra or {})
    return p


def _rel(a: float, b: float) -> float:
    return a / b - 1.0


def summary_numbers(convention: str, inertances: np.ndarray, client: Any,
                    settings: Settings) -> tuple[dict[str, dict[str, float]], dict[str, Any]]:
    """The four dicts of one convention (keys 220 / resonance / 230) and details."""
    p = _params(convention)
    s_res = frc_mod.resonance(None, p).speed_rpm
    speeds = np.array([220.0, s_res, 230.0])
    # three speeds several rpm apart per setting: point-wise shooting costs less than a
    # continued branch there (its start and the arclength steps between the speeds)
    res = run_sweep(SweepGrid(speeds, inertances_kg=inertances, no_tmd=True), params=p,
                    path=settings.path, execution=settings.execution(client, batch_speeds=3),
                    method="pointwise")
    no_tmd = res.amplitude_m[0]
    env, env_I = frc_mod.envelope(res.amplitude_m[1:], res.inertances_kg[1:])
    _, env_r = frc_mod.envelope(res.amplitude_m[1:], res.cvt_ratios[1:])
    out = {"no_tmd_m": dict(zip(KEYS, map(float, no_tmd), strict=True)),
           "envelope_m": dict(zip(KEYS, map(float, env), strict=True)),
           "envelope_inertance_kg": dict(zip(KEYS, map(float, env_I), strict=True)),
           "reduction": dict(zip(KEYS, map(float, no_tmd / env), strict=True))}
    details = {"crank_amplitude_m": p["crank_amplitude"], "resonance_rpm": s_res,
               "envelope_cvt_ratio": dict(zip(KEYS, map(float, env_r), strict=True)),
               "all_converged": bool(res.converged.all()),
               "relative_error_vs_paper": {
                   q: {k: _rel(out[q][k], PAPER[q][k]) for k in KEYS}
                   for q in ("no_tmd_m", "envelope_m", "reduction")}}
    return out, details


def matches(numbers: Mapping[str, Mapping[str, float]]) -> bool:
    """The acceptance test of the reproduction: no-TMD within 3 % and envelope within 20 % of
    the paper's values at all three keys."""
    return all(abs(_rel(numbers[q][k], PAPER[q][k])) <= TOLERANCE[q]
               for q in TOLERANCE for k in KEYS)


def _cosim_check(convention: str, numbers: Mapping[str, Mapping[str, float]],
                 details: Mapping[str, Any]) -> dict[str, Any]:
    """Envelope minima recomputed through the co-simulated pair (the main path), at the
    CVT ratios of the envelope settings; the inertance is TMDCVT's output."""
    from ..analysis.steady_state import steady_state

    p = _params(convention)
    out: dict[str, Any] = {}
    for key, s in zip(KEYS, (220.0, details["resonance_rpm"], 230.0), strict=True):
        r = details["envelope_cvt_ratio"][key]
        t0 = time.perf_counter()
        try:
            st = steady_state(s, r, p, path="cosim")
        except Exception as exc:
            out[key] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        out[key] = {"inertance_kg": st.inertance_kg, "cvt_ratio": r, "cosim_m": st.amplitude_m,
                    "coupled_m": numbers["envelope_m"][key],
                    "relative_difference": _rel(st.amplitude_m, numbers["envelope_m"][key]),
                    "converged": st.converged, "seconds": time.perf_counter() - t0}
    return out


def reproduce(out_dir: Path | str, settings: Settings | None = None) -> dict[str, Any]:
    """Compute everything, write figures (PNG), numbers (CSV, JSON) and DIR/summary.json.
    Returns the summary dict."""
    from . import paper_plots

    st = settings or Settings.default()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    inertances = frc_mod.inertance_grid(n=st.n_inertances)
    summary: dict[str, Any] = {}
    details: dict[str, Any] = {"tolerance": TOLERANCE, "path": st.path,
                               "n_inertances": st.n_inertances}
    from .. import dask_cluster

    client, cluster = dask_cluster.start(st.n_workers, st.scheduler)
    try:
        for conv in CONVENTIONS:
            summary[conv], details[conv] = summary_numbers(conv, inertances, client, st)
        ok = {c: matches(summary[c]) for c in CONVENTIONS}
        matched = [c for c in CONVENTIONS if ok[c]]
        summary["paper"] = PAPER
        summary["matched_convention"] = matched[0] if matched else None
        details["matches"] = ok
        fig_conv = matched[0] if matched else "paper_scale"
        details["figures_convention"] = fig_conv
        p = _params(fig_conv)
        batch = {} if st.method == "pointwise" else {
            "batch_speeds": int(max(st.speeds_rpm.size, st.frc_speeds_rpm.size))}
        kw = dict(params=p, path=st.path, execution=st.execution(client, **batch),
                  method=st.method)

        grid = run_sweep(SweepGrid(st.speeds_rpm, inertances_kg=inertances, no_tmd=True), **kw)
        grid.to_csv(out / "envelope_grid.csv")
        grid.to_json(out / "envelope_grid.json")
        no_tmd_other = {c: frc_mod.frc(st.frc_speeds_rpm, None, _params(c))
                        for c in CONVENTIONS}
        six = run_sweep(SweepGrid(st.frc_speeds_rpm, inertances_kg=fmus.PAPER_INERTANCES_KG),
                        **kw)
        env, env_I = frc_mod.envelope(grid.amplitude_m[1:], grid.inertances_kg[1:])
        wide_p = _params(fig_conv, {"cvt_ratio_max": widened_cvt_ratio_max()})
        wide = run_sweep(SweepGrid(st.speeds_rpm, inertances_kg=WIDENED_INERTANCES_KG),
                         **dict(kw, params=wide_p))
        stacked = np.vstack([grid.amplitude_m[1:], wide.amplitude_m])
        all_I = np.concatenate([grid.inertances_kg[1:], wide.inertances_kg])
        wenv, wenv_I = frc_mod.envelope(stacked, all_I)
        details["grid_all_converged"] = bool(grid.converged.all() and six.converged.all()
                                             and wide.converged.all())
        details["grid_points"] = int(grid.amplitude_m.size + six.amplitude_m.size
                                     + wide.amplitude_m.size)
        details["grid_wall_s"] = grid.wall_s
        curves = _figure_curves(st, kw, wide_p, inertances, env, wenv, wide, no_tmd_other)
        details["figure_refinement_points"] = curves["points"]
        s_res = details[fig_conv]["resonance_rpm"]
        # Fig 7(b): the widened envelope at the summary's speeds (200 I and the 3 widened)
        at_keys = run_sweep(SweepGrid([220.0, s_res, 230.0],
                                      inertances_kg=WIDENED_INERTANCES_KG),
                            **dict(kw, params=wide_p))
        widened = dict(summary[fig_conv])
        widened["envelope_m"] = {k: min(widened["envelope_m"][k],
                                        float(np.min(at_keys.amplitude_m[:, j])))
                                 for j, k in enumerate(KEYS)}
        widened["reduction"] = {k: widened["no_tmd_m"][k] / widened["envelope_m"][k]
                                for k in KEYS}
        details[fig_conv]["widened_envelope_m"] = widened["envelope_m"]
        details[fig_conv]["widened_reduction"] = widened["reduction"]
    finally:
        dask_cluster.stop(client, cluster)
    if st.cosim_check:
        details["cosim_check"] = {c: _cosim_check(c, summary[c], details[c])
                                  for c in CONVENTIONS}

    conv = conventions.get(fig_conv)
    _write_csvs(out, st, no_tmd_other, six, grid, env, env_I, wide, wenv, wenv_I)
    for name in ("fig5_six_frcs", "fig6_envelope", "fig7_widened"):
        extra = {"peak_refinement": curves[name]} if name in curves else {}
        conventions.write_csv_sidecar(out / f"{name}.csv", conv, extra)
    conventions.write_csv_sidecar(out / "fig4_no_tmd.csv", conv, {
        "columns": {f"no_tmd_{c}_m": conventions.get(c).fields() for c in CONVENTIONS},
        "peak_refinement": curves["fig4_no_tmd"]})
    conventions.stamp_json_file(out / "envelope_grid.json", conv)
    no_s, no_a = curves["no_tmd"][fig_conv]
    paper_plots.fig4(out / "fig4_no_tmd.png", st.frc_speeds_rpm,
                     {c: a for c, (_, a) in curves["no_tmd"].items()}, fig_conv,
                     no_tmd_speeds={c: s for c, (s, _) in curves["no_tmd"].items()})
    paper_plots.fig5(out / "fig5_six_frcs.png", six, conv.label)
    paper_plots.fig6(out / "fig6_envelope.png", six, no_s, no_a, curves["speeds"],
                     curves["env"], summary[fig_conv], s_res, conv.label)
    paper_plots.fig7(out / "fig7_widened.png", six, curves["wide"], no_s, no_a,
                     curves["speeds"], curves["env"], curves["wenv"], widened, s_res,
                     conv.label)
    details["wall_s"] = time.perf_counter() - t_start
    (out / "summary.json").write_text(json_text(summary, indent=2))
    (out / "details.json").write_text(json_text(conventions.stamp(details, conv), indent=2))
    return summary


def _figure_curves(st: Settings, kw: Mapping[str, Any], wide_p: Mapping[str, float],
                   inertances: np.ndarray, env: np.ndarray, wenv: np.ndarray,
                   wide: SweepResult, no_tmd: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The plotted curves with fine speeds added between the grid neighbours of their peaks
    (plots.peak_speeds), so the figures show the peaks as computed rather than as polygons
    of the speed step: the envelopes (all inertances at the fine speeds), the widened FRCs
    and the no-TMD FRC of each convention. Also the refinement points, for the sidecars."""
    fine = np.unique(np.concatenate([plots.peak_speeds(st.speeds_rpm, e, points=13,
                                                       max_peaks=1) for e in (env, wenv)]))
    fine_w = np.unique(np.concatenate([fine, *(plots.peak_speeds(st.speeds_rpm, a, points=21,
                                                                  max_peaks=1)
                                               for a in wide.amplitude_m)]))
    out: dict[str, Any] = {"speeds": st.speeds_rpm, "env": env, "wenv": wenv, "points": 0,
                           "wide": {I: (wide.speeds_rpm, a) for I, a in
                                    zip(wide.inertances_kg, wide.amplitude_m, strict=True)}}
    if fine_w.size:
        fw = run_sweep(SweepGrid(fine_w, inertances_kg=WIDENED_INERTANCES_KG),
                       **dict(kw, params=wide_p))
        out["points"] += fw.amplitude_m.size
        out["wide"] = {I: plots.merge_curve(wide.speeds_rpm, a, fine_w, fa) for I, a, fa in
                       zip(wide.inertances_kg, wide.amplitude_m, fw.amplitude_m, strict=True)}
    if fine.size:
        fg = run_sweep(SweepGrid(fine, inertances_kg=inertances), **kw)
        out["points"] += fg.amplitude_m.size
        f_env, _ = frc_mod.envelope(fg.amplitude_m, fg.inertances_kg)
        f_w = fw.amplitude_m[:, np.isin(fine_w, fine)]
        f_wenv = np.minimum(f_env, f_w.min(axis=0))
        out["speeds"], out["env"] = plots.merge_curve(st.speeds_rpm, env, fine, f_env)
        out["wenv"] = plots.merge_curve(st.speeds_rpm, wenv, fine, f_wenv)[1]
        out["fig6_envelope"] = {"speeds_rpm": fine, "envelope_m": f_env}
        out["fig7_widened"] = {"speeds_rpm": fine, "envelope_m": f_env,
                               "widened_envelope_m": f_wenv}
    out["no_tmd"], out["fig4_no_tmd"] = {}, {}
    for c, a in no_tmd.items():
        fs = plots.peak_speeds(st.frc_speeds_rpm, a)
        fa = frc_mod.frc(fs, None, _params(c)) if fs.size else np.empty(0)
        out["points"] += fs.size
        out["no_tmd"][c] = plots.merge_curve(st.frc_speeds_rpm, a, fs, fa)
        out["fig4_no_tmd"][c] = {"speeds_rpm": fs, "no_tmd_m": fa}
    return out


def _write_csvs(out: Path, st: Settings, no_tmd_other: Mapping[str, np.ndarray],
                six: SweepResult, grid: SweepResult, env: np.ndarray, env_I: np.ndarray,
                wide: SweepResult, wenv: np.ndarray, wenv_I: np.ndarray) -> None:
    def save(name: str, header: list[str], cols: list[np.ndarray]) -> None:
        np.savetxt(out / name, np.column_stack(cols), delimiter=",",
                   header=",".join(header), comments="", fmt="%.10g")

    save("fig4_no_tmd.csv", ["speed_rpm"] + [f"no_tmd_{c}_m" for c in no_tmd_other],
         [st.frc_speeds_rpm, *no_tmd_other.values()])
    save("fig5_six_frcs.csv", ["speed_rpm"] + [f"I_{I:g}kg_m" for I in six.inertances_kg],
         [six.speeds_rpm, *six.amplitude_m])
    save("fig6_envelope.csv", ["speed_rpm", "no_tmd_m", "envelope_m", "envelope_inertance_kg"],
         [grid.speeds_rpm, grid.amplitude_m[0], env, env_I])
    save("fig7_widened.csv", ["speed_rpm", "envelope_m", "widened_envelope_m",
                              "widened_inertance_kg"]
         + [f"I_{I:g}kg_m" for I in wide.inertances_kg],
         [grid.speeds_rpm, env, wenv, wenv_I, *wide.amplitude_m])
