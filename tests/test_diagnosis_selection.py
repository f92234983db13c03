"""Model selection of the diagnosis (selection.py) on hand-made surrogate tables: the
complexity penalty (a richer family does not win on noise), pairs (named on two-effect data,
not on one-effect data), the one criterion (the named model has the top weight) and the
leave-one-setting-out algebra against a direct least-squares solve."""

from __future__ import annotations

import numpy as np
import pytest

from pyfmu_wrapper.apps.diagnosis import calibration, fitting, observation, selection, weights
from pyfmu_wrapper.apps.diagnosis.effects import EFFECTS

RATIOS = (None, 0.6, 1.0, 1.4, 1.8)
SPEEDS = np.linspace(160.0, 240.0, 15)
SIGMA = 0.015


def _setup() -> tuple[fitting.Surrogates, np.ndarray, list, np.ndarray, np.ndarray]:
    """Nominal ln A, per-effect tables linear in the magnitude with an effect-specific
    signature (smooth in speed, differing between the settings), the belt's shape tables
    (belt_ratio_exponent 0 and 1, belt_damping_ratio at its alt value), and a smooth
    calibration Jacobian."""
    pts = [(r, s) for r in RATIOS for s in SPEEDS]
    n = len(pts)
    x = np.array([(s - 200.0) / 40.0 for _, s in pts])
    rr = np.array([0.0 if r is None else r for r, _ in pts])
    nominal = np.log(0.01) - 0.5 * x ** 2 + 0.1 * rr
    sur = fitting.Surrogates(nominal)
    sig = {"backlash": np.cos(3 * x + rr), "belt_elasticity": np.sin(2 * x + 2 * rr),
           "support_friction": np.where(rr == 0, 1.0, -0.3) * np.cos(4 * x),
           "spring_nonlinearity": np.exp(-4 * x ** 2) * rr,
           "ratio_offset": np.sin(3 * x) * rr}
    for name, eff in EFFECTS.items():
        grid = np.array(eff.grid)
        scale = grid / np.max(np.abs(grid))
        sur.tables[name] = nominal[None] + 0.2 * scale[:, None] * sig[name][None]
    belt = np.array(EFFECTS["belt_elasticity"].grid) / max(EFFECTS["belt_elasticity"].grid)
    # effects.Effect.variants order: exponent at alt, damping at alt, exponent at t = 1/2
    # (half way: the quadratic interpolant in t is then the linear one)
    alpha = 0.2 * belt[:, None] * (np.cos(5 * x) * rr)[None]
    damping = 0.1 * belt[:, None] * (np.exp(-9 * x ** 2) * rr)[None]
    base = sur.tables["belt_elasticity"]
    sur.shape_tables["belt_elasticity"] = [base + alpha, base + damping, base + 0.5 * alpha]
    J = np.column_stack([np.ones(n), x, x ** 2, rr, rr * x, np.exp(-x ** 2),
                         np.sin(x), rr ** 2, np.cos(x) * rr, x ** 3]) * 0.3
    groups = [("no_tmd", None) if r is None else ("tmd", r) for r, _ in pts]
    ratios = np.where(rr == 0, 1.0, rr)
    return sur, J, groups, ratios, x


def _select(y: np.ndarray, effects=tuple(EFFECTS), pairs: bool = True) -> selection.Selection:
    """As the diagnosis does it: calibrate the nominal model first (MAP, bounded; the
    hand-made model is linear in z, so one step is the MAP), move every table to the
    calibrated nominal, then select."""
    sur, J, groups, ratios, _ = _setup()
    s = calibration.prior_sd()
    sigma = np.full(len(y), SIGMA)
    z_cal, _ = calibration.map_step(y, sigma, sur.nominal, J, np.zeros(J.shape[1]), s)
    shift = J @ z_cal
    sur.nominal = sur.nominal + shift
    for name in sur.tables:
        sur.tables[name] = sur.tables[name] + shift[None]
    for tabs in sur.shape_tables.values():
        tabs[:] = [t + shift[None] for t in tabs]
    eng = selection.Engine(y, sigma, groups, J, z_cal, s)
    return selection.select(eng, sur, y, ratios, effects, pairs=pairs)


def _data(seed: int, **mags: float) -> np.ndarray:
    """ln A of the hand-made model with the given effects' magnitudes (their tables' PCHIP,
    additive in ln A) plus noise."""
    sur, *_ = _setup()
    y = sur.nominal.copy()
    for name, m in mags.items():
        y += sur.interpolant(name)(m) - sur.nominal
    return y + SIGMA * np.random.default_rng(seed).standard_normal(len(y))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_no_family_wins_on_nominal_noise(seed: int) -> None:
    """Nominal model + noise: the verdict's model is the nominal one, and the richer belt
    law (its shape parameter) does not beat the base law after its penalty."""
    sel = _select(_data(seed))
    assert sel.named.family.name == "none"
    assert sel.singles["belt_elasticity"].family.n_shapes == 0
    assert sel.margins.single > 0 and sel.margins.shape_penalty >= 0


def test_a_shape_is_fitted_only_when_the_data_have_it() -> None:
    sel = _select(_data(4, belt_elasticity=0.15))
    assert sel.named.family.name == "belt_elasticity"
    assert sel.named.family.n_shapes == 0                      # base law data
    sur, *_ = _setup()
    y = sur.nominal + 0.75 * (sur.tables["belt_elasticity"][3] - sur.nominal) + 0.6 * (
        sur.shape_tables["belt_elasticity"][0][3] - sur.tables["belt_elasticity"][3])
    y = y + SIGMA * np.random.default_rng(5).standard_normal(len(y))
    sel = _select(y)
    assert sel.named.family.name == "belt_elasticity" and sel.named.family.n_shapes == 1
    alpha = sel.named.shape["belt_ratio_exponent"]              # t = 0.6 -> alpha = 0.8
    assert alpha == pytest.approx(0.8, abs=0.51)


#: three candidates keep the pair tests fast (the pairs of the three best singles)
THREE = ("ratio_offset", "support_friction", "belt_elasticity")


def test_a_pair_is_named_on_two_effect_data_and_not_on_one_effect_data() -> None:
    sel = _select(_data(6, ratio_offset=0.03, support_friction=10.0), THREE)
    assert sel.pairs_considered
    assert sel.named.family.effects == ("ratio_offset", "support_friction")
    m = dict(zip(sel.named.family.effects, sel.named.magnitudes, strict=True))
    assert m["ratio_offset"] == pytest.approx(0.03, abs=0.006)
    assert m["support_friction"] == pytest.approx(10.0, abs=2.0)
    one = _select(_data(7, ratio_offset=0.03), THREE)
    assert one.named.family.name == "ratio_offset"
    assert all(p.score < one.named.score for p in one.pairs)


def test_pair_effects_are_ordered_by_contribution() -> None:
    sel = _select(_data(8, ratio_offset=0.012, belt_elasticity=0.18), THREE)
    assert sel.named.family.effects == ("belt_elasticity", "ratio_offset")


@pytest.mark.parametrize("mags", [{}, {"ratio_offset": 0.02},
                                  {"ratio_offset": 0.03, "support_friction": 10.0}])
def test_the_named_model_has_the_top_weight(mags: dict) -> None:
    """One criterion: the verdict is the highest penalised held-out elpd, and the weights are
    that criterion's pseudo-BMA(+) weights."""
    y = _data(9, **mags)
    sel = _select(y, THREE)
    models = sel.models()
    _, _, groups, _, _ = _setup()
    w = weights.pseudo_bma_plus([m.family.name for m in models],
                                np.vstack([m.heldout for m in models]),
                                np.full(len(y), SIGMA), groups,
                                penalty=[m.penalty for m in models])
    top = w.names[int(np.argmax(w.weight_plain))]
    assert top == sel.named.family.name == models[0].family.name
    assert w.names[int(np.argmax(w.weight))] == sel.named.family.name


def test_an_effect_past_the_margin_without_3_to_1_odds_is_not_named() -> None:
    """A weak ratio offset beats the calibrated nominal past the margin (score above the
    nominal's) but its two-model pseudo-BMA+ weight is below EVIDENCE_WEIGHT: the verdict
    steps down to the nominal; a stronger one passes. The recorded weight is that of
    weights.pseudo_bma_plus on the two models alone."""
    _, _, groups, _, _ = _setup()
    for mag, seed, named in ((0.004, 1, "none"), (0.008, 3, "ratio_offset")):
        y = _data(seed, ratio_offset=mag)
        sel = _select(y, THREE)
        top = sel.models()[0]
        assert top.family.name == "ratio_offset" and top.score > sel.none.score
        (ev,) = sel.evidence
        w = weights.pseudo_bma_plus(["ratio_offset", "none"],
                                    np.vstack([top.heldout, sel.none.heldout]),
                                    np.full(len(y), SIGMA), groups,
                                    penalty=[top.penalty, sel.none.penalty])
        assert (ev.model, ev.against) == ("ratio_offset", "none")
        assert ev.weight == pytest.approx(w.of("ratio_offset"), abs=1e-12)
        assert ev.passed == (ev.weight >= selection.EVIDENCE_WEIGHT)
        assert sel.named.family.name == named
        assert ev.passed == (named != "none")


def test_heldout_fit_equals_direct_least_squares() -> None:
    """One configuration, one fold: the engine's calibration shift and held-out residual
    are those of the ridge problem solved directly (inside the trust region)."""
    sur, J, groups, _, _ = _setup()
    s = calibration.prior_sd()
    y = _data(10) + J @ (0.3 * s)
    z0 = 0.5 * s
    eng = selection.Engine(y, np.full(len(y), SIGMA), groups, J, z0, s)
    fam = selection.none_family(sur)
    fit = eng.fit_least_squares(fam)
    test = np.array([g == ("tmd", 1.0) for g in groups])
    A = np.vstack([J[~test] / SIGMA, np.diag(1 / s)])
    b = np.concatenate([(y - sur.nominal)[~test] / SIGMA, -z0 / s])
    dz = np.linalg.lstsq(A, b, rcond=None)[0]
    assert np.all(np.abs(z0 + dz) < calibration.BOUND_SD * s)
    expect = (y - sur.nominal - J @ dz)[test]
    assert fit.heldout[test] == pytest.approx(expect, abs=1e-10)


def test_calibration_shift_stays_in_the_trust_region() -> None:
    """Data far off the nominal in a calibration direction: the shift is clipped to
    |z_cal + dz| <= BOUND_SD s in every fold and in the full fit."""
    sur, J, groups, _, _ = _setup()
    s = calibration.prior_sd()
    y = sur.nominal + J @ (10 * s)
    eng = selection.Engine(y, np.full(len(y), SIGMA), groups, J, np.zeros(len(s)), s)
    fit = eng.fit_least_squares(selection.none_family(sur))
    assert np.all(np.abs(fit.dz) <= calibration.BOUND_SD * s + 1e-12)
    assert np.any(np.isclose(np.abs(fit.dz), calibration.BOUND_SD * s))
    robust = eng.fit(selection.none_family(sur))
    assert np.all(np.abs(robust.dz) <= calibration.BOUND_SD * s + 1e-12)


def test_mixture_fit_is_least_squares_on_clean_data_and_ignores_a_transient() -> None:
    """The observation model's fit (Engine.fit): on data with Gaussian noise only it picks the
    least-squares configuration with the same shift to 1e-2 of a prior sd; with one reading
    replaced by a transient (+0.8 in ln A at the top of the resonance) the least-squares
    calibration shift moves by more than a prior sd, the mixture's by less than 0.05, and the
    reading is the one read as a transient."""
    y = _data(11, ratio_offset=0.03)
    sur, J, groups, ratios, _ = _setup()
    s = calibration.prior_sd()
    sigma = np.full(len(y), SIGMA)
    fam = selection.single_families(sur, y, ratios, THREE)["ratio_offset"][0]
    eng = selection.Engine(y, sigma, groups, J, np.zeros(len(s)), s)
    ls, mix = eng.fit_least_squares(fam), eng.fit(fam)
    assert mix.index == ls.index
    assert fam.magnitudes[mix.index][0] == pytest.approx(0.03, abs=0.003)
    assert np.max(np.abs((mix.dz - ls.dz) / s)) < 1e-2
    assert not np.any(~observation.settled(mix.heldout, sigma))
    bad = y.copy()
    k = int(np.argmax(sur.nominal))
    bad[k] += 0.8
    eng2 = selection.Engine(bad, sigma, groups, J, np.zeros(len(s)), s)
    ls2, mix2 = eng2.fit_least_squares(fam), eng2.fit(fam)
    assert np.max(np.abs((ls2.dz - ls.dz) / s)) > 1.0
    assert np.max(np.abs((mix2.dz - mix.dz) / s)) < 0.05
    assert np.flatnonzero(~observation.settled(mix2.heldout, sigma)).tolist() == [k]


def test_vectorised_solve_matches_a_solve_per_data_set_and_configuration() -> None:
    """Engine._solve against the same problem solved one (data set, configuration) at a
    time: the ridge shift by lstsq; outside the trust region the better of it clipped to the
    box and scaled back along its direction to the box, compared on the full objective;
    then the configuration of the least objective. Configurations far off the data push
    many shifts outside the box."""
    sur, J, groups, _, _ = _setup()
    s = calibration.prior_sd()
    rng = np.random.default_rng(12)
    n, p = J.shape
    z0 = rng.uniform(-1.0, 1.0, p) * s
    pred = sur.nominal[None] + (rng.uniform(-3.0, 3.0, (40, p)) * s) @ J.T
    Y = sur.nominal[None] + SIGMA * rng.standard_normal((6, n))
    sigma = np.full(n, SIGMA)
    eng = selection.Engine(Y[0], sigma, groups, J, z0, s)
    lo, hi = -calibration.BOUND_SD * s - z0, calibration.BOUND_SD * s - z0
    clipped = 0
    for k in (0, eng.n_groups):
        m = eng.masks[k]
        best, dz = eng._solve(pred, Y, k)
        A = np.vstack([J[m] / SIGMA, np.diag(1 / s)])
        for b in range(len(Y)):
            objs, shifts = [], []
            for c in range(len(pred)):
                rhs = np.concatenate([(Y[b] - pred[c])[m] / SIGMA, -z0 / s])
                d = np.linalg.lstsq(A, rhs, rcond=None)[0]
                if np.any((d < lo) | (d > hi)):
                    clipped += 1
                    t = min(1.0, *(hi[j] / d[j] if d[j] > 0 else lo[j] / d[j]
                                   for j in range(p) if d[j] != 0))
                    d = min((np.clip(d, lo, hi), t * d),
                            key=lambda x: float(np.sum((A @ x - rhs) ** 2)))
                objs.append(float(np.sum((A @ d - rhs) ** 2)))
                shifts.append(d)
            c = int(np.argmin(objs))
            assert best[b] == c
            assert dz[b] == pytest.approx(shifts[c], abs=1e-9)
    assert clipped > len(Y) * len(pred) // 2
