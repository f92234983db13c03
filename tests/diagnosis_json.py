"""The documented layout of diagnosis.json, checked by the diagnosis tests."""

from __future__ import annotations

TOP_KEYS = {"noise_floor_rms_log", "gap", "calibration", "candidates", "verdict"}
VERDICT_KEYS = {"effect", "effects", "confidence", "heldout_rms_log_after", "shrink",
                "heldout_rms_log_all", "transient_readings", "evidence", "margins"}
TRANSIENT_KEYS = {"config", "ratio", "speed_rpm", "direction", "heldout_residual_log"}
MARGIN_KEYS = {"single", "pair", "shape_penalty"}
EVIDENCE_KEYS = {"model", "against", "weight", "passed"}
CANDIDATE_KEYS = {"effect", "effects", "parameters", "shape", "heldout_rms_log_before",
                  "heldout_rms_log_after", "transient_readings", "shrink", "heldout_elpd",
                  "penalty", "weight"}
CALIBRATION_KEYS = {"nominal", "fitted", "se"}


def assert_documented_keys(js: dict) -> None:
    """diagnosis.json has exactly the documented keys at the top, in the verdict, its
    margins, every calibrated parameter and every candidate; a candidate's effect is its
    effects joined by "+"."""
    assert set(js) == TOP_KEYS
    for entry in js["calibration"].values():
        assert set(entry) == CALIBRATION_KEYS
    assert set(js["verdict"]) == VERDICT_KEYS
    assert set(js["verdict"]["margins"]) == MARGIN_KEYS
    for t in js["verdict"]["transient_readings"]:
        assert set(t) == TRANSIENT_KEYS
    for e in js["verdict"]["evidence"]:
        assert set(e) == EVIDENCE_KEYS
        assert 0.0 <= e["weight"] <= 1.0
    for c in js["candidates"]:
        assert set(c) == CANDIDATE_KEYS
        assert c["effect"] == "+".join(c["effects"])
