"""RigEffects FMU (effects off = CoupledRig; effects change the steady state like the
independent emulator), the rig data format and its errors, the diagnosis' building blocks
(noise floor, branch selection, strided speeds) and the diagnosis on withheld-effect data."""

from __future__ import annotations

import ctypes
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis import steady_state as ss
from pyfmu_wrapper.apps.diagnosis import data, effects, fitting, report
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


def _one_point(ratio: float, speed: float, amplitude: float) -> data.Dataset:
    return data.Dataset([data.Point("tmd", ratio, speed, amplitude, line=2)])


@pytest.mark.slow
def test_branch_selection_keeps_only_stable_orbits_nearer_the_data() -> None:
    """Hardening spring, 195 rpm, I = 12 kg: the FMU's stable orbit at h = 0.0015 is the high
    one (~0.083 m; the emulator's at h = 0.0012 too). Data far above it (2.3 m) trigger the
    data-scaled restart; whatever it finds (a probe from 6x that orbit found a 2.3 m orbit
    with Floquet multiplier ~2e9) must not replace the stable orbit. A candidate with a unique orbit
    (ratio offset) does not move however far the data are. (A real switch between coexisting
    stable orbits happens in the confusion benchmark; report.md counts them.)"""
    r = round(em.ratio_of(12.0), 4)
    g = list(effects.EFFECTS["spring_nonlinearity"].grid).index(0.0015)
    high = float(em.steady_amplitudes(np.array([195.2]), np.array([r]),
                                       "spring_nonlinearity", 0.0012)[0])
    sur = fitting.build_surrogates(_one_point(r, 195.0, high),
                                   effects=("spring_nonlinearity",))
    stable = float(sur.tables["spring_nonlinearity"][g, 0])
    assert abs(math.log(high) - stable) < 0.3 and abs(stable - sur.nominal[0]) > 1.0
    sur = fitting.build_surrogates(_one_point(r, 195.0, 2.3),
                                   effects=("spring_nonlinearity",))
    assert sur.branch_switches == 0
    assert sur.tables["spring_nonlinearity"][g, 0] == pytest.approx(stable, abs=0.01)
    far = _one_point(r, 195.0, 3.0 * math.exp(sur.nominal[0]))
    assert fitting.build_surrogates(far, effects=("ratio_offset",)).branch_switches == 0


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


# -- data format -----------------------------------------------------------------------------

GOOD = "config,ratio,speed_rpm,amplitude_m\nno_tmd,,200,0.02\ntmd,1.0,200,0.01\n"


@pytest.mark.parametrize("text,line,column", [
    ("config,ratio,speed_rpm\nno_tmd,,200\n", 1, "amplitude_m"),
    ("config,ratio,speed_rpm,amplitude_m\nno_tmd,,abc,0.02\n", 2, "speed_rpm"),
    ("config,ratio,speed_rpm,amplitude_m\nno_tmd,,200,0.02\ntmd,1.0,200,-0.01\n", 3,
     "amplitude_m"),
    ("config,ratio,speed_rpm,amplitude_m\ntmd,3.5,200,0.01\n", 2, "ratio"),
    ("config,ratio,speed_rpm,amplitude_m\ntmd,1.0,200,0.01\ntmd,1.0,200,0.011\n", 3,
     "speed_rpm"),
    ("config,ratio,speed_rpm,amplitude_m\nbogus,,200,0.01\n", 2, "config"),
])
def test_malformed_file_names_line_and_column(tmp_path: Path, text: str, line: int,
                                              column: str) -> None:
    f = tmp_path / "d.csv"
    f.write_text(text)
    with pytest.raises(data.DataError) as exc:
        data.read_dataset(f)
    assert f"line {line}" in str(exc.value) and f"'{column}'" in str(exc.value)


def test_cli_bad_file_errors_and_writes_nothing(tmp_path: Path) -> None:
    f = tmp_path / "d.csv"
    f.write_text("config,ratio,speed_rpm,amplitude_m\nno_tmd,,200,0.02\ntmd,1.0,200,-0.01\n")
    line = 3
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "pyfmu_wrapper", "diagnose", str(f),
                           "--out", str(out), "--workers", "0"], capture_output=True, text=True)
    assert proc.returncode != 0 and f"line {line}" in proc.stderr
    assert not out.exists()


def test_sidecar_overrides_and_rejects_unknown(tmp_path: Path) -> None:
    f = tmp_path / "d.csv"
    f.write_text(GOOD)
    (tmp_path / "d.json").write_text(json.dumps({"crank_amplitude": 0.015}))
    ds = data.read_dataset(f)
    assert ds.params == {"crank_amplitude": 0.015} and len(ds.points) == 2
    (tmp_path / "d.json").write_text(json.dumps({"crank_amplitud": 0.015}))
    with pytest.raises(data.DataError, match="crank_amplitud"):
        data.read_dataset(f)


# -- end to end on withheld-effect data (a small subset of the confusion benchmark) ----------

@pytest.mark.slow
@pytest.mark.parametrize("effect,magnitude,seed", [
    ("ratio_offset", 0.045, 11),
    ("none", 0.0, 12),
])
def test_diagnosis_finds_withheld_effect(tmp_path: Path, effect: str, magnitude: float,
                                         seed: int) -> None:
    """Emulator data with one effect (magnitude not told) -> the right verdict and a held-out
    residual within 1.5x the noise floor. Candidates restricted to two cheap ones
    (ratio_offset, support_friction) to fit the test budget; the full library runs in
    benchmarks/diagnosis_confusion.py."""
    f = tmp_path / "rig.csv"
    em.write_csv(em.make_dataset(effect, magnitude, seed), str(f))
    js = report.run(f, tmp_path / "out", workers=0, progress=False,
                    effects=("ratio_offset", "support_friction"))
    saved = json.loads((tmp_path / "out" / "diagnosis.json").read_text())
    assert saved == js
    assert set(js) == {"noise_floor_rms_log", "gap", "candidates", "verdict"}
    assert set(js["gap"]) == {"rms_log", "where"}
    assert set(js["verdict"]) == {"effect", "heldout_rms_log_after", "shrink"}
    assert 0.008 < js["noise_floor_rms_log"] < 0.05
    assert js["verdict"]["effect"] == effect
    assert js["verdict"]["heldout_rms_log_after"] <= 1.5 * js["noise_floor_rms_log"]
    if effect == "ratio_offset":
        fitted = js["candidates"][0]["parameters"]["ratio_offset"]
        assert abs(fitted["value"] - magnitude) < 0.01
        assert js["verdict"]["shrink"] > 0.3
    for png in ("frc_overlays.png", "residual_map.png"):
        assert (tmp_path / "out" / png).stat().st_size > 10_000
    assert "Verdict" in (tmp_path / "out" / "report.md").read_text()


# -- noise floor ------------------------------------------------------------------------------

def test_noise_floor_amplitude_part_unbiased_under_speed_jitter(tmp_path: Path) -> None:
    """Datasets that are exactly the nominal (linear) model at jittered true speeds (uniform
    within the 1 rpm servo resolution) with 1.5 % log-normal amplitude noise: averaged over
    six seeds the second-difference estimator recovers sigma_amp = 0.015 within 6 % (its
    median is calibrated for the non-Gaussian jitter part; the Gaussian median constant
    would take part of the uniform jitter for amplitude noise, +8 % on these seeds), each
    seed within 40 %."""
    p = fmus.info("RigEffects").parameters()
    est = []
    for seed in range(3, 9):
        rng = np.random.default_rng(seed)
        no_tmd, tmd = em.paper_speeds(rng)
        rows = []
        for ratio, speeds in [(None, no_tmd)] + [
                (round(em.ratio_of(i), 4), s) for i, s in zip(em.INERTANCES_KG, tmd, strict=True)]:
            for s in speeds:
                true = s + rng.uniform(-0.5, 0.5)
                la = fitting.linear_log_amplitude(true, ratio, p) + 0.015 * rng.standard_normal()
                rows.append({"config": "no_tmd" if ratio is None else "tmd", "ratio": ratio,
                             "speed_rpm": float(s), "amplitude_m": math.exp(la)})
        f = tmp_path / f"lin{seed}.csv"
        em.write_csv(rows, str(f))
        ds = data.read_dataset(f)
        y = np.log([q.amplitude_m for q in ds.points])
        nom = np.array([fitting.linear_log_amplitude(q.speed_rpm, q.ratio, p) for q in ds.points])
        est.append(fitting.estimate_noise(ds, y - nom).sigma_amp)
    assert abs(np.mean(est) / 0.015 - 1.0) < 0.06, est
    assert all(0.6 < e / 0.015 < 1.4 for e in est), est


def test_weak_effect_detected_by_heldout_chi2_within_the_noise() -> None:
    """A gap within the omnibus RMS test's noise band is still attributed to a candidate
    whose held-out chi-square improvement exceeds DETECT_DCHI2; a candidate that only
    matches the noise leaves the verdict `none`."""
    rng = np.random.default_rng(0)
    n, sig = 176, 0.035
    sigma = np.full(n, sig)
    noise = sig * rng.standard_normal(n)
    weak = 0.012 * np.sin(np.linspace(0, 6, n))            # a small systematic gap
    resid = noise + weak
    rms = float(np.sqrt(np.mean(resid ** 2)))
    assert rms <= fitting.none_threshold(n) * sig          # the RMS test alone says none

    def cand(held: np.ndarray) -> fitting.CandidateResult:
        return fitting.CandidateResult("support_friction", 1.0, 0.1, [1.0], held, held, rms,
                                       float(np.sqrt(np.mean(held ** 2))))

    good = cand(noise)                                      # explains the systematic part
    assert fitting.heldout_dchi2(good, resid, sigma) > fitting.DETECT_DCHI2
    assert fitting.verdict([good], sig, rms, n, resid, sigma)[0] == "support_friction"
    spurious = cand(resid + 0.002 * rng.standard_normal(n))
    assert fitting.verdict([spurious], sig, rms, n, resid, sigma)[0] == "none"
    assert fitting.verdict([good], sig, rms, n)[0] == "none"   # without the residuals


# -- surrogate mechanics ----------------------------------------------------------------------

def test_switched_off_dof_columns_are_skipped_without_changing_the_orbit() -> None:
    """Belt on, backlash off: the inerter DOF relaxes to zero, its two Jacobian columns are
    not perturbed (two periods fewer), the orbit is the same; a name that is no state is
    refused by name."""
    r = round(em.ratio_of(7.2), 4)
    p = {**effects.EVAL_PARAMS, **effects.EFFECTS["belt_elasticity"].to_fmu(0.1)}
    assert effects.relaxed_states(p) == effects.INERTER_STATES
    kw = dict(identifier="RigEffects", options=ss.SteadyStateOptions(rtol=1e-6))
    full = ss.steady_state(200.0, r, p, **kw)
    fast = ss.steady_state(200.0, r, p, inactive_states=effects.relaxed_states(p), **kw)
    assert full.converged and fast.converged
    assert fast.amplitude_m == pytest.approx(full.amplitude_m, rel=1e-5)
    assert fast.periods <= full.periods - 2
    with pytest.raises(KeyError, match="flywheel_angle"):
        ss.steady_state(200.0, r, p, inactive_states=("flywheel_angle",), **kw)


def test_branch_aware_interpolant_follows_the_data_across_a_fold_only() -> None:
    """Column 0 rises steeply but smoothly (PCHIP everywhere); column 1 jumps between two
    grid magnitudes (a fold): there the value is the branch the data are on."""
    grid = np.array([0.0, 1.0, 2.0, 3.0])
    table = np.array([[0.0, 0.0], [0.5, 0.05], [1.0, 1.20], [1.5, 1.25]])
    plain = fitting.BranchAwareInterpolant(grid, table, False)
    assert not plain.jump.any()
    smooth = plain(1.3)
    for y1 in (1.2, 0.05, 0.6):
        f = fitting.BranchAwareInterpolant(grid, table, True, np.array([9.0, y1]))
        v = f(1.3)
        assert v[0] == pytest.approx(smooth[0])             # no fold: PCHIP
        expect = {1.2: 1.2, 0.05: 0.05}.get(y1, smooth[1])  # the data's branch
        assert v[1] == pytest.approx(expect)
        x = np.array([0.5, 2.5])                            # segments without a fold
        assert f(x)[:, 1] == pytest.approx(plain(x)[:, 1])


def test_strided_speeds_refined_where_the_nominal_curve_bends() -> None:
    """A sharp anti-resonance between two strided speeds is evaluated after all."""
    speeds = np.arange(150.0, 251.0, 4.0)
    pts = [data.Point("tmd", 1.0, float(s), 0.01, line=i + 2) for i, s in enumerate(speeds)]
    nominal = np.log(0.01) + 0.002 * (speeds - 150.0)
    dip = 10                                                 # 190 rpm, not on the stride
    nominal[dip] -= 0.5
    idx = list(range(len(pts)))
    plain = fitting._strided(pts, idx, 3)
    refined = fitting._strided(pts, idx, 3, nominal)
    assert dip not in plain and dip in refined
    assert set(plain) <= set(refined) and len(refined) <= len(plain) + 3

