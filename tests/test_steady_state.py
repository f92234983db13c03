"""Steady states (pyfmu_wrapper.analysis.steady_state) against independent oracles.

- linear case (friction 0) vs the analytic complex solve of tests/reference/oracle.py, within 0.3 %;
- dry friction at 220 rpm, I = 7.2 kg vs shooting on the scipy Radau oracle, within 1 %;
- the convergence criterion is not fooled by the slowly decaying mode (multiplier ~0.96);
- co-simulated pair vs CoupledRig.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from pyfmu_wrapper import fmus, relations
from pyfmu_wrapper.analysis import steady_state as ss
from pyfmu_wrapper.analysis.period_map import state_names
from tests.reference import oracle


@pytest.fixture(scope="module")
def rig():
    inst = fmus.Instance("CoupledRig")
    yield inst
    inst.free()


@pytest.mark.parametrize("speed", [150.0, 200.0, 220.0, 225.5, 230.0, 250.0])
@pytest.mark.parametrize("inertance", [2.4, 7.2, 12.0])
def test_linear_case_matches_analytic_frc(rig, speed, inertance):
    r = oracle.ratio_for(inertance)
    st = ss.steady_state(speed, r, {"friction_force": 0.0}, instance=rig)
    X, Y = oracle.linear_response(speed, r)
    assert st.converged and st.method == "newton"
    assert st.amplitude_m == pytest.approx(abs(X), rel=3e-3)
    assert st.tmd_relative_amplitude_m == pytest.approx(abs(Y - X), rel=3e-3)


@pytest.mark.parametrize("speed", [150.0, 225.5, 250.0])
def test_no_tmd_matches_eq14(speed):
    st = ss.steady_state(speed, None)
    X, _ = oracle.linear_response(speed, None)
    assert st.converged
    assert st.amplitude_m == pytest.approx(abs(X), rel=3e-3)
    assert math.isnan(st.tmd_relative_amplitude_m)


def _oracle_periodic_amplitude(s_rpm: float, r: float) -> float:
    """Shooting on the scipy oracle alone: fsolve on the Radau period map of eqs 12-13,
    started from the oracle's own linear steady state."""
    f, jac = oracle.rig_rhs(s_rpm, r)
    T = 60.0 / s_rpm
    w = oracle.omega(s_rpm)
    X, Y = oracle.linear_response(s_rpm, r)
    z0 = np.array([X.real, -w * X.imag, Y.real, -w * Y.imag])

    def period(z):
        return solve_ivp(f, (0.0, T), z, method="Radau", rtol=1e-9, atol=1e-12, jac=jac,
                         dense_output=True)

    z = fsolve(lambda z: period(z).y[:, -1] - z, z0, xtol=1e-10)
    sol = period(z)
    x = sol.sol(np.linspace(0.0, T, 2001))[0]
    assert np.max(np.abs(sol.y[:, -1] - z)) < 1e-8
    return 0.5 * (x.max() - x.min())


def test_dry_friction_220rpm_matches_scipy_oracle(rig):
    r = oracle.ratio_for(7.2)
    st = ss.steady_state(220.0, r, instance=rig)
    ref = _oracle_periodic_amplitude(220.0, r)
    assert st.converged
    # friction changes the amplitude by > 1 % here, so this check sees the nonlinearity
    lin = abs(oracle.linear_response(220.0, r)[0])
    assert abs(lin / ref - 1) > 0.01
    assert st.amplitude_m == pytest.approx(ref, rel=1e-2)
    assert st.amplitude_m == pytest.approx(ref, rel=1e-4)   # what it actually achieves


SLOW = (220.0, 2.4)       # slowest Floquet multiplier ~0.957 per period here


def test_slow_mode_setting_is_slow(rig):
    st = ss.steady_state(SLOW[0], oracle.ratio_for(SLOW[1]), instance=rig)
    assert 0.93 < st.floquet_max < 1.0


def test_time_stepping_from_rest_is_not_fooled(rig):
    s, r = SLOW[0], oracle.ratio_for(SLOW[1])
    ref = ss.steady_state(s, r, instance=rig).amplitude_m
    zero = dict.fromkeys(ss.CORE_STATES, 0.0)
    # a naive criterion (amplitude change between periods < 1e-3) stops too early here:
    pm = ss.FmuPeriodMap(rig, s, {"cvt_ratio": r}, ss.CORE_STATES)
    z, prev, naive_err = np.zeros(4), None, None
    for _ in range(400):
        t, Z = pm.sample(z, 48)
        amp = 0.5 * (Z[:, 0].max() - Z[:, 0].min())
        if prev is not None and abs(amp - prev) < 1e-3 * amp:
            naive_err = abs(amp / ref - 1)
            break
        prev, z = amp, Z[-1]
    assert naive_err is not None and naive_err > 3e-3, naive_err
    # ours, from the same start, lands on the orbit
    st = ss.steady_state(s, r, instance=rig, method="time-stepping", initial_state=zero,
                         options=ss.SteadyStateOptions(rtol=1e-6))
    assert st.converged
    assert st.amplitude_m == pytest.approx(ref, rel=1e-4)
    assert st.periods > 100


def test_time_stepping_cut_short_reports_not_converged(rig):
    s, r = SLOW[0], oracle.ratio_for(SLOW[1])
    st = ss.steady_state(s, r, instance=rig, method="time-stepping",
                         options=ss.SteadyStateOptions(max_periods=40),
                         initial_state=dict.fromkeys(ss.CORE_STATES, 0.0))
    assert not st.converged


def test_newton_from_far_start_lands_on_the_orbit(rig):
    s, r = SLOW[0], oracle.ratio_for(SLOW[1])
    ref = ss.steady_state(s, r, instance=rig)
    far = {k: 20.0 * v for k, v in ref.initial_state.items()}
    for start in (far, dict.fromkeys(ss.CORE_STATES, 0.0)):
        st = ss.steady_state(s, r, instance=rig, initial_state=start)
        assert st.converged
        assert st.amplitude_m == pytest.approx(ref.amplitude_m, rel=1e-5)
        # the orbit really is periodic: one more period returns to the start
        pm = ss.FmuPeriodMap(rig, s, {"cvt_ratio": r}, ss.CORE_STATES)
        z = np.array([st.initial_state[k] for k in ss.CORE_STATES])
        w = math.pi * s / 30.0
        A, U = st.amplitude_m, st.tmd_relative_amplitude_m
        scale = np.array([A, w * A, U, w * U])
        assert np.max(np.abs(pm(z) - z) / scale) < 1e-5


def test_newton_stops_before_an_iterate_beyond_max_state(rig):
    """From 20x the orbit, Newton's first step lands near the orbit; a bound below the
    start's scaled norm stops it before that step is evaluated (not converged, the
    iterate still the start), a bound above the start does not."""
    s, r = SLOW[0], oracle.ratio_for(SLOW[1])
    ref = ss.steady_state(s, r, instance=rig)
    far = {k: 20.0 * v for k, v in ref.initial_state.items()}
    opts = ss.SteadyStateOptions(max_periods=0, variational=False)
    free = ss.steady_state(s, r, instance=rig, initial_state=far, options=opts)
    assert free.converged
    stopped = ss.steady_state(s, r, instance=rig, initial_state=far,
                              options=replace(opts, max_state=1e-3))
    assert not stopped.converged
    assert stopped.periods < free.periods
    assert all(stopped.initial_state[k] == pytest.approx(v) for k, v in far.items())
    wide = ss.steady_state(s, r, instance=rig, initial_state=far,
                           options=replace(opts, max_state=1e3))
    assert wide.converged and wide.amplitude_m == free.amplitude_m


def test_unreachable_tolerance_is_not_reported_converged(rig):
    st = ss.steady_state(220.0, oracle.ratio_for(7.2), instance=rig,
                         options=ss.SteadyStateOptions(rtol=1e-15, max_newton=3,
                                                       max_periods=25))
    assert not st.converged


@pytest.mark.parametrize("speed,inertance", [(220.0, 7.2), (200.0, 12.0)])
def test_cosim_path_matches_coupled_path(rig, speed, inertance):
    r = oracle.ratio_for(inertance)
    co = ss.steady_state(speed, r, path="cosim")
    ref = ss.steady_state(speed, r, instance=rig)
    assert co.converged and ref.converged
    assert co.amplitude_m == pytest.approx(ref.amplitude_m, rel=5e-3)
    assert co.amplitude_m == pytest.approx(ref.amplitude_m, rel=5e-4)   # achieved (h=1e-3)
    # the setting as TMDCVT outputs it is CoupledRig's
    assert co.inertance_kg == pytest.approx(ref.inertance_kg, rel=1e-12)
    assert co.damping_Ns_m == pytest.approx(ref.damping_Ns_m, rel=1e-12)


def test_hermite_extrema_refines_the_sampled_maximum():
    t = np.linspace(0.0, 1.0, 13)
    w = 2 * math.pi
    x, v = np.cos(w * t + 0.3), -w * np.sin(w * t + 0.3)
    lo, hi = ss.hermite_extrema(t, x, v)
    assert x.max() < 1 - 1e-3                     # the samples miss the peak
    assert hi == pytest.approx(1.0, abs=2e-4) and lo == pytest.approx(-1.0, abs=2e-4)


@pytest.mark.parametrize("kw,field", [
    (dict(speed_rpm=0.0, cvt_ratio=1.0), "speed_rpm"),
    (dict(speed_rpm=-5.0, cvt_ratio=1.0), "speed_rpm"),
    (dict(speed_rpm=float("nan"), cvt_ratio=1.0), "speed_rpm"),
    (dict(speed_rpm=220.0, cvt_ratio=3.0), "cvt_ratio"),
    (dict(speed_rpm=220.0, cvt_ratio=0.1), "cvt_ratio"),
])
def test_bad_point_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        ss.steady_state(**kw)


def test_unknown_parameter_is_named():
    with pytest.raises(KeyError, match="no_such_parameter"):
        ss.steady_state(220.0, 1.0, {"no_such_parameter": 1.0})


def test_states_are_read_from_the_model_description(rig):
    """An FMU with the CoupledRig interface and extra states (RigEffects: backlash, belt,
    ...; all effects off by default) gives the CoupledRig orbit, its extra states included."""
    names = ss.state_names("RigEffects")
    assert names[:4] == list(ss.CORE_STATES) and len(names) > 4
    r = oracle.ratio_for(7.2)
    st = ss.steady_state(220.0, r, identifier="RigEffects")
    ref = ss.steady_state(220.0, r, instance=rig)
    assert st.converged and list(st.initial_state) == names
    assert st.amplitude_m == pytest.approx(ref.amplitude_m, rel=1e-5)


def test_setting_is_read_from_the_fmu(rig):
    """inertance_kg and damping_Ns_m are the FMU's own outputs (eqs 10, 11 in the oracle);
    nan without TMD."""
    r = oracle.ratio_for(7.2)
    st = ss.steady_state(220.0, r, {"friction_force": 0.0}, instance=rig)
    assert st.inertance_kg == pytest.approx(oracle.inertance(r), rel=1e-12)
    assert st.damping_Ns_m == pytest.approx(oracle.damping(r), rel=1e-12)
    bare = ss.steady_state(220.0, None)
    assert math.isnan(bare.inertance_kg) and math.isnan(bare.damping_Ns_m)


@pytest.mark.parametrize("identifier,ratio", [("CoupledRig", None), ("RigEffects", None),
                                              ("MainStructure", 1.0)])
def test_identifier_that_does_not_fit_the_setting_is_named(identifier, ratio):
    with pytest.raises(ValueError, match="identifier"):
        ss.steady_state(220.0, ratio, identifier=identifier)


def test_explicit_main_structure_is_the_no_tmd_model():
    a = ss.steady_state(220.0, None, identifier="MainStructure")
    b = ss.steady_state(220.0, None)
    assert a.amplitude_m == b.amplitude_m


@pytest.mark.parametrize("kw,field", [
    (dict(rtol=0.0), "rtol"), (dict(samples_per_period=0), "samples_per_period"),
    (dict(max_periods=-1), "max_periods"), (dict(window=0), "window"),
    (dict(fd_step=0.0), "fd_step"), (dict(max_state=0.0), "max_state")])
def test_bad_options_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        ss.SteadyStateOptions(**kw)


def test_bad_method_path_and_macro_step_are_named():
    with pytest.raises(ValueError, match="method"):
        ss.steady_state(220.0, 1.0, method="shooting")
    with pytest.raises(ValueError, match="path"):
        ss.steady_state(220.0, 1.0, path="fast")
    with pytest.raises(ValueError, match="h = "):
        ss.CosimOptions(h=0.0)
    assert set(ss.METHODS) == {"newton", "time-stepping"}


def test_variational_jacobian_with_inactive_states_gives_the_same_orbit():
    """RigEffects with backlash: six active states (the pinion's own, the flywheel's two
    inactive). The variational monodromy (used above VARIATIONAL_BREAK_EVEN active states)
    and forward differences in the active states converge to the same orbit, the
    variational one in fewer period integrations."""
    r = relations.ratio_for_inertance(7.2)
    p = {"backlash_half_gap": 0.002, "solver_rtol": 1e-6}
    inactive = ("flywheel_displacement", "flywheel_velocity")
    assert len(state_names("RigEffects")) - len(inactive) > ss.VARIATIONAL_BREAK_EVEN
    got = {}
    for variational in (True, False):
        got[variational] = ss.steady_state(
            205.0, r, p, identifier="RigEffects", inactive_states=inactive,
            options=ss.SteadyStateOptions(rtol=1e-6, variational=variational))
        assert got[variational].converged
    assert abs(got[True].amplitude_m / got[False].amplitude_m - 1) < 1e-5
    assert got[True].periods < got[False].periods


@pytest.mark.parametrize("speed", [150.0, 221.0, 226.0, 300.0])
@pytest.mark.parametrize("inertance", [None, 2.4, 7.2, 12.0])
def test_linear_start_matches_the_oracle_solve(speed, inertance):
    """The linear steady state the shooting starts from (relations, in closed form) is the
    oracle's complex solve of eqs 12-14, states at t = 0 included."""
    r = None if inertance is None else oracle.ratio_for(inertance)
    p = fmus.info("CoupledRig").parameters()
    lin = relations.linear_steady_state(speed, r, p)
    X, Y = oracle.linear_response(speed, r)
    w = oracle.omega(speed)
    assert lin["X"] == pytest.approx(X, rel=1e-12)
    assert (lin["x"], lin["v"]) == pytest.approx((X.real, -w * X.imag), rel=1e-12)
    if r is not None:
        assert lin["U"] == pytest.approx(Y - X, rel=1e-12)
        assert (lin["relative_displacement"], lin["relative_velocity"]) == pytest.approx(
            ((Y - X).real, -w * (Y - X).imag), rel=1e-12)
