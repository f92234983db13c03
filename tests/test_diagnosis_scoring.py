"""The independent benchmark's scoring rule (benchmarks/diagnosis_independent.accepted_verdicts)
on hand-made truth files: the expected verdict is always right, `none` only where the truth's
calibrated gap says calibration hides the effect, one effect of a pair only where its partner
alone is hidden."""

from __future__ import annotations

from benchmarks.diagnosis_independent import IDENTIFIABLE_SIGMAS, accepted_verdicts, score

SIGMA = 0.02


def _truth(expected: str, effects: list[str], **extra: object) -> dict:
    return {"expected_verdict": expected, "effects": effects, "noise": {"sigma": SIGMA},
            **extra}


def _verdict(effect: str, effects: list[str]) -> dict:
    return {"verdict": {"effect": effect, "effects": effects, "confidence": 0.9,
                        "heldout_rms_log_after": 0.02},
            "noise_floor_rms_log": 0.02, "gap": {"rms_log": 0.05}, "calibration": {},
            "candidates": []}


def test_expected_verdict_only_without_calibrated_gap() -> None:
    assert accepted_verdicts(_truth("backlash", ["backlash"])) == {("backlash",)}
    assert accepted_verdicts(_truth("none", [])) == {()}
    assert accepted_verdicts(_truth("unexplained", ["frame_mode"])) == {("unexplained",)}


def test_hidden_effect_accepts_none_identifiable_does_not() -> None:
    hidden = _truth("ratio_offset", ["ratio_offset"], identifiable=False)
    shown = _truth("ratio_offset", ["ratio_offset"], identifiable=True)
    assert accepted_verdicts(hidden) == {("ratio_offset",), ()}
    assert accepted_verdicts(shown) == {("ratio_offset",)}


def test_pair_accepts_the_effect_whose_partner_is_hidden() -> None:
    small = 0.5 * IDENTIFIABLE_SIGMAS * SIGMA
    large = 3.0 * IDENTIFIABLE_SIGMAS * SIGMA
    t = _truth("compound", ["spring_nonlinearity", "support_friction"], identifiable=True,
               calibrated_gap_ln_each={"spring_nonlinearity": large,
                                       "support_friction": small})
    assert accepted_verdicts(t) == {("spring_nonlinearity", "support_friction"),
                                    ("spring_nonlinearity",)}


def test_score_marks_rows_and_keeps_the_strict_score() -> None:
    t = _truth("backlash", ["backlash"], identifiable=False)
    row = score({"name": "d"}, _verdict("none", []), t)
    assert row["correct"] and not row["correct_strict"]
    row = score({"name": "d"}, _verdict("belt_elasticity", ["belt_elasticity"]), t)
    assert not row["correct"] and not row["correct_strict"]
    pair = _truth("compound", ["backlash", "belt_elasticity"], identifiable=True)
    row = score({"name": "d"}, _verdict("compound", ["belt_elasticity", "backlash"]), pair)
    assert row["correct"] and row["correct_strict"]
