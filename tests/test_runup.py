"""Run-up with the CVTController: the energy balance of a ratio change in TMDCVT, the
default scenario (controller vs best fixed ratio), co-simulation accuracy, and the verb."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pyfmu_wrapper import cli, fmus
from pyfmu_wrapper.apps import runup


def test_ratio_ramp_energy_balance_against_scipy() -> None:
    """Friction and damping off, base at rest: d/dt((m + I) u') = -k u with I held per step.
    The FMU (momentum_consistent) must match an independent scipy solution in (u, p), and its
    energy change must equal the work of the ratio jumps, p^2/2 (1/(m+I_new) - 1/(m+I_old))."""
    h, t_end = 0.01, 2.0
    p = fmus.info("TMDCVT").parameters()
    m, k = p["tmd_mass"], p["tmd_stiffness"]

    def inertance(r: float) -> float:
        return (p["inertia_drive"] + r * r * p["inertia_driven"]) / p["pinion_diameter"] ** 2

    def ratio(n: int) -> float:  # ramp 0.6 -> 1.8 between t = 0.5 s and 1.5 s
        return 0.6 + 1.2 * min(max((n * h - 0.5) / 1.0, 0.0), 1.0)

    n_end = int(round(t_end / h))
    fmu = np.empty((n_end + 1, 2))
    work = 0.0
    inst = fmus.Instance("TMDCVT")
    try:
        inst.initialize({"c_const": 0.0, "c_I": 0.0, "damping_model": 0, "friction_force": 0.0,
                         "base_acceleration": 0.0, "relative_displacement": 0.01,
                         "relative_velocity": 0.0, "cvt_ratio": ratio(0),
                         "momentum_consistent": True, "solver_rtol": 1e-10,
                         "solver_atol": 1e-12})
        for n in range(n_end + 1):
            fmu[n] = inst.get("relative_displacement", "relative_velocity")
            if n == n_end:
                break
            if n > 0 and ratio(n) != ratio(n - 1):
                I0, I1 = inertance(ratio(n - 1)), inertance(ratio(n))
                mom = (m + I0) * fmu[n, 1]
                work += 0.5 * mom ** 2 * (1.0 / (m + I1) - 1.0 / (m + I0))
                inst.set({"cvt_ratio": ratio(n)})
            inst.fmu.doStep(n * h, h)
    finally:
        inst.free()
    # scipy: state (u, p), p continuous across the jumps, I constant on each step
    z = np.array([0.01, 0.0])
    ref = [z.copy()]
    for n in range(n_end):
        mI = m + inertance(ratio(n))
        sol = solve_ivp(lambda t, y, mI=mI: [y[1] / mI, -k * y[0]], (0.0, h), z, rtol=1e-12,
                        atol=1e-14, method="DOP853")
        z = sol.y[:, -1]
        ref.append(np.array([z[0], z[1] / (m + inertance(ratio(n + 1 if n + 1 < n_end
                                                                   else n)))]))
    ref_u = np.array([r[0] for r in ref])
    np.testing.assert_allclose(fmu[:, 0], ref_u, atol=1e-7 * 0.01)
    # energy: E = (m + I) u'^2 / 2 + k u^2 / 2 with the ratio in force over the coming step
    I_first, I_last = inertance(ratio(0)), inertance(ratio(n_end - 1))
    e0 = 0.5 * (m + I_first) * fmu[0, 1] ** 2 + 0.5 * k * fmu[0, 0] ** 2
    e1 = 0.5 * (m + I_last) * fmu[-1, 1] ** 2 + 0.5 * k * fmu[-1, 0] ** 2
    assert abs(work) > 0.05 * e0  # the ramp does change the energy noticeably
    assert e1 - e0 == pytest.approx(work, rel=1e-5, abs=1e-9 * e0)


@pytest.fixture(scope="module")
def default_results() -> dict:
    results, _ = runup.run_all(runup.scenario_pair())
    return results


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["up", "down"])
def test_controller_beats_best_fixed_ratio(default_results: dict, direction: str) -> None:
    """Default scenario (150 <-> 250 rpm in 60 s, h = 5 ms, controller defaults: main-mass
    displacement only). Measured: the controller's peak is lower than the best fixed ratio's
    by x1.65 (up) and x1.20 (down); asserted: > x1.1."""
    r = default_results[direction]
    assert r["best_fixed"]["peak_m"] > 1.1 * r["adaptive"]["peak_m"]
    assert r["best_fixed"]["peak_m"] < 0.5 * r["no_tmd"]["peak_m"]
    assert r["adaptive"]["rms_m"] < r["best_fixed"]["rms_m"]
    rate = fmus.info("CVTController").parameters()["actuator_rate"]
    assert 0.5 * rate < r["adaptive"]["max_ratio_rate"] <= rate * (1 + 1e-9)
    print(f"{direction}: best fixed / controller peak = "
          f"{r['best_fixed']['peak_m'] / r['adaptive']['peak_m']:.3f}")


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["up", "down"])
def test_controller_tolerates_sensor_noise(default_results: dict, direction: str) -> None:
    """White noise of 0.5 mm (about 10 % of the tuned forced amplitude) on the measured
    displacement (and the matching noise on the TMD velocity): still > x1.1 better than the
    best fixed ratio."""
    sc = runup.scenario_pair()[direction]
    run = runup.run_adaptive(sc, sensor_noise_m=5e-4, seed=3)
    assert default_results[direction]["best_fixed"]["peak_m"] > 1.1 * run.peak_m


@pytest.mark.slow
def test_energy_gate_with_tmd_velocity_helps_the_run_down(default_results: dict) -> None:
    """With the TMD relative velocity measured, lowering the ratio only near u' = 0 (gate 0.1,
    0.5/s) beats the slow ungated decrease of the default (measured 49.1 vs 51.1 mm)."""
    sc = runup.scenario_pair(controller={"energy_gate_fraction": 0.1,
                                         "actuator_rate_decrease": 0.5})["down"]
    gated = runup.run_adaptive(sc)
    assert gated.peak_m < default_results["down"]["adaptive"]["peak_m"]
    ungated = runup.run_adaptive(sc, measure_tmd_velocity=False)  # gate inactive: 0.5/s
    assert ungated.peak_m > default_results["down"]["best_fixed"]["peak_m"]


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["up", "down"])
def test_cosimulation_matches_coupled_rig(default_results: dict, direction: str) -> None:
    """The co-simulated peaks agree with the exact CoupledRig (same ratio history)."""
    r = default_results[direction]
    for case in ("best_fixed", "adaptive"):
        assert r[case]["peak_m"] == pytest.approx(r[case]["peak_m_coupled_rig"], rel=1e-3)


def test_best_fixed_is_a_minimum() -> None:
    sc = runup.Scenario(150.0, 250.0, 20.0, hold_s=2.0, tail_s=1.0)
    r_best, peak = runup.best_fixed_ratio(sc, grid=9)
    for dr in (-0.05, 0.05):
        assert runup.run_fixed_coupled(sc, r_best + dr).peak_m > peak


def test_scenario_validation() -> None:
    with pytest.raises(ValueError, match="h"):
        runup.Scenario(h=0.0)
    with pytest.raises(ValueError, match="hold_s"):
        runup.Scenario(hold_s=-1.0)
    with pytest.raises(ValueError, match="duration_s"):
        runup.Scenario(duration_s=math.nan)


def test_runup_verb_writes_json_and_plots(tmp_path) -> None:
    rc = cli.main(["runup", "--out", str(tmp_path), "--duration", "6", "--hold", "2",
                   "--tail", "1", "--quiet"])
    assert rc == 0
    doc = json.loads((tmp_path / "runup.json").read_text())
    assert set(doc) == {"up", "down", "convention", "crank_amplitude_m",
                        "convention_description"}
    for d in ("up", "down"):
        assert set(doc[d]) == {"no_tmd", "best_fixed", "adaptive"}
        assert set(doc[d]["no_tmd"]) == {"peak_m", "rms_m"}
        assert set(doc[d]["best_fixed"]) == {"cvt_ratio", "peak_m", "rms_m"}
        assert set(doc[d]["adaptive"]) == {"peak_m", "rms_m", "max_ratio_rate"}
        assert all(math.isfinite(v) for v in doc[d]["adaptive"].values())
    details = json.loads((tmp_path / "runup_details.json").read_text())
    assert details["up"]["peak_reduction_vs_best_fixed"] > 0
    for name in ("runup_displacement.png", "runup_ratio.png", "runup_up.csv"):
        assert (tmp_path / name).stat().st_size > 1000
