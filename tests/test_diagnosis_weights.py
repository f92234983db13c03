"""Diagnosis confidence: pseudo-BMA+ weights of the nominal model and the candidates from their
held-out residuals, the `unexplained` probability, the verdict's confidence, and the contract
fields they add to diagnosis.json and report.md (written from a hand-made diagnosis result,
no steady states)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pyfmu_wrapper.apps.diagnosis import data, fitting, report, weights
from tests.diagnosis_json import assert_documented_keys

SIG = 0.035


def _settings(n_groups: int, per: int) -> list[tuple[str, float]]:
    return [("tmd", 1.0 + 0.1 * g) for g in range(n_groups) for _ in range(per)]


def test_weights_are_probabilities_ordered_by_heldout_density() -> None:
    """Four models whose held-out residuals are the same noise scaled by 1.0 < 1.1 < 1.3 < 2:
    every weight in [0, 1], they sum to 1, and they fall with the held-out elpd (which
    falls with the scale in every setting, so in every bootstrap draw too)."""
    rng = np.random.default_rng(1)
    groups = _settings(7, 25)
    base = SIG * rng.standard_normal(len(groups))
    scales = [1.0, 1.1, 1.3, 2.0]
    names = ["a", "b", "c", "d"]
    w = weights.pseudo_bma_plus(names, np.vstack([s * base for s in scales]),
                                np.full(len(groups), SIG), groups)
    assert w.weight.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all((w.weight >= 0) & (w.weight <= 1))
    assert np.all(np.diff(w.elpd) < 0)
    assert np.all(np.diff(w.weight) < 0)
    assert w.groups == 7
    assert w.of("a") == w.weight[0]


def test_plain_weights_match_the_two_model_logistic_and_one_group_needs_no_bootstrap() -> None:
    """Oracle: for two models the pseudo-BMA weight is 1 / (1 + exp(-d)) with
    d = sum (r_2^2 - r_1^2) / (2 sigma^2) (the log sigma terms cancel). With a single
    held-out group every Dirichlet draw is [1], so pseudo-BMA+ equals pseudo-BMA."""
    rng = np.random.default_rng(2)
    n = 40
    sigma = SIG * (1.0 + rng.uniform(0, 1, n))
    r1 = 1.0 * sigma * rng.standard_normal(n)
    r2 = 1.05 * sigma * rng.standard_normal(n)
    d = float(np.sum((r2 ** 2 - r1 ** 2) / (2 * sigma ** 2)))
    w = weights.pseudo_bma_plus(["one", "two"], np.vstack([r1, r2]), sigma, ["g"] * n)
    assert w.weight_plain[0] == pytest.approx(1.0 / (1.0 + math.exp(-d)), rel=1e-12)
    assert w.weight == pytest.approx(w.weight_plain, rel=1e-12)
    lpd = -0.5 * (r1 / sigma) ** 2 - np.log(sigma) - 0.5 * math.log(2 * math.pi)
    assert w.elpd[0] == pytest.approx(float(lpd.sum()), rel=1e-12)


def test_a_much_better_candidate_takes_the_weight_and_equal_ones_share_it() -> None:
    """Held-out residuals at the noise (a) against 3x the noise (nominal, b): a's weight -> 1.
    Two candidates with identical held-out residuals get identical weights, and the worse
    nominal model keeps next to none."""
    rng = np.random.default_rng(3)
    groups = _settings(7, 25)
    n = len(groups)
    sigma = np.full(n, SIG)
    good = SIG * rng.standard_normal(n)
    bad = 3.0 * SIG * rng.standard_normal(n)
    w = weights.pseudo_bma_plus(["none", "a", "b"], np.vstack([bad, good, 1.2 * bad]),
                                sigma, groups)
    assert w.of("a") > 0.999 and w.of("none") < 1e-3 and w.of("b") < 1e-3
    w2 = weights.pseudo_bma_plus(["none", "a", "b"], np.vstack([bad, good, good.copy()]),
                                 sigma, groups)
    assert w2.of("a") == w2.of("b")
    assert w2.of("a") == pytest.approx(0.5, abs=1e-3)


def test_bootstrap_tempers_a_difference_the_settings_disagree_on() -> None:
    """Model a is better on four settings and worse on three, slightly better in total: the
    plain pseudo-BMA weight is near certain, the Bayesian bootstrap over settings pulls it
    towards 1/2 and stays on a's side; the weights are deterministic (fixed seed)."""
    rng = np.random.default_rng(4)
    groups = _settings(7, 25)
    n = len(groups)
    sigma = np.full(n, SIG)
    base = SIG * rng.standard_normal(n)
    g = np.repeat(np.arange(7), 25)
    ra = np.where(g < 4, 0.7, 1.2) * base
    rb = base
    w = weights.pseudo_bma_plus(["a", "b"], np.vstack([ra, rb]), sigma, groups)
    assert w.elpd[0] > w.elpd[1]
    assert w.weight_plain[0] > 0.99
    assert 0.5 < w.weight[0] < w.weight_plain[0] - 0.1
    again = weights.pseudo_bma_plus(["a", "b"], np.vstack([ra, rb]), sigma, groups)
    assert np.array_equal(w.weight, again.weight)


def test_unexplained_probability_follows_the_verdict_rule() -> None:
    """Candidates 3x the noise: no draw reaches 1.5x the floor (probability 1); at the noise:
    every draw does (0); one candidate at the noise is enough to make it 0. Near the
    threshold it is in between and falls as the best candidate improves."""
    rng = np.random.default_rng(5)
    groups = _settings(7, 25)
    n = len(groups)
    sigma = np.full(n, SIG)
    z = rng.standard_normal(n)
    z *= 1.0 / np.sqrt(np.mean(z ** 2))                    # RMS exactly sigma

    def p(*scales: float) -> float:
        return weights.unexplained_probability(np.vstack([s * SIG * z for s in scales]), sigma,
                                               fitting.EXPLAINED_FACTOR, groups)

    assert p(3.0, 4.0) == 1.0
    assert p(1.0) == 0.0
    assert p(3.0, 1.0) == 0.0
    near = [p(s) for s in (1.6, 1.5, 1.4)]
    assert 0.0 < near[1] < 1.0
    assert near[0] > near[1] > near[2]


def test_verdict_confidence_names_what_the_verdict_names() -> None:
    w = weights.ModelWeights(("none", "ratio_offset", "backlash"), np.zeros(3),
                             np.array([0.1, 0.7, 0.2]), np.array([0.1, 0.7, 0.2]), 7)
    c = weights.verdict_confidence("ratio_offset", w, 0.0)
    assert c.effects == ["ratio_offset"] and c.confidence == 0.7
    c = weights.verdict_confidence("none", w, 0.0)
    assert c.effects == [] and c.confidence == 0.1
    c = weights.verdict_confidence("unexplained", w, 0.93)
    assert c.effects == [] and c.confidence == 0.93
    with pytest.raises(ValueError, match="verdict"):
        weights.verdict_confidence("belt_elasticity", w, 0.0)


@pytest.mark.parametrize("kwargs,field", [
    (dict(names=["a"], residuals=np.zeros((1, 3)), sigma=np.ones(2)), "sigma"),
    (dict(names=["a"], residuals=np.zeros((1, 3)), sigma=np.array([1.0, 0.0, 1.0])), "sigma"),
    (dict(names=["a"], residuals=np.array([[0.0, np.nan, 0.0]]), sigma=np.ones(3)),
     "residuals"),
    (dict(names=["a", "a"], residuals=np.zeros((2, 3)), sigma=np.ones(3)), "names"),
    (dict(names=["a"], residuals=np.zeros((1, 3)), sigma=np.ones(3), groups=[1, 2]),
     "groups"),
])
def test_bad_input_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}:"):
        weights.pseudo_bma_plus(**kwargs)


# -- the contract: diagnosis.json and report.md from a hand-made result ---------------------

def _result(tmp_path: Path, verdict_kind: str) -> dict:
    """A diagnosis result as report.diagnose returns it, for 3 settings x 6 speeds, with
    hand-made model predictions (no steady states): the data are the nominal model times a
    systematic error that candidate ratio_offset reproduces ('effect'), none ('unexplained'),
    or no error ('none')."""
    rng = np.random.default_rng(6)
    speeds = np.arange(180.0, 216.0, 6.0)
    ratios = [1.2, 1.5, 1.8]
    pts, nominal = [], []
    for r in ratios:
        for s in speeds:
            pts.append((r, s))
            nominal.append(math.log(0.01) + 0.002 * (s - 180.0) - 0.1 * r)
    nominal = np.array(nominal)
    n = len(pts)
    gap = {"effect": 0.12, "unexplained": 0.12, "none": 0.0}[verdict_kind]
    systematic = gap * np.sin(np.arange(n))
    y = nominal + systematic + 0.01 * rng.standard_normal(n)
    ds = data.Dataset([data.Point("tmd", r, float(s), float(math.exp(v)), line=i + 2)
                       for i, ((r, s), v) in enumerate(zip(pts, y, strict=True))],
                      path=tmp_path / "hand.csv")
    sigma = np.full(n, 0.01)
    noise = fitting.NoiseModel(0.01, 1 / math.sqrt(12), sigma, "given")
    resid = y - nominal
    explains = verdict_kind == "effect"

    def cand(name: str, fitted: np.ndarray) -> fitting.CandidateResult:
        held = y - fitted
        return fitting.CandidateResult(name, 0.01, 0.001, [0.01] * 3, held, fitted,
                                       report._rms(resid), report._rms(held))

    cands = sorted([cand("ratio_offset", nominal + (systematic if explains else 0.3 * systematic)),
                    cand("support_friction", nominal + 0.2 * systematic)],
                   key=lambda c: c.heldout_rms_log_after)
    floor, rms_before = noise.floor_rms_log, report._rms(resid)
    effect, after, shrink = fitting.verdict(cands, floor, rms_before, n, resid, sigma)
    assert effect == {"effect": "ratio_offset", "unexplained": "unexplained",
                      "none": "none"}[verdict_kind]
    groups = [q.setting for q in ds.points]
    held = np.vstack([c.heldout_residual for c in cands])
    w = weights.pseudo_bma_plus(["none"] + [c.effect for c in cands], np.vstack([resid, held]),
                                sigma, groups)
    p_un = weights.unexplained_probability(held, sigma, fitting.EXPLAINED_FACTOR, groups)
    sur = fitting.Surrogates(nominal)
    return {"weights": w, "confidence": weights.verdict_confidence(effect, w, p_un),
            "p_unexplained": p_un, "dataset": ds, "surrogates": sur, "noise": noise,
            "residual": resid, "candidates": cands, "regions": report._regions(ds, resid),
            "verdict": effect, "after": after, "shrink": shrink, "rms_before": rms_before,
            "seconds": 0.0}


@pytest.mark.parametrize("kind", ["effect", "unexplained", "none"])
def test_json_has_exactly_the_documented_keys_and_the_report_the_confidence(
        tmp_path: Path, kind: str) -> None:
    res = _result(tmp_path, kind)
    js = report.write_outputs(res, tmp_path / "out")
    assert json.loads((tmp_path / "out" / "diagnosis.json").read_text()) == js
    assert_documented_keys(js)
    for c in js["candidates"]:
        assert c["shape"] == {}
    v = js["verdict"]
    w_none = 1.0 - sum(c["weight"] for c in js["candidates"])
    assert res["weights"].of("none") == pytest.approx(w_none, abs=1e-12)
    assert 0.0 <= v["confidence"] <= 1.0
    text = (tmp_path / "out" / "report.md").read_text()
    assert f"Confidence {v['confidence']:.2f}" in text
    assert "| weight |" in text
    if kind == "effect":
        assert v["effect"] == "ratio_offset" and v["effects"] == ["ratio_offset"]
        assert v["confidence"] == js["candidates"][0]["weight"] > 0.99
        assert "the nominal model (none) (weight" in text and "support_friction (weight" in text
    elif kind == "unexplained":
        assert v["effects"] == [] and v["confidence"] == pytest.approx(1.0)
        assert v["confidence"] == res["p_unexplained"]
    else:
        assert v["effects"] == [] and v["confidence"] == pytest.approx(w_none, abs=1e-12)
        assert "1/3 = 0.33 is no evidence against `none`" in text
