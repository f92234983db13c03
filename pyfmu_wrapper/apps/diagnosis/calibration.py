"""Calibration of the uncertain nominal parameters before an effect is named.

The nominal parameters (paper Sec 3: "measured in a series of dedicated experiments ...
further tuned using curve fitting") are uncertain. Each calibrated parameter theta_j gets a
log-normal prior around its nominal value, z_j = ln(theta_j / theta_j0) ~ N(0, s_j^2) with
s_j from the kind of measurement (PRIORS, docs/diagnosis.md "Calibration"). The maximum a
posteriori (MAP) parameters minimise

    -2 sum_i ln p(y_i - f_i(z)) + sum_j (z_j / s_j)^2,     y_i = ln A_i (data),

with p the observation model (observation.py: Gaussian noise sigma_i for a settled reading,
a small share of wide transient readings; the chi-square sum_i ((y_i - f_i) / sigma_i)^2 where
every reading is settled),

f_i(z) the FMU's steady state (ln amplitude) at the data point with the parameters exp(z)
theta_0. Gauss-Newton in the chord form: the residual is the FMU's, the Jacobian
d f_i / d z_j that of the describing-function linear model (pyfmu_wrapper.relations,
linear_steady_state(describing_function=True); eq 14 exact for no_tmd), which costs no
simulation. Each iteration is one batch of FMU steady states warm-started from the
previous orbits, each step weighted least squares with the weights of the readings' settled
probabilities at the current orbits. The candidates are then fitted on top of the
calibrated nominal (their surrogates are built at the MAP parameters) with the calibration
re-adjusted jointly and linearly (selection.py), the prior still centred on the nominal values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from . import observation
from .data import Dataset
from .fitting import linear_log_amplitude, run_tasks


@dataclass(frozen=True)
class Prior:
    """Log-normal prior of one calibrated nominal parameter: relative standard deviation
    ``rel_sd`` of ln(theta / nominal), and why (the kind of measurement)."""

    parameter: str
    rel_sd: float
    reason: str


#: the nominal parameters' priors: each is known to within a relative half-width w (uniform,
#: docs/diagnosis.md "Calibration" states the reasons); the MAP objective takes the uniform
#: prior's standard deviation s = w / sqrt(3) and BOUND_SD keeps every parameter inside
#: its box, |theta / nominal - 1| <~ w. Not calibrated: pinion_diameter (enters only through
#: I_1 / d_p^2 and I_2 / d_p^2), crank_amplitude (set on the crank, part of the excitation's
#: definition), friction_sharpness (a regularisation). inertia_driven is calibrated within its
#: box: a CVT ratio gain g acts exactly like I_2 (1 + g)^2 (eq 10), so a gain within about
#: +-2.5 % is not told apart from the driven-shaft inertia -- the ratio_offset candidate names
#: what lies beyond.
_HALF_WIDTHS: tuple[tuple[str, float, str], ...] = (
    ("main_mass", 0.01, "weighed; the moving frame parts add an estimate"),
    ("main_stiffness", 0.015, "static load-deflection test of the main springs"),
    ("main_damping", 0.25, "fitted to the response (curve fitting), no direct test"),
    ("tmd_mass", 0.02, "weighed; the moving rack and rollers are estimated"),
    ("tmd_stiffness", 0.03, "equivalent stiffness of four springs, static test"),
    ("c_const", 0.20, "fitted (curve fitting) damping constant"),
    ("c_I", 0.20, "fitted (curve fitting) damping per unit inertance"),
    ("friction_force", 0.30, "fitted dry friction level of the TMD guide"),
    ("inertia_drive", 0.05, "drive-shaft inertia computed from the geometry"),
    ("inertia_driven", 0.05, "driven shaft + flywheel inertia computed from the geometry"),
)
PRIORS: tuple[Prior, ...] = tuple(Prior(n, w / math.sqrt(3.0), why) for n, w, why in _HALF_WIDTHS)

#: the calibration stays within BOUND_SD prior standard deviations of every nominal value
#: (a trust region): a deviation beyond it is a model-form error for an effect to explain,
#: not a calibration -- without the bound, data with a large gap (a hardening spring, gap
#: 0.65 in ln A) pulled c_const to 13x and main_damping to 1/40 of nominal, linearisation
#: far outside its validity, and the candidates fitted on top of that could not recover
BOUND_SD = math.sqrt(3.0)
#: Gauss-Newton iterations (FMU batches) at most; stop when every step is below
#: STEP_TOL prior standard deviations
MAX_ITERATIONS = 3
STEP_TOL = 0.05
#: a parameter is reported as moved when it differs from its nominal value by more than
#: MOVED_SE posterior standard errors (a nominal parameter on nominal data does so with
#: probability 0.27 % each, ~3 % for all ten)
MOVED_SE = 3.0
#: central-difference step in z for the describing-function Jacobian
JAC_STEP = 1e-3


def prior_sd() -> np.ndarray:
    """s_j of PRIORS, in order."""
    return np.array([p.rel_sd for p in PRIORS])


def scaled(params: Mapping[str, float], z: np.ndarray) -> dict[str, float]:
    """The parameters with every calibrated one multiplied by exp(z_j)."""
    out = dict(params)
    for p, zj in zip(PRIORS, z, strict=True):
        out[p.parameter] = params[p.parameter] * math.exp(float(zj))
    return out


def jacobian(ds: Dataset, params: Mapping[str, float], z: np.ndarray) -> np.ndarray:
    """d ln A_i / d z_j (N, P) of the describing-function linear model at exp(z) theta_0,
    by central differences (JAC_STEP)."""
    pts = ds.points
    J = np.empty((len(pts), len(PRIORS)))
    for j in range(len(PRIORS)):
        e = np.zeros(len(PRIORS))
        e[j] = JAC_STEP
        hi, lo = scaled(params, z + e), scaled(params, z - e)
        for i, q in enumerate(pts):
            df = q.ratio is not None
            J[i, j] = (linear_log_amplitude(q.speed_rpm, q.ratio, hi, df)
                       - linear_log_amplitude(q.speed_rpm, q.ratio, lo, df)) / (2 * JAC_STEP)
    return J


@dataclass
class Calibration:
    """The MAP nominal parameters and what the FMU predicts with them.

    z: ln(theta / nominal) per PRIORS entry; se_z: its posterior standard deviation;
    params: every FMU parameter (calibrated ones at the MAP); log_amplitude: the FMU's
    ln A at every data point with ``params``; init: the orbit start per TMD point index;
    jacobian: d ln A / d z at the MAP (N, P); iterations: FMU batches run;
    simulations: steady states solved."""

    nominal: dict[str, float]
    z: np.ndarray
    se_z: np.ndarray
    params: dict[str, float]
    log_amplitude: np.ndarray
    init: dict[int, dict]
    jacobian: np.ndarray
    iterations: int
    simulations: int

    def moved(self, z: np.ndarray | None = None) -> dict[str, dict[str, float]]:
        """diagnosis.json's `calibration`: the parameters whose fitted value (``z``, default
        the MAP of the nominal model) differs from the nominal value by more than MOVED_SE
        posterior standard errors, {name: {nominal, fitted, se}} (se in the parameter's
        unit, delta method from z)."""
        out = {}
        zs = self.z if z is None else z
        for p, z, se in zip(PRIORS, zs, self.se_z, strict=True):
            if abs(z) > MOVED_SE * se:
                nom = self.nominal[p.parameter]
                fit = nom * math.exp(float(z))
                out[p.parameter] = {"nominal": nom, "fitted": fit, "se": fit * float(se)}
        return out


def overrides(ds: Dataset, params: Mapping[str, float]) -> dict[str, float]:
    """The FMU parameter overrides of the dataset (sidecar) with the calibrated parameters
    taken from ``params``."""
    return {**ds.params, **{p.parameter: float(params[p.parameter]) for p in PRIORS}}


def evaluate(ds: Dataset, params: Mapping[str, float], init: Mapping[int, dict],
             client=None, progress: bool | None = False) -> tuple[np.ndarray, dict[int, dict]]:
    """The FMU's ln A at every data point for the parameter set ``params`` (every FMU
    parameter; the calibrated ones and the sidecar's are passed on); TMD points by Newton
    shooting warm-started from ``init`` (fitting.run_tasks), no_tmd points by the exact
    linear eq 14."""
    pts = ds.points
    out = np.empty(len(pts))
    tmd = [i for i, q in enumerate(pts) if q.config == "tmd"]
    for i, q in enumerate(pts):
        if q.config == "no_tmd":
            out[i] = linear_log_amplitude(q.speed_rpm, None, params)
    over = overrides(ds, params)
    res = run_tasks([(pts[i].speed_rpm, pts[i].ratio, over, init.get(i)) for i in tmd],
                    client, progress=progress, desc="diagnosis calibration")
    new = {}
    for i, (a, z0, _) in zip(tmd, res, strict=True):
        out[i] = math.log(a) if a > 0 else math.nan
        new[i] = z0
    bad = ~np.isfinite(out)
    if bad.any():
        raise RuntimeError(f"calibration: {int(bad.sum())} nominal steady states failed")
    return out, new


def map_step(y: np.ndarray, sigma: np.ndarray, f: np.ndarray, J: np.ndarray, z: np.ndarray,
             s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Gauss-Newton step of the MAP objective at z, bounded to |z_j| <= BOUND_SD s_j
    (bounded linear least squares): (new z, posterior covariance of the unbounded step)."""
    from scipy.optimize import lsq_linear

    A = J / sigma[:, None]
    r = (y - f) / sigma
    H = A.T @ A + np.diag(1.0 / s ** 2)
    cov = np.linalg.inv(H)
    # || r - A dz ||^2 + || (z + dz) / s ||^2 as one least-squares problem in dz
    M = np.vstack([A, np.diag(1.0 / s)])
    b = np.concatenate([r, -z / s])
    lim = BOUND_SD * s
    sol = lsq_linear(M, b, bounds=(-lim - z, lim - z))
    return z + sol.x, cov


def objective(y: np.ndarray, sigma: np.ndarray, f: np.ndarray, z: np.ndarray,
              s: np.ndarray) -> float:
    """The MAP objective: -2 ln p(data) under the observation model (observation.py; the
    chi-square where every reading is settled, up to a constant) + the prior's."""
    return float(-2.0 * np.sum(observation.log_density(y - f, sigma)) + np.sum((z / s) ** 2))


def _reweighted(y: np.ndarray, sigma: np.ndarray, f: np.ndarray) -> np.ndarray:
    """sigma_i / sqrt(w_i), w_i the posterior probability that reading i is settled at the
    model f: the Gauss-Newton step of the mixture objective as weighted least squares."""
    return sigma / np.sqrt(np.maximum(observation.settled_probability(y - f, sigma), 1e-12))


def calibrate(ds: Dataset, nominal_params: Mapping[str, float], nominal_log: np.ndarray,
              nominal_init: Mapping[int, dict], sigma: np.ndarray, client=None,
              progress: bool | None = False) -> Calibration:
    """MAP calibration of PRIORS' parameters on the data (chord Gauss-Newton, at most
    MAX_ITERATIONS FMU batches; a step that raises the objective is halved once)."""
    y = np.log([q.amplitude_m for q in ds.points])
    s = prior_sd()
    z = np.zeros(len(PRIORS))
    f, init = np.asarray(nominal_log, float), dict(nominal_init)
    best = objective(y, sigma, f, z, s)
    J = jacobian(ds, nominal_params, z)
    sims, it = 0, 0
    for _ in range(MAX_ITERATIONS):
        z_new, _ = map_step(y, _reweighted(y, sigma, f), f, J, z, s)
        if np.max(np.abs(z_new - z) / s) < STEP_TOL:
            break
        for _ in range(2):
            f_new, init_new = evaluate(ds, scaled(nominal_params, z_new), init, client,
                                       progress)
            sims += len(init_new)
            obj = objective(y, sigma, f_new, z_new, s)
            if obj < best:
                break
            z_new = 0.5 * (z + z_new)
        if obj >= best:
            break
        z, f, init, best = z_new, f_new, init_new, obj
        it += 1
        J = jacobian(ds, nominal_params, z)
    _, cov = map_step(y, _reweighted(y, sigma, f), f, J, z, s)
    return Calibration(dict(nominal_params), z, np.sqrt(np.diag(cov)),
                       scaled(nominal_params, z), f, init, J, it, sims)
