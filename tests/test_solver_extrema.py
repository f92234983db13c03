"""State extrema tracked by the FMUs' solver (solver_extrema, outputs state_max_* /
state_min_*): against the orbit sampled at dense communication points and the states
themselves; switching them on leaves every other output bitwise unchanged; interfaces and
models without them refuse the switch."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis.period_map import FmuPeriodMap, near_orbit, state_names
from pyfmu_wrapper.analysis.steady_state import hermite_extrema

# (model, speed, settings, communication points of the dense reference)
CASES = [("CoupledRig", 196.0, {"cvt_ratio": 1.2}, 2000),
         ("CoupledRig", 240.0, {"cvt_ratio": 0.7}, 2000),
         ("MainStructure", 210.0, {"tmd_force": 0.0}, 2000),
         ("RigEffects", 205.0, {"cvt_ratio": 1.0, "belt_mode_frequency": 40.0,
                                "backlash_half_gap": 1e-3}, 4000)]


POSITION_VELOCITY = (("x", "v"), ("relative_displacement", "relative_velocity"),
                     ("inerter_displacement", "inerter_velocity"))


def _outputs(inst: fmus.Instance, n: int) -> tuple[np.ndarray, np.ndarray]:
    width = len(str(n - 1))
    lo = inst.get(*[f"state_min_{i:0{width}d}" for i in range(n)])
    hi = inst.get(*[f"state_max_{i:0{width}d}" for i in range(n)])
    return np.array(lo), np.array(hi)


@pytest.mark.parametrize("ident, speed, fixed, dense", CASES)
def test_extrema_over_a_period_match_a_densely_sampled_orbit(ident, speed, fixed,
                                                             dense) -> None:
    inst = fmus.Instance(ident)
    try:
        pm = FmuPeriodMap(inst, speed, fixed, state_names(ident))
        z = near_orbit(pm, 30)
        pm(z)
        lo, hi = _outputs(inst, len(z))
        ext = pm.extrema()
        t, Z = pm.sample(z, dense)
    finally:
        inst.free()
    np.testing.assert_array_equal(ext.lo, lo)
    np.testing.assert_array_equal(ext.hi, hi)
    span = np.maximum(Z.max(axis=0) - Z.min(axis=0), 1e-12)
    # every state: the dense samples lie inside the tracked range
    assert np.all(Z.max(axis=0) <= hi + 1e-9 * span)
    assert np.all(Z.min(axis=0) >= lo - 1e-9 * span)
    # displacements: the extrema of the Hermite interpolant of the dense samples with
    # their velocities (an independent implementation, error ~ (2 pi / n)^4 / 384)
    for pos, vel in POSITION_VELOCITY:
        if pos in pm.states:
            i, j = pm.states.index(pos), pm.states.index(vel)
            ref_lo, ref_hi = hermite_extrema(t, Z[:, i], Z[:, j])
            assert abs(hi[i] - ref_hi) < 1e-8 * span[i], (pos, hi[i], ref_hi)
            assert abs(lo[i] - ref_lo) < 1e-8 * span[i], (pos, lo[i], ref_lo)


def test_extrema_leave_the_states_and_outputs_bitwise_unchanged() -> None:
    got = []
    for on in (False, True):
        with fmus.Instance("CoupledRig") as inst:
            inst.initialize({"cvt_ratio": 1.1, "speed_rpm": 205.0, "solver_extrema": on,
                             "x": 1e-3})
            for k in range(5):
                inst.fmu.doStep(0.05 * k, 0.05)
            names = [n for n, v in inst.info.variables.items()
                     if v.type == "Real" and not n.startswith(("state_max", "state_min"))]
            got.append(np.array(inst.get(*names)))
            if on:
                lo, hi = _outputs(inst, 4)
                x = inst.get("x", "v", "relative_displacement", "relative_velocity")
                assert np.all(lo <= x) and np.all(x <= hi) and np.all(lo < hi)
            else:
                assert not np.any(np.concatenate(_outputs(inst, 4)))
    np.testing.assert_array_equal(got[0], got[1])


def test_models_without_extrema_outputs_refuse_the_switch() -> None:
    with fmus.Instance("CVTController") as inst:
        with pytest.raises(FMICallException, match="solver_extrema = true: this model has no"):
            inst.initialize({"solver_extrema": True})


def test_model_exchange_refuses_the_switch() -> None:
    with fmus.Instance("CoupledRig", "ME") as inst:
        with pytest.raises(FMICallException, match="solver_extrema = true needs a Co-Sim"):
            inst.initialize({"solver_extrema": True})


@pytest.mark.parametrize("ident, speed, fixed", [
    ("CoupledRig", 196.0, {"cvt_ratio": 1.2}), ("CoupledRig", 250.0, {"cvt_ratio": 1.39}),
    ("MainStructure", 210.0, {"tmd_force": 0.0})])
def test_extremum_sensitivities_match_central_differences_of_the_extrema(ident, speed,
                                                                          fixed) -> None:
    """With solver_sensitivities the FMU also reports d extremum / d z0 (row i of the
    monodromy at the extremum's time): against central differences of the tracked extrema
    in each initial state, to 3e-4 of the largest entry (scaled by the states' magnitudes
    and the extrema's ranges; the differences' own noise at rtol 1e-10 is ~1e-5)."""
    inst = fmus.Instance(ident)
    try:
        pm = FmuPeriodMap(inst, speed, {**fixed, "solver_rtol": 1e-10}, state_names(ident))
        z = pm(near_orbit(pm, 40))
        ext = pm.flow(z, samples=48).samples
        assert ext.d_lo is not None and ext.d_hi is not None
        n = z.size
        nom = np.maximum(np.abs(z), 1e-3 * np.max(np.abs(z)))
        fd_lo, fd_hi = np.empty((n, n)), np.empty((n, n))
        for j in range(n):
            d = 1e-6 * nom[j]
            zp, zm = z.copy(), z.copy()
            zp[j] += d
            zm[j] -= d
            pm(zp)
            ep = pm.extrema()
            pm(zm)
            em = pm.extrema()
            fd_lo[:, j] = (ep.lo - em.lo) / (zp[j] - zm[j])
            fd_hi[:, j] = (ep.hi - em.hi) / (zp[j] - zm[j])
    finally:
        inst.free()
    w = nom[None, :] / (ext.hi - ext.lo)[:, None]
    for got, ref in ((ext.d_lo, fd_lo), (ext.d_hi, fd_hi)):
        assert np.max(np.abs((got - ref) * w)) < 3e-4 * np.max(np.abs(ref * w))
    # first order: the extrema from z + dz
    dz = 1e-5 * nom * np.array([1.0, -1.0] * (n // 2))
    moved = ext.moved(dz)
    inst = fmus.Instance(ident)
    try:
        pm = FmuPeriodMap(inst, speed, {**fixed, "solver_rtol": 1e-10}, state_names(ident))
        pm(z + dz)
        there = pm.extrema()
    finally:
        inst.free()
    span = ext.hi - ext.lo
    assert np.max(np.abs(moved.hi - there.hi) / span) < 1e-8
    assert np.max(np.abs(moved.lo - there.lo) / span) < 1e-8
