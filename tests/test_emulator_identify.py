"""Calibrated identifiability of the own emulator's datasets, the scoring of its confusion
matrix: a truth that a parameter change inside the prior boxes makes is not identifiable, one
outside them is, and `none` is accepted exactly where the effect is not identifiable."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

import benchmarks.diagnosis_confusion as dc
from benchmarks.diagnosis_confusion import accepted_verdicts
from pyfmu_wrapper.apps.diagnosis.calibration import BOUND_SD, PRIORS
from tests.reference import emulator_identify as ei
from tests.reference import rig_emulator as em


def _rows(params: dict[str, float]) -> list[dict]:
    """A small noiseless design (6 no-TMD, 8 TMD points at two settings) whose truth is the
    emulator without effect at ``params``."""
    no_tmd = np.array([170.0, 200.0, 212.0, 218.0, 233.0, 245.0])
    speeds = np.array([160.0, 185.0, 200.0, 215.0, 160.0, 185.0, 200.0, 215.0])
    ratios = np.array([round(em.ratio_of(5.2), 4)] * 4 + [round(em.ratio_of(9.3), 4)] * 4)
    rows = []
    for s, a in zip(no_tmd, em.steady_amplitudes(no_tmd, None, "none", 0.0, params),
                    strict=True):
        rows.append({"config": "no_tmd", "ratio": None, "true_speed_rpm": float(s),
                     "true_amplitude_m": float(a)})
    for s, r, a in zip(speeds, ratios,
                       em.steady_amplitudes(speeds, ratios, "none", 0.0, params), strict=True):
        rows.append({"config": "tmd", "ratio": float(r), "true_speed_rpm": float(s),
                     "true_amplitude_m": float(a)})
    return rows


@pytest.mark.slow
def test_a_truth_inside_the_prior_boxes_is_not_identifiable() -> None:
    # the driven inertia +3 % (box 5 %), the TMD damping constant -12 % (box 20 %): a
    # recalibrated nominal rig reproduces this truth, which starts 2.4 sigmas off
    truth = {"inertia_driven": em.PAPER["inertia_driven"] * 1.03,
             "c_const": em.PAPER["c_const"] * 0.88}
    got = ei.identify_rows(_rows(truth))
    assert got.uncalibrated_gap_ln > 2.0 * got.sigma_ln
    assert got.gap_ln < 0.3 * got.sigma_ln
    assert not got.identifiable
    half = {p.parameter: math.expm1(BOUND_SD * p.rel_sd) for p in PRIORS}
    assert all(abs(v) <= half[k] + 1e-12 for k, v in got.fitted.items())


@pytest.mark.slow
def test_a_truth_outside_the_boxes_is_identifiable() -> None:
    # main springs +6 % against a box of 1.5 %: the structure's resonance moves by 3 %,
    # more than any calibration may
    got = ei.identify_rows(_rows({"main_stiffness": em.PAPER["main_stiffness"] * 1.06}))
    assert got.identifiable
    assert got.gap_over_noise > ei.IDENTIFIABLE_OVER_NOISE
    box = {p.parameter: BOUND_SD * p.rel_sd for p in PRIORS}
    assert got.fitted["main_stiffness"] == pytest.approx(math.expm1(box["main_stiffness"]),
                                                         rel=1e-6)


def test_none_is_accepted_exactly_where_the_effect_is_not_identifiable() -> None:
    assert accepted_verdicts("backlash", {"identifiable": True}) == ["backlash"]
    assert accepted_verdicts("backlash", {"identifiable": False}) == ["backlash", "none"]
    assert accepted_verdicts("unexplained", {"identifiable": False}) == ["unexplained", "none"]
    assert accepted_verdicts("none", {"identifiable": False}) == ["none"]


def test_identification_refuses_a_truth_without_amplitudes() -> None:
    rows = [{"config": "no_tmd", "ratio": None, "true_speed_rpm": 200.0,
             "true_amplitude_m": math.nan}]
    with pytest.raises(ValueError, match="true_amplitude_m"):
        ei.identify_rows(rows)


def test_the_identification_is_cached_beside_a_reused_dataset(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "backlash_0.001_101.csv").write_text("config,ratio,speed_rpm,amplitude_m\n")
    calls = []

    def fake(effect: str, magnitude: float, seed: int) -> ei.Identification:
        calls.append((effect, magnitude, seed))
        return ei.Identification(0.02, 0.05, 0.015, True, {"main_mass": 0.01}, 3)

    monkeypatch.setattr(dc.emulator_identify, "identify", fake)
    args = argparse.Namespace(out=tmp_path, reuse=True)
    for _ in range(2):                       # the second call reads the cache
        assert dc._dataset(args, "backlash", 0.001, 101) == tmp_path / "backlash_0.001_101.csv"
    assert calls == [("backlash", 0.001, 101)]
    got = json.loads((tmp_path / "backlash_0.001_101.identify.json").read_text())
    assert got["identifiable"] is True
    assert got["gap_over_noise"] == pytest.approx(0.02 / 0.015)
    assert not list(tmp_path.glob("*.part"))
