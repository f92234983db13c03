"""The observation model of one amplitude reading: a settled orbit with noise, or a transient.

A rig reads each amplitude after a finite dwell at the new speed. Where the motion settles
quickly the reading is the settled orbit's amplitude times the measurement noise, ln A_i =
f_i + e_i with e_i ~ N(0, sigma_i^2) (fitting.NoiseModel). Where it settles slowly -- just past
a fold, after a jump to another branch of a hardening spring's or a backlash's S-curve, in a
slowly decaying beat (Floquet multipliers near the unit circle) -- the reading is a transient:
it lies somewhere between the orbit left behind and the one being approached, off the settled
orbit by up to the branch separation (about one unit of ln A). A model of settled orbits does
not predict such a reading at all. Each reading is therefore a transient with a small prior
probability TRANSIENT_RATE, and its residual then is wide, N(0, TRANSIENT_SD^2):

    p(r_i) = (1 - eps) N(r_i; 0, sigma_i^2) + eps N(r_i; 0, TRANSIENT_SD^2),    r_i = y_i - f_i.

Why it matters: on an independent hardening-spring dataset (rig_1_026: a sparse up-sweep
with 7-11 rpm between speeds near the folds) 11 of 69 readings are transients of that rig's
own emulator, four of them 1-3 units of ln A above the settled orbit of its true parameters,
which our model reproduces to 0.01 at the settled readings. Under a Gaussian likelihood those
readings dominated the fit: it chose 4x the true spring hardening, which mispredicted the
rest of the resonance, and the verdict was `unexplained` (held-out RMS 5.9x the noise floor);
under the mixture it is the spring at 1.1x. A reading is given up as a transient only when
the settled orbit explains it much worse, |r| > ~3.3 sigma at the defaults (TRANSIENT_RATE
8 %, sigma 0.045), which Gaussian noise does for 9e-4 of the readings; and at most as many
readings of a data set as the prior rate makes likely (max_transients: the
TRANSIENT_QUANTILE quantile of Binomial(n, TRANSIENT_RATE), 11 of 69 readings), so that a
model that misses the data broadly cannot read them away as transients. The rate is a prior
for paper-like designs, which put most speeds near the resonances, where transients decay
slowest.

Everything that scores a model on data uses this density: the calibration (calibration.py),
the families' fits and their held-out elpd (selection.py) and the weights (weights.py). The
verdict's held-out RMS is taken over the readings the model reads as settled
(docs/diagnosis.md, "Observation model").
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.stats import binom

#: prior probability that a reading is a transient rather than a settled orbit
TRANSIENT_RATE = 0.08
#: spread of a transient reading about the settled orbit [ln A]
TRANSIENT_SD = 1.0
#: a model may read at most the TRANSIENT_QUANTILE quantile of Binomial(n, TRANSIENT_RATE)
#: of n readings as transients and still explain the data
TRANSIENT_QUANTILE = 0.99
#: reweighting passes of the mixture's maximum a posteriori fits (from least squares)
IRLS_ITERATIONS = 4

_LOG_SETTLED = math.log1p(-TRANSIENT_RATE)
_LOG_TRANSIENT = math.log(TRANSIENT_RATE) - math.log(TRANSIENT_SD)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _parts(residuals: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.asarray(residuals, float)
    s = np.asarray(sigma, float)
    settled = _LOG_SETTLED - 0.5 * (r / s) ** 2 - np.log(s)
    transient = _LOG_TRANSIENT - 0.5 * (r / TRANSIENT_SD) ** 2
    return settled, transient


def _capped(residuals: np.ndarray, sigma: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The settled part a, the transient part b, their difference d = b - a (the log odds of
    a transient) and the mask of the readings the mixture may read as transients: the
    max_transients(n) of the n readings along the last axis whose mixture gains most over
    the settled density. The gain ln(e^a + e^b) - a = ln(1 + e^d) grows with d, so these are
    the readings of the largest d."""
    a, b = _parts(residuals, sigma)
    a, b = np.broadcast_arrays(a, b)
    d = b - a
    n = d.shape[-1]
    k = min(max_transients(n), n)
    allowed = np.zeros(d.shape, bool)
    if k > 0:
        top = np.argpartition(-d, k - 1, axis=-1)[..., :k]
        np.put_along_axis(allowed, top, True, axis=-1)
    return a, b, d, allowed


def log_density(residuals: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """ln p(r_i) of residuals in ln A (the readings of one data set along the last axis):
    the mixture for the max_transients(n) readings it favours most, the settled density
    (1 - eps) N(r_i; 0, sigma_i^2) for the others -- a prior on the share of transients
    capped at its TRANSIENT_QUANTILE quantile, so that a model that misses the data
    broadly cannot read them away as transients."""
    a, b, _, allowed = _capped(residuals, sigma)
    return np.where(allowed, np.logaddexp(a, b), a) - _HALF_LOG_2PI


def settled_probability(residuals: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Posterior probability that each reading is a settled orbit under log_density (the
    IRLS weight; 1 for the readings beyond the cap)."""
    _, _, d, allowed = _capped(residuals, sigma)
    p = 1.0 / (1.0 + np.exp(np.clip(d, -700.0, 700.0)))
    return np.where(allowed, p, 1.0)


def settled(residuals: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Readings read as settled (posterior probability >= 1/2)."""
    return settled_probability(residuals, sigma) >= 0.5


@functools.cache
def max_transients(n: int) -> int:
    """The most readings of n that may be transients: the TRANSIENT_QUANTILE quantile of
    Binomial(n, TRANSIENT_RATE)."""
    return int(binom.ppf(TRANSIENT_QUANTILE, n, TRANSIENT_RATE))
