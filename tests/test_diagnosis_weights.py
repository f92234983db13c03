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

from pyfmu_wrapper.apps.diagnosis import calibration, data, fitting, observation, report, weights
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


def _mixture_lpd(r: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """The observation model's density written out: (1 - eps) N(r; 0, sigma^2) +
    eps N(r; 0, tau^2) for the max_transients(n) readings where the transient term adds the
    most (sorted here), (1 - eps) N(r; 0, sigma^2) for the others."""
    eps, tau = observation.TRANSIENT_RATE, observation.TRANSIENT_SD
    settled = (1 - eps) * np.exp(-0.5 * (r / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
    transient = eps * np.exp(-0.5 * (r / tau) ** 2) / (tau * math.sqrt(2 * math.pi))
    both = settled + transient
    k = observation.max_transients(len(r))
    order = sorted(range(len(r)), key=lambda i: -(math.log(both[i]) - math.log(settled[i])))
    out = np.log(settled)
    for i in order[:k]:
        out[i] = math.log(both[i])
    return out


def test_plain_weights_match_the_two_model_logistic_and_one_group_needs_no_bootstrap() -> None:
    """Oracle: for two models the pseudo-BMA weight is 1 / (1 + exp(-d)) with
    d = sum (lpd_1 - lpd_2), lpd the observation model's density. With a single held-out
    group every Dirichlet draw is [1], so pseudo-BMA+ equals pseudo-BMA."""
    rng = np.random.default_rng(2)
    n = 40
    sigma = SIG * (1.0 + rng.uniform(0, 1, n))
    r1 = 1.0 * sigma * rng.standard_normal(n)
    r2 = 1.05 * sigma * rng.standard_normal(n)
    r2[3] = 0.8                                     # a transient reading under model two
    d = float(np.sum(_mixture_lpd(r1, sigma) - _mixture_lpd(r2, sigma)))
    w = weights.pseudo_bma_plus(["one", "two"], np.vstack([r1, r2]), sigma, ["g"] * n)
    assert w.weight_plain[0] == pytest.approx(1.0 / (1.0 + math.exp(-d)), rel=1e-10)
    assert w.weight == pytest.approx(w.weight_plain, rel=1e-12)
    assert w.elpd[0] == pytest.approx(float(_mixture_lpd(r1, sigma).sum()), rel=1e-12)
    # the transient costs model two a bounded amount, not the Gaussian 0.5 (r / sigma)^2
    gauss = -0.5 * (0.8 / sigma[3]) ** 2 - math.log(sigma[3]) - 0.5 * math.log(2 * math.pi)
    assert _mixture_lpd(r2, sigma)[3] > gauss + 50


def test_the_transient_share_is_capped_at_the_prior_quantile() -> None:
    """Twenty readings 1.0 off in ln A among 60 at the noise: only max_transients(60) of them
    get the transient density; the others keep the settled density, so a model that misses
    broadly is not excused."""
    n = 60
    sigma = np.full(n, SIG)
    r = SIG * np.random.default_rng(4).standard_normal(n)
    r[:20] = 1.0
    k = observation.max_transients(n)
    assert 1 <= k < 20
    p = observation.settled_probability(r, sigma)
    assert np.sum(p < 0.5) == k and np.all(p[20:] > 0.99)
    assert observation.log_density(r, sigma) == pytest.approx(_mixture_lpd(r, sigma), rel=1e-12)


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
    """A diagnosis result as report.diagnose returns it (report.decide on hand-made
    surrogates, no steady states), for 5 settings x 12 speeds: the data are the nominal
    model plus noise ('none'), plus the ratio_offset table's change at 0.04 ('effect'), plus
    it and the support_friction table's at its largest magnitude, the larger change
    ('compound'), or plus a systematic error no candidate has ('unexplained'). Candidates
    ratio_offset and support_friction."""
    rng = np.random.default_rng(6)
    speeds = np.linspace(170.0, 230.0, 12)
    ratios = [0.6, 1.0, 1.4, 1.8, 1.2]
    pts = [(r, s) for r in ratios for s in speeds]
    n = len(pts)
    x = np.array([(s - 200.0) / 30.0 for _, s in pts])
    rr = np.array([r for r, _ in pts])
    nominal = np.log(0.01) - 0.5 * x ** 2 + 0.1 * rr
    sur = fitting.Surrogates(nominal)
    for name, sig in (("ratio_offset", np.sin(3 * x) * rr), ("support_friction", np.cos(4 * x))):
        grid = np.array(report.EFFECTS[name].grid)
        sur.tables[name] = nominal[None] + 0.2 * (grid / grid.max())[:, None] * sig[None]
    y = nominal + 0.01 * rng.standard_normal(n)
    if verdict_kind in ("effect", "compound"):
        y = y + sur.interpolant("ratio_offset")(0.04) - nominal
    if verdict_kind == "compound":
        y = y + sur.interpolant("support_friction")(max(report.EFFECTS["support_friction"].grid)) \
            - nominal
    if verdict_kind == "unexplained":
        y = y + 0.12 * np.sin(np.arange(n))
    ds = data.Dataset([data.Point("tmd", r, float(s), float(math.exp(v)), line=i + 2)
                       for i, ((r, s), v) in enumerate(zip(pts, y, strict=True))],
                      path=tmp_path / "hand.csv")
    sigma = np.full(n, 0.01)
    noise = fitting.NoiseModel(0.01, 1 / math.sqrt(12), sigma, "given")
    P = len(calibration.PRIORS)
    J = 0.3 * np.column_stack([x ** k for k in range(P)])
    # posterior standard errors of the calibration as calibration.calibrate gives them
    _, cov = calibration.map_step(y, sigma, nominal, J, np.zeros(P), calibration.prior_sd())
    cal = calibration.Calibration(dict(fitting._nominal_params(ds)), np.zeros(P),
                                  np.sqrt(np.diag(cov)), dict(fitting._nominal_params(ds)),
                                  nominal, {}, J, 0, 0)
    return report.decide(ds, y - nominal, noise, cal, sur,
                         ("ratio_offset", "support_friction"))


@pytest.mark.parametrize("kind", ["effect", "unexplained", "none", "compound"])
def test_json_has_exactly_the_documented_keys_and_the_report_the_confidence(
        tmp_path: Path, kind: str) -> None:
    res = _result(tmp_path, kind)
    js = report.write_outputs(res, tmp_path / "out")
    assert json.loads((tmp_path / "out" / "diagnosis.json").read_text()) == js
    assert_documented_keys(js)
    v = js["verdict"]
    w_none = 1.0 - sum(c["weight"] for c in js["candidates"])
    assert res["weights"].of("none") == pytest.approx(w_none, abs=1e-12)
    assert 0.0 <= v["confidence"] <= 1.0
    text = (tmp_path / "out" / "report.md").read_text()
    assert f"Confidence {v['confidence']:.2f}" in text
    assert "| weight |" in text
    assert v["effect"] == ("ratio_offset" if kind == "effect" else kind)
    named = res["named"].family.name
    top = max(res["weights"].names, key=res["weights"].of)
    if kind == "effect":
        assert v["effects"] == ["ratio_offset"] and named == top == "ratio_offset"
        assert v["confidence"] == js["candidates"][0]["weight"] > 0.9
        assert js["candidates"][0]["shape"] == {"ratio_bias": 0.0}
        fitted = js["candidates"][0]["parameters"]["ratio_offset"]
        assert abs(fitted["value"] - 0.04) < 0.005
        assert "Closest alternatives" in text
    elif kind == "compound":
        assert v["effects"] == ["support_friction", "ratio_offset"]    # by contribution
        assert named == top == "support_friction+ratio_offset"
        c = js["candidates"][0]
        assert c["effect"] == "support_friction+ratio_offset"
        assert set(c["parameters"]) == {"ratio_offset", "support_friction_force"}
        assert "**compound**: support_friction and ratio_offset" in text
    elif kind == "unexplained":
        assert v["effects"] == [] and v["confidence"] == res["p_unexplained"] > 0.9
    else:
        assert v["effects"] == [] and named == top == "none"
        assert v["confidence"] == pytest.approx(w_none, abs=1e-12)
        assert v["confidence"] > 0.5
        assert js["calibration"] == {}
