"""Tests of the independent rig emulator (tests/independent_rig).

Oracles: the closed-form 2-DOF harmonic solution (derived in tests/independent_rig/linear.py and
re-derived inline here for the main oscillator), sqrt(7K/M) for the no-TMD resonance, the CSV
format of the data the diagnosis reads, and the noise level the generator draws.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.independent_rig.design import mini_design
from tests.independent_rig.effects import LIBRARY_EFFECTS, OUTSIDE_EFFECTS, apply, draw_effect
from tests.independent_rig.generate import GENERATION, Spec, build, rms_gap, simulate
from tests.independent_rig.linear import linear_response
from tests.independent_rig.params import NOMINAL, R_MAX, R_MIN, ratio_for_inertance
from tests.independent_rig.steady import SolverSettings, sweep

TIGHT = SolverSettings(rtol=5e-9, tol=5e-8, maxit=10, pre_periods=0)


@pytest.mark.parametrize("speed", [160.0, 225.54, 246.0])
def test_no_tmd_matches_closed_form(speed: float) -> None:
    p = NOMINAL.with_(d=0.0)
    w = speed * math.pi / 30.0
    # main oscillator alone: |X| = K A / |7K - M w^2 + i w C|
    oracle = p.K * p.A / abs(7 * p.K - p.M * w * w + 1j * w * p.C)
    (res,) = sweep(p, "no_tmd", None, [speed], TIGHT)
    assert res.periodic
    assert res.amplitude_m == pytest.approx(oracle, rel=1e-6)


@pytest.mark.parametrize(("I", "speed"), [(2.4, 200.0), (12.0, 235.0)])
def test_tmd_matches_closed_form(I: float, speed: float) -> None:
    p = NOMINAL.with_(d=0.0)
    r = ratio_for_inertance(I)
    (res,) = sweep(p, "tmd", r, [speed], TIGHT)
    lin = linear_response(p, "tmd", r, speed)
    assert res.amplitude_m == pytest.approx(lin.amplitude_m, rel=1e-6)
    assert res.tmd_amplitude_m == pytest.approx(lin.tmd_amplitude_m, rel=1e-6)


def test_ratio_for_inertance_inverts_eq10() -> None:
    for I in (2.4, 5.2, 12.0):
        assert NOMINAL.inertance(ratio_for_inertance(I)) == pytest.approx(I, rel=2e-3)


def test_no_tmd_resonance_at_sqrt_7K_over_M() -> None:
    p = NOMINAL
    expected = math.sqrt(7 * p.K / p.M) * 30.0 / math.pi
    assert expected == pytest.approx(225.54, abs=0.01)
    speeds = list(np.linspace(224.5, 226.5, 9))
    amps = [s.amplitude_m for s in sweep(p, "no_tmd", None, speeds, SolverSettings(rtol=1e-8,
                                                                                  tol=1e-8))]
    i = int(np.argmax(amps))
    assert 0 < i < len(amps) - 1
    # parabola through the three samples around the maximum
    x, y = np.array(speeds[i - 1:i + 2]), np.log(amps[i - 1:i + 2])
    a, b, _ = np.polyfit(x, y, 2)
    peak = -b / (2 * a)
    assert peak == pytest.approx(expected, abs=0.03)


def test_nominal_friction_changes_the_linear_answer() -> None:
    r = ratio_for_inertance(5.2)
    (res,) = sweep(NOMINAL, "tmd", r, [230.0])
    lin = linear_response(NOMINAL.with_(d=0.0), "tmd", r, 230.0)
    assert res.periodic
    assert abs(math.log(res.amplitude_m / lin.amplitude_m)) > 1e-3


def _read(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _mini(tmp: Path, seed: int, effects: tuple[str, ...] = ("ratio_offset",)) -> tuple[Path, dict]:
    verdict = {0: "none", 1: effects[0] if effects else ""}.get(len(effects), "compound")
    spec = Spec("mini", verdict, effects, "mini", seed)
    truth = build(spec, tmp, GENERATION)
    return tmp / "mini.csv", truth


def test_generator_is_deterministic_for_a_seed(tmp_path: Path) -> None:
    # nominal friction, perturbed nominals, no effect: the same seed gives the same bytes
    a, _ = _mini(tmp_path / "a", 7, ())
    b, _ = _mini(tmp_path / "b", 7, ())
    c, _ = _mini(tmp_path / "c", 8, ())
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_generator_writes_valid_csv_and_truth(tmp_path: Path) -> None:
    path, truth = _mini(tmp_path, 3, ("support_friction", "ratio_offset"))
    rows = _read(path)
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    assert header[:4] == ["config", "ratio", "speed_rpm", "amplitude_m"]
    assert set(header) <= {"config", "ratio", "speed_rpm", "amplitude_m", "tmd_amplitude_m",
                           "repeat", "direction"}
    assert rows
    configs = set()
    for row in rows:
        configs.add(row["config"])
        assert row["config"] in ("no_tmd", "tmd")
        if row["config"] == "no_tmd":
            assert row["ratio"] == ""
        else:
            assert R_MIN <= float(row["ratio"]) <= R_MAX
        assert float(row["speed_rpm"]) > 0
        assert float(row["amplitude_m"]) > 0
        assert int(row["repeat"]) >= 0
        assert row["direction"] in ("up", "down", "")
        if row.get("tmd_amplitude_m"):
            assert float(row["tmd_amplitude_m"]) > 0
    assert configs == {"no_tmd", "tmd"}
    assert not (tmp_path / "mini.json").exists()  # no sidecar: the rig's deviations are unknown
    saved = json.loads((tmp_path / "truth" / "mini.json").read_text())
    assert saved["expected_verdict"] == "compound"
    assert sorted(saved["effects"]) == ["ratio_offset", "support_friction"]
    gaps = saved["effect_rms_gap_ln"]
    assert gaps[saved["effects"][0]] >= gaps[saved["effects"][1]]
    assert 0.015 <= saved["noise"]["sigma"] <= 0.04
    assert saved["rms_gap_ln_vs_nominal"] > 0
    assert truth == saved


def test_bad_input_names_the_field() -> None:
    with pytest.raises(ValueError, match="config"):
        NOMINAL.vector("blocked", None)
    with pytest.raises(ValueError, match="ratio"):
        NOMINAL.vector("tmd", 3.0)
    with pytest.raises(ValueError, match="effect"):
        draw_effect(np.random.default_rng(0), "gremlins", NOMINAL)


@pytest.mark.slow
@pytest.mark.parametrize("effect", LIBRARY_EFFECTS + OUTSIDE_EFFECTS)
def test_each_effect_at_large_magnitude_exceeds_the_noise(effect: str) -> None:
    rng = np.random.default_rng(11)
    design = mini_design(rng)
    base = simulate(NOMINAL, design, GENERATION)
    draw = draw_effect(rng, effect, NOMINAL, strength=1.0)
    changed = simulate(apply(NOMINAL, [draw]), design, GENERATION)
    assert rms_gap(changed, base) > 0.04  # the largest noise sigma the generator draws
