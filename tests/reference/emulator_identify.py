"""Calibrated identifiability of the own emulator's datasets (tests/reference/rig_emulator.py).

The diagnosis calibrates the uncertain nominal parameters before it names an effect, each
within its prior box (pyfmu_wrapper.apps.diagnosis.calibration.PRIORS: |ln(theta / nominal)|
<= w). An injected effect that such a calibration absorbs cannot be told from a recalibrated
nominal rig, and then `none` is as right a verdict as the effect. This module measures that
on the emulator itself, not on the diagnosis's model: the emulator's nominal-only rig (no
effect) is fitted to the dataset's noiseless truth (the same true speeds,
rig_emulator.make_dataset's ``true_*`` fields) by bounded least squares over the ten
calibrated parameters, each inside its box: Gauss-Newton in the chord form, the residual the
emulator's, the search direction from the diagnosis calibration's Jacobian of the
describing-function linear model (calibration.jacobian, here at the true speeds; one emulator
run of every point costs ~12 s, a forward-difference Jacobian ten of them). The RMS ln
residual at the best iterate is the calibrated gap; the effect is identifiable when it is at
least sqrt(1.5^2 - 1) = 1.118 noise sigmas (the systematic part of a residual at the
verdict's 1.5x floor threshold): the rule, and its constant, of the independent datasets
(tests/independent_rig/identify.py).

The noise sigma is the dataset's amplitude noise (``noise`` of make_dataset, 0.015 in ln A)
without the speed-jitter part, and the fit may stop short of the optimum (a chord
Gauss-Newton with an approximate Jacobian and at most MAX_ITERATIONS emulator runs): both make an
effect count as identifiable more often, never less, so the scoring they feed is strict
rather than lenient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import lsq_linear

from pyfmu_wrapper.apps.diagnosis.calibration import BOUND_SD, PRIORS, jacobian, scaled
from pyfmu_wrapper.apps.diagnosis.data import Dataset, Point
from tests.independent_rig.identify import IDENTIFIABLE_OVER_NOISE

from . import rig_emulator as em

__all__ = ["IDENTIFIABLE_OVER_NOISE", "Identification", "identify", "identify_rows"]
#: Gauss-Newton steps (emulator runs of every point) at most; a step that does not lower
#: the sum of squares is halved once, then the fit stops
MAX_ITERATIONS = 4
#: stop when no parameter moves by more than this share of its box
STEP_TOL = 0.02


@dataclass(frozen=True)
class Identification:
    """How far the emulator's recalibrated nominal rig comes to one dataset's truth.

    gap_ln: RMS ln residual of the fitted nominal-only rig against the noiseless truth;
    uncalibrated_gap_ln: the same at the nominal parameters; sigma_ln: the amplitude noise;
    identifiable: gap_ln >= IDENTIFIABLE_OVER_NOISE sigma_ln; fitted: the relative change
    theta / nominal - 1 of each calibrated parameter; evaluations: emulator runs of the fit."""

    gap_ln: float
    uncalibrated_gap_ln: float
    sigma_ln: float
    identifiable: bool
    fitted: dict[str, float] = field(default_factory=dict)
    evaluations: int = 0

    @property
    def gap_over_noise(self) -> float:
        return self.gap_ln / self.sigma_ln


def _nominal_log(rows: list[dict], z: np.ndarray) -> np.ndarray:
    """ln A of the emulator without effect at the rows' true speeds, the calibrated
    parameters at nominal * exp(z)."""
    params = scaled(em.PAPER, z)
    out = np.empty(len(rows))
    for config in ("no_tmd", "tmd"):
        idx = [i for i, r in enumerate(rows) if r["config"] == config]
        if not idx:
            continue
        speeds = np.array([rows[i]["true_speed_rpm"] for i in idx])
        ratios = None if config == "no_tmd" else np.array([rows[i]["ratio"] for i in idx])
        out[idx] = np.log(em.steady_amplitudes(speeds, ratios, "none", 0.0, params))
    return out


def identify_rows(rows: list[dict], noise: float = 0.015) -> Identification:
    """The calibrated gap of a dataset made by rig_emulator.make_dataset (its rows, with
    their ``true_*`` fields)."""
    names = tuple(p.parameter for p in PRIORS)
    half = np.array([BOUND_SD * p.rel_sd for p in PRIORS])
    truth = np.log([r["true_amplitude_m"] for r in rows])
    if not np.all(np.isfinite(truth)):
        raise ValueError("true_amplitude_m: the emulator left a point without amplitude")
    # the calibration's describing-function Jacobian (calibration.jacobian), at the true speeds
    at_true = Dataset([Point(r["config"], r["ratio"], r["true_speed_rpm"],
                             r["true_amplitude_m"], i + 1) for i, r in enumerate(rows)])
    calls = 0

    def residual(z: np.ndarray) -> np.ndarray:
        nonlocal calls
        calls += 1
        r = _nominal_log(rows, z) - truth
        # a point whose emulator run diverges at these parameters counts as far off
        return np.where(np.isfinite(r), r, 1.0)

    z = np.zeros(len(names))
    r0 = residual(z)
    r, best = r0, float(np.sum(r0 ** 2))
    J = jacobian(at_true, em.PAPER, z)
    for _ in range(MAX_ITERATIONS):
        # min || r + J dz || within the boxes |z + dz| <= half
        step = lsq_linear(J, -r, bounds=(-half - z, half - z)).x
        if np.max(np.abs(step) / half) < STEP_TOL:
            break
        for _ in range(2):
            r_new = residual(z + step)
            if float(np.sum(r_new ** 2)) < best:
                break
            step = 0.5 * step
        if not float(np.sum(r_new ** 2)) < best:
            break
        z, r, best = z + step, r_new, float(np.sum(r_new ** 2))
        J = jacobian(at_true, em.PAPER, z)
    gap = float(np.sqrt(np.mean(r ** 2)))
    return Identification(
        gap_ln=gap, uncalibrated_gap_ln=float(np.sqrt(np.mean(r0 ** 2))), sigma_ln=noise,
        identifiable=gap >= IDENTIFIABLE_OVER_NOISE * noise,
        fitted={n: math.expm1(float(v)) for n, v in zip(names, z, strict=True)},
        evaluations=calls)


def identify(effect: str, magnitude: float, seed: int, noise: float = 0.015
             ) -> Identification:
    """The calibrated gap of the dataset rig_emulator.make_dataset(effect, magnitude, seed,
    noise) (remade: the emulator is deterministic)."""
    return identify_rows(em.make_dataset(effect, magnitude, seed, noise), noise)
