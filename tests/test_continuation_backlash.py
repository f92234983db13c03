"""Continuation of the backlash FRC (RigEffects ``backlash_half_gap``).

A 3 mm half gap (6 mm play) in the rack-and-pinion, the contact defaults (k_c = 1e5 N/m,
c_c = 300 N s/m, eps = 0.3 mm) and the TMD's dry friction at its default (11 N), I = 7.2 kg:
the pinion is its own degree of freedom, so ``inerter_*`` stay active and only the
flywheel states (no belt elasticity) are inactive. The backlash moves the FRC by up to
~60 % against the rigid rack (230-250 rpm) and bends no fold into it: one stable orbit
per speed over 150-250 rpm (docs/continuation.md, "Backlash").

Oracles: point-wise shooting (an independent Newton solve per speed from the linear
steady state), brute-force time-stepping up and down sweeps (each speed from the previous
orbit: hysteresis would show as the two sweeps disagreeing) and a central-difference
monodromy of the period map for the multipliers of the pinion states.
"""

from __future__ import annotations

import numpy as np
import pytest

from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis import frc
from pyfmu_wrapper.analysis.continuation import (
    STABILITY_TOL,
    ContinuationOptions,
    ContinuationResult,
    continue_frc,
)
from pyfmu_wrapper.analysis.period_map import FmuPeriodMap, central_monodromy, state_names
from pyfmu_wrapper.analysis.steady_state import SteadyStateOptions, steady_state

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


def _sweep(speeds: list[float], start: dict[str, float] | None) -> list[float]:
    """Brute force: time-stepping at each speed from the previous speed's orbit (the first
    from ``start``, None: the linear steady state); only stable orbits are reached."""
    amps = []
    for s in speeds:
        st = steady_state(s, R, BACKLASH, identifier="RigEffects", method="time-stepping",
                          initial_state=start, inactive_states=INACTIVE, options=SWEEP)
        assert st.converged, s
        amps.append(st.amplitude_m)
        start = st.initial_state
    return amps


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
    up = _sweep(speeds, None)
    down = _sweep(speeds[::-1], None)[::-1]
    np.testing.assert_allclose(up, backlash_frc.amplitude_m, rtol=1e-5, atol=0)
    np.testing.assert_allclose(down, backlash_frc.amplitude_m, rtol=1e-5, atol=0)


@pytest.mark.slow
def test_backlash_multipliers_match_central_difference_monodromy(backlash_frc):
    """The multipliers the continuation reports at 200 rpm (variational equations of all
    eight states, the pinion's included) against the eigenvalues of a central-difference
    monodromy of the FMU's period map at solver_rtol 1e-12: within 1e-6."""
    pt = backlash_frc.at(200.0)[0]
    inst = fmus.Instance("RigEffects")
    try:
        pm = FmuPeriodMap(inst, 200.0, {"cvt_ratio": R, "solver_rtol": 1e-12, **BACKLASH},
                          state_names("RigEffects"))
        z = np.array([pt.state[s] for s in pm.states])
        np.testing.assert_allclose(pm(z), z, rtol=0, atol=1e-7 * np.max(np.abs(z)))
        M = central_monodromy(pm, z, np.maximum(np.abs(z), 1e-3 * np.max(np.abs(z))))
    finally:
        inst.free()
    mu = np.linalg.eigvals(M)
    np.testing.assert_allclose(np.sort_complex(pt.multipliers), np.sort_complex(mu),
                               rtol=0, atol=1e-6)
    assert pt.stable == bool(np.max(np.abs(mu)) < 1 - STABILITY_TOL)
    # the pinion's coordinates enter the monodromy (a column a relaxed state would not have)
    iq = pm.states.index("inerter_displacement")
    assert np.max(np.abs(M[:, iq])) > 1e-3


# -- the small S-curve near the free rack's resonance (sqrt(k/m): 291 rpm) -------------

@pytest.fixture(scope="module")
def near_free_rack() -> ContinuationResult:
    """284-290 rpm in steps of at most 0.05 (scaled arclength): with the default ds_max the
    corrector steps from the upper branch onto the lower one across this fold."""
    return continue_frc(np.arange(284.0, 290.01, 1.0), R, BACKLASH, identifier="RigEffects",
                        inactive_states=INACTIVE,
                        options=ContinuationOptions(ds=0.05, ds_max=0.05, sample_branch=True))


@pytest.mark.slow
def test_backlash_fold_near_free_rack_against_brute_force(near_free_rack):
    """Where the rack alone would resonate, the backlash bends the FRC into a narrow
    S: the continued fold is where a brute-force up-sweep (fine steps, each from the
    previous orbit) leaves the upper orbit, to 0.1 rpm; a down-sweep reaches a third orbit
    at 286.8 rpm, distinct from the continued upper (stable) and middle (unstable) ones."""
    folds = [b for b in near_free_rack.folds() if 286.0 < b.parameter < 288.0]
    assert folds, [(b.kind, b.parameter) for b in near_free_rack.bifurcations]
    fold = folds[0]
    assert fold.bracket[1] - fold.bracket[0] <= 0.1
    f = fold.parameter
    s_fold = fold.point.arclength
    upper = [p for p in near_free_rack.branch if p.arclength < s_fold and p.parameter > 285.0]
    middle = [p for p in near_free_rack.branch
              if p.arclength > s_fold and p.parameter < f - 0.05]
    assert upper and middle
    assert all(p.stable for p in upper if p.parameter < f - 0.05)
    assert not any(p.stable for p in middle)
    a_below, a_above = _sweep([286.5, 286.8, f - 0.2, f - 0.1, f + 0.1],
                              near_free_rack.at(286.0)[0].state)[-2:]
    assert abs(a_below / fold.point.amplitude_m - 1) < 0.01
    assert a_above < a_below * (1 - 0.01)            # the jump: 1.7 %
    # three orbits at 286.8 rpm: continued upper and middle, swept lower
    lower = _sweep([288.0, 287.6, 287.2, 287.0, 286.8], None)[-1]
    here = [p for p in near_free_rack.branch if abs(p.parameter - 286.8) < 0.03]
    a_up = min((p for p in here if p.stable), key=lambda p: abs(p.parameter - 286.8))
    a_mid = min((p for p in here if not p.stable), key=lambda p: abs(p.parameter - 286.8))
    assert lower < a_mid.amplitude_m * (1 - 1e-3) < a_up.amplitude_m * (1 - 2e-3)
