"""FMU log messages on an instance: a failed FMI call raises FmuError carrying the FMU's
own message, and the message log stays bounded however long the run."""

from __future__ import annotations

import pytest

from pyfmu_wrapper import fmus


def test_a_failed_fmi_call_carries_the_fmus_message() -> None:
    with fmus.Instance("MainStructure") as inst:
        inst.fmu.setupExperiment(startTime=0.0)
        with pytest.raises(fmus.FmuError, match="crank_amplitude") as info:
            inst.set({"crank_amplitude": -0.02})
        assert "fmi2SetReal failed" in str(info.value)


def test_the_message_log_is_bounded() -> None:
    log = fmus.MessageLog(maxlen=10)
    for i in range(25):
        log.append(("warning", "", f"m{i}"))
        log.append(("warning", "", f"m{i}"))
    assert len(log) == 10 and log[-1][2] == "m24" and log[0][2] == "m15"
    assert log.repeats == 25 and log.dropped == 15
    with fmus.Instance("TMDCVT") as inst:
        inst.initialize({"cvt_ratio": 1.0})
        for k in range(5000):
            inst.set({"cvt_ratio": 3.0 + 1e-3 * k})       # clamped: one warning each
        assert len(inst.messages) == fmus.MAX_MESSAGES
        assert inst.messages.dropped == 5000 - fmus.MAX_MESSAGES
        assert "clamped" in inst.messages[-1][2]
