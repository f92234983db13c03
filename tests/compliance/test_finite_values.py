"""No variable of any FMU ever reads as NaN or infinity (importers such as OMSimulator record
every variable and treat a NaN from getReal as an error): all Real variables in
initialization mode, after initialization and after every step of a run in which the CVTController
locks onto a forcing, crosses its table jump and loses the signal again."""

from __future__ import annotations

import math

import numpy as np
import pytest
from compliance_common import FMU_IDS, check

from pyfmu_wrapper import fmus

H = 5e-3


def _real_vrs(inst: fmus.Instance) -> tuple[list[str], list[int]]:
    names = [v.name for v in inst.info.md.modelVariables if v.type == "Real"]
    return names, [inst.vr(n) for n in names]


def _assert_finite(inst: fmus.Instance, names: list[str], vrs: list[int], when: str) -> None:
    vals = np.array(inst.fmu.getReal(vrs))
    bad = [n for n, x in zip(names, vals, strict=True) if not math.isfinite(x)]
    assert not bad, f"{when}: non-finite {bad}"


@check("no NaN in any variable")
@pytest.mark.parametrize("ident", FMU_IDS)
def test_every_real_variable_is_finite(ident: str) -> None:
    inst = fmus.Instance(ident)
    try:
        names, vrs = _real_vrs(inst)
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        _assert_finite(inst, names, vrs, "initialization mode")
        inst.fmu.exitInitializationMode()
        _assert_finite(inst, names, vrs, "initialized")
        signal = None
        if ident == "CVTController":
            # 150 -> 240 rpm through the table jump, then the signal stops
            def signal(t: float) -> float:
                if t > 14.0:
                    return 0.0
                rpm = 150.0 + 90.0 * min(t, 10.0) / 10.0
                return 0.01 * math.sin(rpm * math.pi / 30.0 * t)
        n_steps = int(round((20.0 if signal else 1.0) / H))
        for n in range(n_steps):
            t = n * H
            if signal:
                inst.fmu.setReal([inst.vr("main_displacement")], [signal(t)])
            inst.fmu.doStep(t, H)
            _assert_finite(inst, names, vrs, f"t = {t + H:.3f}")
            if signal and abs(t + H - 12.0) < H / 2:
                assert inst.get("ctl_lookup_valid", "ctl_last_up_valid") == [1.0, 1.0]
    finally:
        inst.free()
