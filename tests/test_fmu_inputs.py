"""Bad input to the FMUs: a CVT ratio outside its range is clamped with a warning; non-finite
inputs, invalid parameters, an inverted ratio range and bad doStep arguments are fmi2Error
with a log message naming the field."""

from __future__ import annotations

import pytest
from fmpy.fmi1 import FMICallException

from pyfmu_wrapper import fmus
from tests.reference import oracle

IDS = fmus.FMU_IDS


def test_ratio_outside_range_is_clamped_with_a_warning() -> None:
    with fmus.Instance("TMDCVT") as inst:
        inst.initialize({"cvt_ratio": 0.5283})
        i_min = inst.get("inertance")[0]
        assert i_min == pytest.approx(2.4, abs=1e-3)
        inst.set({"cvt_ratio": 3.0})
        assert any(s == "warning" and "cvt_ratio = 3" in m and "clamped to 1.893" in m
                   for s, _, m in inst.messages)
        assert inst.get("applied_cvt_ratio")[0] == 1.893
        assert inst.get("inertance")[0] == pytest.approx(oracle.inertance(1.893))


@pytest.mark.parametrize("ident,name", [("TMDCVT", "base_acceleration"), ("TMDCVT", "cvt_ratio"),
                                        ("MainStructure", "tmd_force")])
def test_non_finite_input_is_an_error_with_a_log_message(ident: str, name: str) -> None:
    with fmus.Instance(ident) as inst:
        inst.initialize({})
        before = inst.get(name)[0]
        with pytest.raises(FMICallException):
            inst.fmu.setReal([inst.vr(name)], [float("nan")])
        assert any(s == "error" and name in m and "not finite" in m for s, _, m in inst.messages)
        assert inst.get(name)[0] == before  # nothing corrupted
        inst.fmu.doStep(0.0, 0.01)  # still usable


@pytest.mark.parametrize("ident,name,value", [
    ("TMDCVT", "tmd_mass", 0.0), ("TMDCVT", "tmd_stiffness", -1.0),
    ("TMDCVT", "pinion_diameter", 0.0), ("CoupledRig", "tmd_mass", 0.0),
    ("MainStructure", "main_mass", 0.0), ("CoupledRig", "main_stiffness", 0.0),
])
def test_invalid_parameter_is_named_at_exit_initialization(ident: str, name: str,
                                                           value: float) -> None:
    with fmus.Instance(ident) as inst:
        inst.fmu.setupExperiment(startTime=0.0)
        try:
            inst.set({name: value})  # the table's min = 0 may already refuse negatives
        except FMICallException:
            assert any(name in m for s, _, m in inst.messages if s == "error")
            return
        inst.fmu.enterInitializationMode()
        with pytest.raises(FMICallException):
            inst.fmu.exitInitializationMode()
        assert any(s == "error" and name in m for s, _, m in inst.messages)


def test_ratio_range_inverted_is_an_error() -> None:
    with fmus.Instance("TMDCVT") as inst:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.set({"cvt_ratio_min": 2.0, "cvt_ratio_max": 1.0})
        inst.fmu.enterInitializationMode()
        with pytest.raises(FMICallException):
            inst.fmu.exitInitializationMode()
        assert any("cvt_ratio_min" in m for s, _, m in inst.messages if s == "error")


def test_bad_do_step_arguments_are_errors() -> None:
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({})
        for t, h, what in [(0.0, 0.0, "communicationStepSize"),
                           (0.0, -1e-3, "communicationStepSize"),
                           (0.5, 1e-3, "currentCommunicationPoint"),
                           (0.0, float("nan"), "communicationStepSize")]:
            with pytest.raises(FMICallException):
                inst.fmu.doStep(t, h)
            assert what in inst.messages[-1][2]
        inst.fmu.doStep(0.0, 1e-3)  # the instance was not corrupted
