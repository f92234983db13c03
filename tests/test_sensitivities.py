"""Sensitivities from the FMUs' variational equations (solver_sensitivities) against central
finite differences of the same FMU's period map at a tight tolerance, and the properties
that make them safe to switch on: the states are bitwise those without sensitivities, FMU
states carry and validate them, models and interfaces without them refuse the switch.

Relative errors are measured on the matrices scaled by the states' magnitudes
(S_ij nom_j / nom_i, nom = the larger of |z| and the state's nominal/1e3), so that entries
in mixed units (m, m/s, per rpm) count alike."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis.period_map import (
    CosimPeriodMap,
    FmuPeriodMap,
    PeriodMap,
    central_monodromy,
    central_parameter,
    near_orbit,
    state_names,
)

TIGHT = 1e-12     # solver_rtol of the finite-difference reference
SENS_RTOL = 1e-10  # solver_rtol of the variational run
TOL = 1e-6        # relative agreement


def period_map(ident: str, speed: float, fixed: dict, rtol: float) -> FmuPeriodMap:
    inst = fmus.Instance(ident)
    return FmuPeriodMap(inst, speed, {**fixed, "solver_rtol": rtol}, state_names(ident),
                        owns_instance=True)


def scales(z: np.ndarray, pm: PeriodMap) -> np.ndarray:
    md = fmus.info(pm.instance.info.md.modelName).md
    nominal = {v.name: float(v.nominal) if v.nominal else 1.0 for v in md.modelVariables}
    return np.array([max(abs(float(z[i])), 1e-3 * nominal.get(s, 1.0))
                     for i, s in enumerate(pm.states)])


def scaled_error(a: np.ndarray, ref: np.ndarray, nom: np.ndarray) -> float:
    w = nom[None, :] / nom[:, None]
    return float(np.max(np.abs((a - ref) * w)) / np.max(np.abs(ref * w)))


def multiplier_error(a: np.ndarray, ref: np.ndarray) -> float:
    """Largest distance of an eigenvalue of a to the nearest of ref (and back), relative
    to the spectral radius of ref."""
    ea, er = np.linalg.eigvals(a), np.linalg.eigvals(ref)
    d = max(np.max(np.min(np.abs(ea[:, None] - er[None, :]), axis=1)),
            np.max(np.min(np.abs(er[:, None] - ea[None, :]), axis=1)))
    return float(d / np.max(np.abs(er)))


def check_flow(ident: str, speed: float, fixed: dict, parameters: tuple[str, ...]) -> None:
    ref = period_map(ident, speed, fixed, TIGHT)
    sens = period_map(ident, speed, fixed, SENS_RTOL)
    try:
        z = near_orbit(ref, 4)
        nom = scales(z, ref)
        phi_ref = central_monodromy(ref, z, nom)
        for parameter in parameters:
            flow = sens.flow(z, parameter)
            assert flow.evaluations == 1
            assert flow.parameter == parameter
            assert flow.monodromy.shape == (len(z), len(z))
            err = scaled_error(flow.monodromy, phi_ref, nom)
            assert err < TOL, f"{ident} at {speed} rpm: monodromy error {err:.2e}"
            mult = multiplier_error(flow.monodromy, phi_ref)
            assert mult < TOL, f"{ident} at {speed} rpm: Floquet multiplier error {mult:.2e}"
            d_ref = central_parameter(ref, z, parameter)
            # d z / d p in units of the states' scales
            d_err = float(np.max(np.abs(flow.d_parameter - d_ref) / nom) /
                          np.max(np.abs(d_ref) / nom))
            assert d_err < TOL, f"{ident} at {speed} rpm: d/d{parameter} error {d_err:.2e}"
    finally:
        ref.free()
        sens.free()


# (speed [rpm], cvt ratio): near the TMD's resonance (about 215 rpm at r = 1) and away
@pytest.mark.parametrize("speed, ratio", [(215.0, 1.0), (150.0, 1.0), (250.0, 0.6),
                                          (190.0, 1.6)])
def test_coupled_rig_flow_matches_central_differences(speed: float, ratio: float) -> None:
    check_flow("CoupledRig", speed, {"cvt_ratio": ratio}, ("speed_rpm", "cvt_ratio"))


def test_coupled_rig_flow_during_a_run_up_matches_central_differences() -> None:
    """With a run-up the speed does not enter as a phase s t alone: d/ds by central
    differences of the right-hand side inside the FMU."""
    check_flow("CoupledRig", 200.0, {"cvt_ratio": 1.0, "runup_duration": 0.2,
                                     "speed_end_rpm": 230.0}, ("speed_rpm",))


def test_rig_effects_flow_with_belt_mode_matches_central_differences() -> None:
    check_flow("RigEffects", 200.0, {"cvt_ratio": 1.0, "belt_mode_frequency": 40.0},
               ("speed_rpm",))


def test_main_structure_flow_matches_central_differences() -> None:
    check_flow("MainStructure", 200.0, {"tmd_force": 0.0}, ("speed_rpm",))


def test_other_parameter_falls_back_to_a_difference_in_that_parameter() -> None:
    pm = period_map("CoupledRig", 215.0, {"cvt_ratio": 1.0}, SENS_RTOL)
    try:
        z = near_orbit(pm, 4)
        flow = pm.flow(z, "main_damping")
        assert flow.evaluations == 2            # the variational period + one difference
        fd = PeriodMap.flow(pm, z, "main_damping")
        assert fd.evaluations == len(z) + 2
        nom = scales(z, pm)
        assert np.allclose(flow.d_parameter, fd.d_parameter, rtol=0,
                           atol=1e-3 * np.max(np.abs(fd.d_parameter)))
        assert scaled_error(flow.monodromy, fd.monodromy, nom) < 1e-3
    finally:
        pm.free()


def outputs(ident: str, sensitivities: bool, steps: int = 20) -> tuple[list, np.ndarray]:
    """Every Real output except the sensitivities' and the states after each of
    ``steps`` communication steps from a state off rest."""
    with fmus.Instance(ident) as inst:
        md = inst.info.md
        vrs = [v.valueReference for v in md.modelVariables
               if v.type == "Real" and v.causality in ("output", "local")
               and not v.name.startswith(("monodromy_", "speed_sensitivity_",
                                          "ratio_sensitivity_"))]
        start = {state_names(ident)[0]: 1e-3, "solver_sensitivities": sensitivities}
        if "solver_ratio_sensitivity" in inst.info.variables:
            start["solver_ratio_sensitivity"] = sensitivities
        inst.initialize(start)
        rows = []
        for k in range(steps):
            inst.fmu.doStep(k * 0.01, 0.01)
            rows.append(inst.fmu.getReal(vrs))
        sens = [v.name for v in md.modelVariables if v.name.startswith("monodromy_")]
        return inst.get(*sens), np.array(rows)


@pytest.mark.parametrize("ident", ["CoupledRig", "TMDCVT", "MainStructure", "RigEffects"])
def test_sensitivities_leave_every_other_output_bitwise_unchanged(ident: str) -> None:
    phi_off, off = outputs(ident, False)
    phi_on, on = outputs(ident, True)
    assert off.tobytes() == on.tobytes()
    assert all(v == 0.0 for v in phi_off)      # switched off: the outputs stay 0
    n = len(state_names(ident))
    phi = np.array(phi_on).reshape(n, n)
    assert np.all(np.isfinite(phi)) and not np.allclose(phi, np.eye(n))


def test_monodromy_is_identity_at_initialization_and_composes_over_steps() -> None:
    """Phi(t0 -> t2) = Phi(t1 -> t2) Phi(t0 -> t1): restarting at z(t1) with the sensitivities
    reset gives the second factor."""
    ident = "CoupledRig"
    n = 4
    vr = fmus.info(ident).vr
    mono = [vr(f"monodromy_{i:02d}") for i in range(n * n)]
    states = [vr(s) for s in state_names(ident)]
    base = {"cvt_ratio": 1.0, "solver_sensitivities": True, "solver_rtol": 1e-11}
    with fmus.Instance(ident) as inst:
        inst.initialize({**base, "x": 2e-3})
        assert np.array_equal(np.array(inst.fmu.getReal(mono)).reshape(n, n), np.eye(n))
        inst.fmu.doStep(0.0, 0.1)
        phi1 = np.array(inst.fmu.getReal(mono)).reshape(n, n)
        z1 = inst.fmu.getReal(states)
        inst.fmu.doStep(0.1, 0.1)
        phi02 = np.array(inst.fmu.getReal(mono)).reshape(n, n)
    with fmus.Instance(ident) as inst:
        inst.initialize({**base, **dict(zip(state_names(ident), z1, strict=True))},
                        start_time=0.1)
        inst.fmu.doStep(0.1, 0.1)
        phi12 = np.array(inst.fmu.getReal(mono)).reshape(n, n)
    nom = np.array([1e-3, 1e-2, 1e-3, 1e-2])
    assert scaled_error(phi12 @ phi1, phi02, nom) < 1e-7


def test_fmu_state_carries_and_validates_the_sensitivities() -> None:
    ident = "CoupledRig"
    vr = fmus.info(ident).vr
    mono = [vr(f"monodromy_{i:02d}") for i in range(16)]
    with fmus.Instance(ident) as a:
        a.initialize({"cvt_ratio": 1.0, "solver_sensitivities": True, "x": 2e-3})
        a.fmu.doStep(0.0, 0.05)
        blob = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
        a.fmu.doStep(0.05, 0.05)
        expected = a.fmu.getReal(mono)
    with fmus.Instance(ident) as b:
        b.fmu.setupExperiment(startTime=0.0)
        b.fmu.enterInitializationMode()
        b.fmu.exitInitializationMode()
        b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
        b.fmu.doStep(0.05, 0.05)
        assert b.fmu.getReal(mono) == expected   # the state held Phi(0.05): bit-identical
        # a non-finite monodromy entry in the bytes is rejected, naming the entry
        state = bytes(b.fmu.serializeFMUstate(b.fmu.getFMUstate()))
        value = struct.pack("d", b.fmu.getReal([mono[5]])[0])
        assert state.count(value) == 1
        bad = state.replace(value, struct.pack("d", float("nan")))
        with pytest.raises(FMICallException, match="status 3"):
            b.fmu.deSerializeFMUstate(bad)
        assert "monodromy_05" in b.messages[-1][2]


def test_models_without_sensitivity_outputs_refuse_the_switch() -> None:
    with fmus.Instance("CVTController") as inst:
        with pytest.raises(FMICallException,
                           match="solver_sensitivities = true: this model has no monodromy"):
            inst.initialize({"solver_sensitivities": True})


def test_model_exchange_refuses_the_switch() -> None:
    with fmus.Instance("CoupledRig", "ME") as inst:
        with pytest.raises(FMICallException,
                           match="solver_sensitivities = true needs a Co-Simulation"):
            inst.initialize({"solver_sensitivities": True})


def test_forward_difference_flow_of_any_map() -> None:
    """The base class's flow: n + 2 maps, and it agrees with the variational flow to the
    accuracy of forward differences."""
    pm = period_map("CoupledRig", 215.0, {"cvt_ratio": 1.0}, SENS_RTOL)
    try:
        z = near_orbit(pm, 4)
        fd = PeriodMap.flow(pm, z, "speed_rpm")
        var = pm.flow(z, "speed_rpm")
        assert fd.evaluations == 6
        assert np.array_equal(fd.z_end, var.z_end)
        nom = scales(z, pm)
        assert scaled_error(fd.monodromy, var.monodromy, nom) < 1e-3
        assert np.max(np.abs(fd.d_parameter - var.d_parameter) / nom) < 1e-3 * np.max(
            np.abs(var.d_parameter) / nom)
        with pytest.raises(ValueError, match="z: 4 states"):
            pm.flow(z[:3])
        with pytest.raises(KeyError, match="no_such"):
            pm.flow(z, "no_such")
    finally:
        pm.free()


def test_co_simulated_pair_flow_by_forward_differences() -> None:
    """The co-simulated MainStructure + TMDCVT pair (no variational outputs of its own):
    forward differences, a speed change on a temporary pair; it agrees with CoupledRig's
    variational flow to the co-simulation error (macro step 1 ms: about 1 %)."""
    pair = CosimPeriodMap(215.0, 1.0, {}, 1e-3, None)
    rig = period_map("CoupledRig", 215.0, {"cvt_ratio": 1.0}, 1e-8)
    try:
        z = near_orbit(pair, 4)
        fd = pair.flow(z)
        var = rig.flow(z)
        assert fd.evaluations == 6
        assert np.max(np.abs(fd.monodromy - var.monodromy)) < 3e-2 * np.max(
            np.abs(var.monodromy))
        assert np.max(np.abs(fd.d_parameter - var.d_parameter)) < 3e-2 * np.max(
            np.abs(var.d_parameter))
        assert multiplier_error(fd.monodromy, var.monodromy) < 3e-2
        assert pair.speed_rpm == 215.0 and pair.T == pytest.approx(60.0 / 215.0)
    finally:
        pair.free()
        rig.free()
