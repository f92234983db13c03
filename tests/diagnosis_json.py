"""The documented layout of diagnosis.json, checked by the diagnosis tests."""

from __future__ import annotations

TOP_KEYS = {"noise_floor_rms_log", "gap", "calibration", "candidates", "verdict"}
VERDICT_KEYS = {"effect", "effects", "confidence", "heldout_rms_log_after", "shrink"}
CANDIDATE_KEYS = {"effect", "parameters", "shape", "heldout_rms_log_before",
                  "heldout_rms_log_after", "shrink", "weight"}


def assert_documented_keys(js: dict) -> None:
    """diagnosis.json has exactly the documented keys at the top, in the verdict and in
    every candidate, and an empty calibration."""
    assert set(js) == TOP_KEYS
    assert js["calibration"] == {}
    assert set(js["verdict"]) == VERDICT_KEYS
    for c in js["candidates"]:
        assert set(c) == CANDIDATE_KEYS
