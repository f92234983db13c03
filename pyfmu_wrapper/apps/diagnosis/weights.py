"""Model weights from held-out predictive performance: pseudo-BMA+ (Yao, Vehtari, Simpson and
Gelman 2018, "Using stacking to average Bayesian predictive distributions", Sec 3.3).

Every model k (the nominal model and each candidate effect with its magnitude fitted without
the held-out unit) predicts each point's ln A; the noise model (fitting.NoiseModel) makes
that prediction Gaussian with the point's sigma_i, and the observation model
(observation.py) admits a small share of transient readings, so the held-out log predictive
density of point i is

    lpd_ki = ln((1 - eps) N(r_ki; 0, sigma_i^2) + eps N(r_ki; 0, TRANSIENT_SD^2)),
    r_ki = y_i - prediction,

the transient term for at most observation.max_transients(n) of model k's n readings (those
it favours most), the settled term alone for the others.

The unit held out together is half a setting (selection.cv_groups), so the densities are summed
per held-out unit g, elpd_kg = sum_{i in g} lpd_ki, and the Bayesian bootstrap resamples
those units: alpha^b ~ Dirichlet(1, ..., 1) over the G units,

    elpd_k^b = G sum_g alpha_g^b elpd_kg,    w_k^b = exp(elpd_k^b) / sum_j exp(elpd_j^b),
    w_k = (1/B) sum_b w_k^b.

Deterministic: the B draws come from a fixed seed. Why pseudo-BMA+ rather than stacking, and
what the verdict's confidence means: docs/diagnosis.md, "Confidence".
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from . import observation

#: Bayesian-bootstrap draws and their seed (fixed: the weights are deterministic)
BOOTSTRAP_DRAWS = 4000
BOOTSTRAP_SEED = 2018


@dataclass(frozen=True)
class ModelWeights:
    """Pseudo-BMA+ weights of the models ``names`` (same order as the residuals given)."""

    names: tuple[str, ...]
    #: held-out expected log predictive density, summed over all points
    elpd: np.ndarray
    #: pseudo-BMA+ weights, each in [0, 1], summing to 1
    weight: np.ndarray
    #: pseudo-BMA weights without the bootstrap (exp(elpd_k) normalised)
    weight_plain: np.ndarray
    #: number of held-out groups (half settings) the bootstrap resamples
    groups: int

    def of(self, name: str) -> float:
        """Weight of the model ``name``."""
        return float(self.weight[self.names.index(name)])


def _groups(groups: Sequence[Hashable] | None, n: int) -> np.ndarray:
    """Integer group index per point (each point its own group when None)."""
    if groups is None:
        return np.arange(n)
    if len(groups) != n:
        raise ValueError(f"groups: {len(groups)} labels for {n} points")
    index: dict[Hashable, int] = {}
    return np.array([index.setdefault(g, len(index)) for g in groups])


def _check(residuals: np.ndarray, sigma: np.ndarray) -> None:
    if residuals.ndim != 2 or residuals.shape[0] == 0 or residuals.shape[1] == 0:
        raise ValueError(f"residuals: need shape (models, points), got {residuals.shape}")
    if sigma.shape != (residuals.shape[1],):
        raise ValueError(f"sigma: need shape ({residuals.shape[1]},), got {sigma.shape}")
    if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
        raise ValueError("sigma: every per-point noise must be finite and > 0")
    if not np.all(np.isfinite(residuals)):
        raise ValueError("residuals: every held-out residual must be finite")


def dirichlet_draws(n_groups: int, draws: int = BOOTSTRAP_DRAWS,
                    seed: int = BOOTSTRAP_SEED) -> np.ndarray:
    """Bayesian-bootstrap weights (draws, n_groups), each row Dirichlet(1, ..., 1)."""
    rng = np.random.default_rng(seed)
    return rng.dirichlet(np.ones(n_groups), size=draws)


def pointwise_lpd(residuals: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Log predictive density (models, points) of held-out residuals in ln A: the
    observation model's settled-or-transient mixture (observation.log_density)."""
    return observation.log_density(residuals, sigma)


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def pseudo_bma_plus(names: Sequence[str], residuals: np.ndarray, sigma: np.ndarray,
                    groups: Sequence[Hashable] | None = None,
                    draws: int = BOOTSTRAP_DRAWS, seed: int = BOOTSTRAP_SEED,
                    penalty: Sequence[float] | None = None) -> ModelWeights:
    """Pseudo-BMA+ weights of the models whose held-out residuals in ln A are the rows of
    ``residuals`` (models, points), per-point noise ``sigma``; ``groups`` labels the points
    held out together (half settings; None = every point alone). ``penalty``: per model a
    log-density subtracted from its elpd (the noise-calibrated complexity margins, a log
    prior odds; None = 0); ``elpd`` is reported without it."""
    r = np.asarray(residuals, float)
    s = np.asarray(sigma, float)
    _check(r, s)
    if len(names) != r.shape[0] or len(set(names)) != len(names):
        raise ValueError(f"names: need {r.shape[0]} distinct names, got {list(names)}")
    pen = np.zeros(r.shape[0]) if penalty is None else np.asarray(penalty, float)
    if pen.shape != (r.shape[0],) or not np.all(np.isfinite(pen)):
        raise ValueError(f"penalty: need {r.shape[0]} finite values, got {penalty!r}")
    g = _groups(groups, r.shape[1])
    n_g = int(g.max()) + 1
    lpd = pointwise_lpd(r, s)
    elpd_g = np.zeros((r.shape[0], n_g))
    np.add.at(elpd_g, (slice(None), g), lpd)
    alpha = dirichlet_draws(n_g, draws, seed)                       # (B, G)
    elpd_b = n_g * alpha @ elpd_g.T - pen[None, :]                  # (B, K)
    w = _softmax(elpd_b).mean(axis=0)
    elpd = elpd_g.sum(axis=1)
    return ModelWeights(tuple(names), elpd, w / w.sum(), _softmax(elpd - pen), n_g)


def unexplained_probability(residuals: np.ndarray, sigma: np.ndarray, factor: float,
                            groups: Sequence[Hashable] | None = None,
                            draws: int = BOOTSTRAP_DRAWS, seed: int = BOOTSTRAP_SEED,
                            keep: np.ndarray | None = None) -> float:
    """Bayesian-bootstrap probability that no candidate (rows of ``residuals``) brings the
    held-out RMS log residual within ``factor`` x the noise floor (the verdict's rule for
    `unexplained`): the fraction of draws alpha^b (Dirichlet over the groups, the same draws
    as the weights) in which, for every candidate k,
    sum_g alpha_g SS_kg > factor^2 sum_g alpha_g S2_kg, with SS_kg the candidate's squared
    held-out residuals and S2_kg the squared sigma_i summed over group g. At alpha_g = 1/G the
    inequality is the verdict's own (RMS_k > factor * floor). ``keep`` (models, points): the
    readings each candidate reads as settled, the only ones its sums take (observation.py;
    None: all)."""
    r = np.asarray(residuals, float)
    s = np.asarray(sigma, float)
    _check(r, s)
    if not (factor > 0 and math.isfinite(factor)):
        raise ValueError(f"factor: need a finite value > 0, got {factor}")
    kp = np.ones(r.shape, bool) if keep is None else np.asarray(keep, bool)
    if kp.shape != r.shape:
        raise ValueError(f"keep: need shape {r.shape}, got {kp.shape}")
    g = _groups(groups, r.shape[1])
    n_g = int(g.max()) + 1
    ss = np.zeros((r.shape[0], n_g))
    np.add.at(ss, (slice(None), g), np.where(kp, r ** 2, 0.0))
    s2 = np.zeros((r.shape[0], n_g))
    np.add.at(s2, (slice(None), g), np.where(kp, s[None] ** 2, 0.0))
    alpha = dirichlet_draws(n_g, draws, seed)                       # (B, G)
    above = alpha @ ss.T > factor ** 2 * (alpha @ s2.T)             # (B, K)
    return float(np.mean(np.all(above, axis=1)))


#: the model name of the nominal model among the weights (the verdict `none`)
NOMINAL = "none"


@dataclass(frozen=True)
class VerdictConfidence:
    """What the verdict names and how sure it is (docs/diagnosis.md, "Confidence")."""

    #: effect names ordered by contribution: [effect] for one effect, [a, b] for a pair
    #: ("compound", model name "a+b"), [] for none/unexplained
    effects: list[str]
    #: in [0, 1]: the named effect's weight; for `none` the nominal model's weight; for
    #: `unexplained` the bootstrap probability that no candidate reaches the noise
    confidence: float


#: separator of the two effect names in a pair's model name
PAIR_SEPARATOR = "+"


def verdict_confidence(verdict: str, weights: ModelWeights, unexplained: float
                       ) -> VerdictConfidence:
    """Confidence of the verdict ``verdict`` (a model name: an effect, a pair "a+b",
    `none`; or `unexplained`)."""
    if verdict == "unexplained":
        return VerdictConfidence([], unexplained)
    if verdict not in weights.names:
        raise ValueError(f"verdict: {verdict!r} is not among the weighted models "
                         f"{list(weights.names)}")
    effects = [] if verdict == NOMINAL else verdict.split(PAIR_SEPARATOR)
    return VerdictConfidence(effects, weights.of(verdict))
