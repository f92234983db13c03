"""Tests of the calibrated identifiability (tests/independent_rig/identify.py).

Oracles: a rig without effects is its own nominal model at other parameter values, so calibrating
from the box centre must take the gap to ~0 (a none dataset, a pure K change inside the prior);
the no-TMD resonance sqrt(7K/M) pins K/M whatever else the fit trades; a main-spring error of
6-12 % on 6K lies outside what the K (1.5 %) and M (1 %) priors can absorb, so its gap survives;
the truth records the generator wrote are the reference the rebuilt rigs must reproduce.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.independent_rig.design import paper_design
from tests.independent_rig.effects import PERTURBATION
from tests.independent_rig.generate import plan, subsample
from tests.independent_rig.identify import (
    FIT_PARAMS,
    IDENTIFIABLE_OVER_NOISE,
    calibrate,
    calibrate_rig,
    datasets,
    ln_amplitudes,
    rebuild,
    rms,
)
from tests.independent_rig.params import NOMINAL

ROOT = Path(__file__).resolve().parents[2]
RIG_DIR = ROOT / "benchmarks" / "data" / "independent_rig"
SAMPLE_DIR = ROOT / "examples" / "data"
BOX_CENTRE = {n: getattr(NOMINAL, n) for n in FIT_PARAMS}


def _rig(name: str):
    spec = {s.name: s for s in plan(45, 1)}[name]
    truth = json.loads((RIG_DIR / "truth" / f"{name}.json").read_text())
    return rebuild(spec, truth), truth


def test_threshold_is_the_systematic_part_of_a_1_5_sigma_residual() -> None:
    assert math.hypot(IDENTIFIABLE_OVER_NOISE, 1.0) == pytest.approx(1.5)


def test_every_dataset_rebuilds_to_its_truth_record() -> None:
    found = datasets(RIG_DIR, 45, 1) + datasets(SAMPLE_DIR, 45, 1)
    assert len(found) == 46
    for spec, path in found:
        truth = json.loads(path.read_text())
        rig = rebuild(spec, truth)
        assert rig.sub.n_points == truth["contribution_points"]
        assert sorted(d.effect for d in rig.draws) == sorted(truth["effects"])


def test_rebuild_names_the_field_that_differs() -> None:
    spec = {s.name: s for s in plan(45, 1)}["rig_1_030"]
    truth = json.loads((RIG_DIR / "truth" / "rig_1_030.json").read_text())
    truth["perturbed_nominals"]["K"] *= 1.001
    with pytest.raises(ValueError, match="perturbed_nominals"):
        rebuild(spec, truth)


@pytest.mark.slow
def test_none_dataset_calibrates_from_the_box_centre_to_below_a_tenth_sigma() -> None:
    rig, truth = _rig("rig_1_030")
    assert truth["expected_verdict"] == "none"
    target = ln_amplitudes(rig.base, rig.sub.sweeps)
    start_gap = rms(target - ln_amplitudes(NOMINAL, rig.sub.sweeps))
    assert start_gap > 0.5 * rig.sigma  # the perturbation alone is visible before calibration
    cal = calibrate(target, rig.sub, {"box_centre": BOX_CENTRE}, 0.0)
    assert cal.gap_ln / rig.sigma < 0.1
    for n in FIT_PARAMS:  # inside the prior box
        assert abs(cal.params[n] / getattr(NOMINAL, n) - 1.0) <= PERTURBATION[n] + 1e-12


@pytest.mark.slow
def test_pure_K_change_inside_the_box_calibrates_to_zero_and_recovers_K_over_M() -> None:
    design = subsample(paper_design(np.random.default_rng(7), n_settings=3), 24)
    truth_rig = NOMINAL.with_(K=NOMINAL.K * 1.012)
    target = ln_amplitudes(truth_rig, design.sweeps)
    start_gap = rms(target - ln_amplitudes(NOMINAL, design.sweeps))
    assert start_gap > 5e-3
    cal = calibrate(target, design, {"box_centre": BOX_CENTRE}, start_gap)
    assert cal.gap_ln < 0.1 * 0.015  # a tenth of the smallest noise sigma drawn
    ratio = (cal.params["K"] / cal.params["M"]) / (truth_rig.K / truth_rig.M)
    assert ratio == pytest.approx(1.0, abs=1e-3)


@pytest.mark.slow
def test_large_main_spring_error_stays_identifiable() -> None:
    rig, truth = _rig("rig_1_034")
    assert truth["effects"] == ["main_spring_error"] and truth["gap_over_noise"] > 10
    cal = calibrate_rig(rig, rig.draws)
    assert cal.uncalibrated_gap_ln == pytest.approx(truth["effect_rms_gap_ln"]["main_spring_error"],
                                                    rel=0.05)
    assert cal.gap_ln / rig.sigma >= IDENTIFIABLE_OVER_NOISE
