"""Model families, their held-out fits (half a setting at a time, cv_groups) on top of the
calibrated nominal, the
noise-calibrated margins and the verdict: one criterion, the held-out log predictive density
(docs/diagnosis.md, "Method" and "Confidence").

A model family is a finite set of configurations c (magnitudes and shape values on grids),
each with a prediction P_c of ln A at every data point (surrogate tables at the calibrated
nominal parameters, no simulation). Every family also re-adjusts the calibration linearly,
ln A = P_c + J dz, with the prior of the nominal parameters centred on their nominal values
(calibration.PRIORS). For a training set T the fit minimises over c and dz

    sum_{i in T} ((y_i - P_ci - J_i dz) / sigma_i)^2 + (z_cal + dz)' diag(1/s^2) (z_cal + dz),

dz in closed form for every c (the normal matrix depends on T only) and projected onto the
calibration's trust region |z_cal + dz| <= BOUND_SD s, c by enumeration. The
fit leaves out one half of a setting at a time (cv_groups) and predicts it; the held-out
residuals give the
held-out log predictive density (elpd, weights.pointwise_lpd) -- the one criterion for the
verdict and the weights. Everything is vectorised over replicate data sets, so the margins
are calibrated on simulated data with the data's noise at little cost.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator

from . import observation
from .calibration import BOUND_SD
from .effects import EFFECTS, LEVELS, RATIO_BIAS_LEVELS, fine_grid
from .fitting import Surrogates
from .weights import PAIR_SEPARATOR, pointwise_lpd, pseudo_bma_plus

#: magnitudes per effect in the single-effect fits (the surrogate range, evenly)
SINGLE_GRID = 121
#: magnitudes per effect in the pair fits
PAIR_GRID = 41
#: replicate data sets of every margin calibration, their seed, and the quantile taken
#: (a richer family wins on noise with probability 1 - MARGIN_QUANTILE)
REPLICATES = 200
REPLICATE_SEED = 4242
MARGIN_QUANTILE = 0.99
#: singles the pairs are formed from (the best by score)
PAIR_TOP = 3
#: the named model's pseudo-BMA+ weight against the simpler model it was chosen over (the
#: calibrated nominal for an effect, the best single for a pair) must reach this: odds of at
#: least 3 : 1, "positive" evidence on the scale of Kass and Raftery (1995)
EVIDENCE_WEIGHT = 0.75
#: the same as odds, as the report states it
EVIDENCE_ODDS = EVIDENCE_WEIGHT / (1.0 - EVIDENCE_WEIGHT)
#: replicate x configuration x point elements per vectorised block (memory bound)
BLOCK = 4_000_000


@dataclass
class Family:
    """Configurations of one model: name ("none", an effect, or "a+b"), its effects, the
    predictions pred (C, N), per configuration the magnitudes (C, n_effects) and the shape
    values (C dicts), and the number of shape parameters the family fits."""

    name: str
    effects: tuple[str, ...]
    pred: np.ndarray
    magnitudes: np.ndarray
    shapes: list[dict[str, float]]
    n_shapes: int = 0
    #: pairs: the magnitude grid (G_a, G_b) the configurations enumerate, row-major
    grid_shape: tuple[int, ...] = ()


@dataclass
class FamilyFit:
    """Leave-one-setting-out fit of a family on one data set (or, vectorised, on B)."""

    family: Family
    index: int                      # full-data configuration
    dz: np.ndarray                  # full-data calibration shift (P,)
    fitted: np.ndarray              # full-data prediction (N,)
    heldout: np.ndarray             # held-out residual y - prediction (N,)
    fold_index: list[int]           # configuration of each fold
    elpd: float
    #: the calibration's prior cost of the full-data fit, (1/2) sum ((z_cal + dz) / s)^2
    calibration_cost: float = 0.0
    #: everything subtracted from the elpd in the score: calibration_cost + the margins
    penalty: float = 0.0

    @property
    def score(self) -> float:
        return self.elpd - self.penalty

    @property
    def magnitudes(self) -> np.ndarray:
        return self.family.magnitudes[self.index]

    @property
    def shape(self) -> dict[str, float]:
        return self.family.shapes[self.index]

    def magnitude_stderr(self) -> np.ndarray:
        """Jackknife standard error of the magnitudes over the folds."""
        m = self.family.magnitudes[self.fold_index]
        n = len(m)
        se = np.sqrt((n - 1) / n * np.sum((m - m.mean(axis=0)) ** 2, axis=0))
        return np.where(np.ptp(m, axis=0) > 0, se, 0.0)    # equal folds: exactly 0


class Engine:
    """The held-out fits for data y (N,), noise sigma (N,), held-out units ``groups``
    (a label per point), calibration Jacobian J (N, P) at the calibrated z_cal and the prior
    standard deviations s (P,)."""

    def __init__(self, y: np.ndarray, sigma: np.ndarray, groups: Sequence, J: np.ndarray,
                 z_cal: np.ndarray, s: np.ndarray) -> None:
        self.y, self.sigma, self.J = np.asarray(y, float), np.asarray(sigma, float), J
        labels: dict = {}
        self.g = np.array([labels.setdefault(k, len(labels)) for k in groups])
        self.n_groups = len(labels)
        lam = 1.0 / s ** 2
        self.lam, self.z_cal = lam, np.asarray(z_cal, float)
        self.lz = lam * self.z_cal
        # the calibration's trust region, |z_cal + dz| <= BOUND_SD s
        self.lo = -BOUND_SD * s - self.z_cal
        self.hi = BOUND_SD * s - self.z_cal
        self.masks = [self.g != k for k in range(self.n_groups)] + [np.ones(len(y), bool)]
        self.Hinv, self.G = [], []
        for m in self.masks:
            A = J[m] / sigma[m, None]
            self.G.append(A.T @ A)
            self.Hinv.append(np.linalg.inv(A.T @ A + np.diag(lam)))

    def _solve(self, pred: np.ndarray, Y: np.ndarray, k: int
               ) -> tuple[np.ndarray, np.ndarray]:
        """Best configuration (B,) and calibration shift (B, P) on training mask k. The
        shift of every configuration is the ridge solution made feasible for the trust region
        [lo, hi] (clipped, or scaled back along its direction, whichever fits better); the
        objective is evaluated at that shift."""
        m = self.masks[k]
        w = 1.0 / self.sigma[m]
        Ps, Ys = pred[:, m] * w, Y[:, m] * w
        A = self.J[m] * w[:, None]
        gp, gy = Ps @ A, Ys @ A                                    # (C, P), (B, P)
        pp = np.einsum("cn,cn->c", Ps, Ps)
        H = self.Hinv[k]
        M = self.G[k] + np.diag(self.lam)                          # H = M^-1
        # g = A' r - lam z_cal and the ridge solution dz = H g of every (data set,
        # configuration) are differences of a data part and a configuration part:
        # g = gyl - gp, dz = fy - fp
        gyl = gy - self.lz
        fy, fp = gyl @ H, gp @ H
        # the objective |r - A dz|^2 + |(z_cal + dz) / s|^2 up to |r|^2 is
        # pp - 2 yp - 2 dz.g + dz' M dz, at the ridge solution pp - 2 yp - g.dz, where
        # g.dz = gyl.fy - 2 fy.gp + gp.fp (H is symmetric): matrix products only
        base_c = pp - np.einsum("cp,cp->c", gp, fp)
        base_b = np.einsum("bp,bp->b", gyl, fy)
        best = np.empty(len(Y), int)
        dz_best = np.empty((len(Y), A.shape[1]))
        step = max(1, BLOCK // max(1, len(pred) * A.shape[1]))
        for b0 in range(0, len(Y), step):
            sl = slice(b0, b0 + step)
            fys, gyls = fy[sl], gyl[sl]
            yp = Ys[sl] @ Ps.T
            obj = base_c[None, :] - base_b[sl, None] - 2.0 * (yp - fys @ gp.T)
            # the ridge solutions outside the trust region [lo, hi], one shift component at
            # a time
            out = np.zeros(obj.shape, bool)
            for j in range(A.shape[1]):
                dzj = fys[:, j, None] - fp[None, :, j]
                out |= (dzj < self.lo[j]) | (dzj > self.hi[j])
            # a feasible shift's objective is never below the ridge solution's, so only a
            # configuration whose ridge objective is at most the best feasible one found so
            # far can be the best: the bound is the best inside the box or, if lower, the
            # feasible objective of the outside configuration of the least ridge objective
            rows = np.arange(len(obj))
            bound = np.min(np.where(out, np.inf, obj), axis=1)
            ridge_out = np.where(out, obj, np.inf)
            c1 = np.argmin(ridge_out, axis=1)
            has = np.isfinite(ridge_out[rows, c1])
            parts = (fys, fp, gyls, gp, pp, yp, M)
            if np.any(has):
                first = self._feasible(rows[has], c1[has], *parts)[0]
                bound[has] = np.minimum(bound[has], first)
            bi, ci = np.nonzero(out & (obj <= bound[:, None]))
            obj[out] = np.inf
            fixed = None
            if len(bi):
                obj[bi, ci], fixed = self._feasible(bi, ci, *parts)
            bb = np.argmin(obj, axis=1)
            best[sl] = bb
            dz_best[sl] = fys - fp[bb]
            if fixed is not None:
                hit = ci == bb[bi]                                  # the chosen was clipped
                dz_best[sl][bi[hit]] = fixed[hit]
        return best, dz_best

    def _feasible(self, bi: np.ndarray, ci: np.ndarray, fy: np.ndarray, fp: np.ndarray,
                  gyl: np.ndarray, gp: np.ndarray, pp: np.ndarray, yp: np.ndarray,
                  M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Objective and shift of the (data set, configuration) pairs bi, ci whose ridge
        solution fy[bi] - fp[ci] is outside the box (_solve's parts): two feasible shifts,
        the better one kept: the ridge solution clipped to the box, and scaled back along its
        direction to the box (z_cal is inside the box and the objective is convex, so the
        scaled shift is never worse than no shift)."""
        free = fy[bi] - fp[ci]                                      # (K, P)
        gk = gyl[bi] - gp[ci]
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(free > 0, self.hi / free,
                            np.where(free < 0, self.lo / free, np.inf))
        t = np.clip(np.min(room, axis=1, keepdims=True), 0.0, 1.0)
        cands = (np.clip(free, self.lo, self.hi), t * free)
        base = pp[ci] - 2.0 * yp[bi, ci]
        objs = [base - 2.0 * np.sum(d * gk, axis=1) + np.sum((d @ M) * d, axis=1)
                for d in cands]
        use_scaled = objs[1] < objs[0]
        return (np.where(use_scaled, objs[1], objs[0]),
                np.where(use_scaled[:, None], cands[1], cands[0]))

    def fit_many(self, fam: Family, Y: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For B data sets Y (B, N): held-out residuals (B, N), fold configurations
        (B, G), full-data configuration (B,), full-data shift (B, P) and fitted (B, N)."""
        B, N = Y.shape
        held = np.empty((B, N))
        folds = np.empty((B, self.n_groups), int)
        for k in range(self.n_groups):
            best, dz = self._solve(fam.pred, Y, k)
            test = ~self.masks[k]
            held[:, test] = Y[:, test] - fam.pred[best][:, test] - dz @ self.J[test].T
            folds[:, k] = best
        best, dz = self._solve(fam.pred, Y, self.n_groups)
        fitted = fam.pred[best] + dz @ self.J.T
        return held, folds, best, dz, fitted

    def elpd(self, held: np.ndarray) -> np.ndarray:
        """Held-out log predictive density summed over points, per row of ``held``."""
        return np.sum(pointwise_lpd(held, self.sigma), axis=-1)

    def calibration_cost(self, dz: np.ndarray) -> np.ndarray:
        """(1/2) sum_j ((z_cal + dz_j) / s_j)^2 per row of dz: minus the log prior density of
        the calibration a model needs (up to a constant). Part of every model's score: a
        model that explains the data only with the nominal parameters far from their priors
        pays for it."""
        return 0.5 * np.sum(self.lam * (self.z_cal + dz) ** 2, axis=-1)

    def _solve_mixture(self, pred: np.ndarray, k: int) -> tuple[int, np.ndarray]:
        """Best configuration and calibration shift (P,) on training mask k for the data
        under the observation model's settled-or-transient mixture (observation.py): per
        configuration the MAP shift by iteratively reweighted least squares (weights: the
        posterior probability that a reading is settled; IRLS_ITERATIONS passes from least
        squares, each shift clipped to the trust region), then the configuration of the
        least mixture objective -ln p(training residuals) + the calibration prior."""
        m = self.masks[k]
        s = self.sigma[m]
        A = self.J[m] / s[:, None]                                 # (Nm, P)
        P = A.shape[1]
        # the weighted normal matrices A' diag(w_c) A of all configurations as one product
        AA = (A[:, :, None] * A[:, None, :]).reshape(len(A), P * P)
        best_obj, best_c, best_dz = math.inf, 0, np.zeros(P)
        step = max(1, BLOCK // max(1, m.sum() * P * P))
        for c0 in range(0, len(pred), step):
            R0 = (self.y[m][None] - pred[c0:c0 + step, m]) / s[None]      # (c, Nm)
            W = np.ones_like(R0)
            for it in range(observation.IRLS_ITERATIONS):
                H = (W @ AA).reshape(len(W), P, P) + np.diag(self.lam)[None]
                g = (R0 * W) @ A - self.lz[None]
                dz = np.clip(np.linalg.solve(H, g[..., None])[..., 0], self.lo, self.hi)
                r = (R0 - dz @ A.T) * s[None]
                if it + 1 < observation.IRLS_ITERATIONS:
                    W = observation.settled_probability(r, s[None])
            obj = (-np.sum(observation.log_density(r, s[None]), axis=1)
                   + self.calibration_cost(dz))
            c = int(np.argmin(obj))
            if obj[c] < best_obj:
                best_obj, best_c, best_dz = float(obj[c]), c0 + c, dz[c]
        return best_c, best_dz

    def fit(self, fam: Family) -> FamilyFit:
        """The family's held-out fits on the data under the observation model (each fold and
        the full data by _solve_mixture)."""
        N = len(self.y)
        held = np.empty(N)
        folds = []
        for k in range(self.n_groups):
            c, dz = self._solve_mixture(fam.pred, k)
            test = ~self.masks[k]
            held[test] = self.y[test] - fam.pred[c, test] - self.J[test] @ dz
            folds.append(c)
        c, dz = self._solve_mixture(fam.pred, self.n_groups)
        fitted = fam.pred[c] + self.J @ dz
        cost = float(self.calibration_cost(dz))
        return FamilyFit(fam, c, dz, fitted, held, folds, float(self.elpd(held[None])[0]),
                         cost, cost)

    def fit_least_squares(self, fam: Family) -> FamilyFit:
        """The family's held-out fits by least squares (the Gaussian noise model alone, as
        the margin replicates are fitted)."""
        held, folds, best, dz, fitted = self.fit_many(fam, self.y[None])
        cost = float(self.calibration_cost(dz[0]))
        return FamilyFit(fam, int(best[0]), dz[0], fitted[0], held[0],
                         [int(c) for c in folds[0]], float(self.elpd(held)[0]), cost, cost)

    def replicates(self, mean: np.ndarray, draws: int = REPLICATES,
                   seed: int = REPLICATE_SEED) -> np.ndarray:
        """Data sets mean + sigma * standard normal (draws, N), fixed seed."""
        rng = np.random.default_rng(seed)
        return mean[None] + self.sigma[None] * rng.standard_normal((draws, len(mean)))

    def replicate_elpd(self, fam: Family, Y: np.ndarray) -> np.ndarray:
        """Held-out elpd minus the calibration cost of the family on every data set of Y."""
        held, _, _, dz, _ = self.fit_many(fam, Y)
        return self.elpd(held) - self.calibration_cost(dz)


def cv_groups(points: Sequence) -> list[tuple]:
    """The unit held out together, per point: one half of a setting (config + ratio), the
    setting's distinct speeds split into two interleaved halves (even / odd rank; repeats and
    both sweep directions of a speed stay together). Why halves and not whole settings: the
    calibration has parameters that one setting alone pins down (the no_tmd data alone carry
    the main structure's resonance, each ratio's I = (I_1 + r^2 I_2) / d_p^2 its own tuning); a
    fit without the setting has them from the prior only, so a held-out setting would test the
    prior, not the model. On rig_1_016 of the independent datasets (nominal parameters
    perturbed, an unidentifiable ratio error) the calibrated nominal fits all data to 0.020
    RMS (noise 0.019) but predicted held-out whole settings at 0.054; replicates of the
    calibrated nominal on the sample dataset predicted a held-out no_tmd setting at 2.1 sigma
    RMS. Held-out halves still test every model out of sample, on speeds between those it
    was fitted on."""
    rank: dict[tuple, dict[float, int]] = {}
    for setting in {q.setting for q in points}:
        speeds = sorted({q.speed_rpm for q in points if q.setting == setting})
        rank[setting] = {s: k for k, s in enumerate(speeds)}
    return [(q.config, q.ratio, rank[q.setting][q.speed_rpm] % 2) for q in points]


# -- the families ------------------------------------------------------------------------------

def _effect_delta(sur: Surrogates, name: str, y: np.ndarray, mags: np.ndarray,
                  variant: int = 0) -> np.ndarray:
    """ln A change of one effect table over the nominal at magnitudes ``mags`` (len, N)."""
    return sur.interpolant(name, y, variant)(mags) - sur.nominal[None]


def _ratio_with_bias(sur: Surrogates, ratios: np.ndarray, mags: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, list[dict[str, float]]]:
    """ratio_offset with ratio_bias beta: the true ratio r (1 + delta) + beta is the table's
    at delta' = delta + beta / r (per point; no_tmd points do not depend on the ratio)."""
    grid = np.array(EFFECTS["ratio_offset"].grid)
    pchip = PchipInterpolator(grid, sur.tables["ratio_offset"], axis=0)
    N = len(ratios)
    rows, conf, shp = [], [], []
    for beta in RATIO_BIAS_LEVELS:
        X = mags[:, None] + beta / ratios[None, :]                 # (G, N)
        ok = np.all((X >= grid[0] - 1e-12) & (X <= grid[-1] + 1e-12), axis=1)
        Xc = np.clip(X, grid[0], grid[-1])
        vals = pchip(Xc.ravel()).reshape(len(mags), N, N)[:, np.arange(N), np.arange(N)]
        rows.append(vals[ok] - sur.nominal[None])
        conf.append(mags[ok])
        shp += [{"ratio_bias": beta}] * int(ok.sum())
    return np.vstack(rows), np.concatenate(conf), shp


def single_families(sur: Surrogates, y: np.ndarray, ratios: np.ndarray,
                    effects: Sequence[str]) -> dict[str, list[Family]]:
    """Per effect: [base law] or [base law, law with its shape parameters]."""
    out: dict[str, list[Family]] = {}
    for name in effects:
        eff = EFFECTS[name]
        mags = fine_grid(eff, SINGLE_GRID)
        base_delta = _effect_delta(sur, name, y, mags)
        base_shape = {sh.parameter: sh.base for sh in eff.shapes}
        if name == "ratio_offset":
            base_shape = {"ratio_bias": 0.0}
        fams = [Family(name, (name,), sur.nominal[None] + base_delta, mags[:, None],
                       [dict(base_shape)] * len(mags))]
        if name == "ratio_offset":
            d, m, shp = _ratio_with_bias(sur, ratios, mags)
            fams.append(Family(name, (name,), sur.nominal[None] + d, m[:, None], shp, 1))
        elif eff.shapes and name in sur.shape_tables:
            fams += _shaped_families(sur, y, name, mags, base_delta, base_shape)
        out[name] = fams
    return out


def _shape_delta(sur: Surrogates, y: np.ndarray, name: str, mags: np.ndarray,
                 base_delta: np.ndarray, j: int) -> Callable[[float], np.ndarray]:
    """The change of ln A over the base law that shape j makes at level t (len(mags), N):
    linear in t to its alt table, or quadratic through its mid table (effects.Shape)."""
    eff = EFFECTS[name]
    alt = _effect_delta(sur, name, y, mags, j + 1) - base_delta
    mv = eff.mid_variant(j)
    if mv is None:
        return lambda t: t * alt
    mid = _effect_delta(sur, name, y, mags, mv) - base_delta
    return lambda t: t * (2.0 * t - 1.0) * alt + 4.0 * t * (1.0 - t) * mid


def _shaped_families(sur: Surrogates, y: np.ndarray, name: str, mags: np.ndarray,
                     base_delta: np.ndarray, base_shape: dict[str, float]) -> list[Family]:
    """One family per non-empty subset of the effect's shapes: those shapes on LEVELS (the
    others at their base values), the magnitude on ``mags``; the shapes' changes add in
    ln A."""
    eff = EFFECTS[name]
    deltas = [_shape_delta(sur, y, name, mags, base_delta, j) for j in range(len(eff.shapes))]
    out = []
    for k in range(1, len(eff.shapes) + 1):
        for subset in itertools.combinations(range(len(eff.shapes)), k):
            rows, conf, shp = [], [], []
            for ts in itertools.product(LEVELS, repeat=k):
                rows.append(base_delta + sum(deltas[j](t) for j, t in
                                             zip(subset, ts, strict=True)))
                conf.append(mags)
                shape = dict(base_shape)
                shape.update({eff.shapes[j].parameter: eff.shapes[j].value(t)
                              for j, t in zip(subset, ts, strict=True)})
                shp += [shape] * len(mags)
            out.append(Family(name, (name,), sur.nominal[None] + np.vstack(rows),
                              np.concatenate(conf)[:, None], shp, k))
    return out


def none_family(sur: Surrogates) -> Family:
    return Family("none", (), sur.nominal[None], np.zeros((1, 0)), [{}])


def pair_family(sur: Surrogates, y: np.ndarray, a: FamilyFit, b: FamilyFit) -> Family:
    """Two effects at once: ln A = nominal + change_a + change_b (additive in ln A; each
    effect's shape held at its single fit), magnitudes on PAIR_GRID x PAIR_GRID."""
    parts = []
    for f in (a, b):
        name = f.family.name
        mags = fine_grid(EFFECTS[name], PAIR_GRID)
        same = [i for i, sh in enumerate(f.family.shapes) if sh == f.shape]
        fam_mags = f.family.magnitudes[same, 0]
        idx = np.array([same[int(np.argmin(np.abs(fam_mags - m)))] for m in mags])
        parts.append((f.family.pred[idx] - sur.nominal[None], f.family.magnitudes[idx, 0]))
    (da, ma), (db, mb) = parts
    pred = sur.nominal[None, None] + da[:, None, :] + db[None, :, :]
    mags = np.stack(np.meshgrid(ma, mb, indexing="ij"), axis=-1).reshape(-1, 2)
    shape = {**a.shape, **b.shape}
    return Family(PAIR_SEPARATOR.join((a.family.name, b.family.name)),
                  (a.family.name, b.family.name),
                  pred.reshape(-1, len(sur.nominal)), mags, [shape] * len(mags),
                  a.family.n_shapes + b.family.n_shapes, (len(ma), len(mb)))


# -- margins and the verdict -----------------------------------------------------------------

@dataclass
class Margins:
    """Noise-calibrated margins in held-out log density (docs/diagnosis.md, "Method"):
    shape_penalty per fitted shape parameter, single (an effect over the calibrated
    nominal), pair (two effects over the best single); and the replicates behind them."""

    shape_penalty: float
    single: float
    pair: float = math.nan
    replicates: int = REPLICATES
    quantile: float = MARGIN_QUANTILE


def _q(x: np.ndarray) -> float:
    return max(0.0, float(np.quantile(x, MARGIN_QUANTILE)))


def calibrate_single_margins(eng: Engine, none_fit: FamilyFit,
                             singles: dict[str, list[Family]]) -> Margins:
    """On REPLICATES data sets simulated from the calibrated nominal fit with the data's
    noise: the shape penalty per shape parameter is the MARGIN_QUANTILE of the held-out
    gain of a law with shapes over its base law (per shape parameter, pooled over the
    effects); the single margin that of the best single's penalised gain over the nominal."""
    Y = eng.replicates(none_fit.fitted)
    e_none = eng.replicate_elpd(none_fit.family, Y)
    base = {n: eng.replicate_elpd(f[0], Y) for n, f in singles.items()}
    rich = {n: [(eng.replicate_elpd(g, Y), g.n_shapes) for g in f[1:]]
            for n, f in singles.items() if len(f) > 1}
    gains = [(e - base[n]) / k for n, fl in rich.items() for e, k in fl]
    lam = _q(np.concatenate(gains)) if gains else 0.0
    scores = np.vstack([np.max([base[n], *(e - lam * k for e, k in rich.get(n, []))], axis=0)
                        for n in singles])
    return Margins(lam, _q(scores.max(axis=0) - e_none))


def calibrate_pair_margin(eng: Engine, best: FamilyFit, chosen: dict[str, FamilyFit],
                          pairs: list[Family], lam: float) -> float:
    """On REPLICATES data sets simulated from the best single's fit: the MARGIN_QUANTILE of
    the best pair's held-out gain (each with its shape penalty) over the best single's."""
    Y = eng.replicates(best.fitted)
    singles = np.vstack([eng.replicate_elpd(f.family, Y) - lam * f.family.n_shapes
                         for f in chosen.values()])
    pr = np.vstack([eng.replicate_elpd(p, Y) - lam * p.n_shapes for p in pairs])
    return _q(pr.max(axis=0) - singles.max(axis=0))


def none_threshold(n_points: int) -> float:
    """RMS of z-scores above which the residual is significant: the mean square of n
    standard normal residuals exceeds 1 + 3 sqrt(2/n) with probability ~0.1 %."""
    return math.sqrt(1.0 + 3.0 * math.sqrt(2.0 / n_points))


@dataclass(frozen=True)
class Evidence:
    """The named model's check against the simpler model it was chosen over: its two-model
    pseudo-BMA+ weight (penalised held-out elpd, Bayesian bootstrap over the held-out units)
    and whether it passed (weight >= EVIDENCE_WEIGHT)."""

    model: str
    against: str
    weight: float

    @property
    def passed(self) -> bool:
        return self.weight >= EVIDENCE_WEIGHT


def evidence_weight(eng: Engine, model: FamilyFit, simpler: FamilyFit) -> float:
    """Pseudo-BMA+ weight of ``model`` against ``simpler`` alone (their penalised held-out
    elpds, resampled over the held-out units as in weights.pseudo_bma_plus)."""
    w = pseudo_bma_plus([model.family.name, simpler.family.name],
                        np.vstack([model.heldout, simpler.heldout]), eng.sigma, eng.g,
                        penalty=[model.penalty, simpler.penalty])
    return float(w.weight[0])


@dataclass
class Selection:
    """Everything the verdict rests on: the fits (none, the singles' chosen laws, the pairs
    considered), the margins, the named model and why pairs were (not) considered."""

    none: FamilyFit
    singles: dict[str, FamilyFit]
    pairs: list[FamilyFit]
    margins: Margins
    named: FamilyFit
    pairs_considered: bool
    all_single_fits: dict[str, list[FamilyFit]] = field(default_factory=dict)
    #: the evidence checks from the best-scoring model down to the named one
    evidence: list[Evidence] = field(default_factory=list)

    def models(self) -> list[FamilyFit]:
        """All scored models, best score first."""
        return sorted([self.none, *self.singles.values(), *self.pairs],
                      key=lambda f: -f.score)


def select(eng: Engine, sur: Surrogates, y: np.ndarray, ratios: np.ndarray,
           effects: Sequence[str], pairs: bool = True) -> Selection:
    """Fit every family, calibrate the margins and take the model of the highest penalised
    held-out elpd (penalties: the single margin for an effect, + the pair margin for a pair,
    + the shape penalty per shape parameter); name it if its weight against the simpler model
    it was chosen over reaches EVIDENCE_WEIGHT, else check that simpler model the same way."""
    none_fit = eng.fit(none_family(sur))
    fams = single_families(sur, y, ratios, effects)
    margins = calibrate_single_margins(eng, none_fit, fams)
    fits = {n: [eng.fit(f) for f in fl] for n, fl in fams.items()}
    chosen: dict[str, FamilyFit] = {}
    for n, fl in fits.items():
        for f in fl:
            f.penalty = (f.calibration_cost + margins.single
                         + margins.shape_penalty * f.family.n_shapes)
        chosen[n] = max(fl, key=lambda f: f.score)
    ranked = sorted(chosen.values(), key=lambda f: -f.score)
    best = ranked[0]
    z = best.heldout / eng.sigma
    consider = bool(pairs and len(ranked) > 1
                    and math.sqrt(float(np.mean(z ** 2))) > none_threshold(len(z)))
    pair_fits: list[FamilyFit] = []
    if consider:
        top = ranked[:PAIR_TOP]
        pfams = [pair_family(sur, y, a, b) for i, a in enumerate(top) for b in top[i + 1:]]
        margins.pair = calibrate_pair_margin(eng, best, chosen, pfams, margins.shape_penalty)
        for pf in pfams:
            fit = eng.fit(pf)
            # the larger contribution first: the effect whose removal costs more chi-square
            fit.penalty = (fit.calibration_cost + margins.single + margins.pair
                           + margins.shape_penalty * pf.n_shapes)
            pair_fits.append(_ordered(eng, sur, fit))
    models = [none_fit, *chosen.values(), *pair_fits]
    named = max(models, key=lambda f: f.score)
    evidence: list[Evidence] = []
    while named is not none_fit:
        # the margins hold the false-positive rate on Gaussian replicates; the bootstrap over
        # the held-out units asks whether the gain is carried by the data as they scatter
        simpler = none_fit if len(named.family.effects) == 1 else best
        evidence.append(Evidence(named.family.name, simpler.family.name,
                                 evidence_weight(eng, named, simpler)))
        if evidence[-1].passed:
            break
        named = simpler
    return Selection(none_fit, chosen, pair_fits, margins, named, consider, fits, evidence)


def _ordered(eng: Engine, sur: Surrogates, fit: FamilyFit) -> FamilyFit:
    """A pair fit with its effects ordered by contribution: the squared ln A change each
    effect makes at the fitted magnitudes, weighted by 1/sigma^2."""
    fam = fit.family
    a, b = fam.effects
    ga, gb = fam.grid_shape
    ia, ib = divmod(fit.index, gb)
    pred = fam.pred.reshape(ga, gb, -1)
    mags = fam.magnitudes.reshape(ga, gb, 2)
    ia0 = int(np.argmin(np.abs(mags[:, 0, 0])))
    ib0 = int(np.argmin(np.abs(mags[0, :, 1])))
    ca = float(np.sum(((pred[ia, ib0] - sur.nominal) / eng.sigma) ** 2))
    cb = float(np.sum(((pred[ia0, ib] - sur.nominal) / eng.sigma) ** 2))
    if cb > ca:
        # reorder configurations so that index keeps pointing to the same model
        order = np.arange(ga * gb).reshape(ga, gb).T.ravel()
        new = Family(PAIR_SEPARATOR.join((b, a)), (b, a), fam.pred[order],
                     fam.magnitudes[order][:, ::-1], [fam.shapes[i] for i in order],
                     fam.n_shapes, (gb, ga))
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        return FamilyFit(new, int(inv[fit.index]), fit.dz, fit.fitted, fit.heldout,
                         [int(inv[c]) for c in fit.fold_index], fit.elpd,
                         fit.calibration_cost, fit.penalty)
    return fit
