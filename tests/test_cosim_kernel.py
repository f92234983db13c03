"""The co-simulation master's native loop (pyfmu_wrapper.cosim_kernel) against its Python
loop, which stays the reference: bitwise the same records, counters and switching signature
for every scheme, with and without friction; runs split over several calls; an FMU error in
the loop is the Python loop's CouplingError. And the period map built on it: moved in place
= built anew; the piecewise-smooth co-simulated branch continued through its switches."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pyfmu_wrapper import cosim_kernel, master, relations
from pyfmu_wrapper.analysis.continuation import continue_frc, continue_parameter
from pyfmu_wrapper.analysis.period_map import CORE_STATES, CosimPeriodMap
from pyfmu_wrapper.analysis.steady_state import CosimOptions, steady_state

START = {"x": 1e-3, "v": 0.0, "relative_displacement": 1e-3, "relative_velocity": 0.0}


def _ratio() -> float:
    return relations.ratio_for_inertance(7.2)


def _run(native: bool, scheme: str, tmd: dict | None = None,
         cuts: tuple[float, ...] = (1.3, 2.0)) -> tuple[list[dict], master.CoSimStats]:
    with master.CoSimPair(master.scheme_options(scheme, h=1e-3), tmd_params=tmd,
                          native=native) as pair:
        assert pair.native is native
        pair.reset(200.0, _ratio(), initial_state=START)
        recs = [pair.run(t, record_every=every) for t, every in zip(cuts, (7, 3), strict=True)]
        return recs, dataclasses.replace(pair.stats)


def test_kernel_is_available_in_the_checkout():
    assert cosim_kernel.load() is not None, cosim_kernel.unavailable_reason()
    assert cosim_kernel.library_path().is_file()


@pytest.mark.parametrize("scheme", master.SCHEMES)
@pytest.mark.parametrize("tmd", [None, {"friction_force": 0.0}], ids=["friction", "smooth"])
def test_native_loop_is_bitwise_the_python_loop(scheme: str, tmd: dict | None):
    py, py_stats = _run(False, scheme, tmd)
    c, c_stats = _run(True, scheme, tmd)
    for a, b in zip(py, c, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert c_stats == py_stats
    if tmd is None:                        # dry friction: reversals were refined
        assert py_stats.refined_steps > 0 and py_stats.switching != 0
    else:
        assert py_stats.refined_steps == 0 and py_stats.switching == 0


def test_environment_forces_the_python_loop(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv(cosim_kernel.ENV, "python")
    assert cosim_kernel.load() is None
    assert cosim_kernel.unavailable_reason() == f"{cosim_kernel.ENV}=python"
    with master.CoSimPair("gauss_seidel") as pair:
        assert not pair.native
    with pytest.raises(RuntimeError, match="native co-simulation loop unavailable"):
        master.CoSimPair("gauss_seidel", native=True)


def test_fmu_error_in_the_loop_is_a_coupling_error():
    """A doStep the FMU refuses (here: its time moved by a step the master did not make)
    stops the native loop with the Python loop's error naming the FMU, call and time."""
    msgs = []
    for native in (False, True):
        with master.CoSimPair("gauss_seidel", native=native) as pair:
            pair.reset(200.0, _ratio(), initial_state=START)
            pair.run(0.01)
            pair._s.step(pair.time, 1e-3)          # desynchronise MainStructure
            with pytest.raises(master.CouplingError) as err:
                pair.run(0.02)
            msgs.append(str(err.value))
    assert msgs[0] == msgs[1]
    assert msgs[1].startswith("MainStructure: fmi2DoStep(t=0.008, h=0.004) failed")


def test_period_map_moved_in_place_is_a_new_map():
    z = np.array([2e-3, 0.0, 1e-3, 0.0])
    moved = CosimPeriodMap(190.0, _ratio(), {}, 1e-3, "gauss_seidel")
    try:
        moved(z)
        moved.set_value("speed_rpm", 213.0)
        moved.set_value("cvt_ratio", relations.ratio_for_inertance(5.2))
        got = moved(z)
        steps = moved.steps
    finally:
        moved.free()
    fresh = CosimPeriodMap(213.0, relations.ratio_for_inertance(5.2), {}, 1e-3, "gauss_seidel")
    try:
        np.testing.assert_array_equal(got, fresh(z))
        assert steps == fresh.steps
    finally:
        fresh.free()


def test_coupled_jacobian_gives_the_cosim_orbits_and_close_multipliers():
    """The CoupledRig Jacobian (the default) and forward differences of the co-simulated map
    converge to the same orbits of that map; the multipliers (the rig's equations linearised
    on the orbit vs the discrete map's own) agree to the coupling error, at well under half
    the periods."""
    speeds = np.arange(200.0, 211.0, 1.0)
    coupled = continue_frc(speeds, _ratio(), path="cosim", cosim=CosimOptions())
    own = continue_frc(speeds, _ratio(), path="cosim",
                       cosim=CosimOptions(jacobian="differences"))
    assert coupled.complete and own.complete
    np.testing.assert_allclose(coupled.amplitude_m, own.amplitude_m, rtol=1e-6, atol=0)
    for a, b in zip(coupled.first(), own.first(), strict=True):
        np.testing.assert_allclose(np.abs(a.multipliers), np.abs(b.multipliers), atol=0.01)
        assert a.stable and b.stable
    assert coupled.evaluations < 0.5 * own.evaluations


def test_cosim_continuation_in_the_cvt_ratio_with_either_jacobian():
    """Continued in the CVT ratio at 210 rpm (I = 6.0-8.4 kg), the CoupledRig Jacobian
    (ratio sensitivities of its variational flow) and forward differences reach the same
    co-simulated orbits, which are the point-wise ones at the ends."""
    ratios = [relations.ratio_for_inertance(i) for i in (6.0, 7.2, 8.4)]
    got = {jac: continue_parameter("cvt_ratio", ratios, 210.0, ratios[0], path="cosim",
                                   cosim=CosimOptions(jacobian=jac))
           for jac in ("coupled", "differences")}
    assert all(r.complete for r in got.values())
    np.testing.assert_allclose(got["coupled"].amplitude_m, got["differences"].amplitude_m,
                               rtol=1e-6, atol=0)
    for k in (0, 2):
        st = steady_state(210.0, ratios[k], path="cosim", cosim=CosimOptions())
        assert abs(got["coupled"].amplitude_m[k] / st.amplitude_m - 1) < 1e-5


def test_bad_cosim_jacobian_names_the_field():
    with pytest.raises(ValueError, match="jacobian"):
        CosimOptions(jacobian="exact")


@pytest.mark.parametrize("jacobian", ["coupled", "differences"])
def test_continued_cosim_frc_passes_its_switches(jacobian: str):
    """On 1-rpm steps the co-simulated branch meets points where a friction reversal crosses
    a communication point (the macro-step map switches branch and the orbit jumps by the
    coupling error). The continuation hops them and goes on to the end of the range; where
    it lands, the orbits are the point-wise co-simulated steady states (Newton on the same
    map). A requested speed right at a switch (175 rpm here, 0.006 rpm from one) may have no
    orbit of the discrete map within the acceptance tolerance and is then left out (nan)."""
    speeds = np.arange(165.0, 186.0, 1.0)
    co = CosimOptions(h=1e-3, scheme="gauss_seidel", jacobian=jacobian)
    res = continue_frc(speeds, _ratio(), path="cosim", cosim=co)
    assert res.complete
    landed = [p.parameter for p in res.first()]
    assert len(landed) >= len(speeds) - 1 and landed[0] == 165.0 and landed[-1] == 185.0
    amp = dict(zip(speeds.tolist(), res.amplitude_m.tolist(), strict=True))
    for s in (165.0, 176.0, 185.0):
        st = steady_state(s, _ratio(), path="cosim", cosim=co)
        assert abs(amp[s] / st.amplitude_m - 1) < 1e-5, s
    assert list(CORE_STATES) == list(res.first()[0].state)
