"""Run the diagnosis and write DIR/diagnosis.json + DIR/report.md with PNG figures."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ...outputs import json_text
from . import calibration, fitting, observation, selection, weights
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
             effects: Sequence[str] | None = None, pairs: bool = True) -> dict:
    """Full diagnosis of a dataset; returns the internal result (see write_outputs).
    ``effects``: candidate subset (default: the whole library); ``pairs``: consider two
    effects at once where the best single leaves a significant held-out residual."""
    t0 = time.perf_counter()
    effects = tuple(EFFECTS) if effects is None else tuple(effects)
    unknown = set(effects) - set(EFFECTS)
    if unknown or not effects:
        raise ValueError(f"effects: unknown {sorted(unknown)}; known: {', '.join(EFFECTS)}")
    pnom = fitting._nominal_params(ds)
    y = np.log([q.amplitude_m for q in ds.points])
    nominal_log, init = calibration.evaluate(ds, pnom, {}, client, progress)
    resid = y - nominal_log
    noise = fitting.estimate_noise(ds, resid)
    cal = calibration.calibrate(ds, pnom, nominal_log, init, noise.sigma, client, progress)
    # the smooth effects' changes of ln A at the nominal parameters, added to the calibrated
    # nominal; the effects with coexisting orbits at the calibrated parameters, where their
    # folds lie (docs/diagnosis.md, "Calibration")
    at_cal = tuple(e for e in effects if EFFECTS[e].branch_jumps)
    smooth = tuple(e for e in effects if e not in at_cal)
    sur = fitting.build_surrogates(ds, smooth, client=client, progress=progress,
                                   nominal=(nominal_log, init))
    sur.shift(cal.log_amplitude - nominal_log)
    if at_cal:
        folds = fitting.build_surrogates(ds, at_cal, client=client, progress=progress,
                                         nominal=(cal.log_amplitude, cal.init),
                                         overrides=calibration.overrides(ds, cal.params))
        sur.merge(folds)
    sur.simulations += len(init) + cal.simulations
    return decide(ds, resid, noise, cal, sur, effects, pairs, t0)


def decide(ds: Dataset, resid: np.ndarray, noise: fitting.NoiseModel,
           cal: calibration.Calibration, sur: fitting.Surrogates, effects: Sequence[str],
           pairs: bool = True, t0: float | None = None) -> dict:
    """Everything after the simulations: the families' fits on top of the calibrated nominal
    (selection.select), the verdict, the weights and the confidence. ``resid``: ln(data /
    uncalibrated nominal); ``sur``: the surrogates at the calibrated nominal."""
    y = np.log([q.amplitude_m for q in ds.points])
    groups = selection.cv_groups(ds.points)
    ratios = np.array([q.ratio if q.ratio is not None else 1.0 for q in ds.points])
    eng = selection.Engine(y, noise.sigma, groups, cal.jacobian, cal.z,
                           calibration.prior_sd())
    sel = selection.select(eng, sur, y, ratios, effects, pairs=pairs)
    models = sel.models()
    named = sel.named
    keep = observation.settled(named.heldout, noise.sigma)
    # the held-out RMS over the readings the named model reads as settled, against the
    # noise of those readings (observation.py)
    after = _rms(named.heldout[keep])
    if after > fitting.EXPLAINED_FACTOR * _rms(noise.sigma[keep]):
        verdict = "unexplained"
    elif named.family.name == "none":
        verdict = "none"
    elif len(named.family.effects) == 2:
        verdict = "compound"
    else:
        verdict = named.family.name
    held = np.vstack([m.heldout for m in models])
    w = weights.pseudo_bma_plus([m.family.name for m in models], held, noise.sigma, groups,
                                penalty=[m.penalty for m in models])
    p_unexplained = weights.unexplained_probability(
        held, noise.sigma, fitting.EXPLAINED_FACTOR, groups,
        keep=observation.settled(held, noise.sigma[None]))
    conf = weights.verdict_confidence("unexplained" if verdict == "unexplained"
                                      else named.family.name, w, p_unexplained)
    rms_before = _rms(resid)
    return {"weights": w, "confidence": conf, "p_unexplained": p_unexplained,
            "dataset": ds, "surrogates": sur, "noise": noise, "residual": resid,
            "calibration": cal, "selection": sel, "models": models, "named": named,
            "regions": _regions(ds, resid), "verdict": verdict, "after": after,
            "after_all": _rms(named.heldout), "settled": keep,
            "shrink": 1.0 - after / rms_before if rms_before > 0 else 0.0,
            "rms_before": rms_before,
            "seconds": 0.0 if t0 is None else time.perf_counter() - t0}


def _parameters(fit: selection.FamilyFit) -> dict:
    """The fitted magnitudes of a model as diagnosis.json's `parameters`."""
    out = {}
    se = fit.magnitude_stderr()
    for k, name in enumerate(fit.family.effects):
        eff = EFFECTS[name]
        mag, mse = float(fit.magnitudes[k]), float(se[k])
        val = eff.to_reported(mag)
        if name == "belt_elasticity" and mag > 0:   # delta method for omega_b
            mse = 0.5 * val / mag * mse
        out[eff.parameter] = {"value": val, "stderr": mse, "unit": eff.unit}
    return out


def to_json(res: dict) -> dict:
    """diagnosis.json: the keys noise_floor_rms_log, gap {rms_log, where}, calibration
    {parameter: {nominal, fitted, se}}, candidates [{effect, effects, parameters, shape,
    heldout_rms_log_before, heldout_rms_log_after, shrink, heldout_elpd, penalty, weight}]
    and verdict {effect, effects, confidence, heldout_rms_log_after, shrink, margins} (the
    contract in docs/diagnosis.md)."""
    w: weights.ModelWeights = res["weights"]
    conf: weights.VerdictConfidence = res["confidence"]
    before = res["rms_before"]
    cands = []
    for m in res["models"]:
        if m.family.name == weights.NOMINAL:
            continue
        keep = observation.settled(m.heldout, res["noise"].sigma)
        after = _rms(m.heldout[keep])
        cands.append({"effect": m.family.name, "effects": list(m.family.effects),
                      "parameters": _parameters(m),
                      "shape": dict(m.shape),
                      "heldout_rms_log_before": before,
                      "heldout_rms_log_after": after,
                      "transient_readings": int(np.sum(~keep)),
                      "shrink": 1.0 - after / before if before > 0 else 0.0,
                      "heldout_elpd": m.elpd, "penalty": m.penalty,
                      "weight": w.of(m.family.name)})
    where = [{k: r[k] for k in ("config", "ratio", "speed_rpm_min", "speed_rpm_max", "share")}
             for r in res["regions"]]
    cal: calibration.Calibration = res["calibration"]
    mg: selection.Margins = res["selection"].margins
    return {"noise_floor_rms_log": res["noise"].floor_rms_log,
            "gap": {"rms_log": before, "where": where},
            "calibration": cal.moved(cal.z + res["named"].dz),
            "candidates": cands,
            "verdict": {"effect": res["verdict"], "effects": list(conf.effects),
                        "confidence": conf.confidence,
                        "heldout_rms_log_after": res["after"], "shrink": res["shrink"],
                        "heldout_rms_log_all": res["after_all"],
                        "transient_readings": _transients(res),
                        "evidence": [{"model": e.model, "against": e.against,
                                      "weight": e.weight, "passed": e.passed}
                                     for e in res["selection"].evidence],
                        "margins": {"single": mg.single,
                                    "pair": mg.pair if math.isfinite(mg.pair) else None,
                                    "shape_penalty": mg.shape_penalty}}}


def _transients(res: dict) -> list[dict]:
    """The readings the named model reads as transients (observation.py), with their
    held-out residuals."""
    named = res["named"]
    return [{"config": q.config, "ratio": q.ratio, "speed_rpm": q.speed_rpm,
             "direction": q.direction, "heldout_residual_log": float(r)}
            for q, r, k in zip(res["dataset"].points, named.heldout, res["settled"],
                               strict=True)
            if not k]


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
    named = res["named"]
    none_fit = res["selection"].none
    settings = ds.settings()
    prm = fitting._nominal_params(ds)
    uncal = np.log([q.amplitude_m for q in ds.points]) - res["residual"]
    fig, axes = plt.subplots(2, math.ceil(len(settings) / 2), figsize=(16, 7.5), squeeze=False)
    for ax, s in zip(axes.flat, settings, strict=False):
        ii = sorted((i for i, q in enumerate(ds.points) if q.setting == s),
                    key=lambda i: ds.points[i].speed_rpm)
        sp = [ds.points[i].speed_rpm for i in ii]
        ax.semilogy(sp, [ds.points[i].amplitude_m for i in ii], "ko", ms=4, label="data")
        ax.semilogy(sp, np.exp(uncal[ii]), "b:", label="nominal model")
        ax.semilogy(sp, np.exp(none_fit.fitted[ii]), "b-", label="calibrated nominal")
        if named.family.name != weights.NOMINAL:
            ax.semilogy(sp, np.exp(named.fitted[ii]), "r--", label=f"+ {named.family.name}")
        ax.set_title(_label(s, prm))
        ax.set_xlabel("servo speed [rpm]")
        ax.set_ylabel("main-mass amplitude [m]")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(settings):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("Frequency response: data vs nominal, calibrated nominal and the named model "
                 "(models evaluated at the measured speeds, fitted on all settings)")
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
    return "the calibrated nominal model (none)" if name == weights.NOMINAL else name


def _confidence_text(res: dict, js: dict) -> str:
    """The Verdict section's sentence on how sure the verdict is and what else was close."""
    w: weights.ModelWeights = res["weights"]
    v = js["verdict"]
    named = res["named"].family.name
    order = sorted(range(len(w.names)), key=lambda k: -w.weight[k])
    if v["effect"] == "unexplained":
        head = (f"Confidence {v['confidence']:.2f}: the share of Bayesian-bootstrap "
                f"resamplings of the held-out half settings in which no model reaches "
                f"{fitting.EXPLAINED_FACTOR}x the noise floor.")
        others = order[:RUNNERS_UP]
        lead = "Largest weights"
    else:
        what = "the calibrated nominal model's" if named == weights.NOMINAL else f"{named}'s"
        head = (f"Confidence {v['confidence']:.2f} ({what} pseudo-BMA+ weight from the "
                "penalised held-out predictive densities, the criterion that names it).")
        top = w.names[order[0]]
        if top != named:
            head += (f" The largest weight is {_model_label(top)}'s ({w.weight[order[0]]:.2f}):"
                     " the bootstrap over held-out half settings averages the weights, the "
                     "verdict takes the total held-out density.")
        others = [k for k in order if w.names[k] != named][:RUNNERS_UP]
        lead = "Closest alternatives"
    alts = ", ".join(f"{_model_label(w.names[k])} (weight {w.weight[k]:.2f})" for k in others)
    return f"{head} {lead}: {alts}." if alts else head


def _parameter_text(c: dict) -> str:
    parts = [f"{pn} = {with_uncertainty(pv)}" for pn, pv in c["parameters"].items()]
    parts += [f"{k} = {v:.4g}" for k, v in c["shape"].items()]
    return ", ".join(parts)


def _markdown(res: dict, js: dict) -> str:
    n = res["noise"]
    v = js["verdict"]
    floor = js["noise_floor_rms_log"]
    named = res["named"]
    mg = v["margins"]
    L = ["# Sim-to-real gap diagnosis", "",
         f"Data: `{res['dataset'].path}` ({len(res['dataset'].points)} points, "
         f"{len(res['dataset'].settings())} settings). Residuals are natural-log amplitude "
         "ratios ln(data / model); 0.01 is about a 1 % amplitude error.", "",
         "## Verdict", ""]
    cal_text = ", ".join(f"{k} {c['nominal']:.4g} -> {c['fitted']:.4g} ± {c['se']:.2g}"
                         for k, c in js["calibration"].items()) or "no parameter moved"
    if v["effect"] == "none":
        L.append(f"**none** — the calibrated nominal model predicts the held-out half settings "
                 f"within the noise (held-out RMS {v['heldout_rms_log_after']:.4f}, noise "
                 f"floor {floor:.4f}; uncalibrated nominal {js['gap']['rms_log']:.4f}) and no "
                 f"effect beats it by the noise-calibrated margin ({mg['single']:.2f} in "
                 f"held-out log density) with odds of at least {selection.EVIDENCE_ODDS:g} : 1.")
    elif v["effect"] == "unexplained":
        L.append(f"**unexplained** — the best model, **{named.family.name}**, leaves a "
                 f"held-out RMS {v['heldout_rms_log_after']:.4f} above "
                 f"{fitting.EXPLAINED_FACTOR}x the noise floor ({floor:.4f}).")
    else:
        c = next(c for c in js["candidates"] if c["effect"] == named.family.name)
        what = (f"**compound**: {' and '.join(v['effects'])} (by contribution)"
                if v["effect"] == "compound" else
                f"**{v['effect']}** ({EFFECTS[v['effect']].description})")
        L.append(f"{what} — held-out RMS log residual {js['gap']['rms_log']:.4f} -> "
                 f"{v['heldout_rms_log_after']:.4f} (noise floor {floor:.4f}), shrink "
                 f"{v['shrink']:.0%}; fitted {_parameter_text(c)}.")
    tr = v["transient_readings"]
    if tr:
        listed = "; ".join(f"{_label((t['config'], t['ratio']))} at {t['speed_rpm']:g} rpm "
                           f"({t['heldout_residual_log']:+.2f})" for t in tr)
        L += ["", f"Read as transients (observation model, docs/diagnosis.md; at most "
              f"{observation.max_transients(len(res['dataset'].points))} of "
              f"{len(res['dataset'].points)} allowed), left out of the held-out RMS: "
              f"{len(tr)} reading{'s' if len(tr) > 1 else ''}, {listed}. Held-out RMS over "
              f"all readings: {v['heldout_rms_log_all']:.4f}."]
    L += ["", f"Calibration (nominal parameters, MAP with the priors of docs/diagnosis.md; "
          f"moved = more than {calibration.MOVED_SE:g} standard errors): {cal_text}."]
    L += ["", _confidence_text(res, js)]
    failed = [e for e in v["evidence"] if not e["passed"]]
    if failed:
        L += ["", "Scored higher but not named, its weight against the simpler model below "
              f"{selection.EVIDENCE_WEIGHT:g} (odds {selection.EVIDENCE_ODDS:g} : 1; "
              "docs/diagnosis.md, Method): "
              + "; ".join(f"{e['model']} against {_model_label(e['against'])}, weight "
                          f"{e['weight']:.2f}" for e in failed) + "."]
    L += ["", "## Where the gap is", "",
          f"Noise floor (RMS of the per-point noise): **{floor:.4f}**; amplitude noise "
          f"{n.sigma_amp:.4f}, speed jitter std {n.sigma_speed_rpm:.3f} rpm. Obtained by: "
          f"{n.method}.", "",
          f"Gap (RMS of ln(data/nominal)): **{js['gap']['rms_log']:.4f}** = "
          f"{js['gap']['rms_log'] / floor:.2f} x the noise floor; calibrated nominal, held "
          f"out: {_rms(res['selection'].none.heldout):.4f}.", "",
          "![residual map](residual_map.png)", "",
          "| rank | setting | speeds [rpm] | share of squared residual | RMS before "
          "| held-out after (named model) | shrink |", "|---|---|---|---|---|---|---|"]
    prm = fitting._nominal_params(res["dataset"])
    for k, r in enumerate(res["regions"][:10]):
        idx = r["_idx"]
        b = _rms(res["residual"][idx])
        a = _rms(named.heldout[idx])
        L.append(f"| {k + 1} | {_label((r['config'], r['ratio']), prm)} | {r['speed_rpm_min']:g}-"
                 f"{r['speed_rpm_max']:g} | {r['share']:.1%} | {b:.4f} | {a:.4f} | "
                 f"{1 - a / b:.0%} |")
    pair_note = (f"pairs of the {selection.PAIR_TOP} best singles were considered (the best "
                 f"single left a significant held-out residual), margin {mg['pair']:.2f}"
                 if res["selection"].pairs_considered else
                 "pairs were not considered (the best single's held-out residual is within "
                 "the noise)")
    L += ["", "## Which effect", "",
          "Every model is fitted on top of the calibrated nominal (calibration re-adjusted "
          "jointly, priors kept) on all data but one half of a setting and scored on the "
          "half left out (a setting = configuration + CVT ratio, split into two interleaved "
          "halves along speed). Score: held-out log predictive density (elpd) minus "
          "the penalty: the calibration's prior cost plus the noise-calibrated margins, "
          f"{mg['single']:.2f} for an effect, {mg['shape_penalty']:.2f} per fitted shape "
          f"parameter; {pair_note}. The verdict names the highest score if its pseudo-BMA+ "
          "weight against the simpler model it was chosen over (the calibrated nominal for an "
          f"effect, the best single for a pair) is at least {selection.EVIDENCE_WEIGHT:g}, "
          "else that simpler model; weight: its "
          "pseudo-BMA+ weight (docs/diagnosis.md, Confidence); the calibrated nominal's "
          f"weight is {res['weights'].of(weights.NOMINAL):.3f} (elpd "
          f"{res['selection'].none.elpd:.1f}).", "",
          "| rank | model | fitted parameters | held-out RMS after | shrink | elpd | penalty "
          "| weight |",
          "|---|---|---|---|---|---|---|---|"]
    for k, c in enumerate(js["candidates"]):
        L.append(f"| {k + 1} | {c['effect']} | {_parameter_text(c)} | "
                 f"{c['heldout_rms_log_after']:.4f} | {c['shrink']:.0%} | "
                 f"{c['heldout_elpd']:.1f} | {c['penalty']:.2f} | {c['weight']:.3f} |")
    L += ["", "## How far it shrinks", "", "![FRC overlays](frc_overlays.png)", "",
          f"Diagnosis took {res['seconds']:.1f} s ({res['surrogates'].simulations} steady "
          f"states, of which {res['calibration'].simulations} for the calibration in "
          f"{res['calibration'].iterations} Gauss-Newton iterations; "
          f"{res['surrogates'].branch_switches} candidate predictions moved to a "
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
        progress: bool | None = None, effects: Sequence[str] | None = None,
        pairs: bool = True) -> dict:
    """Validate, diagnose (dask LocalCluster with ``workers`` processes; 0 = serial) and
    write the outputs. A malformed file raises before anything is written."""
    ds = read_dataset(csv_path)
    client = cluster = None
    if workers > 0:
        from ... import dask_cluster

        client, cluster = dask_cluster.start(workers)
    try:
        # one BLAS thread in this process (dask's workers have one already): the selection's
        # matrix products are too small for a second thread to shorten them, and its spinning
        # doubled their CPU time (docs/diagnosis.md, "Speed")
        with threadpool_limits(limits=1, user_api="blas"):
            res = diagnose(ds, client, progress=progress, effects=effects, pairs=pairs)
    finally:
        if client is not None:
            dask_cluster.stop(client, cluster)
    return write_outputs(res, Path(out))
