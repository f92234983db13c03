"""Continuation of the periodic orbit (pyfmu_wrapper.analysis.continuation).

Oracles: the point-wise shooting FRC (an independent Newton solve per speed from the linear
steady state), time-stepping of the FMU (what a brute-force up/down sweep sees: only stable
orbits survive, and a fold is where the swept orbit jumps), and a central-difference
monodromy of the period map for the Floquet multipliers.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pyfmu_wrapper import cli, fmus
from pyfmu_wrapper.analysis import frc
from pyfmu_wrapper.analysis.continuation import (
    STABILITY_TOL,
    ContinuationOptions,
    continue_frc,
    continue_parameter,
)
from pyfmu_wrapper.analysis.period_map import (
    Extrema,
    FmuPeriodMap,
    state_names,
)
from pyfmu_wrapper.analysis.steady_state import (
    SteadyStateOptions,
    hermite_extrema,
    steady_state,
)
from tests.reference.floquet import central_difference_multipliers

PAPER_INERTANCES = (2.4, 4.2, 5.2, 7.2, 9.3, 12.0)
INACTIVE = ("inerter_displacement", "inerter_velocity", "flywheel_displacement",
            "flywheel_velocity")
# RigEffects with a hardening TMD spring (no dry friction): an S-curve near 209-211 rpm
HARD = {"tmd_spring_hardening": 2.0, "friction_force": 0.0}
TIGHT = SteadyStateOptions(rtol=1e-10)


def _ratio(I: float) -> float:
    return float(frc.ratios_for_inertances([I])[0])


def _pointwise(speeds: np.ndarray, r: float, params: dict | None = None) -> np.ndarray:
    return np.array([p.amplitude_m for p in frc.frc_points(speeds, r, params, options=TIGHT)])


def test_reproduces_pointwise_frc_quick():
    speeds = np.linspace(200.0, 240.0, 5)
    r = _ratio(7.2)
    res = continue_frc(speeds, r)
    assert res.complete
    assert [p.parameter for p in res.first()] == speeds.tolist()   # requested speeds hit
    np.testing.assert_allclose(res.amplitude_m, _pointwise(speeds, r), rtol=1e-7, atol=0)
    assert res.stable.all() and not res.bifurcations        # the paper's FRCs: no folds


@pytest.mark.slow
@pytest.mark.parametrize("inertance", [2.4, 12.0])
def test_landings_on_one_flow_keep_the_amplitudes(inertance):
    """At 1 rpm most landings end on the Newton step from one variational flow, their
    extrema moved by the flow's extremum sensitivities (no verifying period): the FRC still
    equals the point-wise one at Newton tolerance 1e-10 to 1e-7, and both kinds of landing
    occur."""
    speeds = np.linspace(150.0, 250.0, 101)
    r = _ratio(inertance)
    res = continue_frc(speeds, r)
    iterations = [p.iterations for p in res.first()]
    assert iterations.count(1) >= 20 and sum(i >= 2 for i in iterations) >= 20
    np.testing.assert_allclose(res.amplitude_m, _pointwise(speeds, r), rtol=1e-7, atol=0)


@pytest.mark.slow
@pytest.mark.parametrize("inertance", PAPER_INERTANCES)
def test_reproduces_pointwise_frc_paper_settings(inertance):
    speeds = np.linspace(150.0, 250.0, 21)
    r = _ratio(inertance)
    res = continue_frc(speeds, r, options=ContinuationOptions(sample_branch=False))
    assert res.complete and len(res.first()) == speeds.size
    np.testing.assert_allclose(res.amplitude_m, _pointwise(speeds, r), rtol=1e-7, atol=0)
    # every branch point is on the orbit: one more period from it returns to it
    assert all(np.isfinite(p.floquet_max) and p.floquet_max < 1 for p in res.branch)


def test_multipliers_match_central_difference_monodromy():
    """The multipliers of a continued point (default tolerances, requested values 5 rpm
    apart) against the eigenvalues of a central-difference monodromy of the FMU's period
    map at solver_rtol 1e-12, at the reported orbit: within 1e-6."""
    r = _ratio(7.2)
    res = continue_frc([215.0, 220.0, 225.0], r)
    pt = res.at(225.0)[0]
    mu = central_difference_multipliers("CoupledRig", 225.0, {"cvt_ratio": r},
                                        pt.state).multipliers
    got = np.sort_complex(pt.multipliers)
    want = np.sort_complex(mu)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert pt.stable == bool(np.max(np.abs(mu)) < 1 - STABILITY_TOL)


def test_continuation_in_inertance_matches_pointwise():
    Is = [6.0, 7.2, 8.4]
    res = continue_parameter("inertance_kg", Is, 225.0, _ratio(7.2))
    want = [steady_state(225.0, _ratio(I), options=TIGHT).amplitude_m for I in Is]
    np.testing.assert_allclose(res.amplitude_m, want, rtol=1e-7, atol=0)


def test_bad_parameter_names_the_field():
    with pytest.raises(KeyError, match="no_such_parameter"):
        continue_parameter("no_such_parameter", [1.0, 2.0], 200.0, _ratio(7.2))
    with pytest.raises(ValueError, match="ds"):
        ContinuationOptions(ds=-1.0)


# -- the hardening spring: an S-curve ----------------------------------------------------

@pytest.fixture(scope="module")
def s_curve():
    speeds = np.arange(150.0, 212.01, 2.0)
    return continue_frc(speeds, _ratio(7.2), HARD, identifier="RigEffects",
                        inactive_states=INACTIVE,
                        options=ContinuationOptions(sample_branch=False))


def _swept_amplitude(speed: float, start: dict) -> tuple[float, dict]:
    """Brute force: time-stepping at ``speed`` from the orbit ``start`` (the previous
    point of a sweep); only a stable orbit is reached."""
    st = steady_state(speed, _ratio(7.2), HARD, identifier="RigEffects",
                      method="time-stepping", initial_state=start,
                      inactive_states=INACTIVE,
                      options=SteadyStateOptions(rtol=1e-4, max_periods=3000))
    return st.amplitude_m, st.initial_state


def _sweep(speeds: list[float], start: dict) -> tuple[float, dict]:
    """A brute-force sweep over ``speeds``, each point from the previous one's orbit."""
    amp = float("nan")
    for s in speeds:
        amp, start = _swept_amplitude(s, start)
    return amp, start


@pytest.mark.slow
def test_s_curve_two_folds_against_brute_force_sweeps(s_curve):
    folds = [b for b in s_curve.folds() if 205.0 < b.parameter < 212.0]
    assert len(folds) == 2, [b.parameter for b in s_curve.bifurcations]
    upper, lower = folds                              # the branch turns back, then up
    assert upper.parameter > lower.parameter
    for b in folds:
        assert b.bracket[1] - b.bracket[0] <= 0.1
    up_start = s_curve.at(210.0)[0]                   # the up-sweep's orbit
    low_start = s_curve.at(210.0)[-1]                 # the orbit beyond the second fold
    assert abs(up_start.amplitude_m / low_start.amplitude_m - 1) > 0.1
    # up-sweep in fine steps: the first orbit survives 0.1 rpm below the first fold and
    # jumps 0.1 rpm above it
    f_up = upper.parameter
    a_below, orbit = _sweep([210.4, 210.7, f_up - 0.2, f_up - 0.1], up_start.state)
    a_above, _ = _swept_amplitude(f_up + 0.1, orbit)
    assert abs(a_below / upper.point.amplitude_m - 1) < 0.05
    assert abs(a_above / a_below - 1) > 0.1
    # down-sweep: the last orbit survives 0.1 rpm above the second fold, not below
    f_lo = lower.parameter
    a_above, orbit = _sweep([209.7, 209.4, f_lo + 0.2, f_lo + 0.1], low_start.state)
    a_below, _ = _swept_amplitude(f_lo - 0.1, orbit)
    assert abs(a_above / lower.point.amplitude_m - 1) < 0.05
    assert abs(a_below / a_above - 1) > 0.1


@pytest.mark.slow
def test_s_curve_middle_branch_unstable_outer_stable(s_curve):
    folds = [b for b in s_curve.folds() if 205.0 < b.parameter < 212.0]
    s_up, s_low = folds[0].point.arclength, folds[1].point.arclength
    p_up, p_low = folds[0].parameter, folds[1].parameter
    middle = [p for p in s_curve.branch if s_up < p.arclength < s_low]
    # the outer branches, 0.05 rpm away from the folds (where a multiplier nears 1)
    before = [p for p in s_curve.branch
              if 205.0 < p.parameter < p_up - 0.05 and p.arclength < s_up]
    after = [p for p in s_curve.branch
             if p_low + 0.05 < p.parameter < 210.5 and p.arclength > s_low]
    assert middle and before and after
    assert not any(p.stable for p in middle)
    assert all(p.stable for p in before + after)
    # beyond, a real multiplier crosses +1 while the speed goes on rising: a branch point
    # (not a fold), after which the continued orbit is unstable
    bps = [b for b in s_curve.bifurcations if b.kind == "branch-point" and b.parameter > p_low
           and b.point.arclength > s_low]
    assert bps, [(b.kind, b.parameter) for b in s_curve.bifurcations]
    assert not any(p.stable for p in s_curve.branch if p.arclength > bps[0].point.arclength
                   and p.parameter <= 212.0)
    assert len(s_curve.at(210.0)) == 3                # three coexisting orbits at 210 rpm
    assert [p.stable for p in s_curve.at(210.0)] == [True, False, True]


def test_frc_verb_writes_stability(tmp_path):
    out = tmp_path / "frc"
    assert cli.main(["frc", "--inertance", "7.2", "--speeds", "210", "230", "10", "--out",
                     str(out)]) == 0
    doc = json.loads((out / "frc.json").read_text())
    assert doc["method"] == "continuation" and doc["stable"] == [True] * 3
    assert len(doc["multipliers_abs"][0]) == 3 and max(doc["multipliers_abs"][0]) < 1
    head = (out / "frc.csv").read_text().splitlines()[0]
    assert head.startswith("speed_rpm,amplitude_m,stable,floquet_max")
    assert (out / "frc.png").stat().st_size > 0 and (out / "branch.csv").exists()


def test_recorded_flow_is_the_one_step_flow_with_the_extrema_of_its_period():
    """The corrector's last integration: a variational period asked for its orbit record
    is the same single doStep as the plain flow (bitwise the same end state and monodromy)
    and carries the extrema the solver tracked over it: those of x agree with the Hermite
    interpolant of (x, v) sampled at 2000 communication points to 1e-8 of the range."""
    r = _ratio(7.2)
    inst = fmus.Instance("CoupledRig")
    try:
        pm = FmuPeriodMap(inst, 197.0, {"cvt_ratio": r}, state_names("CoupledRig"))
        z = np.zeros(len(pm.states))
        for _ in range(40):
            z = pm(z)
        one, recorded = pm.flow(z), pm.flow(z, samples=48)
        t, Z = pm.sample(z, 2000)
    finally:
        inst.free()
    assert one.samples is None and isinstance(recorded.samples, Extrema)
    np.testing.assert_array_equal(recorded.z_end, one.z_end)
    np.testing.assert_array_equal(recorded.monodromy, one.monodromy)
    ix, iv = pm.states.index("x"), pm.states.index("v")
    lo, hi = hermite_extrema(t, Z[:, ix], Z[:, iv])
    span = hi - lo
    assert abs(recorded.samples.hi[ix] - hi) < 1e-8 * span
    assert abs(recorded.samples.lo[ix] - lo) < 1e-8 * span


def test_stale_monodromy_between_refreshes():
    """refresh_every = 3: the same orbits and amplitudes; a point without its own flow
    reports the multipliers of the last refreshed one, and stability agrees with the
    refreshed-everywhere branch (every |mu| stays well inside the unit circle here)."""
    speeds = np.linspace(210.0, 230.0, 11)
    r = _ratio(7.2)
    every = continue_frc(speeds, r)
    some = continue_frc(speeds, r, options=ContinuationOptions(refresh_every=3))
    np.testing.assert_allclose(some.amplitude_m, every.amplitude_m, rtol=1e-7, atol=0)
    np.testing.assert_array_equal(some.stable, every.stable)
    mus = [p.multipliers for p in some.first()]
    repeated = sum(np.array_equal(a, b) for a, b in zip(mus, mus[1:], strict=False))
    assert repeated >= 3                       # stale points carry the last multipliers
    fresh = [p.floquet_max for p in every.first()]
    stale = [p.floquet_max for p in some.first()]
    assert np.max(np.abs(np.subtract(fresh, stale))) < 0.05
