"""Directional derivatives with respect to time (the independent variable as a known, FMI
2.0.1+ / 3.0.2): every state derivative and Real output against a central difference in
time in Model Exchange, and the FMI 3.0 value against the FMI 2.0 one."""

from __future__ import annotations

from ctypes import c_double

import numpy as np
import pytest
from compliance_common import FMU_IDS, check, fmu_file
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Slave

TIME_DEPENDENT = [i for i in ("MainStructure", "CoupledRig", "TMDCVT") if i in FMU_IDS]


def _unknowns(md) -> list:
    ders = [u.variable for u in md.derivatives]
    outs = [u.variable for u in md.outputs if u.variable.type in ("Real", "Float64")]
    return ders + outs


def _time(md):
    return next(v for v in md.modelVariables if v.causality == "independent")


def _instance(cls, path: str, md, name: str):
    unzipped = extract(path)
    iface = md.modelExchange if cls is FMU2Model else md.coSimulation
    fmu = cls(guid=md.guid if cls is not FMU3Slave else md.instantiationToken,
              unzipDirectory=unzipped, modelIdentifier=iface.modelIdentifier,
              instanceName=name)
    fmu.instantiate()
    if cls is FMU3Slave:
        fmu.enterInitializationMode(startTime=0.0)
    else:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu


@check("directional derivative w.r.t. time")
@pytest.mark.parametrize("ident", TIME_DEPENDENT)
def test_time_derivative_matches_finite_difference(ident: str) -> None:
    path = fmu_file(ident)
    md = read_model_description(path)
    unknowns = _unknowns(md)
    vrs = [v.valueReference for v in unknowns]
    fmu = _instance(FMU2Model, path, md, "me")
    fmu.newDiscreteStates()
    fmu.enterContinuousTimeMode()
    nx = len(md.derivatives)
    x = [1e-3 * (k + 1) * (-1) ** k for k in range(nx)]
    t0 = 0.37
    fmu.setTime(t0)
    fmu.setContinuousStates((c_double * nx)(*x), nx)

    def values(t: float) -> np.ndarray:
        fmu.setTime(t)
        return np.array(fmu.getReal(vrs))

    fmu.setTime(t0)
    dd = np.array(fmu.getDirectionalDerivative(vrs, [_time(md).valueReference], [1.0]))
    h = 1e-6
    fd = (values(t0 + h) - values(t0 - h)) / (2 * h)
    scale = np.maximum(np.abs(fd), 1e-6 * max(1.0, float(np.max(np.abs(fd)))))
    assert np.all(np.abs(dd - fd) <= 1e-4 * scale + 1e-9), dict(
        zip([v.name for v in unknowns], zip(dd, fd, strict=True), strict=True))
    # time and a state together: the contributions add
    fmu.setTime(t0)
    both = fmu.getDirectionalDerivative(vrs, [_time(md).valueReference,
                                              md.derivatives[0].variable.derivative
                                              .valueReference], [1.0, 2.0])
    state = fmu.getDirectionalDerivative(vrs, [md.derivatives[0].variable.derivative
                                               .valueReference], [2.0])
    np.testing.assert_allclose(both, dd + np.array(state), rtol=1e-12, atol=1e-15)
    fmu.terminate()
    fmu.freeInstance()


@check("directional derivative w.r.t. time")
@pytest.mark.parametrize("ident", TIME_DEPENDENT)
def test_time_derivative_fmi3_equals_fmi2(ident: str) -> None:
    md2 = read_model_description(fmu_file(ident))
    md3 = read_model_description(fmu_file(ident, 3))
    names = [v.name for v in _unknowns(md2)]
    by3 = {v.name: v for v in md3.modelVariables}
    cs2 = _instance(FMU2Slave, fmu_file(ident), md2, "cs2")
    cs3 = _instance(FMU3Slave, fmu_file(ident, 3), md3, "cs3")
    for f in (cs2, cs3):
        f.doStep(0.0, 0.3)
    d2 = cs2.getDirectionalDerivative([v.valueReference for v in _unknowns(md2)],
                                      [_time(md2).valueReference], [1.0])
    d3 = cs3.getDirectionalDerivative([by3[n].valueReference for n in names],
                                      [_time(md3).valueReference], [1.0])
    np.testing.assert_array_equal(d2, d3)
    # zero exactly where ModelStructure declares no dependence on time
    declared = {u.variable.name: any(d.causality == "independent" for d in u.dependencies)
                for u in [*md2.outputs, *md2.derivatives]}
    for n, d in zip(names, d2, strict=True):
        if not declared[n]:
            assert d == 0.0, n
    if any(declared.values()):
        assert any(abs(d) > 0 for d in d2), "no time dependence seen"
    for f in (cs2, cs3):
        f.terminate()
        f.freeInstance()


@check("directional derivative w.r.t. time")
def test_fmi3_value_references_equal_fmi2_indices() -> None:
    """FMI 3.0 valueReference = 1-based position, so a dependency list reads the same as
    value references and as FMI 2.0-style indices; time is not value reference 0."""
    for ident in ("MainStructure", "CoupledRig", "TMDCVT"):
        md3 = read_model_description(fmu_file(ident, 3))
        assert [v.valueReference for v in md3.modelVariables] == list(
            range(1, len(md3.modelVariables) + 1))
        md2 = read_model_description(fmu_file(ident))
        deps2 = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md2.outputs}
        deps3 = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md3.outputs}
        assert deps2 == deps3
