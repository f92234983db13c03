"""CVTController FMU: frequency estimate, table lookup, rate limit, hysteresis, gate, FMU
state, bad parameters, and the generated ratio table against the envelope sweep."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis.steady_state import steady_state
from pyfmu_wrapper.apps.controller_table import table_ratio

H = 5e-3


def drive(inst: fmus.Instance, signal, t_end: float, t0: float = 0.0) -> dict[str, np.ndarray]:
    """Feed signal(t) [m] at every communication point; record the outputs after each step."""
    names = ("cvt_ratio", "target_cvt_ratio", "estimated_speed_rpm")
    vin = [inst.vr("main_displacement")]
    vout = [inst.vr(n) for n in names]
    n0, n1 = int(round(t0 / H)), int(round(t_end / H))
    rec = np.empty((n1 - n0, 4))
    for k, n in enumerate(range(n0, n1)):
        t = n * H
        inst.fmu.setReal(vin, [float(signal(t))])
        inst.fmu.doStep(t, H)
        rec[k] = (t + H, *inst.fmu.getReal(vout))
    return {"time": rec[:, 0], **{n: rec[:, i + 1] for i, n in enumerate(names)}}


def table(inst: fmus.Instance) -> tuple[np.ndarray, np.ndarray]:
    p = inst.info.parameters()
    n = int(p["ratio_table_points"])
    return (np.array([p[f"ratio_table_speed_{i:02d}"] for i in range(n)]),
            np.array([p[f"ratio_table_ratio_{i:02d}"] for i in range(n)]))


def sine(speed_rpm: float, amp: float = 0.01, offset: float = 0.0, noise: float = 0.0,
         seed: int = 1):
    w = speed_rpm * math.pi / 30.0
    rng = np.random.default_rng(seed)
    return lambda t: offset + amp * math.cos(w * t) + noise * rng.standard_normal()


@pytest.fixture
def ctrl():
    inst = fmus.Instance("CVTController")
    yield inst
    inst.free()


@pytest.mark.parametrize("speed", [160.0, 205.0, 237.0])
def test_estimate_and_table_ratio(ctrl: fmus.Instance, speed: float) -> None:
    # sensor offset 5 cm and 2 % noise: the band-pass and the Schmitt trigger remove both
    ctrl.initialize({"signal_lowpass": 0.05, "signal_baseline": 0.05})
    out = drive(ctrl, sine(speed, 0.01, 0.05, 2e-4), 12.0)
    assert abs(out["estimated_speed_rpm"][-1] - speed) < 0.2  # 0.1 %
    assert out["cvt_ratio"][-1] == pytest.approx(table_ratio(speed, ctrl.info.parameters()),
                                                 abs=0.011)


def test_rate_limit_deadband_and_no_chatter(ctrl: fmus.Instance) -> None:
    rate, rate_down = 0.2, 0.01
    ctrl.initialize({"actuator_rate": rate, "actuator_rate_decrease": rate_down,
                     "initial_cvt_ratio": 0.6})
    # 4 s at 160 rpm (ratio down to r_min), then 230 rpm (up): each at its rate, never faster
    w1, w2 = 160 * math.pi / 30, 230 * math.pi / 30

    def sig(t: float) -> float:
        return 0.01 * math.cos(w1 * t) if t < 4.0 else 0.01 * math.cos(w1 * 4.0 + w2 * (t - 4.0))

    out = drive(ctrl, sig, 20.0)
    dr = np.diff(out["cvt_ratio"])
    assert np.max(dr) <= rate * H * (1 + 1e-9)
    assert np.max(dr) >= rate * H * 0.999  # it did move at full rate
    assert -np.min(dr) <= rate_down * H * (1 + 1e-9)
    assert -np.min(dr) >= rate_down * H * 0.999
    assert out["cvt_ratio"][-1] == pytest.approx(table_ratio(230, ctrl.info.parameters()),
                                                 abs=0.011)
    # once settled, constant forcing with noise: the command does not move at all
    noisy = drive(ctrl, lambda t: sig(t) + 3e-4 * math.sin(997.0 * t), 40.0, 20.0)
    assert np.ptp(noisy["cvt_ratio"]) == 0.0


def test_gate_rejects_a_burst_at_another_frequency(ctrl: fmus.Instance) -> None:
    ctrl.initialize({})
    base = sine(220.0, 0.005)
    w_b = 180 * math.pi / 30

    def sig(t: float) -> float:  # a 1.5 s free-vibration burst (3x larger) at 180 rpm
        burst = 0.015 * math.cos(w_b * t) * math.exp(-(t - 10.0)) if t > 10.0 else 0.0
        return base(t) + (burst if t < 11.5 else 0.0)

    out = drive(ctrl, sig, 16.0)
    after = out["time"] > 8.0
    assert np.max(np.abs(out["estimated_speed_rpm"][after] - 220.0)) < 10.0


def test_state_survives_get_set_and_serialize(ctrl: fmus.Instance) -> None:
    ctrl.initialize({})
    sig = sine(200.0, 0.01)
    drive(ctrl, sig, 3.0)
    state = ctrl.fmu.getFMUstate()
    blob = ctrl.fmu.serializeFMUstate(state)
    ref = drive(ctrl, sine(230.0, 0.01), 8.0, 3.0)
    ctrl.fmu.setFMUstate(state)
    again = drive(ctrl, sine(230.0, 0.01), 8.0, 3.0)
    other = fmus.Instance("CVTController")
    try:
        other.initialize({})
        other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(blob))
        copy = drive(other, sine(230.0, 0.01), 8.0, 3.0)
    finally:
        other.free()
    ctrl.fmu.freeFMUstate(state)
    assert np.ptp(ref["cvt_ratio"]) > 0.1  # the controller did act in the replayed window
    for k in ref:
        np.testing.assert_array_equal(again[k], ref[k])
        np.testing.assert_array_equal(copy[k], ref[k])


@pytest.mark.parametrize("values,name", [
    ({"ratio_table_speed_03": 100.0}, "ratio_table_speed"),
    ({"ratio_table_ratio_02": 5.0}, "ratio_table_ratio"),
    ({"initial_cvt_ratio": 3.0}, "initial_cvt_ratio"),
    ({"highpass_cutoff": 100.0}, "highpass_cutoff"),
    ({"actuator_rate": 0.0}, "actuator_rate"),
])
def test_bad_parameters_are_errors(ctrl: fmus.Instance, values: dict, name: str) -> None:
    with pytest.raises(Exception):  # noqa: B017 - fmpy raises on fmi2Error
        ctrl.initialize(values)
    assert any(st == "error" and name in msg for st, _, msg in ctrl.messages), ctrl.messages


def test_generated_table_matches_json_and_minimises_amplitude(ctrl: fmus.Instance) -> None:
    from pyfmu_wrapper.apps.controller_table import TABLE_JSON

    data = json.loads(TABLE_JSON.read_text())
    s, r = table(ctrl)
    np.testing.assert_allclose(s, data["speed_rpm"])
    np.testing.assert_allclose(r, data["cvt_ratio"])
    p = fmus.info("CoupledRig").parameters()
    lo, hi = p["cvt_ratio_min"], p["cvt_ratio_max"]
    inst = fmus.Instance("CoupledRig")
    try:
        for speed, ratio in [(170.0, None), (214.0, None), (242.0, None)]:
            ratio = float(table_ratio(speed, ctrl.info.parameters()))
            a0 = steady_state(speed, ratio, instance=inst).amplitude_m
            for dr in (-0.03, 0.03):
                rr = min(max(ratio + dr, lo), hi)
                if rr != ratio:
                    assert steady_state(speed, rr, instance=inst).amplitude_m > a0
    finally:
        inst.free()


@pytest.mark.parametrize("gate", [0.0, 0.1])
def test_energy_gate_lowers_the_ratio_only_near_tmd_turning_points(ctrl: fmus.Instance,
                                                                    gate: float) -> None:
    ctrl.initialize({"initial_cvt_ratio": 1.8, "energy_gate_fraction": gate,
                     "actuator_rate_decrease": 1.0})
    w = 240 * math.pi / 30
    vin = [ctrl.vr("main_displacement"), ctrl.vr("tmd_relative_velocity")]
    vout = [ctrl.vr("cvt_ratio")]
    r_prev, vel_at_decrease, n_dec = 1.8, [], 0
    for n in range(int(20.0 / H)):  # with the gate: open ~6 % of the time
        t = n * H
        vel = 0.5 * math.sin(w * t + 0.3)
        ctrl.fmu.setReal(vin, [0.01 * math.cos(w * t), vel])
        ctrl.fmu.doStep(t, H)
        r = ctrl.fmu.getReal(vout)[0]
        if r < r_prev:
            vel_at_decrease.append(abs(vel))
            n_dec += 1
        r_prev = r
    # it still got there
    assert r_prev == pytest.approx(table_ratio(240, ctrl.info.parameters()), abs=0.011)
    if gate:
        assert max(vel_at_decrease) < gate * 0.5
    else:
        assert max(vel_at_decrease) > 0.4  # without the gate it moves at any velocity
