"""The FMUs' physics against independent oracles (tests/reference: scipy integration of eqs
12-14 and the analytic linear solution): CoupledRig and TMDCVT trajectories, steady
amplitudes, Model Exchange vs Co-Simulation, FMU state replay, the momentum-consistent ratio
change and the run-up speed profile."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import simulate_fmu

from pyfmu_wrapper import fmus
from tests.reference import oracle


def coupled_run(inst: fmus.Instance, t_end: float, h: float, name: str = "x") -> np.ndarray:
    vr = inst.vr(name)
    n = int(round(t_end / h))
    out = np.empty(n + 1)
    out[0] = inst.fmu.getReal([vr])[0]
    for i in range(n):
        inst.fmu.doStep(i * h, h)
        out[i + 1] = inst.fmu.getReal([vr])[0]
    return out


@pytest.fixture(scope="module")
def rig_reference():
    """scipy Radau (rtol 1e-10) of eqs 12-13 over 10 s at 220 rpm, I = 7.2 kg."""
    r = oracle.ratio_for(7.2)
    f, jac = oracle.rig_rhs(220.0, r)
    from scipy.integrate import solve_ivp

    sol = solve_ivp(f, (0, 10.0), [0, 0, 0, 0], method="Radau", rtol=1e-10, atol=1e-13,
                    jac=jac, dense_output=True)
    assert sol.success
    return r, sol


@pytest.mark.slow
@pytest.mark.parametrize("h", [1e-3, 0.05])
def test_coupled_rig_matches_scipy_radau(rig_reference, h: float) -> None:
    r, sol = rig_reference
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"cvt_ratio": r, "speed_rpm": 220.0})
        x = coupled_run(inst, 10.0, h)
    t = np.arange(len(x)) * h
    ref = sol.sol(t)[0]
    assert np.max(np.abs(ref)) > 0.01  # a real response, not a trivially small one
    assert np.max(np.abs(x - ref)) < 1e-6


@pytest.mark.slow
def test_coupled_rig_accurate_for_a_whole_period_step(rig_reference) -> None:
    r, sol = rig_reference
    h = 60.0 / 220.0  # one forcing period per communication step
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"cvt_ratio": r, "speed_rpm": 220.0})
        x = coupled_run(inst, 36 * h, h)
    t = np.arange(len(x)) * h
    assert np.max(np.abs(x - sol.sol(t)[0])) < 1e-6


def test_tmdcvt_on_moving_base_matches_scipy() -> None:
    """TMDCVT alone, base acceleration a(t) = -X w^2 cos(w t) with input derivatives,
    against eq 13 integrated in absolute coordinates with the base motion prescribed."""
    X, s, I = 0.01, 210.0, 5.2
    w = oracle.omega(s)
    r = oracle.ratio_for(I)
    p = oracle.PAPER
    m, k, c, d, sig = p["m"], p["k"], oracle.damping(r), p["d"], p["sigma"]

    def f(t, z):
        y, vy = z
        x, vx, ax = X * math.cos(w * t), -X * w * math.sin(w * t), -X * w * w * math.cos(w * t)
        g = k * (x - y) + c * (vx - vy) + d * 2 / math.pi * math.atan(sig * (vx - vy))
        # eq 13: m y'' - I (x'' - y'') - g = 0
        return [vy, (g + I * ax) / (m + I)]

    from scipy.integrate import solve_ivp

    sol = solve_ivp(f, (0, 3.0), [X, 0.0], method="Radau", rtol=1e-10, atol=1e-13,
                    dense_output=True)
    h = 1e-3
    with fmus.Instance("TMDCVT") as inst:
        inst.initialize({"cvt_ratio": r, "base_acceleration": -X * w * w})
        vr_a, vr_u = inst.vr("base_acceleration"), inst.vr("relative_displacement")
        n = 3000
        u = np.empty(n + 1)
        u[0] = 0.0
        for i in range(n):
            t = i * h
            inst.fmu.setReal([vr_a], [-X * w * w * math.cos(w * t)])
            inst.fmu.setRealInputDerivatives([vr_a, vr_a], [1, 2],
                                             [X * w ** 3 * math.sin(w * t),
                                              X * w ** 4 * math.cos(w * t)])
            inst.fmu.doStep(t, h)
            u[i + 1] = inst.fmu.getReal([vr_u])[0]
    t = np.arange(n + 1) * h
    y_ref = sol.sol(t)[0]
    x_base = X * np.cos(w * t)
    assert np.max(np.abs(y_ref - x_base)) > 1e-3
    assert np.max(np.abs(u - (y_ref - x_base))) < 2e-7


def steady_amplitude(ident: str, values: dict, t_end: float, h: float = 0.01) -> float:
    """max |x| over the last forcing period of a plain run."""
    T = 60.0 / values["speed_rpm"]
    with fmus.Instance(ident) as inst:
        inst.initialize(values)
        x = coupled_run(inst, t_end, h / 10)
    t = np.arange(len(x)) * h / 10
    return float(np.max(np.abs(x[t >= t_end - T])))


def test_no_tmd_amplitude_matches_analytic() -> None:
    X, _ = oracle.linear_response(220.0, None)
    assert abs(abs(X) - 0.0858) < 5e-4  # MODEL_NOTES sanity value
    w = oracle.omega(220.0)
    amp = steady_amplitude("MainStructure", {"speed_rpm": 220.0, "x": X.real,
                                             "v": (1j * w * X).real}, 3.0)
    assert amp == pytest.approx(abs(X), rel=2e-4)


@pytest.mark.slow
def test_coupled_rig_steady_state_amplitude_matches_scipy_reference() -> None:
    """CoupledRig's steady-state amplitude at 220 rpm, I = 7.2 kg, default parameters, within
    1 % of the scipy Radau oracle's."""
    r = oracle.ratio_for(7.2)
    s = 220.0
    w, T = oracle.omega(s), 60.0 / s
    X, Y = oracle.linear_response(s, r)  # start near the orbit (d = 0 steady state)
    z0 = [X.real, (1j * w * X).real, Y.real, (1j * w * Y).real]
    t_end = 120 * T
    t_eval = np.linspace(t_end - T, t_end, 2001)
    sol = oracle.simulate_rig(s, r, t_end, t_eval, z0=z0, rtol=1e-9, atol=1e-12)
    ref = float(np.max(np.abs(sol.y[0])))
    amp = steady_amplitude("CoupledRig", {
        "speed_rpm": s, "cvt_ratio": r, "x": z0[0], "v": z0[1],
        "relative_displacement": z0[2] - z0[0], "relative_velocity": z0[3] - z0[1]}, t_end,
        h=T / 200)
    assert amp == pytest.approx(ref, rel=0.01)
    assert amp == pytest.approx(ref, rel=1e-4)  # in fact far closer than the 1 %


def test_model_exchange_and_cosimulation_agree() -> None:
    r = oracle.ratio_for(4.2)
    common = dict(stop_time=2.0, output_interval=0.01, output=["x", "relative_displacement"],
                  start_values={"cvt_ratio": r, "speed_rpm": 230.0})
    cs = simulate_fmu(str(fmus.fmu_path("CoupledRig")), fmi_type="CoSimulation", step_size=0.01,
                      **common)
    me = simulate_fmu(str(fmus.fmu_path("CoupledRig")), fmi_type="ModelExchange",
                      relative_tolerance=1e-10, **common)
    assert np.allclose(cs["time"], me["time"])
    assert np.max(np.abs(cs["x"])) > 1e-3
    assert np.max(np.abs(cs["x"] - me["x"])) < 2e-6
    assert np.max(np.abs(cs["relative_displacement"] - me["relative_displacement"])) < 2e-6


def _trajectory(inst: fmus.Instance, i0: int, n: int, h: float) -> list[float]:
    """n steps from communication point i0 * h (points t0 + n h from integers)."""
    vrs = [inst.vr(n_) for n_ in ("x", "relative_displacement", "relative_force")]
    out = []
    for i in range(i0, i0 + n):
        inst.fmu.doStep(i * h, h)
        out.extend(inst.fmu.getReal(vrs))
    return out


def test_fmu_state_get_set_replays_bit_identically() -> None:
    r = oracle.ratio_for(9.3)
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"cvt_ratio": r, "speed_rpm": 215.0})
        _trajectory(inst, 0, 50, 0.01)
        state = inst.fmu.getFMUstate()
        first = _trajectory(inst, 50, 100, 0.01)
        inst.fmu.setFMUstate(state)
        second = _trajectory(inst, 50, 100, 0.01)
        inst.fmu.freeFMUstate(state)
        assert first == second  # bit-identical
        blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    with fmus.Instance("CoupledRig") as fresh:
        fresh.initialize({"cvt_ratio": r, "speed_rpm": 215.0})
        restored = fresh.fmu.deSerializeFMUstate(blob)
        fresh.fmu.setFMUstate(restored)
        third = _trajectory(fresh, 150, 20, 0.01)
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"cvt_ratio": r, "speed_rpm": 215.0})
        _trajectory(inst, 0, 150, 0.01)
        direct = _trajectory(inst, 150, 20, 0.01)
    assert third == direct


def test_ratio_change_keeps_generalized_momentum() -> None:
    """Between steps r changes: (m + I) u' is continuous on a fixed base (Lagrange)."""
    p = oracle.PAPER
    with fmus.Instance("TMDCVT") as inst:
        inst.initialize({"cvt_ratio": 0.8, "friction_force": 0.0,
                         "relative_displacement": 0.01})
        for i in range(20):
            inst.fmu.doStep(i * 1e-3, 1e-3)
        w0, i0 = inst.get("relative_velocity", "inertance")
        inst.set({"cvt_ratio": 1.6})
        inst.fmu.doStep(0.02, 1e-9)
        w1, i1 = inst.get("relative_velocity", "inertance")
    assert i1 > i0 * 1.5
    assert (p["m"] + i1) * w1 == pytest.approx((p["m"] + i0) * w0, rel=1e-6)


def test_runup_speed_profile_integrates_the_crank_phase() -> None:
    """MainStructure with a linear run-up 150 -> 250 rpm over 4 s starting at 0.5 s, against
    eq 14 with phi(t) = integral of s(t) pi/30 dt evaluated by quadrature."""
    from scipy.integrate import quad, solve_ivp

    p = oracle.PAPER
    s0, s1, t0, D = 150.0, 250.0, 0.5, 4.0

    def speed(t: float) -> float:
        return s0 if t <= t0 else s1 if t >= t0 + D else s0 + (s1 - s0) * (t - t0) / D

    def phase(t: float) -> float:
        return quad(lambda tau: speed(tau) * math.pi / 30, 0, t, points=[t0, t0 + D],
                    limit=200)[0]

    def f(t, z):
        return [z[1], (p["K"] * p["A"] * math.cos(phase(t)) - 7 * p["K"] * z[0]
                       - p["C"] * z[1]) / p["M"]]

    h = 0.01
    t = np.arange(0, 601) * h
    sol = solve_ivp(f, (0, 6.0), [0, 0], t_eval=t, rtol=1e-10, atol=1e-12, max_step=0.01)
    with fmus.Instance("MainStructure") as inst:
        inst.initialize({"speed_rpm": s0, "speed_end_rpm": s1, "runup_start_time": t0,
                         "runup_duration": D})
        vr_x, vr_s = inst.vr("x"), inst.vr("current_speed_rpm")
        x, s = [0.0], [inst.fmu.getReal([vr_s])[0]]
        for i in range(600):
            inst.fmu.doStep(i * h, h)
            x.append(inst.fmu.getReal([vr_x])[0])
            s.append(inst.fmu.getReal([vr_s])[0])
    assert np.allclose(s, [speed(tt) for tt in t], rtol=0, atol=1e-9)
    assert np.max(np.abs(sol.y[0])) > 0.01
    assert np.max(np.abs(np.array(x) - sol.y[0])) < 1e-7
