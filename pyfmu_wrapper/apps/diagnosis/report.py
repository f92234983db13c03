"""Run the diagnosis and write DIR/diagnosis.json + DIR/report.md with PNG figures."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...outputs import json_text
from . import fitting, weights
from .data import Dataset, read_dataset
from .effects import EFFECTS

BANDS_PER_SETTING = 3


def plus_minus(value: float, stderr: float) -> str:
    """``value ± stderr`` with the standard error to two significant digits and the value
    to the same decimal place: ``0.0307 ± 0.0010``; ``value`` alone (4 significant digits)
    when the error is not a finite positive number."""
    if not (math.isfinite(stderr) and stderr > 0) or not math.isfinite(value):
        return f"{value:.4g}"
    decimals = max(0, 1 - math.floor(math.log10(stderr)))
    return f"{value:.{decimals}f} ± {stderr:.{decimals}f}"


def with_uncertainty(parameter: dict) -> str:
    """A fitted parameter of diagnosis.json as ``value ± stderr unit`` (no unit for 1)."""
    unit = parameter.get("unit") or ""
    text = plus_minus(float(parameter["value"]), float(parameter["stderr"]))
    return text if unit in ("", "1") else f"{text} {unit}"


def _regions(ds: Dataset, residual: np.ndarray) -> list[dict]:
    """Speed bands per setting ranked by their share of the squared nominal residual."""
    total = float(np.sum(residual ** 2)) or 1.0
    out = []
    for s in ds.settings():
        ii = sorted((i for i, q in enumerate(ds.points) if q.setting == s),
                    key=lambda i: ds.points[i].speed_rpm)
        for band in np.array_split(np.array(ii), min(BANDS_PER_SETTING, len(ii))):
            sp = [ds.points[i].speed_rpm for i in band]
            out.append({"config": s[0], "ratio": s[1], "speed_rpm_min": min(sp),
                        "speed_rpm_max": max(sp),
                        "share": float(np.sum(residual[band] ** 2) / total),
                        "_idx": [int(i) for i in band]})
    return sorted(out, key=lambda r: -r["share"])


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x ** 2))) if len(x) else math.nan


def diagnose(ds: Dataset, client=None, progress: bool | None = False,
             effects: Sequence[str] | None = None) -> dict:
    """Full diagnosis of a dataset; returns the internal result (see write_outputs).
    ``effects``: candidate subset (default: the whole library)."""
    t0 = time.perf_counter()
    effects = tuple(EFFECTS) if effects is None else tuple(effects)
    unknown = set(effects) - set(EFFECTS)
    if unknown or not effects:
        raise ValueError(f"effects: unknown {sorted(unknown)}; known: {', '.join(EFFECTS)}")
    sur = fitting.build_surrogates(ds, effects, client=client, progress=progress)
    y = np.log([q.amplitude_m for q in ds.points])
    resid = y - sur.nominal
    noise = fitting.estimate_noise(ds, resid)
    cands = sorted((fitting.cross_validate(ds, sur, noise, n) for n in effects),
                   key=lambda c: c.heldout_rms_log_after)
    floor = noise.floor_rms_log
    rms_before = _rms(resid)
    effect, after, shrink = fitting.verdict(cands, floor, rms_before, len(y), resid,
                                           noise.sigma)
    groups = [q.setting for q in ds.points]
    held = np.vstack([c.heldout_residual for c in cands])
    w = weights.pseudo_bma_plus([weights.NOMINAL] + [c.effect for c in cands],
                                np.vstack([resid, held]), noise.sigma, groups)
    p_unexplained = weights.unexplained_probability(held, noise.sigma,
                                                    fitting.EXPLAINED_FACTOR, groups)
    return {"weights": w, "confidence": weights.verdict_confidence(effect, w, p_unexplained),
            "p_unexplained": p_unexplained,
"dataset": ds, "surrogates": sur, "noise": noise, "residual": resid,
            "candidates": cands, "regions": _regions(ds, resid), "verdict": effect,
            "after": after, "shrink": shrink, "rms_before": rms_before,
            "seconds": time.perf_counter() - t0}


def to_json(res: dict) -> dict:
    """diagnosis.json: exactly the keys noise_floor_rms_log, gap {rms_log, where},
    calibration {} (no nominal parameter is calibrated: always empty), candidates [{effect,
    parameters, shape, heldout_rms_log_before, heldout_rms_log_after, shrink, weight}] and
    verdict {effect, effects, confidence, heldout_rms_log_after, shrink} (the contract in
    docs/diagnosis.md)."""
    w: weights.ModelWeights = res["weights"]
    conf: weights.VerdictConfidence = res["confidence"]
    cands = []
    for c in res["candidates"]:
        eff = EFFECTS[c.effect]
        val = eff.to_reported(c.magnitude)
        if c.effect == "belt_elasticity" and c.magnitude > 0:   # delta method for omega_b
            se = 0.5 * val / c.magnitude * c.magnitude_stderr
        else:
            se = c.magnitude_stderr
        cands.append({"effect": c.effect,
                      "parameters": {eff.parameter: {"value": val, "stderr": se,
                                                     "unit": eff.unit}},
                      "shape": {},
                      "heldout_rms_log_before": c.heldout_rms_log_before,
                      "heldout_rms_log_after": c.heldout_rms_log_after,
                      "shrink": c.shrink,
                      "weight": w.of(c.effect)})
    where = [{k: r[k] for k in ("config", "ratio", "speed_rpm_min", "speed_rpm_max", "share")}
             for r in res["regions"]]
    return {"noise_floor_rms_log": res["noise"].floor_rms_log,
            "gap": {"rms_log": res["rms_before"], "where": where},
            "calibration": {},
            "candidates": cands,
            "verdict": {"effect": res["verdict"], "effects": list(conf.effects),
                        "confidence": conf.confidence,
                        "heldout_rms_log_after": res["after"], "shrink": res["shrink"]}}


def _label(s: tuple, params: dict | None = None) -> str:
    """Title of a setting; with ``params``, the inertance RigEffects outputs at its ratio."""
    if s[0] == "no_tmd":
        return "no TMD"
    if params is None:
        return f"TMD, r = {s[1]:g}"
    from ...analysis.period_map import fmu_tmd_setting

    inertance, _ = fmu_tmd_setting("RigEffects", params, s[1])
    return f"TMD, r = {s[1]:g} (I = {inertance:.1f} kg)"


def _plots(res: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds: Dataset = res["dataset"]
    best = res["candidates"][0]
    settings = ds.settings()
    prm = fitting._nominal_params(ds)
    fig, axes = plt.subplots(2, math.ceil(len(settings) / 2), figsize=(16, 7.5), squeeze=False)
    for ax, s in zip(axes.flat, settings, strict=False):
        ii = sorted((i for i, q in enumerate(ds.points) if q.setting == s),
                    key=lambda i: ds.points[i].speed_rpm)
        sp = [ds.points[i].speed_rpm for i in ii]
        ax.semilogy(sp, [ds.points[i].amplitude_m for i in ii], "ko", ms=4, label="data")
        ax.semilogy(sp, np.exp(res["surrogates"].nominal[ii]), "b-", label="nominal model")
        ax.semilogy(sp, np.exp(best.fitted_log[ii]), "r--", label=f"+ {best.effect}")
        ax.set_title(_label(s, prm))
        ax.set_xlabel("servo speed [rpm]")
        ax.set_ylabel("main-mass amplitude [m]")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(settings):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("Frequency response: data vs nominal vs best augmented model (models "
                 "evaluated at the measured speeds)")
    fig.tight_layout()
    fig.savefig(out / "frc_overlays.png", dpi=90)
    plt.close(fig)

    z = res["residual"] / res["noise"].sigma
    fig, ax = plt.subplots(figsize=(11, 4))
    for row, s in enumerate(settings):
        ii = [i for i, q in enumerate(ds.points) if q.setting == s]
        sc = ax.scatter([ds.points[i].speed_rpm for i in ii], [row] * len(ii), c=z[ii],
                        cmap="coolwarm", vmin=-5, vmax=5, s=90, marker="s")
    ax.set_yticks(range(len(settings)), [_label(s, prm) for s in settings])
    ax.set_xlabel("servo speed [rpm]")
    ax.set_title("Residual map: ln(data / nominal) in units of the per-point noise floor")
    fig.colorbar(sc, ax=ax, label="residual / noise")
    fig.tight_layout()
    fig.savefig(out / "residual_map.png", dpi=90)
    plt.close(fig)


#: runner-ups the Verdict section names with their weights
RUNNERS_UP = 2


def _model_label(name: str) -> str:
    return "the nominal model (none)" if name == weights.NOMINAL else name


def _confidence_text(res: dict, js: dict) -> str:
    """The Verdict section's sentence on how sure the verdict is and what else was close."""
    w: weights.ModelWeights = res["weights"]
    v = js["verdict"]
    order = sorted(range(len(w.names)), key=lambda k: -w.weight[k])
    if v["effect"] == "unexplained":
        head = (f"Confidence {v['confidence']:.2f}: the share of Bayesian-bootstrap "
                f"resamplings of the settings in which no candidate reaches "
                f"{fitting.EXPLAINED_FACTOR}x the noise floor.")
        others = order[:RUNNERS_UP]
        lead = "Largest weights"
    else:
        what = "the nominal model's" if v["effect"] == "none" else f"{v['effect']}'s"
        head = (f"Confidence {v['confidence']:.2f} ({what} pseudo-BMA+ weight among the "
                "nominal model and the candidates, from their held-out predictive "
                "densities).")
        others = [k for k in order if w.names[k] != v["effect"]][:RUNNERS_UP]
        lead = "Closest alternatives"
    if v["effect"] == "none":
        head += (f" The candidates contain the nominal model (magnitude 0), so near-zero fits "
                 f"share its weight: 1/{len(w.names)} = {1 / len(w.names):.2f} is no "
                 "evidence against `none`.")
    alts = ", ".join(f"{_model_label(w.names[k])} (weight {w.weight[k]:.2f})" for k in others)
    return f"{head} {lead}: {alts}." if alts else head


def _markdown(res: dict, js: dict) -> str:
    n = res["noise"]
    v = js["verdict"]
    floor = js["noise_floor_rms_log"]
    L = ["# Sim-to-real gap diagnosis", "",
         f"Data: `{res['dataset'].path}` ({len(res['dataset'].points)} points, "
         f"{len(res['dataset'].settings())} settings). Residuals are natural-log amplitude "
         "ratios ln(data / model); 0.01 is about a 1 % amplitude error.", "",
         "## Verdict", ""]
    if v["effect"] == "none":
        L.append(f"**none** — the nominal model fits within the noise floor "
                 f"(RMS {js['gap']['rms_log']:.4f} vs noise floor {floor:.4f}).")
    elif v["effect"] == "unexplained":
        c = js["candidates"][0]
        L.append(f"**unexplained** — no candidate brings the held-out residual within "
                 f"{fitting.EXPLAINED_FACTOR}x the noise floor ({floor:.4f}). Best partial "
                 f"candidate: **{c['effect']}** (held-out {c['heldout_rms_log_after']:.4f}, "
                 f"shrink {c['shrink']:.0%}).")
    else:
        c = js["candidates"][0]
        (pn, pv), = c["parameters"].items()
        L.append(f"**{v['effect']}** ({EFFECTS[v['effect']].description}) — held-out RMS "
                 f"log residual {js['gap']['rms_log']:.4f} -> "
                 f"{v['heldout_rms_log_after']:.4f} (noise floor {floor:.4f}), shrink "
                 f"{v['shrink']:.0%}; fitted {pn} = {with_uncertainty(pv)}.")
        if len(js["candidates"]) > 1:
            c2 = js["candidates"][1]
            L += ["", f"Runner-up: {c2['effect']} (held-out "
                  f"{c2['heldout_rms_log_after']:.4f}). A runner-up within 1.5x the noise "
                  "floor too means the data separate the two only by the ranking."]
    L += ["", _confidence_text(res, js)]
    L += ["", "## Where the gap is", "",
          f"Noise floor (RMS of the per-point noise): **{floor:.4f}**; amplitude noise "
          f"{n.sigma_amp:.4f}, speed jitter std {n.sigma_speed_rpm:.3f} rpm. Obtained by: "
          f"{n.method}.", "",
          f"Gap (RMS of ln(data/nominal)): **{js['gap']['rms_log']:.4f}** = "
          f"{js['gap']['rms_log'] / floor:.2f} x the noise floor.", "",
          "![residual map](residual_map.png)", "",
          "| rank | setting | speeds [rpm] | share of squared residual | held-out RMS before "
          "| after (best candidate) | shrink |", "|---|---|---|---|---|---|---|"]
    best = res["candidates"][0]
    prm = fitting._nominal_params(res["dataset"])
    y = np.log([q.amplitude_m for q in res["dataset"].points])
    for k, r in enumerate(res["regions"][:10]):
        idx = r["_idx"]
        b = _rms(y[idx] - res["surrogates"].nominal[idx])
        a = _rms(best.heldout_residual[idx])
        L.append(f"| {k + 1} | {_label((r['config'], r['ratio']), prm)} | {r['speed_rpm_min']:g}-"
                 f"{r['speed_rpm_max']:g} | {r['share']:.1%} | {b:.4f} | {a:.4f} | "
                 f"{1 - a / b:.0%} |")
    L += ["", "## Which effect", "",
          "Each candidate's magnitude is fitted with the nominal parameters fixed and scored "
          "on the setting left out (leave-one-setting-out cross-validation; a setting = "
          "configuration + CVT ratio). Ranked by held-out RMS log residual. Weight: "
          "pseudo-BMA+ weight from the held-out predictive densities (docs/diagnosis.md, "
          f"Confidence); the nominal model's is {res['weights'].of(weights.NOMINAL):.3f}.",
          "",
          "| rank | effect | fitted parameter | held-out before | held-out after | shrink "
          "| weight |",
          "|---|---|---|---|---|---|---|"]
    for k, c in enumerate(js["candidates"]):
        (pn, pv), = c["parameters"].items()
        L.append(f"| {k + 1} | {c['effect']} | {pn} = {with_uncertainty(pv)} | "
                 f"{c['heldout_rms_log_before']:.4f} | "
                 f"{c['heldout_rms_log_after']:.4f} | {c['shrink']:.0%} | "
                 f"{c['weight']:.3f} |")
    L += ["", "## How far it shrinks", "", "![FRC overlays](frc_overlays.png)", "",
          f"Diagnosis took {res['seconds']:.1f} s ({res['surrogates'].simulations} steady "
          f"states; {res['surrogates'].branch_switches} candidate predictions moved to a "
          f"second stable orbit nearer the data, {res['surrogates'].failed} failed solves "
          "interpolated over the magnitude). Effect equations: docs/diagnosis.md.", ""]
    return "\n".join(L)


def write_outputs(res: dict, out: Path) -> dict:
    """Write diagnosis.json, report.md, frc_overlays.png, residual_map.png into ``out``."""
    js = to_json(res)
    text = json_text(js, indent=2)      # strict JSON; fails before any file is written
    markdown = _markdown(res, js)
    out.mkdir(parents=True, exist_ok=True)
    _plots(res, out)
    (out / "report.md").write_text(markdown)
    (out / "diagnosis.json").write_text(text)
    return json.loads(text)


def run(csv_path: str | Path, out: str | Path, workers: int = 2,
        progress: bool | None = None, effects: Sequence[str] | None = None) -> dict:
    """Validate, diagnose (dask LocalCluster with ``workers`` processes; 0 = serial) and
    write the outputs. A malformed file raises before anything is written."""
    ds = read_dataset(csv_path)
    client = cluster = None
    if workers > 0:
        from ... import dask_cluster

        client, cluster = dask_cluster.start(workers)
    try:
        res = diagnose(ds, client, progress=progress, effects=effects)
    finally:
        if client is not None:
            dask_cluster.stop(client, cluster)
    return write_outputs(res, Path(out))
