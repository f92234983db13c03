"""Model Exchange as an ME-only importer sees it: the CVTController samples at time events
(nextEventTime every sample_period) and acts like in Co-Simulation, in FMI 2.0 and FMI 3.0;
every state declares a realistic nominal in both FMI versions and
fmi2/fmi3GetNominalsOfContinuousStates return it."""

from __future__ import annotations

import math
from ctypes import c_double

import numpy as np
import pytest
from compliance_common import FMI3_IDS, FMU_IDS, check, fmu_file
from fmpy import read_model_description, simulate_fmu

from build_tools import tables
from pyfmu_wrapper import fmus


def _controller_run(kind: str, speed: float, t_end: float, h: float,
                    version: int = 2) -> dict[str, np.ndarray]:
    w = speed * math.pi / 30.0
    t = np.arange(0.0, t_end + h / 2, h)
    signal = np.array(list(zip(t, 0.01 * np.cos(w * t), strict=True)),
                      dtype=[("time", float), ("main_displacement", float)])
    start = {"sample_period": h} if kind == "ModelExchange" else {}
    return simulate_fmu(fmu_file("CVTController", version), fmi_type=kind, stop_time=t_end,
                        input=signal, output_interval=h, start_values=start,
                        output=["cvt_ratio", "estimated_speed_rpm", "ctl_next_sample"])


@check("Model Exchange time events")
@pytest.mark.parametrize("speed", [160.0, 205.0])
def test_controller_acts_in_model_exchange_like_in_cosimulation(speed: float) -> None:
    h, t_end = 5e-3, 8.0
    me = _controller_run("ModelExchange", speed, t_end, h)
    cs = _controller_run("CoSimulation", speed, t_end, h)
    assert me["estimated_speed_rpm"][-1] == pytest.approx(speed, abs=0.2)
    assert me["estimated_speed_rpm"][-1] == pytest.approx(cs["estimated_speed_rpm"][-1],
                                                          abs=0.05)
    assert abs(me["cvt_ratio"][-1] - me["cvt_ratio"][0]) > 0.05, "the command never moved"
    assert me["cvt_ratio"][-1] == pytest.approx(cs["cvt_ratio"][-1], abs=1e-3)
    # the next sample is always one sample_period ahead of the last one
    assert me["ctl_next_sample"][-1] == pytest.approx(t_end + h, abs=1e-9)


@check("Model Exchange time events")
def test_controller_time_events_identical_in_fmi3() -> None:
    h, t_end = 5e-3, 3.0
    a = _controller_run("ModelExchange", 205.0, t_end, h, version=2)
    b = _controller_run("ModelExchange", 205.0, t_end, h, version=3)
    for n in ("cvt_ratio", "estimated_speed_rpm", "ctl_next_sample"):
        assert np.array_equal(a[n], b[n]), n
    assert np.ptp(a["estimated_speed_rpm"]) > 100.0, "the estimate never moved"


@check("Model Exchange time events")
@pytest.mark.parametrize("ident", FMI3_IDS)
def test_only_the_controller_has_fmi3_time_events(ident: str) -> None:
    from fmpy.fmi3 import FMU3Model

    fi = fmus.info(fmu_file(ident, 3))
    m = FMU3Model(guid=fi.md.guid, unzipDirectory=str(fi.unzipdir),
                  modelIdentifier=fi.md.modelExchange.modelIdentifier, instanceName="te")
    m.instantiate()
    try:
        m.enterInitializationMode(startTime=0.0)
        m.exitInitializationMode()
        info = m.updateDiscreteStates()
        assert bool(info[4]) == (ident == "CVTController"), ident  # nextEventTimeDefined
        if ident == "CVTController":
            sample = next(v for v in fi.md.modelVariables if v.name == "sample_period")
            assert info[5] == pytest.approx(float(sample.start))
    finally:
        m.freeInstance()


@check("Model Exchange time events")
def test_only_the_controller_has_time_events() -> None:
    for ident in FMU_IDS:
        inst = fmus.Instance(ident, kind="ME")
        try:
            inst.initialize()
            info = inst.fmu.newDiscreteStates()
            assert bool(info[4]) == (ident == "CVTController"), ident  # nextEventTimeDefined
            if ident == "CVTController":
                assert info[5] == pytest.approx(inst.info.start("sample_period"))
        finally:
            inst.free()


@check("state nominals")
@pytest.mark.parametrize("ident", FMU_IDS)
def test_state_nominals_declared_and_returned(ident: str) -> None:
    table = next(t for t in tables.all_models() if t.identifier == ident)
    expected = [s.nominal for s in table.states]
    assert all(n is not None and n < 1.0 for n in expected), "nominal 1 m is not realistic"
    versions = [2, 3] if ident in FMI3_IDS else [2]
    for version in versions:
        md = read_model_description(fmu_file(ident, version))
        by_name = {v.name: v for v in md.modelVariables}
        got = [float(by_name[s.name].nominal) for s in table.states]
        assert got == expected, (version, got)
    inst = fmus.Instance(ident, kind="ME")
    try:
        n = len(expected)
        buf = (c_double * n)()
        assert inst.fmu.fmi2GetNominalsOfContinuousStates(inst.fmu.component, buf, n) == 0
        assert list(buf) == expected
    finally:
        inst.free()
    if ident in FMI3_IDS:
        from fmpy.fmi3 import FMU3Model

        fi = fmus.info(fmu_file(ident, 3))
        m = FMU3Model(guid=fi.md.guid, unzipDirectory=str(fi.unzipdir),
                      modelIdentifier=fi.md.modelExchange.modelIdentifier, instanceName="n")
        m.instantiate()
        try:
            buf3 = (c_double * n)()
            assert m.fmi3GetNominalsOfContinuousStates(m.component, buf3, n) == 0
            assert list(buf3) == expected
            assert m.getNumberOfContinuousStates() == n
        finally:
            m.freeInstance()
