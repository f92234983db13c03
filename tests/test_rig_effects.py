"""The RigEffects FMU: with every effect off it is CoupledRig (derivatives, outputs and
trajectories), the ratio offset is CoupledRig at the true ratio, and each effect changes
the steady state like the independent rig emulator (tests/reference/rig_emulator.py), whose
own time-marching and nominal orbit are checked here too."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis import steady_state as ss
from pyfmu_wrapper.apps.diagnosis import effects
from tests.reference import rig_emulator as em

CORE = ("x", "v", "relative_displacement", "relative_velocity")


OUTPUTS = ("a", "relative_force", "y", "inertance", "damping", "applied_cvt_ratio",
           "excitation_force")


def _me(identifier: str, params: dict, ratio: float):
    inst = fmus.Instance(identifier, kind="ME")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set({**params, "cvt_ratio": ratio})
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    inst.fmu.enterContinuousTimeMode()
    return inst


def _eval(inst, n_states: int, t: float, z: np.ndarray) -> tuple[np.ndarray, list]:
    inst.fmu.setTime(t)
    full = (ctypes.c_double * n_states)(*z, *([0.0] * (n_states - 4)))
    inst.fmu.setContinuousStates(full, n_states)
    der = (ctypes.c_double * n_states)()
    inst.fmu.getDerivatives(der, n_states)
    return np.array(der), inst.get(*OUTPUTS)


@pytest.mark.parametrize("ratio", [0.5283, 1.2, 1.893])
def test_rig_effects_off_is_coupled_rig(ratio: float) -> None:
    """All effects off: derivatives and outputs equal CoupledRig's to 1e-12 relative at
    random states and times (the nominal branch does CoupledRig's arithmetic)."""
    params = {"speed_rpm": 215.0}
    a, b = _me("CoupledRig", params, ratio), _me("RigEffects", params, ratio)
    rng = np.random.default_rng(5)
    try:
        for _ in range(50):
            z = rng.normal(size=4) * np.array([0.05, 1.0, 0.03, 0.8])
            t = float(rng.uniform(0, 5))
            da, oa = _eval(a, 4, t, z)
            db, ob = _eval(b, 8, t, z)
            assert np.allclose(db[:4], da, rtol=1e-12, atol=0.0)
            assert np.all(db[4:] == 0.0)              # unused DOFs stay at rest
            assert np.allclose(ob, oa, rtol=1e-12, atol=1e-300)
    finally:
        a.free()
        b.free()


def test_rig_effects_off_trajectory_matches_coupled_rig() -> None:
    """Co-Simulation over 3 s: the same trajectory within the solver tolerance (the error
    norm counts 8 instead of 4 states, so the step sequences differ)."""
    out = {}
    for ident in ("CoupledRig", "RigEffects"):
        with fmus.Instance(ident) as inst:
            inst.initialize({"speed_rpm": 222.0, "cvt_ratio": 1.1, "solver_rtol": 1e-11,
                             "x": 0.01})
            for k in range(60):
                inst.fmu.doStep(k * 0.05, 0.05)
            out[ident] = np.array(inst.get(*CORE))
    scale = np.max(np.abs(out["CoupledRig"]))
    assert np.max(np.abs(out["RigEffects"] - out["CoupledRig"])) < 1e-8 * scale


def test_ratio_offset_is_coupled_rig_at_true_ratio() -> None:
    """ratio_offset delta at set ratio r is the nominal rig at r (1 + delta)."""
    r, delta = 1.2, 0.05
    a = _me("CoupledRig", {}, r * (1 + delta))
    b = _me("RigEffects", {"ratio_offset": delta}, r)
    try:
        z = np.array([0.01, -0.2, 0.004, 0.3])
        da, _ = _eval(a, 4, 0.3, z)
        db, _ = _eval(b, 8, 0.3, z)
        assert np.allclose(db[:4], da, rtol=1e-12)
        assert math.isclose(b.get("true_cvt_ratio")[0], r * (1 + delta), rel_tol=1e-15)
    finally:
        a.free()
        b.free()


@pytest.mark.slow
@pytest.mark.parametrize("effect,magnitude,params", [
    ("backlash", 1e-3, {"backlash_half_gap": 1e-3, **effects.BACKLASH_CONTACT}),
    ("belt_elasticity", 80.0, {"belt_mode_frequency": 80.0}),
    ("support_friction", 8.0, {"support_friction_force": 8.0}),
    ("spring_nonlinearity", 0.001, {"tmd_spring_hardening": 0.001}),
])
def test_effects_change_the_steady_state_like_the_emulator(effect: str, magnitude: float,
                                                           params: dict) -> None:
    """Each FMU effect visibly moves the steady state, by an RMS log change within a factor
    of 3 of the independent emulator's own law at the same magnitude (different
    formulations on purpose: smoothed contact in the FMU, dead zone in the emulator)."""
    speeds, r = (190.0, 240.0), em.ratio_of(7.2)
    kw = dict(identifier="RigEffects", options=ss.SteadyStateOptions(rtol=1e-6))
    d_fmu = [math.log(ss.steady_state(s, r, params, **kw).amplitude_m
                      / ss.steady_state(s, r, {}, **kw).amplitude_m) for s in speeds]
    sp, rr = np.array(speeds), np.full(len(speeds), r)
    d_emu = np.log(em.steady_amplitudes(sp, rr, effect, magnitude)
                   / em.steady_amplitudes(sp, rr, "none", 0.0))
    rms_f, rms_e = float(np.sqrt(np.mean(np.square(d_fmu)))), float(np.sqrt(np.mean(d_emu ** 2)))
    assert rms_f > 0.01, f"{effect} has no visible effect"
    assert 1 / 3 < rms_f / rms_e < 3.0


@pytest.mark.slow
def test_emulator_time_marching_where_newton_diverges() -> None:
    """Hardening spring at 195.2 rpm, I = 12 kg, h = 0.0012: Newton from the linear guess
    diverges (coexisting orbits). The emulator then marches in time from the linear response
    and lands on the attracting high branch, as the rig would: a finite amplitude well above
    the nominal one."""
    sp, rr = np.array([195.2]), np.array([round(em.ratio_of(12.0), 4)])
    b = em._batch(sp * math.pi / 30, rr, "spring_nonlinearity", 0.0012, em.PAPER)
    z, ok = em._shoot(b, "spring_nonlinearity", 0.0012, em._linear_guess(b, em.PAPER, rr),
                      10, em.LOOSE_TOL)
    assert not ok[0]
    a = em.steady_amplitudes(sp, rr, "spring_nonlinearity", 0.0012)
    a0 = em.steady_amplitudes(sp, rr, "none", 0.0)
    assert np.isfinite(a[0]) and a[0] > 3 * a0[0]


def test_emulator_nominal_matches_fmu() -> None:
    """The independent emulator's nominal rig agrees with the FMU steady state well below
    the 1.5 % noise (0.3 %)."""
    speeds = np.array([150.0, 195.0, 240.0])
    r = em.ratio_of(4.2)
    emu = em.steady_amplitudes(speeds, np.full(3, r))
    fmu = [ss.steady_state(s, r, identifier="CoupledRig",
                           options=ss.SteadyStateOptions(rtol=1e-7)).amplitude_m
           for s in speeds]
    assert np.allclose(emu, fmu, rtol=3e-3)
