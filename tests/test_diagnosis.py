"""The sim-to-real gap diagnosis: the rig data format and its errors, branch selection by the
data, the noise floor, the surrogate mechanics (skipped inactive columns, branch-aware
interpolation, strided speeds) and the diagnosis of withheld-effect data made by the
independent emulator."""

from __future__ import annotations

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
from tests.diagnosis_json import assert_documented_keys
from tests.reference import rig_emulator as em


def _one_point(ratio: float, speed: float, amplitude: float) -> data.Dataset:
    return data.Dataset([data.Point("tmd", ratio, speed, amplitude, line=2)])


@pytest.mark.slow
def test_branch_selection_keeps_only_stable_orbits_nearer_the_data() -> None:
    """Hardening spring, 195 rpm, I = 12 kg: the FMU's stable orbit at h = 0.0015 is the high
    one (~0.083 m; the emulator's at h = 0.0012 too). Data far above it (2.3 m) trigger the
    data-scaled restart; whatever it finds (a probe from 6x that orbit found a 2.3 m orbit
    with Floquet multiplier ~2e9) must not replace the stable orbit. A candidate with a unique
    orbit (ratio offset) is not re-solved however far the data are. (A real switch between
    coexisting stable orbits happens in the confusion benchmark; report.md counts them.)"""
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
    unique = fitting.build_surrogates(far, effects=("ratio_offset",))
    assert unique.branch_switches == 0
    # the nominal orbit and one solve per magnitude: no data-scaled re-solve
    assert unique.simulations == 1 + sum(m != 0 for m in effects.EFFECTS["ratio_offset"].grid)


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


@pytest.mark.slow
@pytest.mark.parametrize("effect,magnitude,seed", [
    ("support_friction", 12.0, 11),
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
    assert_documented_keys(js)
    assert set(js["gap"]) == {"rms_log", "where"}
    assert sum(c["weight"] for c in js["candidates"]) <= 1.0 + 1e-12
    assert js["verdict"]["effects"] == ([] if effect == "none" else [effect])
    assert 0.0 <= js["verdict"]["confidence"] <= 1.0
    assert 0.008 < js["noise_floor_rms_log"] < 0.05
    assert js["verdict"]["effect"] == effect
    assert js["verdict"]["heldout_rms_log_after"] <= 1.5 * js["noise_floor_rms_log"]
    if effect != "none":
        # dry support friction trades off against the calibrated main damping (within its
        # prior box): the fitted magnitude is the part calibration cannot absorb
        fitted = js["candidates"][0]["parameters"][effects.EFFECTS[effect].parameter]["value"]
        assert 0.3 * magnitude < fitted < 1.7 * magnitude
        assert js["verdict"]["shrink"] > 0.1
    for png in ("frc_overlays.png", "residual_map.png"):
        assert (tmp_path / "out" / png).stat().st_size > 10_000
    assert "Verdict" in (tmp_path / "out" / "report.md").read_text()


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


def test_switched_off_dof_columns_are_skipped_without_changing_the_orbit() -> None:
    """Belt on, backlash off: the inerter DOF relaxes to zero, its two forward-difference
    Jacobian columns are not perturbed (two periods fewer), the orbit is the same (also as
    with the variational Jacobian); a name that is no state is refused by name."""
    r = round(em.ratio_of(7.2), 4)
    p = {**effects.EVAL_PARAMS, **effects.EFFECTS["belt_elasticity"].to_fmu(0.1)}
    assert effects.relaxed_states(p) == effects.INERTER_STATES
    kw = dict(identifier="RigEffects",
              options=ss.SteadyStateOptions(rtol=1e-6, variational=False))
    full = ss.steady_state(200.0, r, p, **kw)
    fast = ss.steady_state(200.0, r, p, inactive_states=effects.relaxed_states(p), **kw)
    var = ss.steady_state(200.0, r, p, identifier="RigEffects",
                          options=ss.SteadyStateOptions(rtol=1e-6))
    assert full.converged and fast.converged and var.converged
    assert fast.amplitude_m == pytest.approx(full.amplitude_m, rel=1e-5)
    assert var.amplitude_m == pytest.approx(full.amplitude_m, rel=1e-5)
    assert fast.periods <= full.periods - 2
    with pytest.raises(KeyError, match="flywheel_angle"):
        ss.steady_state(200.0, r, p, inactive_states=("flywheel_angle",), **kw)


def test_a_table_carries_its_jacobian_across_magnitudes_without_moving_the_orbits(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Hardening spring at three speeds, six magnitudes each, solved in a table's order: with
    the previous magnitude's Jacobian as Newton's start the amplitudes are those of fresh
    forward differences (within the solve tolerance) for fewer integrated periods; a belt
    (an extra degree of freedom, variational Jacobian) is solved as without it."""
    r = round(em.ratio_of(7.2), 4)
    spring = [(s, r, {"tmd_spring_hardening": h}, None) for s in (190.0, 205.0, 240.0)
              for h in (0.00015, 0.0003, 0.0006, 0.0011, 0.0021, 0.004)]
    belt = [(205.0, r, effects.EFFECTS["belt_elasticity"].to_fmu(phi), None)
            for phi in (0.1, 0.2, 0.35)]
    periods = []
    solve = ss.steady_state

    def counted(*a, **kw):
        st = solve(*a, **kw)
        periods.append(st.periods)
        return st

    monkeypatch.setattr(fitting.ss, "steady_state", counted)
    cost, amps = {}, {}
    for reuse in (False, True):
        periods.clear()
        amps[reuse] = [a for a, _, _ in fitting._eval_chunk(spring + belt, reuse)]
        cost[reuse] = sum(periods)
    assert np.allclose(amps[True], amps[False], rtol=1e-3)
    assert amps[True][-3:] == amps[False][-3:]
    assert cost[True] < cost[False] - 2 * len(spring)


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


def test_the_diagnosing_process_runs_one_blas_thread_and_its_workers_no_profiler(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """report.run holds BLAS at one thread while it diagnoses (a second one only spins on the
    selection's small products) and starts dask workers without the statistical profiler,
    whose stack sampling every 10 ms cost ~10 % of the workers' CPU."""
    from threadpoolctl import threadpool_info

    seen: dict = {}

    def profiler_setting() -> bool:
        import dask

        return dask.config.get("distributed.worker.profile.enabled")

    def fake_diagnose(ds, client, **kw):
        seen["blas"] = [i["num_threads"] for i in threadpool_info()
                        if i["user_api"] == "blas"]
        seen["profiler"] = set(client.run(profiler_setting).values())
        return {}

    monkeypatch.setattr(report, "diagnose", fake_diagnose)
    monkeypatch.setattr(report, "write_outputs", lambda res, out: {})
    csv = tmp_path / "d.csv"
    csv.write_text(GOOD)
    report.run(csv, tmp_path / "out", workers=1)
    assert seen["blas"] and set(seen["blas"]) == {1}
    assert seen["profiler"] == {False}
