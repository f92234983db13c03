"""Continuation of the backlash FRC (RigEffects ``backlash_half_gap``).

A 3 mm half gap (6 mm play) in the rack-and-pinion, the contact defaults (k_c = 1e5 N/m,
c_c = 300 N s/m, eps = 0.3 mm) and the TMD's dry friction at its default (11 N), I = 7.2 kg:
the pinion is its own degree of freedom, so ``inerter_*`` stay active and only the
flywheel states (no belt elasticity) are inactive. Over 150-250 rpm the backlash moves the
FRC by up to ~60 % against the rigid rack (230-250 rpm) and bends no fold into it: one
stable orbit per speed. Near the free rack's resonance (sqrt(k/m), 291 rpm) it bends the
FRC into a narrow S with folds at 287.09 and 286.31 rpm, the two stable orbits 1.5 %
apart in main-mass amplitude (docs/continuation.md, "Backlash").

Oracles: point-wise shooting (an independent Newton solve per speed from the linear
steady state), brute-force time-stepping up and down sweeps (each speed from the previous
orbit: only stable orbits are reached, a fold or loss of stability shows as a jump) and a
central-difference monodromy of the period map for the multipliers of the pinion states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from pyfmu_wrapper.analysis import frc
from pyfmu_wrapper.analysis.continuation import (
    STABILITY_TOL,
    Bifurcation,
    BranchPoint,
    ContinuationOptions,
    ContinuationResult,
    continue_frc,
)
from pyfmu_wrapper.analysis.steady_state import SteadyStateOptions, steady_state
from tests.reference.floquet import central_difference_multipliers

BACKLASH = {"backlash_half_gap": 0.003}
INACTIVE = ("flywheel_displacement", "flywheel_velocity")
RIGID_INACTIVE = INACTIVE + ("inerter_displacement", "inerter_velocity")
TIGHT = SteadyStateOptions(rtol=1e-10)
SWEEP = SteadyStateOptions(rtol=1e-7, max_periods=3000)
SPEEDS = np.arange(150.0, 250.01, 10.0)


def _ratio(I: float) -> float:
    return float(frc.ratios_for_inertances([I])[0])


R = _ratio(7.2)


def _continued(speeds: np.ndarray) -> ContinuationResult:
    return continue_frc(speeds, R, BACKLASH, identifier="RigEffects",
                        inactive_states=INACTIVE)


def _pointwise(speeds: np.ndarray, params: dict, inactive: tuple[str, ...]) -> np.ndarray:
    return np.array([steady_state(float(s), R, params, identifier="RigEffects",
                                  inactive_states=inactive, options=TIGHT).amplitude_m
                     for s in speeds])


@dataclass
class Sweep:
    """A brute-force sweep: the amplitude at each speed [m], whether time-stepping settled
    there, and the last orbit's states (the start of a continued sweep)."""

    amplitude_m: list[float]
    converged: list[bool]
    last_state: dict[str, float]


def _sweep(speeds: list[float], start: dict[str, float] | None) -> Sweep:
    """Brute force: time-stepping at each speed from the previous speed's orbit (the first
    from ``start``, None: the linear steady state); only stable orbits are reached."""
    amps, settled = [], []
    for s in speeds:
        st = steady_state(float(s), R, BACKLASH, identifier="RigEffects",
                          method="time-stepping", initial_state=start,
                          inactive_states=INACTIVE, options=SWEEP)
        amps.append(st.amplitude_m)
        settled.append(st.converged)
        start = st.initial_state
    return Sweep(amps, settled, dict(start or {}))


@pytest.fixture(scope="module")
def backlash_frc() -> ContinuationResult:
    return _continued(SPEEDS)


def test_backlash_frc_reproduces_pointwise_quick():
    speeds = np.array([195.0, 200.0, 205.0])
    res = _continued(speeds)
    assert res.complete
    assert [p.parameter for p in res.first()] == speeds.tolist()
    np.testing.assert_allclose(res.amplitude_m, _pointwise(speeds, BACKLASH, INACTIVE),
                               rtol=1e-7, atol=0)
    # the pinion moves: its own DOF, not relaxed to zero
    assert all(abs(p.state["inerter_velocity"]) > 1e-3 for p in res.first())


@pytest.mark.slow
def test_backlash_frc_matches_pointwise_shooting(backlash_frc):
    res = backlash_frc
    assert res.complete and len(res.first()) == SPEEDS.size
    np.testing.assert_allclose(res.amplitude_m, _pointwise(SPEEDS, BACKLASH, INACTIVE),
                               rtol=1e-7, atol=0)
    # the backlash is a real nonlinearity here: against the rigid rack (same FMU, gap 0)
    rigid = _pointwise(SPEEDS, {}, RIGID_INACTIVE)
    change = np.abs(res.amplitude_m / rigid - 1)
    assert change.max() > 0.3 and change.min() < 0.02
    # one stable orbit per speed: no fold, no branch point, no period doubling
    assert not res.bifurcations, [(b.kind, b.parameter) for b in res.bifurcations]
    assert all(len(res.at(s)) == 1 for s in SPEEDS)
    assert all(p.stable for p in res.branch)


@pytest.mark.slow
def test_backlash_frc_against_brute_force_sweeps(backlash_frc):
    """Up- and down-sweeps by time-stepping (each from the previous orbit) land on the
    continued orbits at every requested speed: no hysteresis, so no coexisting stable
    orbits the continuation could have missed. Time-stepping to an estimated scaled
    distance of 1e-7 from the orbit gives the amplitude to ~1e-6; asserted to 1e-5."""
    speeds = SPEEDS.tolist()
    up, down = _sweep(speeds, None), _sweep(speeds[::-1], None)
    assert all(up.converged) and all(down.converged)
    up, down = up.amplitude_m, down.amplitude_m[::-1]
    np.testing.assert_allclose(up, backlash_frc.amplitude_m, rtol=1e-5, atol=0)
    np.testing.assert_allclose(down, backlash_frc.amplitude_m, rtol=1e-5, atol=0)


@pytest.mark.slow
def test_backlash_multipliers_match_central_difference_monodromy(backlash_frc):
    """The multipliers the continuation reports at 200 rpm (variational equations of all
    eight states, the pinion's included) against the eigenvalues of a central-difference
    monodromy of the FMU's period map at solver_rtol 1e-12: within 1e-6."""
    pt = backlash_frc.at(200.0)[0]
    cd = central_difference_multipliers("RigEffects", 200.0, {"cvt_ratio": R, **BACKLASH},
                                        pt.state)
    mu = cd.multipliers
    np.testing.assert_allclose(np.sort_complex(pt.multipliers), np.sort_complex(mu),
                               rtol=0, atol=1e-6)
    assert pt.stable == bool(np.max(np.abs(mu)) < 1 - STABILITY_TOL)
    # the pinion's coordinates enter the monodromy (a column a relaxed state would not have)
    iq = cd.states.index("inerter_displacement")
    assert np.max(np.abs(cd.monodromy[:, iq])) > 1e-3


# -- the S-curve near the free rack's resonance (sqrt(k/m): 291 rpm) --------------------
#
# Below 291 rpm the rack swings ~6 mm (twice the half gap) and the engaged share of each
# period, i.e. the inertance the rack carries, grows with the amplitude: the effective
# frequency falls with amplitude and the FRC bends back into a narrow S between
# 286.31 and 287.09 rpm. Its middle branch is short in arclength, and the turn at the
# lower fold is sharp: ds_max = 0.05 keeps the corrector on the branch (with the default
# it can step across the S onto the lower branch), ds_min = 1e-7 lets it turn at that fold.

S_OPTIONS = ContinuationOptions(ds=0.05, ds_max=0.05, ds_min=1e-7, sample_branch=True)
S_RANGE = (286.0, 287.5)


@pytest.fixture(scope="module")
def s_curve() -> ContinuationResult:
    return continue_frc(np.arange(284.0, 290.01, 1.0), R, BACKLASH, identifier="RigEffects",
                        inactive_states=INACTIVE, options=S_OPTIONS)


def _s_folds(res: ContinuationResult) -> list[Bifurcation]:
    return [b for b in res.folds() if S_RANGE[0] < b.parameter < S_RANGE[1]]


def _lower_branch_regains_stability(res: ContinuationResult) -> tuple[BranchPoint,
                                                                      BranchPoint]:
    """(last unstable, first stable) point of the lower branch beyond the lower fold."""
    lower_fold = _s_folds(res)[1]
    lower = [p for p in res.branch
             if p.arclength > lower_fold.point.arclength and p.parameter < S_RANGE[1]]
    k = max(i for i, p in enumerate(lower) if not p.stable)
    return lower[k], lower[k + 1]


def _amplitude_on(points: list[BranchPoint], speed: float) -> float:
    """Amplitude [m] at ``speed`` interpolated linearly along a run of branch points on
    which the speed is monotone (0.05 rpm apart here)."""
    pts = sorted(points, key=lambda p: p.parameter)
    par = [p.parameter for p in pts]
    assert par[0] <= speed <= par[-1], speed
    return float(np.interp(speed, par, [p.amplitude_m for p in pts]))


@pytest.mark.slow
def test_s_curve_two_folds(s_curve):
    assert s_curve.complete
    folds = _s_folds(s_curve)
    assert len(folds) == 2, [(b.kind, b.parameter) for b in s_curve.bifurcations]
    upper, lower = folds                              # the branch turns back, then up
    assert upper.parameter > lower.parameter + 0.5
    for b in folds:
        assert b.bracket[1] - b.bracket[0] <= 0.1
    # at the folds a real multiplier is 1 (its distance from 1 is the bracket's doing)
    for b in folds:
        real = b.point.multipliers[np.isreal(b.point.multipliers)].real
        assert np.min(np.abs(real - 1)) < 0.05


@pytest.mark.slow
def test_s_curve_middle_branch_unstable_outer_stable(s_curve):
    upper, lower = _s_folds(s_curve)
    s_up, s_lo = upper.point.arclength, lower.point.arclength
    middle = [p for p in s_curve.branch if s_up < p.arclength < s_lo]
    before = [p for p in s_curve.branch
              if p.arclength < s_up and 284.0 <= p.parameter < upper.parameter - 0.05]
    last_unstable, first_stable = _lower_branch_regains_stability(s_curve)
    after = [p for p in s_curve.branch
             if p.arclength >= first_stable.arclength and p.parameter <= 290.0]
    assert middle and before and after
    assert not any(p.stable for p in middle)
    # the middle branch: one real multiplier outside the unit circle (saddle)
    assert all(np.isreal(p.multipliers[0]) and p.multipliers[0].real > 1 for p in middle
               if p.parameter < upper.parameter - 0.05 and p.parameter > lower.parameter + 0.05)
    assert all(p.stable for p in before + after)
    # the lower branch leaves the lower fold stable only for a moment: a complex pair
    # is outside the unit circle up to ~286.6 rpm (not located: a Neimark-Sacker pair)
    mu = last_unstable.multipliers[0]
    assert np.iscomplex(mu) and abs(mu) > 1
    assert lower.parameter + 0.1 < first_stable.parameter < upper.parameter - 0.1
    assert first_stable.parameter - last_unstable.parameter <= 0.1
    orbits = s_curve.at(287.0)                        # three coexisting orbits
    assert [p.stable for p in orbits] == [True, False, True]
    amps = [p.amplitude_m for p in orbits]
    assert amps[0] > amps[1] > amps[2]
    assert amps[0] / amps[2] - 1 > 0.01              # 1.5 % apart


@pytest.mark.slow
def test_s_curve_against_brute_force_sweeps(s_curve):
    """Brute force, each speed from the previous orbit. Up: the upper orbit is kept
    0.1 rpm below the upper fold and left 0.1 rpm above it. Down: the lower orbit is kept
    0.1 rpm above the speed where the continued lower branch turns stable; 0.1 rpm below
    it time-stepping settles on no periodic orbit within 3000 periods (the complex pair
    outside the unit circle), and 0.05 rpm above the lower fold it lands on the continued
    upper orbit. The lower fold itself is out of the brute force's reach: the lower branch
    is stable for only ~2e-3 rpm next to it. At 286 and 287 rpm the sweeps land on the
    continued orbits (the up-sweep's at 286, the outer two of the three at 287)."""
    upper, lower = _s_folds(s_curve)
    f_up = upper.parameter
    up = _sweep([286.0, 286.5, 286.8, f_up - 0.2, f_up - 0.1, 287.0, f_up + 0.1],
                s_curve.at(285.0)[0].state)
    assert all(up.converged)
    a_below, a_above = up.amplitude_m[4], up.amplitude_m[6]
    upper_run = [p for p in s_curve.branch if p.arclength <= upper.point.arclength]
    assert abs(a_below / _amplitude_on(upper_run, f_up - 0.1) - 1) < 1e-3
    assert a_above < a_below * (1 - 0.01)

    _, first_stable = _lower_branch_regains_stability(s_curve)
    p_ns = first_stable.parameter
    down = _sweep([288.0, 287.6, 287.2, 287.0, p_ns + 0.2, p_ns + 0.1], None)
    assert all(down.converged)
    lower_run = [p for p in s_curve.branch if p.arclength >= first_stable.arclength]
    assert abs(down.amplitude_m[-1] / _amplitude_on(lower_run, p_ns + 0.1) - 1) < 1e-3
    unsettled = _sweep([p_ns - 0.1], down.last_state)
    assert not unsettled.converged[0]
    jumped = _sweep([lower.parameter + 0.05], down.last_state)
    assert jumped.converged[0]
    assert abs(jumped.amplitude_m[0] / _amplitude_on(upper_run, lower.parameter + 0.05)
               - 1) < 1e-3
    assert jumped.amplitude_m[0] > down.amplitude_m[-1] * (1 + 0.01)

    orbits = s_curve.at(287.0)
    np.testing.assert_allclose([up.amplitude_m[0], up.amplitude_m[5], down.amplitude_m[3]],
                               [s_curve.at(286.0)[0].amplitude_m, orbits[0].amplitude_m,
                                orbits[-1].amplitude_m], rtol=1e-5, atol=0)


@pytest.mark.slow
def test_s_curve_stable_branches_match_time_stepping(s_curve):
    """Off the S, at requested speeds on both sides, the continued amplitudes equal
    time-stepping from the linear steady state to 1e-5."""
    speeds = [284.0, 285.0, 288.0, 289.0, 290.0]
    got = [s_curve.at(s)[0].amplitude_m for s in speeds]
    want = [_sweep([s], None).amplitude_m[0] for s in speeds]
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=0)
